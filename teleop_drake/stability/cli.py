"""``teleop-drake stability`` (issue 3 item 6): check, margin, synthesize.

Exit codes: 0 = stable / certified, 1 = not certified (or unstable), 2 = bad input or numerically
inconclusive.  ``check --method all`` decides by the correct certificate and the spectrum; Theorem 1
(infeasible for every gain, errata 5) is reported beside them.  Solver failures are verdicts ("numerically inconclusive"), never tracebacks.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from teleop_drake.errors import ConfigError

METHODS = ("theorem1", "certificate", "spectrum", "all")


def _delays(args):
    from .uncertainty import PAPER_DELAYS, DelayBounds

    h = args.h or [PAPER_DELAYS[0], PAPER_DELAYS[1]]
    mu = args.mu or [PAPER_DELAYS[2], PAPER_DELAYS[3]]
    if len(h) not in (1, 2):
        raise ConfigError("--h", "give one value (both directions) or two (h_l h_r)")
    if len(mu) not in (1, 2):
        raise ConfigError("--mu", "give one value (both directions) or two (mu_l mu_r)")
    h = h * 2 if len(h) == 1 else h
    mu = mu * 2 if len(mu) == 1 else mu
    return DelayBounds(h[0], h[1], mu[0], mu[1])


def _load(args):
    from teleop_drake.gains import load_gains

    from .model import LoopGains

    preset = load_gains(args.gains)
    gains = LoopGains.from_preset(preset)
    if args.system == "auto":
        uncertain = "uncertain" in preset.name
    else:
        uncertain = args.system == "uncertain"
    return preset, gains, uncertain


def _common(p, gains_default="damped"):
    p.add_argument("--gains", default=gains_default, help="gain preset name or YAML file (default %(default)s)")
    p.add_argument("--system", choices=("auto", "nominal", "uncertain"), default="auto",
                   help="nominal or uncertain (Table II) box; auto: uncertain iff the preset name says so")
    p.add_argument("--h", type=float, nargs="+", help="delay bounds h_l [h_r] (default 0.8 0.79)")
    p.add_argument("--mu", type=float, nargs="+", help="delay-rate bounds mu_l [mu_r] (default 0.72 0.75)")
    p.add_argument("--json", action="store_true", help="print a JSON document instead of text")


def _emit(args, doc, lines):
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    else:
        print("\n".join(lines))


def _guard(func):
    def run(args):
        try:
            return func(args)
        except ConfigError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except Exception as exc:  # solver or numerical failure: a verdict, not a traceback
            print(f"numerically inconclusive: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 2
    run.__name__ = func.__name__
    run.__doc__ = func.__doc__
    return run


@_guard
def cmd_check(args) -> int:
    """Judge one gain set by Theorem 1 as printed, the correct certificate and/or the spectrum."""
    from .certificate import certify
    from .spectrum import vertex_spectra
    from .theorem1 import check_theorem1
    from .uncertainty import default_uncertainty

    preset, gains, uncertain = _load(args)
    delays = _delays(args)
    unc = default_uncertainty()
    methods = ("theorem1", "certificate", "spectrum") if args.method == "all" else (args.method,)
    strengths = ("frozen", "global") if args.strength == "all" else (args.strength,)
    doc = {"gains": preset.name, "label": gains.label(), "system": "uncertain" if uncertain else "nominal",
           "delays": {"h_l": delays.h_l, "h_r": delays.h_r, "mu_l": delays.mu_l, "mu_r": delays.mu_r}}
    lines = [f"gains {preset.name} {gains.label()} ({doc['system']} system), h = {delays.h_l:g}/{delays.h_r:g}, "
             f"mu = {delays.mu_l:g}/{delays.mu_r:g}", unc.summary()]
    if args.vertices:
        from .uncertainty import enumerate_vertices, format_vertices

        verts = enumerate_vertices(gains, unc, uncertain)
        doc["vertices"] = [v.__dict__ for v in verts]
        lines.append("the 16 vertices of Remark 2 (pi_x uses theta_l, beta_l; pi_y uses theta_r, beta_r):")
        lines.append(format_vertices(verts))
    ok, inconclusive = True, False
    if "theorem1" in methods:
        r = check_theorem1(gains, delays, uncertain, unc=unc)
        doc["theorem1"] = r.as_dict()
        lines.append(r.summary())
        if methods == ("theorem1",):  # with other methods, Theorem 1 is reported but does not decide
            ok = ok and r.verdict == "feasible"
    if "certificate" in methods:
        doc["certificate"] = {}
        for s in strengths:
            r = certify(gains, s, delays, uncertain, unc=unc)
            doc["certificate"][s] = r.as_dict()
            lines.append(r.summary())
            ok = ok and r.certified
            inconclusive = inconclusive or r.verdict == "numerically inconclusive"
    if "spectrum" in methods:
        r = vertex_spectra(gains, delays.h_l, delays.h_r, uncertain, unc=unc)
        doc["spectrum"] = r.as_dict()
        root = r.per_vertex[0][1].roots[0]
        lines.append(f"spectrum at constant T = ({delays.h_l:g}, {delays.h_r:g}): abscissa {r.abscissa:.5g} 1/s "
                     f"(rightmost non-structural root {root:.5g} at vertex theta = ({r.worst_vertex.theta_l:.4g}, "
                     f"{r.worst_vertex.theta_r:.4g})); structural zero root one per joint: {r.structural_ok}")
        ok = ok and r.abscissa < 0
    doc["ok"] = ok
    _emit(args, doc, lines)
    return 0 if ok else (2 if inconclusive else 1)


@_guard
def cmd_margin(args) -> int:
    """Largest certified delay bound at the given mu, and the exact constant round-trip delay margin."""
    from .certificate import h_is_capped, max_certified_h
    from .spectrum import delay_margin

    preset, gains, uncertain = _load(args)
    delays = _delays(args)
    doc = {"gains": preset.name, "label": gains.label(), "system": "uncertain" if uncertain else "nominal"}
    lines = [f"gains {preset.name} {gains.label()} ({doc['system']} system), mu = {delays.mu_l:g}/{delays.mu_r:g}"]
    found = False
    if args.method in ("certificate", "all"):
        doc["certified"] = {}
        strengths = ("frozen", "global") if args.strength == "all" else (args.strength,)
        for s in strengths:
            d, res, solves = max_certified_h(gains, s, delays, uncertain, rel_tol=args.rel_tol)
            capped = h_is_capped(d, delays)
            doc["certified"][s] = {"h_l": d.h_l if d else 0.0, "h_r": d.h_r if d else 0.0, "solves": solves,
                                   "margin": res.margin if res else None, "search_cap_reached": capped}
            lines.append(f"{s} certificate: largest certified h {'>=' if capped else '='} {d.h_l:.4g}/{d.h_r:.4g} s "
                         f"({solves} certificate runs{', search cap' if capped else ''})"
                         if d else f"{s} certificate: no certified h >= 1e-4 x the bounds ({solves} runs)")
            found = found or d is not None
    if args.method in ("spectrum", "all"):
        tau = delay_margin(gains, uncertain, tau_max=args.tau_max)
        doc["spectral_round_trip_margin"] = tau
        lines.append(f"spectrum: constant round-trip delay margin T_l + T_r = {tau:.4g} s"
                     + (" (stable over the whole scanned range)" if tau >= args.tau_max else ""))
        found = found or tau > 0
    _emit(args, doc, lines)
    return 0 if found else 1


@_guard
def cmd_synthesize(args) -> int:
    """Search gains that the certificate accepts, confirm them, save the best as a preset."""
    from .synthesis import DEFAULT_GRID, save_synthesis, synthesize

    delays = _delays(args)
    grid = dict(DEFAULT_GRID)
    if args.quick:
        grid = {"position": (-1.0, -3.0, -10.0), "damping": (-50.0, -200.0), "coupling": (-0.25, -0.5),
                "integral": (-0.01, -0.03)}
    systems = ("nominal", "uncertain") if args.system == "both" else (args.system,)
    doc, lines, ok = {}, [], True
    for system in systems:
        log = None if args.json else (lambda s, system=system: print(f"[{system}] {s}", flush=True))
        res = synthesize(delays, system == "uncertain", grid=grid, simulate_duration=args.sim_duration, log=log,
                         n_frozen=None if args.exhaustive else 24)
        name = args.name or ("certified-uncertain" if system == "uncertain" else "certified")
        preset_path, json_path = save_synthesis(res, name, args.out)
        doc[system] = res.as_dict()
        doc[system]["preset"] = preset_path
        best = res.best()
        if best is None:
            lines.append(f"[{system}] no gain set in the searched range passed the certificate")
            ok = False
        else:
            lines.append(f"[{system}] best: {best.gains.label()} [{best.strength}] margin {best.margin:.3g}, abscissa "
                         f"{best.abscissa:.4g} 1/s; saved {preset_path}; {res.seconds:.0f} s")
    _emit(args, doc, lines)
    return 0 if ok else 1


def register(subparsers) -> None:
    """Add ``stability`` with ``check``, ``margin`` and ``synthesize`` to the teleop-drake CLI."""
    st = subparsers.add_parser("stability", help="Theorem 1, the correct LK certificate, the delay spectrum, synthesis")
    sub = st.add_subparsers(dest="stability_command", required=True)

    check = sub.add_parser("check", help="judge one gain set")
    _common(check)
    check.add_argument("--method", choices=METHODS, default="all")
    check.add_argument("--vertices", action="store_true", help="print the 16-vertex set of Remark 2")
    check.add_argument("--strength", choices=("frozen", "global", "global-scalar", "all"), default="all",
                       help="certificate strength (default: frozen and global)")
    check.set_defaults(func=cmd_check)

    margin = sub.add_parser("margin", help="largest certified h at mu, and the spectral delay margin")
    _common(margin)
    margin.add_argument("--method", choices=("certificate", "spectrum", "all"), default="all")
    margin.add_argument("--strength", choices=("frozen", "global", "global-scalar", "all"), default="frozen")
    margin.add_argument("--rel-tol", type=float, default=0.02, help="bisection relative tolerance")
    margin.add_argument("--tau-max", type=float, default=4.0, help="round-trip delay scan limit (s)")
    margin.set_defaults(func=cmd_margin)

    syn = sub.add_parser("synthesize", help="search certified gains and save presets")
    syn.add_argument("--h", type=float, nargs="+", help="delay bounds h_l [h_r] (default 0.8 0.79)")
    syn.add_argument("--mu", type=float, nargs="+", help="delay-rate bounds mu_l [mu_r] (default 0.72 0.75)")
    syn.add_argument("--system", choices=("nominal", "uncertain", "both"), default="both")
    syn.add_argument("--out", help="output directory (default: the package's presets/gains)")
    syn.add_argument("--name", help="preset name (default certified / certified-uncertain)")
    syn.add_argument("--quick", action="store_true", help="a small grid (for tests)")
    syn.add_argument("--exhaustive", action="store_true",
                     help="certify every spectrally stable candidate (default: best 24 by abscissa + most damped)")
    syn.add_argument("--sim-duration", type=float, default=60.0, help="scenario-2 confirmation run length, 0 = skip")
    syn.add_argument("--json", action="store_true")
    syn.set_defaults(func=cmd_synthesize)


def main(argv=None) -> int:
    """Run ``stability`` standalone: ``python -m teleop_drake.stability.cli check ...``."""
    parser = argparse.ArgumentParser(prog="teleop-drake")
    register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())
