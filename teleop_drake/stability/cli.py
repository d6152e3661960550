"""``teleop-drake stability``: check, margin, synthesize, benchmark (docs/theory.md).

Exit codes of ``check``: 0 = certified (every judge run agrees: certificate re-verified in double
precision and, with the spectrum, all non-structural roots in Re s < 0; with ``--scenario``/``--config``
the run covered too, docs/theory.md §8), 1 = not certified (or unstable, or the run not covered), 2 = bad input (a one-line error naming the field or option) or numerically inconclusive.
``margin`` and ``synthesize``: 0 = something certified / found, 1 = nothing, 2 = bad input; ``benchmark``: 0 or 2.

What is judged by default: the gains ``teleop-drake simulate`` runs (``TeleopConfig().gains``), on
the mass box stated by ``--system``, else by ``--config`` (its ``simulation.true_masses`` and
``arm.mass_uncertainty``), else by the preset's ``system`` metadata, else nominal.  ``--config FILE``
takes the arm, gains, delays and masses from the YAML that ``simulate --config`` reads."""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from teleop_drake.errors import ConfigError

from .cli_inputs import (Inputs, _load_preset, _number_list, _precheck_yaml,  # noqa: F401
                         add_enclosure_options, resolve_inputs)

METHODS = ("theorem1", "certificate", "spectrum", "all")
STRENGTH_CHOICES = ("frozen", "global", "global-scalar", "all")
SOLVER_CHOICES = ("clarabel", "cvxopt", "both")
FORCE_FORMS = ("amplitude", "rate")


def _common(p):
    p.add_argument("--gains", help="gain preset name or YAML file (default: the gains `teleop-drake simulate` runs)")
    p.add_argument("--config", help="TeleopConfig YAML (as for `simulate --config`): arm, gains, delays, masses")
    p.add_argument("--system", choices=("nominal", "uncertain"),
                   help="mass box (default: from --config, else the preset's system metadata, else nominal)")
    p.add_argument("--h", type=float, nargs="+", help="delay bounds h_l [h_r] (default 0.8 0.79 or the config's)")
    p.add_argument("--mu", type=float, nargs="+", help="delay-rate bounds mu_l [mu_r] (default 0.72 0.75)")
    p.add_argument("--constant-delay", action="store_true", help="constant delays T = h (mu = 0, one window)")
    p.add_argument("--functional", default="jensen",
                   help="jensen | wirtinger | bessel-legendre:N (N = 1..6; docs/theory.md §2; default jensen)")
    p.add_argument("--max-depth", type=int, default=2, help="frozen certificate: splits of a failing cell (default 2)")
    p.add_argument("--uncertainty", choices=("norm-bounded", "scalar-beta"), default="norm-bounded",
                   help="uncertain system: matrix mismatch as norm-bounded inputs (default) or the scalar-beta "
                        "reading (docs/theory.md §5)")
    p.add_argument("--no-gravity", action="store_true",
                   help="uncertain system: leave the gravity mismatch out of the certificate (default: covered as "
                        "a norm-bounded input, docs/theory.md §5.4; the verdict then says it is not covered)")
    p.add_argument("--json", action="store_true", help="print a JSON document instead of text")
    add_enclosure_options(p)


def _gravity(args):
    """certify's ``gravity`` from --no-gravity: False, or None (the certificate's default)."""
    return False if getattr(args, "no_gravity", False) else None


def _emit(args, doc, lines):
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    else:
        print("\n".join(lines))


def _guard(func):
    def run(args):
        try:
            return func(args)
        except ConfigError:
            raise                      # the one handler in teleop_drake.cli.main prints it (exit 2)
        except KeyboardInterrupt:
            print("teleop-drake: interrupted", file=sys.stderr)
            return 130
        except Exception as exc:  # solver or numerical failure: a verdict, not a traceback
            first = str(exc).splitlines()[0] if str(exc) else ""
            print(f"teleop-drake: numerically inconclusive: {type(exc).__name__}: {first}", file=sys.stderr)
            return 2
    run.__name__ = func.__name__
    run.__doc__ = func.__doc__
    return run


def _check_common(args):
    from .lmi import parse_functional

    fn = parse_functional(args.functional)
    if not (isinstance(args.max_depth, int) and 0 <= args.max_depth <= 12):
        raise ConfigError("--max-depth", f"must be an integer 0..12, got {args.max_depth!r}")
    return fn


