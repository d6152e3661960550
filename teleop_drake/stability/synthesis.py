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
    "integral": (-0.01, -0.03, -0.1, -0.3, -1.0),
}
STRENGTH_RANK = {"global": 3, "global-scalar": 2, "frozen": 1, "none": 0}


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
        return {"gains": {"local": [list(v) if isinstance(v, tuple) else v for v in self.gains.local],
                          "remote": [list(v) if isinstance(v, tuple) else v for v in self.gains.remote]},
                "label": self.gains.label(), "strength": self.strength, "margin": self.margin,
                "abscissa_at_bounds": self.abscissa, "spectrum_grid_max_abscissa": self.spectrum_grid_max,
                "frozen": self.frozen, "global": self.global_, "simulation": self.simulation}

    def certificate_text(self, uncertain: bool, delays: DelayBounds) -> str:
        """The preset's ``certificate:`` summary."""
        sim = self.simulation
        sim_txt = (f"scenario-2 simulation {sim.get('duration', 0):g} s: {sim.get('verdict', 'not run')}, "
                   f"final |e| {sim.get('final_error_max', float('nan')):.2g} rad, final |q_dot| "
                   f"{sim.get('final_speed_max', float('nan')):.2g} rad/s") if sim else "simulation: not run"
        box = ("uncertain masses, matrix mismatch and gravity-mismatch gradient as norm-bounded inputs"
               if uncertain else "nominal")
        return (f"{self.strength} certificate ({box}) at "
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


GAIN_STRUCTURES = ("scalar", "diagonal")


def matrix_abscissa(gains: LoopGains, T_l: float, T_r: float, uncertain: bool = False, unc=None, N: int = 32,
                    arm_q2=(0.0, 0.5 * math.pi, math.pi)) -> float:
    """Spectral abscissa (worst case) of the 2-joint linearised loop (:func:`.model.full_dde`, n = 2) for
    scalar or diagonal gains at constant delays (docs/theory.md §3.1, §6): theta_l, theta_r each over the
    diagonal corners {a I, b I, diag(a, b), diag(b, a)} of the inverse-inertia range (with scalar gains this
    contains the per-joint corners of :func:`.spectrum.vertex_spectra`) and, at equal theta, the arm's
    M(q)^-1 at q2 in ``arm_q2`` (full matrices, the equilibria of the built-in arm); beta = f22 x (the
    relative mass ratio ends) -+ delta_C theta_max when ``uncertain`` (the scalar-beta reading of
    docs/theory.md §5.1, a spectrum sample, not a proof).  Structural zeros set aside."""
    from teleop_drake.arm import ArmConfig, make_arm_plant
    from teleop_drake.nominal import NominalModel

    from .spectrum import loop_spectrum

    unc = unc or default_uncertainty()
    a, b = unc.theta_range(uncertain)
    corners = [a * np.eye(2), b * np.eye(2), np.diag([a, b]), np.diag([b, a])]
    pairs = [(x, y) for x in corners for y in corners]
    if arm_q2:
        nominal = NominalModel(make_arm_plant(ArmConfig()))
        for q2 in arm_q2:
            th = np.linalg.inv(nominal.mass_matrix(np.array([0.0, q2])))
            pairs.append((th, th))
    if uncertain:
        lo_r, hi_r = unc.ratio
        c_term = unc.delta_C * unc.theta_uncertain[1] * np.eye(2)
        betas = {side: [gains.matrix(side, 1, 2) * r + sgn * c_term for r in (lo_r, hi_r) for sgn in (-1, 1)]
                 for side in ("local", "remote")}
    else:
        betas = {side: [gains.matrix(side, 1, 2)] for side in ("local", "remote")}
    worst = -math.inf
    for tl, tr in pairs:
        for bl in betas["local"]:
            for br in betas["remote"]:
                worst = max(worst, loop_spectrum(gains, T_l, T_r, tl, tr, bl, br, n=2, N=N).abscissa)
    return float(worst)


def abscissa_at(gains: LoopGains, T_l: float, T_r: float, uncertain: bool, unc=None) -> float:
    """The worst spectral abscissa used for ranking: :func:`.spectrum.vertex_spectra` for scalar gains,
    :func:`matrix_abscissa` for diagonal gains."""
    if gains.is_scalar:
        return vertex_spectra(gains, T_l, T_r, uncertain, unc=unc).abscissa
    return matrix_abscissa(gains, T_l, T_r, uncertain, unc=unc)


def confirm_spectrum(gains: LoopGains, delays: DelayBounds, uncertain: bool, n_grid: int = 3, unc=None) -> float:
    """Max spectral abscissa (every vertex) over an n_grid x n_grid grid of constant (T_l, T_r) in
    [0, h_l] x [0, h_r]; negative means confirmed (:func:`abscissa_at`)."""
    worst = -math.inf
    for tl in np.linspace(0.0, delays.h_l, n_grid):
        for tr in np.linspace(0.0, delays.h_r, n_grid):
            worst = max(worst, abscissa_at(gains, float(tl), float(tr), uncertain, unc=unc))
    return worst


def gains_preset(gains: LoopGains, name: str, description: str, certificate: str, system: str = ""):
    """A :class:`teleop_drake.gains.GainPreset` of scalar or per-joint (diagonal) gains; ``system``: its
    mass-box metadata."""
    from teleop_drake.gains import GainPreset, SideGains

    def one(v):
        return list(v) if isinstance(v, tuple) else [v]

    def side(t):
        return SideGains(position=one(t[0]), damping=one(t[1]), coupling=one(t[2]), integral=one(t[3]))

    return GainPreset(name=name, description=description, local=side(gains.local), remote=side(gains.remote),
                      certificate=certificate, system=system)


def confirm_by_simulation(gains: LoopGains, uncertain: bool, duration: float = 60.0, seed: int = 0,
                          delays: DelayBounds | None = None) -> dict:
    """Scenario 2 (no passive forces, random time-varying delays within (h, mu)) simulated with the
    lead's :func:`teleop_drake.simulate.simulate`; true masses drawn within +-10 % when ``uncertain``.

    Returns the run's metrics (``diverged``, ``verdict``, final errors) plus ``confirmed``: not
    diverged and the final speed below 1e-2 rad/s (the integral mode may still be closing e), and
    ``settle_time`` (:func:`settle_time`, |q_l - q_r| below ``SETTLE_TOL`` rad from then on).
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
    out["settle_time"] = settle_time(result.t, result.q_l - result.q_r, SETTLE_TOL)
    out["settle_tol_rad"] = SETTLE_TOL
    return out


SETTLE_TOL = 0.01


def settle_time(t, err, tol: float = SETTLE_TOL) -> float:
    """The scenario-2 convergence time (docs/theory.md §7): the first time after which every joint's
    |q_l - q_r| stays below ``tol`` rad until the end of the run; nan if it never does."""
    t = np.asarray(t, dtype=float)
    bad = np.flatnonzero(np.max(np.abs(np.atleast_2d(np.asarray(err, dtype=float)).reshape(len(t), -1)), axis=1) >= tol)
    if len(bad) == 0:
        return float(t[0]) if len(t) else float("nan")
    k = bad[-1] + 1
    return float(t[k]) if k < len(t) else float("nan")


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


def _bound_abscissa(job) -> float:
    gains, h_l, h_r, uncertain, unc = job
    return vertex_spectra(gains, h_l, h_r, uncertain, unc=unc, N=32).abscissa


def default_workers() -> int:
    """Processes for the spectrum stage of a command-line synthesis: the CPU count, at most 4."""
    return min(os.cpu_count() or 1, 4)


def bound_abscissae(cands: list, delays: DelayBounds, uncertain: bool, unc, workers: int = 1) -> list:
    """Spectral abscissa at the delay bounds (every vertex, :func:`vertex_spectra`) of each candidate,
    on ``workers`` processes (one below 16 candidates, where starting processes costs more than it
    saves; :func:`teleop_drake.workers.spawn_pool`, whose workers need the caller's ``__main__``
    guard).  The spectra are independent, so the result is the sequential one, in order."""
    jobs = [(g, delays.h_l, delays.h_r, uncertain, unc) for g in cands]
    if workers <= 1 or len(jobs) < 16:
        return [_bound_abscissa(job) for job in jobs]
    from teleop_drake.workers import spawn_pool, stop_workers

    pool = spawn_pool(workers, ignore_sigint=True)
    try:
        result = list(pool.map(_bound_abscissa, jobs, chunksize=max(1, len(jobs) // (4 * workers))))
    except BaseException:      # Ctrl-C or a failed worker: drop the queued work instead of waiting for it
        stop_workers(pool)
        raise
    pool.shutdown()
    return result


def _heaviness(c: Candidate) -> tuple:
    """Order of the global stage (docs/theory.md §7): most damping first, then the stiffest position
    spring, then the fastest slowest root (the gains are negative, so ascending means heavier)."""
    return (float(np.min(c.gains.local[1])), float(np.min(c.gains.local[0])), c.abscissa)


def synthesize(delays: DelayBounds | None = None, uncertain: bool = False, grid: dict | None = None,
               n_global: int = 6, n_confirm: int = 3, simulate_duration: float = 60.0, log=None,
               unc=None, candidates: list | None = None, confirm_grid: int = 3,
               n_frozen: int | None = 24, functional="jensen", workers: int = 1) -> SynthesisResult:
    """Search, certify, rank and confirm (module docstring).  ``log``: optional callable for progress;
    ``candidates``: explicit LoopGains list instead of the grid; ``confirm_grid``: points per delay
    axis of the constant-delay spectrum confirmation; ``n_frozen``: stop certifying (frozen) after
    this many successes, candidates being tried best-abscissa first (None: try all); ``workers``:
    processes for the spectrum stage (:func:`bound_abscissae`)."""
    start = time.perf_counter()
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    say = log or (lambda *_: None)
    if unc.n != 2 and simulate_duration > 0:
        # the scenario-2 confirmation run is the 2-DOF scenario; other arms are confirmed by the spectrum
        say(f"n = {unc.n}: scenario-2 simulation confirmation skipped (spectrum confirmation only)")
        simulate_duration = 0.0
    cands = list(candidates) if candidates is not None else candidate_grid(grid)
    stable = [Candidate(g, a) for g, a in zip(cands, bound_abscissae(cands, delays, uncertain, unc, workers)) if a < 0]
    say(f"spectrum at the bounds: {len(stable)}/{len(cands)} stable")
    # frozen certificate in order of performance (spectral abscissa), until n_frozen are certified;
    # the n_global heaviest stable sets are always tried: the global certificate needs large |f22|, and
    # with the gravity-mismatch input also a large |f21| (the position spring must dominate ||K_g||)
    stable.sort(key=lambda c: c.abscissa)
    heavy = sorted(stable, key=_heaviness)[:n_global]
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
    # global certificate for the heaviest frozen sets and the best ranked
    frozen.sort(key=Candidate.sort_key)
    pool = sorted(frozen, key=_heaviness)[:n_global]
    pool += [c for c in frozen[:n_global] if c not in pool]
    n_glob = 0
    for c in pool:
        sname = "global" if unc.n >= 2 else "global-scalar"
        r = certify(c.gains, sname, delays, uncertain, unc=unc, functional=functional)
        c.global_ = r.as_dict()
        if r.certified:
            c.strength, c.margin = sname, r.margin
            n_glob += 1
    say(f"global certificate: {n_glob}/{len(pool)} tried certified")
    ranked = sorted(frozen, key=Candidate.sort_key)
    # confirm the best of each strength
    to_confirm = []
    for strength in ("global", "global-scalar", "frozen"):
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


def _global_problem(gains: LoopGains, delays: DelayBounds, uncertain: bool, unc, structure: str = "scalar",
                    n_poly: int | None = None):
    """The Jensen global certificate's LK problem (nominal or norm-bounded uncertain; docs/theory.md §3, §5.2);
    ``structure`` "diagonal": full decision matrices and independent theta_l, theta_r (docs/theory.md §3.1)."""
    from .certificate import NormBounded, diagonal_global_problem, teleop_problem, theta_pairs

    if structure == "diagonal":
        from .certificate import N_POLY_DIAGONAL

        return diagonal_global_problem(gains, delays, uncertain, unc, n_poly=n_poly or N_POLY_DIAGONAL)
    th_min, th_max = unc.theta_range(uncertain)
    matrix = unc.n >= 2
    nb = None
    if uncertain:  # as certify's default: the gravity mismatch included (docs/theory.md §5.4)
        nb = NormBounded.from_uncertainty(unc, gravity=True)
    return teleop_problem(gains, delays, theta_pairs(th_min, th_max, matrix), [gains.local[1]], [gains.remote[1]],
                          n=2 if matrix else 1, name="global" if matrix else "global-scalar", nb=nb,
                          split_diagonal=False)  # the gain step maps one F per vertex


def refine_alternating(start: LoopGains, delays: DelayBounds | None = None, uncertain: bool = False, unc=None,
                       iterations: int = 6, box: float = 3.0, log=None, structure: str = "scalar",
                       n_poly: int | None = None):
    """Synthesis beyond the grid (docs/theory.md §7): asymmetric local/remote gains by alternating convex
    steps started from ``start`` (e.g. the grid's best), for the Jensen global certificate.

    ``structure`` "scalar": the eight scalar gains; "diagonal" (n = 2): the 2 x 8 per-joint, per-side
    gains with the diagonal-gain certificate of docs/theory.md §3.1 (full decision matrices; ``n_poly``
    its polygon, default ``certificate.N_POLY_DIAGONAL``).
    Step A: gains fixed, (P, S, R) by :func:`.lmi.solve_lk` (re-verified in double precision).
    Step B: P fixed, the LMIs are affine in the gains: :func:`.lmi.gain_step` maximises the same
    margin t over gains, S, R within the box [box g0, g0 / box] (signs kept).  Each step's answer is
    feasible for the next, so t does not decrease (up to the solver's accuracy; the first certificate's
    coordinate scaling is kept, since t depends on it).  Returns a list of (LoopGains, certified margin)
    per certified iterate, in iteration order."""
    from .lmi import gain_step, solve_lk

    if structure not in GAIN_STRUCTURES:
        raise ConfigError("gain_structure", f"must be one of {', '.join(GAIN_STRUCTURES)}, got {structure!r}")
    delays = delays or DelayBounds()
    unc = unc or default_uncertainty()
    if structure == "diagonal" and unc.n != 2:
        raise ConfigError("gain_structure", "diagonal gain synthesis is implemented for n = 2 joints")
    if structure == "scalar" and not start.is_scalar:
        raise ConfigError("gain_structure", "scalar refinement needs scalar start gains")
    say = log or (lambda *_: None)
    nj = 2 if structure == "diagonal" else 1
    x0 = start.vector(nj)
    ng = len(x0)
    bounds = [(min(box * v, v / box), max(box * v, v / box)) for v in x0]
    g = start
    history = []
    scale0 = None
    for it in range(iterations):
        prob = _global_problem(g, delays, uncertain, unc, structure, n_poly)
        if scale0 is not None:  # the margin t depends on the coordinates: keep the first certificate's
            prob.scalings = [scale0] + [sc for sc in prob.scalings if not np.array_equal(sc, scale0)]
        res = solve_lk(prob)
        if res.certified and scale0 is None:
            scale0 = res.scale
        if not res.certified:
            say(f"iteration {it}: {g.label()} not certified ({res.verdict}); stop")
            break
        history.append((g, res.margin))
        say(f"iteration {it}: {g.label()} certified, margin {res.margin:.4g} ({res.seconds:.0f} s)")
        x = g.vector(nj)
        base = [v.F for v in prob.vertices]
        Fk = []
        for k in range(ng):  # F is affine in each gain: one difference per gain is exact
            xe = x.copy()
            xe[k] += 1.0 if abs(x[k]) < 1 else 0.1 * abs(x[k])
            step = xe[k] - x[k]
            pk = _global_problem(LoopGains.from_vector(xe, nj), delays, uncertain, unc, structure, n_poly)
            Fk.append([(vk.F - b0) / step for vk, b0 in zip(pk.vertices, base)])
        maps = []
        for j, b0 in enumerate(base):
            F_ks = [Fk[k][j] for k in range(ng)]
            maps.append((b0 - sum(x[k] * F_ks[k] for k in range(ng)), F_ks))
        t_b, x_new = gain_step(prob, res.scale, {"P": res.P}, maps, bounds)
        if x_new is None:
            say(f"iteration {it}: gain step failed; stop")
            break
        say(f"iteration {it}: gain step margin {t_b:.4g}")
        if np.allclose(x_new, x, rtol=1e-4, atol=1e-9):
            break
        g = LoopGains.from_vector(x_new, nj)
    return history


def refine_best(result: SynthesisResult, iterations: int = 6, simulate_duration: float = 60.0, unc=None, log=None,
                structure: str = "scalar"):
    """Refine the grid's best set (global strength) by :func:`refine_alternating` and confirm the result
    like the grid's sets (spectrum grid, scenario-2 run).  Returns a Candidate or None; it is also put
    first in ``result.ranked`` when it is confirmed and its margin beats the grid's best.  ``structure``
    "diagonal": per-joint gains with the certificate of docs/theory.md §3.1, whose margins are on that
    certificate's scale (more conservative than the grid's Kronecker margin, so a diagonal result rarely
    replaces the grid's best)."""
    best = result.best()
    if best is None or best.strength not in ("global", "global-scalar"):
        return None
    unc = unc or default_uncertainty()
    hist = refine_alternating(best.gains, result.delays, result.uncertain, unc, iterations=iterations, log=log,
                              structure=structure)
    if not hist:
        return None
    g, margin = max(hist, key=lambda h: h[1])
    if g == best.gains:
        return None
    c = Candidate(g, abscissa_at(g, result.delays.h_l, result.delays.h_r, result.uncertain, unc=unc),
                  strength=best.strength, margin=margin)
    c.spectrum_grid_max = confirm_spectrum(g, result.delays, result.uncertain, unc=unc)
    if simulate_duration > 0 and unc.n == 2:
        try:
            c.simulation = confirm_by_simulation(g, result.uncertain, simulate_duration, delays=result.delays)
        except Exception as exc:  # the simulation core is another module: report, do not crash
            c.simulation = {"confirmed": False, "error": f"{type(exc).__name__}: {exc}"}
    ok = c.spectrum_grid_max < 0 and (simulate_duration <= 0 or unc.n != 2 or c.simulation.get("confirmed"))
    if ok and margin > best.margin:
        result.ranked.insert(0, c)
    return c
