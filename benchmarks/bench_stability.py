"""Performance figures of the stability toolchain (docs/theory.md §2, §6).

Targets: one 16-vertex Theorem 1 check < 0.5 s; one correct-certificate feasibility at the paper's
bounds < 5 s; the spectrum at one delay pair < 1 s; synthesis < 10 min.  Prints measured figures
(best of ``--repeat`` warm runs; the first call pays for imports and the uncertainty box) and the
machine's load (the machine may be shared).  ``--literature`` also runs
``teleop-drake stability benchmark`` (textbook problem per functional, teleoperator margins).

    python benchmarks/bench_stability.py [--repeat 3] [--synthesis] [--literature] [--diagonal] [--gravity]
    python benchmarks/bench_stability.py --scenario scenario2 [--draws 5] [--cli] [--synthesize]
        [--gains f21,f22,f23,f24]   (run-level certificate, docs/theory.md §8)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from teleop_drake.config import TeleopConfig  # noqa: E402
from teleop_drake.gains import load_gains  # noqa: E402
from teleop_drake.stability.certificate import certify  # noqa: E402
from teleop_drake.stability.model import LoopGains  # noqa: E402
from teleop_drake.stability.spectrum import vertex_spectra  # noqa: E402
from teleop_drake.stability.theorem1 import check_theorem1  # noqa: E402
from teleop_drake.stability.uncertainty import compute_uncertainty, default_uncertainty  # noqa: E402

PAPER = LoopGains.symmetric(-1, -12, -1.5, -0.01)
PAPER_U = LoopGains.symmetric(-1.3, -14, -1.5, -0.01)
DAMPED = LoopGains.symmetric(-1, -50, -0.5, -0.01)
STRONG = LoopGains.symmetric(-10, -200, -0.5, -0.01)
DEFAULT = LoopGains.from_preset(load_gains(TeleopConfig().gains))  # the gains `simulate` runs


def best_of(fn, repeat):
    """Best wall time of ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main(argv=None) -> int:
    """Command-line entry point."""
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--synthesis", action="store_true", help="also time a full synthesis (minutes)")
    ap.add_argument("--literature", action="store_true", help="also run the literature benchmark (minutes)")
    ap.add_argument("--diagonal", action="store_true",
                    help="also time the diagonal-gain global certificate (docs/theory.md §3.1; a minute or more)")
    ap.add_argument("--gravity", action="store_true",
                    help="also print the gravity-mismatch root table (docs/theory.md §5.4)")
    ap.add_argument("--scenario", action="append", default=[],
                    help="run-level certificate of a scenario name or config file (docs/theory.md §8): CPU time of "
                         "one check (target 30 s), the verdict, and --draws simulations' max |q_l - q_r|, max |q_dot|")
    ap.add_argument("--draws", type=int, default=5, help="simulations per --scenario (seeds 0..draws-1, 0 = none)")
    ap.add_argument("--gains", default="", help="with --scenario: symmetric gains f21,f22,f23,f24 instead of the "
                    "scenario's (checked and simulated)")
    ap.add_argument("--cli", action="store_true", help="with --scenario: also the CPU of the whole check command")
    ap.add_argument("--synthesize", action="store_true",
                    help="with --scenario: also the CPU of `stability synthesize --scenario` (minutes)")
    ap.add_argument("--force-form", default="rate", choices=("rate", "amplitude"),
                    help="with --scenario: the force form of the check (docs/theory.md §8, §8.2; default rate)")
    args = ap.parse_args(argv)
    from teleop_drake.stability.benchmark import machine_note

    print(machine_note())
    if args.scenario:
        return bench_scenarios(args.scenario, args.draws, args.cli, args.synthesize, args.gains, args.force_form)
    t = time.perf_counter()
    compute_uncertainty()
    print(f"uncertainty box from the MultibodyPlant (rigorous enclosure): {time.perf_counter() - t:.2f} s")
    default_uncertainty()
    check_theorem1(PAPER)  # warm-up (cvxpy import)
    rows = [
        ("Theorem 1, 16 vertices, nominal Table II", lambda: check_theorem1(PAPER), 0.5),
        ("Theorem 1, 16 vertices, uncertain Table II", lambda: check_theorem1(PAPER_U, uncertain=True), 0.5),
        ("certificate frozen, nominal, damped, paper bounds", lambda: certify(DAMPED, "frozen"), 5.0),
        ("certificate frozen, uncertain, damped, paper bounds", lambda: certify(DAMPED, "frozen", uncertain=True), 5.0),
        ("certificate global 2x2, nominal, (-10,-200,-0.5,-0.01)", lambda: certify(STRONG, "global"), 5.0),
        ("certificate global 2x2, uncertain norm-bounded, (-10,-200,-0.5,-0.01)",
         lambda: certify(STRONG, "global", uncertain=True), 5.0),
        ("certificate global 2x2, uncertain, default gains (gravity included)",
         lambda: certify(DEFAULT, "global", uncertain=True), 5.0),
        ("certificate global 2x2, uncertain scalar-beta, (-10,-200,-0.5,-0.01)",
         lambda: certify(STRONG, "global", uncertain=True, uncertainty="scalar-beta"), 5.0),
        ("certificate frozen, nominal, damped, wirtinger", lambda: certify(DAMPED, "frozen", functional="wirtinger"),
         5.0),
        ("certificate global 2x2, nominal, (-10,-200,-0.5,-0.01), wirtinger",
         lambda: certify(STRONG, "global", functional="wirtinger"), 5.0),
        ("spectrum at T = (0.8, 0.79), nominal (4 vertices)", lambda: vertex_spectra(PAPER, 0.8, 0.79), 1.0),
        ("spectrum at T = (0.8, 0.79), uncertain (16 vertices)",
         lambda: vertex_spectra(PAPER_U, 0.8, 0.79, uncertain=True), 1.0),
    ]
    print(f"{'task':60s} {'best s':>8s} {'target':>7s}  result")
    for name, fn, target in rows:
        sec, out = best_of(fn, args.repeat)
        verdict = getattr(out, "verdict", None) or f"abscissa {out.abscissa:.4g}"
        flag = "ok" if sec < target else "OVER"
        print(f"{name:60s} {sec:8.3f} {target:7.1f}  {flag:4s} {verdict}", flush=True)
    if args.literature:
        from teleop_drake.stability.benchmark import run_benchmark

        run_benchmark(log=print)
    if args.diagonal:
        diag = LoopGains((-3.0, (-200.0, -150.0), -0.05, -0.3), (-3.0, (-200.0, -150.0), -0.05, -0.3))
        for uncertain in (False, True):
            t = time.perf_counter()
            r = certify(diag, "global", uncertain=uncertain)
            print(f"{'certificate global, diagonal gains ' + diag.label() + (' uncertain' if uncertain else ' nominal'):60s} "
                  f"{time.perf_counter() - t:8.3f} {5.0:7.1f}  {r.verdict}", flush=True)
    if args.gravity:
        from teleop_drake.stability.benchmark import gravity_mismatch_roots

        t = time.perf_counter()
        gains = LoopGains.symmetric(-3, -200, -0.05, -0.3)
        print(f"gravity mismatch at equilibria, {gains.label()}, T = (0.8, 0.79), masses all -10 % / all +10 % per arm:")
        for r in gravity_mismatch_roots(gains):
            print(f"  q0 = ({r['q0'][0]:.3f}, {r['q0'][1]:.3f}): max ||K_g|| {r['max_norm_K']:.4f} N m/rad, roots at 0: "
                  f"{r['structural_zeros']}, abscissa {r['abscissa_without']:.5f} -> {r['abscissa_with_mismatch']:.5f} 1/s")
        print(f"  ({time.perf_counter() - t:.1f} s)")
    if args.synthesis:
        from teleop_drake.stability.synthesis import synthesize

        for uncertain in (False, True):
            t = time.perf_counter()
            res = synthesize(uncertain=uncertain, simulate_duration=60.0)
            best = res.best()
            print(f"synthesis ({'uncertain' if uncertain else 'nominal'}): {time.perf_counter() - t:.1f} s "
                  f"(target 600 s), {res.n_candidates} candidates, best "
                  f"{best.gains.label() if best else None} [{best.strength if best else '-'}]", flush=True)
    return 0