def _strengths(args):
    """Strengths run for ``--strength``: "all" is frozen and global, for every n (the n-joint global
    certificate is the 2-joint check by the two-subspace reduction, docs/theory.md §3)."""
    if args.strength == "all":
        return ("frozen", "global")
    return (args.strength,)


def _header(inp, fn, args):
    d = inp.delays
    delay = "constant T = h" if args.constant_delay else f"mu = {d.mu_l:g}/{d.mu_r:g}"
    system = "uncertain" if inp.uncertain else "nominal"
    doc = {"gains": inp.preset.name, "label": inp.gains.label(), "n": inp.n, "system": system,
           "system_from": inp.box_source, "functional": fn.name, "config": inp.config_file,
           "uncertainty_model": args.uncertainty if inp.uncertain else None,
           "delays": {"h_l": d.h_l, "h_r": d.h_r, "mu_l": d.mu_l, "mu_r": d.mu_r,
                      "constant": bool(args.constant_delay)}}
    lines = [f"gains {inp.preset.name} {inp.gains.label()} (n = {inp.n} joints, {system} system from "
             f"{inp.box_source}), h = {d.h_l:g}/{d.h_r:g}, {delay}, functional {fn.name}"]
    if inp.unc is not None:  # None: past the enclosure's reach (stability/inner_set.py)
        lines.append(inp.unc.summary())
    return doc, lines


