"""The gain search for a configured run: symmetric scalar sets checked by the run-level certificate
(docs/theory.md §8, §8.2) with their spectral abscissa, and the binding constraint of the best."""

from __future__ import annotations

import itertools
import math

from .model import LoopGains
from .scenario_check import check_scenario
from .uncertainty import DelayBounds

SYNTH_GRID = {"position": (-3.0, -10.0), "damping": (-200.0, -400.0, -800.0), "coupling": (-0.03,),
              "integral": (-0.3, -1.0)}
# forces by amplitude: the momenta's budget H grows with |f22|, the integral mode speeds up with |f24|
SYNTH_GRID_AMPLITUDE = {"position": (-30.0, -100.0), "damping": (-1600.0, -3200.0), "coupling": (-0.03,),
                        "integral": (-3.0, -10.0)}
ABSCISSA_LIMIT = -0.15  # a default set must converge: spectral abscissa at the delay bounds <= this (1/s)


def synthesize_for_scenario(cfg, uncertain: bool, grid=None, v_grid=None, log=None, form: str = "rate",
                            delays: DelayBounds | None = None) -> dict:
    """Search symmetric scalar gains whose run-level certificate (``form``) covers the configured run
    (docs/theory.md §8, §8.2): every set of ``grid`` (default per form, plus the configured gains) is checked by
    :func:`check_scenario` and its spectral abscissa at the delay bounds computed (:func:`.spectrum.vertex_spectra`,
    the mass box of the run); returns the ranking (rate: by c*/L; amplitude: by the tolerated amplitude over
    the run's), the best set, the covered ones, the covered ones with abscissa <= ``ABSCISSA_LIMIT``, and the
    binding constraint with numbers."""
    from teleop_drake.gains import load_gains

    from .spectrum import vertex_spectra
    from .uncertainty import compute_uncertainty

    grid = grid or (SYNTH_GRID_AMPLITUDE if form == "amplitude" else SYNTH_GRID)
    delays = delays or DelayBounds(cfg.forward_delay.h, cfg.backward_delay.h, cfg.forward_delay.mu,
                                   cfg.backward_delay.mu)
    unc = compute_uncertainty(cfg.arm)
    cands = [LoopGains.from_preset(load_gains(cfg.gains))]
    for f in itertools.product(grid["position"], grid["damping"], grid["coupling"], grid["integral"]):
        g = LoopGains.symmetric(*f)
        if g not in cands:
            cands.append(g)
    rows = []
    for g in cands:
        v = check_scenario(cfg, g, uncertain, delays, v_grid=v_grid, cross_check=False, form=form)
        ratio = v.certified_level / v.run_level if v.run_level and math.isfinite(v.run_level) else 0.0
        start_share = v.start_level / v.run_level if ratio else math.nan
        ab = vertex_spectra(g, delays.h_l, delays.h_r, uncertain, unc=unc).abscissa
        rows.append({"gains": g.label(), "vector": g.vector(1).tolist(), "covered": v.covered, "ratio": ratio,
                     "start_level": v.start_level, "run_level": v.run_level, "certified_level": v.certified_level,
                     "v_max": v.v_max, "start_share_of_run_level": start_share, "seconds": v.seconds,
                     "error_bound": v.error_bound, "speed_bound": v.speed_bound, "solver": v.solver,
                     "force_bound": v.force_bound, "force_amplitude": v.force_amplitude, "form": form,
                     "alpha": v.alpha, "momentum_budget": v.momentum_budget, "delta_C": v.delta_C, "abscissa": ab})
        if log:
            log(f"{g.label()}: {'covered' if v.covered else 'not covered'}, c*/L = {ratio:.3g}, force bound "
                f"{v.force_bound:.3g} N m, abscissa {ab:.4g} 1/s")
    if form == "amplitude":
        rows.sort(key=lambda r: (-r["covered"], -r["force_bound"], -r["ratio"]))
    else:
        rows.sort(key=lambda r: -r["ratio"])
    best = rows[0]
    if best["ratio"] or best["force_bound"] > 0:  # the best set again, cross-checked by the second solver
        v = check_scenario(cfg, LoopGains.from_vector(best["vector"], 1), uncertain, delays, v_grid=(best["v_max"],),
                           form=form)
        best["solver"], best["level_by_solver"] = v.solver, v.by_solver
        if log:
            log(f"best {best['gains']}: cross-check {v.by_solver}")
    covered = [r for r in rows if r["covered"]]
    convergent = [r for r in covered if r["abscissa"] <= ABSCISSA_LIMIT]
    return {"candidates": rows, "best": best, "covered": covered, "covered_convergent": convergent,
            "abscissa_limit": ABSCISSA_LIMIT, "form": form, "binding": _binding(best, form)}


def _binding(best: dict, form: str) -> str:
    """The binding constraint of the best set, with its numbers (what it holds for: this functional, margin
    floor and v_max grid)."""
    if best["covered"]:
        return "none (covered)"
    if not (best["ratio"] or best["force_bound"] > 0):
        return "no verified dissipation certificate for any candidate"
    if form == "amplitude":
        return (f"the speed bound through the momenta: the slow part's level L = {best['run_level']:.3g} (alpha = "
                f"{best['alpha']:g} 1/s) exceeds c* = {best['certified_level']:.3g}, the level up to which the "
                f"momenta's "
                f"bound (budget H = {best['momentum_budget']:.4g} 1/s) keeps |q_dot| below v_max = {best['v_max']:g} "
                f"rad/s; tolerated amplitude {best['force_bound']:.3g} N m against the run's "
                f"{best['force_amplitude']:.3g} (for this functional, margin floor, alpha and v_max grids)")
    part = "the start" if best["start_share_of_run_level"] > 0.5 else "the force rates"
    return (f"the speed bound: the run needs L = {best['run_level']:.3g}, the level on which |q_dot| <= "
            f"{best['v_max']:g} rad/s is proved is c* = {best['certified_level']:.3g} ({1 / best['ratio']:.3g} x "
            f"short), dominated by {part} ({100 * best['start_share_of_run_level']:.0f} % of L from V(0)); for this "
            f"functional, margin floor and v_max grid")