def _cpu_of_cli(argv) -> tuple:
    """CPU seconds (this process) and exit code of ``teleop-drake`` run in-process, its stdout dropped."""
    import contextlib
    import io

    from teleop_drake.cli import main as cli_main

    t = time.process_time()
    with contextlib.redirect_stdout(io.StringIO()):
        code = cli_main(argv)
    return time.process_time() - t, code


def _with_gains(cfg, gains_text):
    """``cfg`` with the symmetric gains "f21,f22,f23,f24" as an in-memory preset (simulation and check alike)."""
    from teleop_drake.gains import GainPreset, SideGains

    f = [float(x) for x in gains_text.split(",")]
    side = SideGains(position=[f[0]], damping=[f[1]], coupling=[f[2]], integral=[f[3]])
    cfg.gains = GainPreset(name="bench", description=f"({gains_text})", local=side, remote=side, certificate="",
                           system="uncertain")
    return cfg


def bench_scenarios(names, draws, cli: bool = False, synth: bool = False, gains_text: str = "",
                    form: str = "rate") -> int:
    """The run-level certificate per scenario against simulations (docs/theory.md §8): CPU of one
    check_scenario (target 30 s), with ``cli`` of the whole ``stability check --scenario`` command, with
    ``synth`` of ``stability synthesize --scenario`` (target 15 min)."""
    import copy

    import numpy as np

    from teleop_drake.config import load_config
    from teleop_drake.simulate import simulate
    from teleop_drake.stability.scenario_check import check_scenario
    from teleop_drake.stability.uncertainty import compute_uncertainty

    for name in names:
        cfg = load_config(name)
        if gains_text:
            cfg = _with_gains(cfg, gains_text)
        gains = LoopGains.from_preset(cfg.gains if gains_text else load_gains(cfg.gains))
        uncertain = bool(cfg.simulation.true_masses) and cfg.arm.mass_uncertainty > 0
        compute_uncertainty(cfg.arm)  # the enclosure at the default speed is shared with `check` (cached)
        t = time.process_time()
        v = check_scenario(cfg, gains, uncertain, form=form)
        cpu = time.process_time() - t
        print(f"{name}: check_scenario {cpu:.1f} s CPU (target 30 s)  {v.line()}")
        for c in v.candidates:
            print(f"    v_max candidate: {c}")
        for s_, f in v.by_solver.items():
            print(f"    at the chosen v_max, {s_}: {f}")
        if cli and not gains_text:
            arg = ["--scenario", name] if os.sep not in name and not name.endswith(".yaml") else ["--config", name]
            sec, code = _cpu_of_cli(["stability", "check", *arg, "--json"])
            print(f"    `teleop-drake stability check {' '.join(arg)}` (every judge, both solvers): {sec:.1f} s CPU "
                  f"(exit {code}; the enclosures of the v_max grid cached by the call above)", flush=True)
        if synth and not gains_text:
            sec, code = _cpu_of_cli(["stability", "synthesize", "--scenario", name, "--json"])
            print(f"    `teleop-drake stability synthesize --scenario {name}`: {sec:.1f} s CPU (target 900 s), "
                  f"exit {code}", flush=True)
        if draws <= 0:
            continue
        dmax, vmax, bad, statuses = 0.0, 0.0, 0, set()
        for seed in range(draws):
            c = copy.deepcopy(cfg)
            c.simulation.seed = seed
            r = simulate(c)
            # Euclidean figures against the Euclidean bounds (|q_l - q_r|, and |q_dot_i| per arm)
            d = float(np.linalg.norm(r.q_l - r.q_r, axis=1).max())
            sp = float(max(np.linalg.norm(r.v_l, axis=1).max(), np.linalg.norm(r.v_r, axis=1).max()))
            statuses.add(r.metrics.get("status"))
            bad += int(d > v.error_bound or sp > v.speed_bound)
            dmax, vmax = max(dmax, d), max(vmax, sp)
        print(f"    simulated over {draws} draws ({', '.join(sorted(map(str, statuses)))}): max |q_l - q_r| = {dmax:.4g} "
              f"rad (certified {v.error_bound:.4g}, ratio {v.error_bound / dmax:.3g}), max |q_dot| = {vmax:.4g} rad/s "
              f"(certified {v.speed_bound:.4g}); draws outside a bound: {bad}" + ("" if v.covered else " (not proved)"),
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