@_guard
def cmd_check(args) -> int:
    """Judge one gain set by Theorem 1 as printed, the correct certificate and/or the spectrum
    (docs/theory.md §2-§6)."""
    from .certificate import certify
    from .spectrum import vertex_spectra
    from .theorem1 import check_theorem1

    fn = _check_common(args)
    if args.channel is not None and args.rig:
        raise ConfigError("--channel", "judges the continuous controller over a packet channel; not with --rig")
    inp = resolve_inputs(args, inner_ok=True)
    if inp.unc is None:  # past the rigorous enclosure's reach: the inertia set tested from the inside
        from .inner_set import inner_check

        doc, lines, code = inner_check(args, inp, *_header(inp, fn, args))
        _emit(args, doc, lines)
        return code
    if args.channel is not None:  # a packet channel with hold and bounded bursts (docs/network.md §7)
        from .channel_check import channel_check

        doc, lines, code = channel_check(args, inp)
        _emit(args, doc, lines)
        return code
    if args.rig:  # the loop the rig runs: sampled, held, saturated (docs/theory.md §9)
        from .rig_check import rig_check

        doc, lines, code = rig_check(args, inp)
        _emit(args, doc, lines)
        return code
    strengths = _strengths(args)
    delays, unc, gains, uncertain = inp.delays, inp.unc, inp.gains, inp.uncertain
    methods = ("theorem1", "certificate", "spectrum") if args.method == "all" else (args.method,)
    notes = []
    if not gains.is_scalar:  # diagonal (per-joint) gains, docs/theory.md §3.1
        if args.strength == "all":
            strengths = ("global",)
            if "certificate" in methods:
                notes.append("frozen certificate: not available for diagonal gains (docs/theory.md §3.1)")
        if "theorem1" in methods:
            if methods == ("theorem1",):
                raise ConfigError("--method", "Theorem 1 as printed takes scalar gains")
            methods = tuple(m for m in methods if m != "theorem1")
            notes.append("Theorem 1 as printed: not run (scalar gains only)")
    if "theorem1" in methods and inp.n != 2:
        methods = tuple(m for m in methods if m != "theorem1")
        if not methods:
            raise ConfigError("--method", "Theorem 1 as printed is written for the paper's 2-DOF arm")
    doc, lines = _header(inp, fn, args)
    lines += notes
    if notes:
        doc["notes"] = notes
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
            r = certify(gains, s, delays, uncertain, unc=unc, functional=fn, constant=args.constant_delay,
                        max_depth=args.max_depth, uncertainty=args.uncertainty, gravity=_gravity(args),
                        solver=args.solver)
            doc["certificate"][s] = r.as_dict()
            lines.append(r.summary())
            lines += [f"    assumption: {a}" for a in r.assumptions]
            ok = ok and r.certified
            inconclusive = inconclusive or r.verdict == "numerically inconclusive"
    if "spectrum" in methods and not gains.is_scalar:
        from .synthesis import matrix_abscissa

        a = matrix_abscissa(gains, delays.h_l, delays.h_r, uncertain, unc=unc)
        doc["spectrum"] = {"T_l": delays.h_l, "T_r": delays.h_r, "abscissa": a,
                           "assumptions": ["constant delays T = (h_l, h_r)", "loop linearised at an equilibrium (eqs. (38)–(39))",
                                           "2-joint loop, theta at the diagonal corners of its range and the arm's "
                                           "M(q)^-1 at q2 = 0, pi/2, pi (docs/theory.md §3.1)"]}
        lines.append(f"spectrum at constant T = ({delays.h_l:g}, {delays.h_r:g}): abscissa {a:.5g} 1/s "
                     "(2-joint loop, diagonal gains)")
        ok = ok and a < 0
    elif "spectrum" in methods:
        r = vertex_spectra(gains, delays.h_l, delays.h_r, uncertain, unc=unc)
        doc["spectrum"] = r.as_dict()
        doc["spectrum"]["assumptions"] = ["constant delays T = (h_l, h_r)", "loop linearised at an equilibrium (eqs. (38)–(39))",
                                          "per-joint scalar inverse inertia at the vertices of its range"]
        root = r.per_vertex[0][1].roots[0]
        lines.append(f"spectrum at constant T = ({delays.h_l:g}, {delays.h_r:g}): abscissa {r.abscissa:.5g} 1/s "
                     f"(rightmost non-structural root {root:.5g} at vertex theta = ({r.worst_vertex.theta_l:.4g}, "
                     f"{r.worst_vertex.theta_r:.4g})); structural zero root one per joint: {r.structural_ok}")
        ok = ok and r.abscissa < 0
    if inp.config is not None and args.scenario_check:
        from .scenario_check import check_scenario

        if not gains.is_scalar:
            raise ConfigError("gains", "the scenario certificate (docs/theory.md §8) takes scalar gains")
        try:
            v = check_scenario(inp.config, gains, uncertain, delays, gravity=_gravity(args) is None,
                               form=args.force_form)
        except ConfigError:
            raise
        except Exception as exc:  # a numerical failure of the run-level certificate: reported, not covered
            first = str(exc).splitlines()[0] if str(exc) else ""
            doc["scenario"] = {"covered": False, "form": args.force_form, "error": f"{type(exc).__name__}: {first}"}
            lines.append(f"scenario: NOT covered - the run-level certificate failed numerically ({type(exc).__name__})")
        else:
            doc["scenario"] = v.as_dict()
            lines += [f"    scenario assumption: {a}" for a in v.assumptions]
            lines += [f"    scenario not covered: {r}" for r in v.reasons]
            lines.append(v.line())
        ok = ok and bool(doc["scenario"]["covered"])  # the run was asked about: not covered is not certified
    doc["ok"] = ok
    code = 0 if ok else (2 if inconclusive else 1)
    doc["exit_code"] = code
    _emit(args, doc, lines)
    return code


