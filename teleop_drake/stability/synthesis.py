"""Gain synthesis (docs/theory.md §7): search the four scalar IDA-PBC gains (same on both sides) for
sets the correct certificate accepts at the paper's (h, mu), rank them, confirm them.  Gains pass
in memory (:class:`.model.LoopGains`, :class:`teleop_drake.gains.GainPreset`); nothing is written
except the presets the user asks for, in the directory the user names.

Pipeline per candidate (cheap judges first, each one necessary for the next):

1. spectrum at the delay bounds (constant T = h, every vertex): abscissa < 0, else rejected;
2. frozen-inertia certificate (docs/theory.md §4);
3. for the best ``n_global`` frozen-certified sets, the global 2x2 certificate (docs/theory.md §3).

Ranking: certificate strength (global before frozen), then the slowest non-structural root (the
performance measure: a more negative spectral abscissa means faster convergence), then the margin.
Every returned set is confirmed by the spectrum on a grid of constant delays within the bounds and
by a scenario-2 simulation with random time-varying delays (:func:`confirm_by_simulation`).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import json
import math
import os
import time

import numpy as np

from teleop_drake.errors import ConfigError

from .certificate import certify
from .model import LoopGains
from .spectrum import vertex_spectra
from .uncertainty import DelayBounds, default_uncertainty

DEFAULT_GRID = {
    "position": (-1.0, -3.0, -10.0),
    "damping": (-25.0, -50.0, -100.0, -200.0),
    "coupling": (-0.1, -0.25, -0.5, -1.0),
    "integral": (-0.01, -0.03, -0.1, -0.3),
}
STRENGTH_RANK = {"global": 2, "frozen": 1, "none": 0}


@dc.dataclass
class Candidate:
    """One gain set with the verdicts of the three judges."""

    gains: LoopGains
    abscissa: float
    strength: str = "none"
    margin: float = float("nan")
    frozen: dict = dc.field(default_factory=dict)
    global_: dict = dc.field(default_factory=dict)
    spectrum_grid_max: float = float("nan")
    simulation: dict = dc.field(default_factory=dict)

    def sort_key(self):
        """Ranking key: strength (global first), slowest non-structural root, margin."""
        return (-STRENGTH_RANK[self.strength], self.abscissa, -(self.margin if math.isfinite(self.margin) else 0))

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"gains": {"local": list(self.gains.local), "remote": list(self.gains.remote)},
                "label": self.gains.label(), "strength": self.strength, "margin": self.margin,
                "abscissa_at_bounds": self.abscissa, "spectrum_grid_max_abscissa": self.spectrum_grid_max,
                "frozen": self.frozen, "global": self.global_, "simulation": self.simulation}

    def certificate_text(self, uncertain: bool, delays: DelayBounds) -> str:
        """The preset's ``certificate:`` summary."""
        sim = self.simulation
        sim_txt = (f"scenario-2 simulation {sim.get('duration', 0):g} s: {sim.get('verdict', 'not run')}, "
                   f"final |e| {sim.get('final_error_max', float('nan')):.2g} rad, final |q_dot| "
                   f"{sim.get('final_speed_max', float('nan')):.2g} rad/s") if sim else "simulation: not run"
        return (f"{self.strength} certificate ({'uncertain, relative delta_M reading' if uncertain else 'nominal'}) at "
                f"h = {delays.h_l:g}/{delays.h_r:g}, mu = {delays.mu_l:g}/{delays.mu_r:g}, margin {self.margin:.3g}; "
                f"spectral abscissa at the bounds {self.abscissa:.4g} 1/s, max over the constant-delay grid "
                f"{self.spectrum_grid_max:.4g} 1/s; {sim_txt} (teleop-drake stability synthesize)")


def candidate_grid(grid: dict | None = None) -> list:
    """All symmetric gain sets of the search grid (f21, f22, f23, f24 on both sides)."""
    grid = grid or DEFAULT_GRID
    for key in ("position", "damping", "coupling", "integral"):
        if key not in grid or not grid[key]:
            raise ConfigError(f"grid.{key}", "needs at least one value")
    return [LoopGains.symmetric(*g) for g in itertools.product(grid["position"], grid["damping"],
                                                                 grid["coupling"], grid["integral"])]


def confirm_spectrum(gains: LoopGains, delays: DelayBounds, uncertain: bool, n_grid: int = 3, unc=None) -> float:
    """Max spectral abscissa (every vertex) over an n_grid x n_grid grid of constant (T_l, T_r) in
    [0, h_l] x [0, h_r]; negative means confirmed."""
    worst = -math.inf
    for tl in np.linspace(0.0, delays.h_l, n_grid):
        for tr in np.linspace(0.0, delays.h_r, n_grid):
            worst = max(worst, vertex_spectra(gains, float(tl), float(tr), uncertain, unc=unc).abscissa)
    return worst