@_guard
def cmd_margin(args) -> int:
    """Largest certified delay bound at the given mu (docs/theory.md §2) and the exact constant
    round-trip delay margin from the spectrum (docs/theory.md §6)."""
    from .certificate import h_is_capped, max_certified_h
    from .spectrum import delay_margin

    fn = _check_common(args)
    if not (math.isfinite(args.tau_max) and args.tau_max > 0):
        raise ConfigError("--tau-max", f"must be positive, got {args.tau_max!r}")
    if not (0 < args.rel_tol < 1):
        raise ConfigError("--rel-tol", f"must lie in (0, 1), got {args.rel_tol!r}")
    inp = resolve_inputs(args)
    strengths = _strengths(args)
    doc, lines = _header(inp, fn, args)
    found = False
    if args.method in ("certificate", "all"):
        doc["certified"] = {}
        for s in strengths:
            d, res, solves = max_certified_h(inp.gains, s, inp.delays, inp.uncertain, rel_tol=args.rel_tol,
                                             unc=inp.unc, functional=fn, constant=args.constant_delay,
                                             max_depth=args.max_depth, uncertainty=args.uncertainty,
                                             gravity=_gravity(args), solver=args.solver)
            capped = h_is_capped(d, inp.delays)
            doc["certified"][s] = {"h_l": d.h_l if d else 0.0, "h_r": d.h_r if d else 0.0, "solves": solves,
                                   "margin": res.margin if res else None, "search_cap_reached": capped,
                                   "assumptions": res.assumptions if res else []}
            lines.append(f"{s} certificate: largest certified h {'>=' if capped else '='} {d.h_l:.4g}/{d.h_r:.4g} s "
                         f"(round trip {d.h_l + d.h_r:.4g} s; {solves} certificate runs{', search cap' if capped else ''})"
                         if d else f"{s} certificate: no certified h >= 1e-4 x the bounds ({solves} runs)")
            found = found or d is not None
    if args.method in ("spectrum", "all") and not inp.gains.is_scalar:
        msg = "spectrum delay margin: not available for diagonal gains (per-joint scalar scan; docs/theory.md §3.1)"
        doc["spectrum"] = {"verdict": "not run", "detail": msg}
        lines.append(msg)
    elif args.method in ("spectrum", "all"):
        tau = delay_margin(inp.gains, inp.uncertain, tau_max=args.tau_max, unc=inp.unc)
        doc["spectral_round_trip_margin"] = tau
        lines.append(f"spectrum: constant round-trip delay margin T_l + T_r = {tau:.4g} s"
                     + (" (stable over the whole scanned range)" if tau >= args.tau_max else ""))
        found = found or tau > 0
    _emit(args, doc, lines)
    return 0 if found else 1


def default_preset_dir() -> str:
    """Where ``synthesize`` writes by default: ``./presets/gains`` under the current directory."""
    return os.path.join(os.getcwd(), "presets", "gains")


def _check_out_dir(path: str) -> str:
    """The output directory must be creatable and writable, and must not be inside the installed package."""
    import teleop_drake

    path = os.path.abspath(path)
    pkg = os.path.dirname(os.path.abspath(teleop_drake.__file__))
    if "site-packages" in path.split(os.sep) or "dist-packages" in path.split(os.sep):
        raise ConfigError("--out", f"{path} is inside an installed package; name a project or user directory")
    if os.path.commonpath([path, pkg]) == pkg:
        raise ConfigError("--out", f"{path} is inside the package's own directory; name a project or user directory")
    if os.path.exists(path) and not os.path.isdir(path):
        raise ConfigError("--out", f"{path} exists and is not a directory")
    try:
        os.makedirs(path, exist_ok=True)
    except OSError as exc:
        raise ConfigError("--out", f"cannot create {path}: {exc.strerror}") from None
    if not os.access(path, os.W_OK):
        raise ConfigError("--out", f"{path} is not writable")
    return path


@_guard
def cmd_synthesize(args) -> int:
    """Search gains that the certificate accepts, confirm them, save the best as presets in the
    directory the user names (docs/theory.md §7)."""
    from .lmi import parse_functional
    from .synthesis import DEFAULT_GRID, default_workers, save_synthesis, synthesize

    fn = parse_functional(args.functional)
    if (args.rig or args.rig_duration is not None) and not args.scenario:
        raise ConfigError("--rig", "needs --scenario NAME (the run both loops are judged on)")
    if args.scenario:
        from .synthesize_scenario import synthesize_scenario

        return synthesize_scenario(args)
    if not (math.isfinite(args.sim_duration) and args.sim_duration >= 0):
        raise ConfigError("--sim-duration", f"must be >= 0, got {args.sim_duration!r}")
    if not (isinstance(args.refine, int) and 0 <= args.refine <= 50):
        raise ConfigError("--refine", f"must be an integer 0..50, got {args.refine!r}")
    from .synthesis import GAIN_STRUCTURES

    if args.gain_structure not in GAIN_STRUCTURES:
        raise ConfigError("--gain-structure", f"must be one of {', '.join(GAIN_STRUCTURES)}, got {args.gain_structure!r}")
    if args.name is not None and (not args.name or os.sep in args.name):
        raise ConfigError("--name", f"must be a plain file name, got {args.name!r}")
    out_dir = _check_out_dir(args.out or default_preset_dir())
    inp = resolve_inputs(argparse.Namespace(config=args.config, gains=None, h=args.h, mu=args.mu, system=None),
                         need_gains=False)
    if args.gain_structure == "diagonal" and inp.n != 2:
        raise ConfigError("--gain-structure", f"diagonal gains are synthesised for n = 2 joints, the arm has {inp.n}")
    grid = dict(DEFAULT_GRID)
    if args.quick:
        grid = {"position": (-1.0, -3.0, -10.0), "damping": (-50.0, -200.0), "coupling": (-0.25, -0.5),
                "integral": (-0.01, -0.03)}
    systems = ("nominal", "uncertain") if args.system == "both" else (args.system,)
    doc, lines, ok = {"n": inp.n, "functional": fn.name, "out": out_dir}, [], True
    for system in systems:
        log = None if args.json else (lambda s, system=system: print(f"[{system}] {s}", flush=True))
        res = synthesize(inp.delays, system == "uncertain", grid=grid, simulate_duration=args.sim_duration, log=log,
                         n_frozen=None if args.exhaustive else 24, unc=inp.unc, functional=fn,
                         workers=default_workers())
        refined = None
        if args.refine > 0:
            from .synthesis import refine_best

            grid_best = res.best()
            refined = refine_best(res, args.refine, args.sim_duration, unc=inp.unc, log=log,
                                  structure=args.gain_structure)
            if refined is not None:
                doc.setdefault("refined", {})[system] = {"grid_best": grid_best.as_dict(), "refined": refined.as_dict(),
                                                         "gain_structure": args.gain_structure}
                lines.append(f"[{system}] alternating refinement ({args.gain_structure} gains) from "
                             f"{grid_best.gains.label()}: margin "
                             f"{grid_best.margin:.4g} -> {refined.margin:.4g}, abscissa {grid_best.abscissa:.4g} -> "
                             f"{refined.abscissa:.4g} 1/s, constant-delay grid max {refined.spectrum_grid_max:.4g}, "
                             f"simulation {refined.simulation.get('verdict', 'skipped')}")
        name = args.name or ("certified-uncertain" if system == "uncertain" else "certified")
        if args.name and len(systems) > 1:
            name = f"{args.name}-{system}"
        from teleop_drake.outputs import signals_held

        with signals_held():    # the preset and its ranking are written as a pair (a stop waits for both)
            preset_path, json_path = save_synthesis(res, name, out_dir)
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


@_guard
def cmd_benchmark(args) -> int:
    """The literature problems (docs/theory.md §6): the textbook system per functional against the exact
    limit from the spectrum, and the teleoperator's frozen-inertia constant-delay margins."""
    from .benchmark import run_benchmark

    doc, lines = run_benchmark(quick=args.quick, log=None if args.json else (lambda s: print(s, flush=True)))
    if args.json:
        print(json.dumps(doc, indent=2, default=str))
    return 0