def gains_preset(gains: LoopGains, name: str, description: str, certificate: str, system: str = ""):
    """A :class:`teleop_drake.gains.GainPreset` of scalar gains; ``system``: its mass-box metadata."""
    from teleop_drake.gains import GainPreset, SideGains

    def side(t):
        return SideGains(position=[t[0]], damping=[t[1]], coupling=[t[2]], integral=[t[3]])

    return GainPreset(name=name, description=description, local=side(gains.local), remote=side(gains.remote),
                      certificate=certificate, system=system)


def confirm_by_simulation(gains: LoopGains, uncertain: bool, duration: float = 60.0, seed: int = 0,
                          delays: DelayBounds | None = None) -> dict:
    """Scenario 2 (no passive forces, random time-varying delays within (h, mu)) simulated with the
    lead's :func:`teleop_drake.simulate.simulate`; true masses drawn within +-10 % when ``uncertain``.

    Returns the run's metrics (``diverged``, ``verdict``, final errors) plus ``confirmed``: not
    diverged and the final speed below 1e-2 rad/s (the integral mode may still be closing e).
    """
    from teleop_drake.config import load_config
    from teleop_drake.simulate import simulate

    config = load_config("scenario2")
    config.gains = gains_preset(gains, "candidate", "synthesis candidate", "")  # in memory
    config.simulation.duration = float(duration)
    config.simulation.seed = int(seed)
    config.simulation.true_masses = bool(uncertain)
    if delays is not None:  # forward = local -> remote = T_l, backward = T_r
        config.forward_delay.h, config.forward_delay.mu = delays.h_l, delays.mu_l
        config.backward_delay.h, config.backward_delay.mu = delays.h_r, delays.mu_r
        for d in (config.forward_delay, config.backward_delay):
            d.profile.t_min = min(d.profile.t_min, 0.5 * d.h)
    result = simulate(config)
    m = result.metrics
    out = {k: m[k] for k in ("diverged", "verdict", "final_error_max", "final_speed_max", "max_abs_error",
                             "end_time")}
    out.update(duration=float(duration), seed=int(seed), uncertain=bool(uncertain),
               wall_time=float(m.get("wall_time", float("nan"))))
    out["confirmed"] = (not m["diverged"]) and m["final_speed_max"] < 1e-2
    return out


@dc.dataclass
class SynthesisResult:
    """The returned sets (``ranked``: certified and confirmed by spectrum and simulation, best first),
    the certified-but-unconfirmed rest (``unconfirmed``) and the run's statistics."""

    uncertain: bool
    delays: DelayBounds
    ranked: list
    n_candidates: int
    n_spectrum_stable: int
    n_frozen: int
    n_global: int
    seconds: float
    n_frozen_tried: int = 0
    unconfirmed: list = dc.field(default_factory=list)

    def best(self):
        """The best confirmed candidate, or None."""
        return self.ranked[0] if self.ranked else None

    def as_dict(self) -> dict:
        """JSON-ready dictionary of the result."""
        return {"uncertain": self.uncertain, "delays": dc.asdict(self.delays), "n_candidates": self.n_candidates,
                "n_spectrum_stable": self.n_spectrum_stable, "n_frozen_certified": self.n_frozen,
                "n_global_certified": self.n_global, "n_frozen_tried": self.n_frozen_tried,
                "seconds": self.seconds,
                "ranked": [c.as_dict() for c in self.ranked],
                "certified_not_confirmed": [c.as_dict() for c in self.unconfirmed]}