def register(subparsers) -> None:
    """Add ``stability`` with ``check``, ``margin``, ``synthesize`` and ``benchmark`` to the teleop-drake CLI."""
    st = subparsers.add_parser("stability", help="Theorem 1, the correct LK certificate, the delay spectrum, synthesis")
    sub = st.add_subparsers(dest="stability_command", required=True)

    check = sub.add_parser("check", help="judge one gain set (exit 0 certified, 1 not, 2 bad input/inconclusive)")
    _common(check)
    check.add_argument("--method", choices=METHODS, default="all")
    check.add_argument("--solver", choices=SOLVER_CHOICES, default="both",
                       help="interior-point code: clarabel, cvxopt or both (default: both, each answer re-verified "
                            "in double precision; the verdict names the solver whose margin it reports)")
    check.add_argument("--vertices", action="store_true", help="print the 16-vertex set of Remark 2")
    check.add_argument("--scenario", help="a shipped scenario by name: judge the run as configured (its start, tau0 "
                                          "tables, S, D, mass box and delays; docs/theory.md §8)")
    check.add_argument("--no-scenario-check", dest="scenario_check", action="store_false",
                       help="with --scenario/--config: skip the scenario block (the run-level certificate)")
    check.add_argument("--force-form", choices=FORCE_FORMS, default="amplitude",
                       help="scenario block: forces by amplitude, any shape with |tau0| <= F (default; docs/theory.md "
                            "§8.2), or by rate, the configured tables scaled (docs/theory.md §8)")
    check.add_argument("--strength", choices=STRENGTH_CHOICES, default="all",
                       help="certificate strength (default: frozen and global)")
    check.add_argument("--rig", action="store_true",
                       help="judge the rig's loop instead: sampled at hardware.rate with a hold and a computation "
                            "delay, torque within motor.tau_max (docs/theory.md §9)")
    check.add_argument("--channel", help="a packet preset (presets/channels/) or a Packet YAML file: certify bursts "
                       "of up to N losses for the largest N (docs/network.md §7; not with --rig)")
    check.add_argument("--control-period", type=float, help="with --rig: control period (s; default 1/hardware.rate)")
    check.add_argument("--computation-delay", type=float,
                       help="with --rig: from a sample to its torque taking effect (s; default 0.0025)")
    check.set_defaults(func=cmd_check)

    margin = sub.add_parser("margin", help="largest certified h at mu, and the spectral delay margin")
    _common(margin)
    margin.add_argument("--method", choices=("certificate", "spectrum", "all"), default="all")
    margin.add_argument("--solver", choices=SOLVER_CHOICES, default="clarabel",
                        help="interior-point code for the bisection (default clarabel; both = cross-check each step)")
    margin.add_argument("--strength", choices=STRENGTH_CHOICES, default="frozen")
    margin.add_argument("--rel-tol", type=float, default=0.02, help="bisection relative tolerance")
    margin.add_argument("--tau-max", type=float, default=4.0, help="round-trip delay scan limit (s)")
    margin.set_defaults(func=cmd_margin)

    syn = sub.add_parser("synthesize", help="search certified gains and save presets")
    syn.add_argument("--config", help="TeleopConfig YAML: arm, delays and masses")
    syn.add_argument("--scenario", help="search gains whose run-level certificate covers this scenario (name or "
                                        "file; docs/theory.md §8); reports the best level reached and the binding "
                                        "constraint, writes nothing")
    syn.add_argument("--force-form", choices=FORCE_FORMS, default="amplitude",
                     help="with --scenario: the force form searched (default amplitude, docs/theory.md §8.2)")
    syn.add_argument("--rig", action="store_true", help="with --scenario: judge each set for the continuous loop "
                     "(forces by amplitude) and the rig's loop, and run it in rig mode (docs/theory.md §9)")
    syn.add_argument("--rig-duration", type=float, help="with --rig: rig-mode run length (s; default 10)")
    syn.add_argument("--h", type=float, nargs="+", help="delay bounds h_l [h_r] (default 0.8 0.79; with "
                                                        "--scenario: the scenario's)")
    syn.add_argument("--mu", type=float, nargs="+", help="delay-rate bounds mu_l [mu_r] (default 0.72 0.75)")
    syn.add_argument("--system", choices=("nominal", "uncertain", "both"), default="both")
    syn.add_argument("--out", help="output directory (default ./presets/gains under the current directory)")
    syn.add_argument("--name", help="preset name (default certified / certified-uncertain)")
    syn.add_argument("--functional", default="jensen", help="jensen | wirtinger | bessel-legendre:N")
    syn.add_argument("--quick", action="store_true", help="a small grid")
    syn.add_argument("--refine", type=int, default=0,
                     help="alternating convex iterations (asymmetric local/remote gains) from the grid's best "
                          "global set (docs/theory.md §7; default 0 = grid only)")
    syn.add_argument("--gain-structure", default="scalar",
                     help="gains searched by --refine: scalar (eight local/remote gains) or diagonal (per joint "
                          "and side, n = 2, docs/theory.md §3.1; slower certificate)")
    syn.add_argument("--exhaustive", action="store_true",
                     help="certify every spectrally stable candidate (default: best 24 by abscissa + most damped)")
    syn.add_argument("--sim-duration", type=float, default=60.0, help="scenario-2 confirmation run length, 0 = skip")
    syn.add_argument("--json", action="store_true")
    syn.set_defaults(func=cmd_synthesize)

    bench = sub.add_parser("benchmark", help="literature problems: certified h per functional vs the exact limit")
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--quick", action="store_true", help="fewer functionals and coarser tolerances")
    bench.set_defaults(func=cmd_benchmark)


def main(argv=None) -> int:
    """Run ``stability`` standalone: ``python -m teleop_drake.stability.cli check ...`` (the same
    entry point and error handling as ``teleop-drake stability``)."""
    from teleop_drake.cli import main as teleop_main

    return teleop_main(["stability", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