def synthesize(delays: DelayBounds | None = None, uncertain: bool = False, grid: dict | None = None,
               n_global: int = 6, n_confirm: int = 3, simulate_duration: float = 60.0, log=None,
               unc=None, candidates: list | None = None, confirm_grid: int = 3,
               n_frozen: int | None = 24, functional="jensen") -> SynthesisResult:
    """Search, certify, rank and confirm (module docstring).  ``log``: optional callable for progress;
    ``candidates``: explicit LoopGains list instead of the grid; ``confirm_grid``: points per delay
    axis of the constant-delay spectrum confirmation; ``n_frozen``: stop certifying (frozen) after
    this many successes, candidates being tried best-abscissa first (None: try all)."""
    start = time.perf_counter()
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    say = log or (lambda *_: None)
    cands = list(candidates) if candidates is not None else candidate_grid(grid)
    stable = []
    for g in cands:
        a = vertex_spectra(g, delays.h_l, delays.h_r, uncertain, unc=unc, N=32).abscissa
        if a < 0:
            stable.append(Candidate(g, a))
    say(f"spectrum at the bounds: {len(stable)}/{len(cands)} stable")
    # frozen certificate in order of performance (spectral abscissa), until n_frozen are certified;
    # the n_global most strongly damped stable sets are always tried (global needs large |f22|)
    stable.sort(key=lambda c: c.abscissa)
    heavy = sorted(stable, key=lambda c: (c.gains.local[1], c.abscissa))[:n_global]
    frozen, tried = [], 0
    for c in stable:
        if n_frozen is not None and len(frozen) >= n_frozen and c not in heavy:
            continue
        tried += 1
        r = certify(c.gains, "frozen", delays, uncertain, unc=unc, functional=functional)
        c.frozen = r.as_dict()
        if r.certified:
            c.strength, c.margin = "frozen", r.margin
            frozen.append(c)
    say(f"frozen-inertia certificate: {len(frozen)}/{tried} tried certified "
        f"(tried in order of spectral abscissa{'' if n_frozen is None else f', up to {n_frozen} certified'})")
    # global certificate for the strongest-damped frozen sets (global needs large |f22|) and the best ranked
    frozen.sort(key=Candidate.sort_key)
    pool = sorted(frozen, key=lambda c: c.gains.local[1])[:n_global]
    pool += [c for c in frozen[:n_global] if c not in pool]
    n_glob = 0
    for c in pool:
        r = certify(c.gains, "global" if unc.n == 2 else "global-scalar", delays, uncertain, unc=unc,
                    functional=functional)
        c.global_ = r.as_dict()
        if r.certified:
            c.strength, c.margin = "global", r.margin
            n_glob += 1
    say(f"global certificate: {n_glob}/{len(pool)} tried certified")
    ranked = sorted(frozen, key=Candidate.sort_key)
    # confirm the best of each strength
    to_confirm = []
    for strength in ("global", "frozen"):
        to_confirm += [c for c in ranked if c.strength == strength][:n_confirm]
    for c in to_confirm:
        c.spectrum_grid_max = confirm_spectrum(c.gains, delays, uncertain, n_grid=confirm_grid, unc=unc)
        if simulate_duration > 0:
            try:
                c.simulation = confirm_by_simulation(c.gains, uncertain, simulate_duration, delays=delays)
            except Exception as exc:  # the simulation core is another module: report, do not crash
                c.simulation = {"confirmed": False, "error": f"{type(exc).__name__}: {exc}"}
        say(f"confirmed {c.gains.label()} [{c.strength}]: grid abscissa {c.spectrum_grid_max:.4g}, "
            f"simulation {c.simulation.get('verdict', c.simulation.get('error', 'skipped'))}")
    confirmed = [c for c in to_confirm if c.spectrum_grid_max < 0 and (simulate_duration <= 0 or
                                                                        c.simulation.get("confirmed"))]
    confirmed.sort(key=Candidate.sort_key)
    rest = [c for c in ranked if c not in confirmed]
    return SynthesisResult(uncertain, delays, confirmed, len(cands), len(stable), len(frozen), n_glob,
                           time.perf_counter() - start, tried, rest)


def save_synthesis(result: SynthesisResult, preset_name: str, out_dir: str):
    """Save the best confirmed set as a gain preset ``OUT_DIR/NAME.yaml`` (with its ``system``
    metadata) and the full ranking as ``OUT_DIR/NAME.synthesis.json``.  ``out_dir`` is the user's
    (the CLI's default is ``./presets/gains``).  Returns (preset path or None, json path)."""
    from teleop_drake.gains import save_gains

    if not out_dir:
        raise ConfigError("--out", "an output directory is required")
    os.makedirs(out_dir, exist_ok=True)
    json_path = os.path.join(out_dir, f"{preset_name}.synthesis.json")
    best = result.best()
    preset_path = None
    if best is not None:
        desc = (f"Synthesised by teleop-drake stability synthesize ({'uncertain' if result.uncertain else 'nominal'} "
                f"system, grid of {result.n_candidates} symmetric gain sets): {best.gains.label()}")
        preset = gains_preset(best.gains, preset_name, desc, best.certificate_text(result.uncertain, result.delays),
                              system="uncertain" if result.uncertain else "nominal")
        preset_path = os.path.join(out_dir, f"{preset_name}.yaml")
        save_gains(preset, preset_path)
    tmp = json_path + ".tmp"
    with open(tmp, "w") as f:
        json.dump(result.as_dict(), f, indent=2, default=str)
    os.replace(tmp, json_path)
    return preset_path, json_path
