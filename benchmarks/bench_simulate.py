"""Benchmark: the teleoperator Diagram's speed and accuracy, alone or against JiTCDDE, and Monte Carlo runs/s.

Default mode prints, per (scenario, controller): simulated seconds per wall second, integrator
steps, and the max position error against the reference run (REFERENCE: RK5 at accuracy 1e-8).

``--vs-jitcdde`` runs the same closed loop — eqs. (1)–(2) with the IDA-PBC laws of eqs. (27)–(28),
the scenario's forces (eqs. (13)–(14): τ0 tables, S, D), the scenario's gains, the drawn true
masses, and sinusoidal delays T_l(t), T_r(t) that both can read — in the Diagram (``simulate``) and
in JiTCDDE (the closed-form arm of docs/errata.md §1–§2, compiled to C, rtol 1e-6), paired in one
process, best of 3, for scenario 1 and scenario 2.  It prints both wall times, their ratio, the max
position difference between the two, and the Diagram's max position error against the reference
Diagram run (RK5, accuracy 1e-8).  Then (unless ``--no-monte-carlo``) Monte Carlo runs/s for 20
scenario-2 draws of 60 s on all cores, with the default and with the paper gains, at the study's
Monte Carlo accuracy (``Plan.mc_accuracy``).

``--sweep`` prints, per integrator setting (``scheme:accuracy``) and case (scenario 1 and 2, random
and sinusoidal delays, default gains): steps, evaluations, evaluations/step, wall time and the max
position error against the reference.  Usage:

    python benchmarks/bench_simulate.py [--scenario scenario2] [--gains PRESET] [--duration 60] [--also-scenario1]
    python benchmarks/bench_simulate.py --vs-jitcdde [--duration 80] [--runs 20] [--no-monte-carlo] [--max-step 0.1]
    python benchmarks/bench_simulate.py --sweep [--cases scenario2] [--settings radau3:1e-4,runge_kutta3:1e-4]
    python benchmarks/bench_simulate.py --session [--duration 30]

``--session`` runs a headless scripted live session (:class:`teleop_drake.teleop.TeleopSession`,
no browser, not paced) of the 3-DOF example arm (``tests/stability/three_link_arm.yaml``) following
a recorded operator trace, and prints its CPU seconds per simulated second (best of 3).

Position errors compare samples at the Diagram's own step times (it logs every step); the reference
Diagram run is read there by cubic Hermite interpolation with its logged velocities, JiTCDDE is
integrated to exactly those times.
"""

import argparse
import copy
import os
import tempfile
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # no idle BLAS threads competing for the 2 cores
import sys  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "tests"))
import closed_form  # noqa: E402  (the independent closed-form arm, shared with the tests)
from teleop_drake.config import load_config, with_gains_loaded  # noqa: E402
from teleop_drake.delay_profiles import Sinusoid  # noqa: E402
from teleop_drake.gains import as_matrix, load_gains  # noqa: E402
from teleop_drake.simulate import simulate  # noqa: E402

# The delays both solvers read: T(t) = mean + amplitude sin(2π f t + phase), inside (h, μ) of Section 4.
SINUSOIDS = {"forward": Sinusoid(mean=0.45, amplitude=0.3, frequency=0.2, phase=0.0),
             "backward": Sinusoid(mean=0.42, amplitude=0.3, frequency=0.25, phase=1.0)}


def hermite_at(t_ref, q_ref, v_ref, t):
    """q_ref (samples at t_ref, derivative v_ref) at times t by cubic Hermite interpolation, per column."""
    k = np.clip(np.searchsorted(t_ref, t, side="right") - 1, 0, len(t_ref) - 2)
    t0, t1 = t_ref[k], t_ref[k + 1]
    dt = (t1 - t0)[:, None]
    s = np.clip((t - t0) / (t1 - t0), 0.0, 1.0)[:, None]
    s2, s3 = s * s, s * s * s
    return ((2 * s3 - 3 * s2 + 1) * q_ref[k] + (s3 - 2 * s2 + s) * dt * v_ref[k]
            + (-2 * s3 + 3 * s2) * q_ref[k + 1] + (s3 - s2) * dt * v_ref[k + 1])


def position_error(run, ref) -> float:
    """max over joints/arms/samples of |q − q_ref| (ref Hermite-interpolated at run's sample times)."""
    end = min(run.t[-1], ref.t[-1])
    keep = run.t <= end
    err = 0.0
    for q, v in (("q_l", "v_l"), ("q_r", "v_r")):
        ours = getattr(run, q)[keep]
        theirs = hermite_at(ref.t, getattr(ref, q), getattr(ref, v), run.t[keep])
        err = max(err, float(np.max(np.abs(ours - theirs))))
    return err


#: The reference every error is measured against: RK5 at accuracy 1e-8 (>= 100x tighter than any
#: default; radau3 at 1e-7 needs 136 000 steps and 126 s for 60 s of scenario 1, RK5 36 000 and 20 s).
REFERENCE = {"scheme": "runge_kutta5", "accuracy": 1e-8}


def reference_run(config):
    """The config simulated with the REFERENCE integrator settings, max step at most 0.01 s (RK5's
    first trial step of 0.1 s overflows on scenario 1's −1440 s⁻¹ root, and Drake then stops at the
    NaN force).  A reference that does not reach the end is an error, not a zero."""
    tight = copy.deepcopy(config)
    tight.simulation.simulator.integration_scheme = REFERENCE["scheme"]
    tight.simulation.simulator.accuracy = REFERENCE["accuracy"]
    tight.simulation.simulator.max_step_size = min(tight.simulation.simulator.max_step_size, 0.01)
    ref = simulate(tight)
    if ref.metrics.get("end_time", 0.0) < tight.simulation.duration - 1e-9:
        raise RuntimeError(f"the reference run stopped at t = {ref.metrics.get('end_time')} s: "
                           f"{ref.metrics.get('diverged_reason', ref.metrics.get('status'))}")
    return ref


def best_of(n, fn):
    """The result with the smallest ``wall_time`` among n calls of fn()."""
    best = None
    for _ in range(n):
        out = fn()
        if best is None or out["wall_time"] < best["wall_time"]:
            best = out
    return best


# --- default mode: the Diagram alone -----------------------------------------------------------------

def bench(name, controller, gains, duration):
    config = load_config(name)
    config.controller = controller
    if gains:
        config.gains = gains
    config.simulation.duration = duration
    simulate(copy.deepcopy(config))  # warm-up (imports, parsing)
    best = None
    for _ in range(3):
        run = simulate(copy.deepcopy(config))
        if best is None or run.stats["wall_time"] < best.stats["wall_time"]:
            best = run
    ref = reference_run(config)
    label = controller if controller == "pd" else f"ida-pbc/{config.gains}"
    print(f"{name:10s} {label:20s} {best.stats['integrator']:13s} RTF {best.stats['realtime_factor']:6.1f}x "
          f"({best.stats['sim_time']:.0f} s in {best.stats['wall_time']:.2f} s, {best.stats['steps']} steps)  "
          f"|q − q_ref| <= {position_error(best, ref):.2e} rad  [ref: {REFERENCE['scheme']} accuracy {REFERENCE['accuracy']:g}, "
          f"RTF {ref.stats['realtime_factor']:.1f}x]  verdict {best.metrics['verdict']}", flush=True)


# --- --sweep: integrator settings against one tight reference ------------------------------------

SWEEP = ("radau3:1e-4", "radau3:5e-5", "radau3:3e-5", "radau3:1e-4:0.2", "radau3:1e-4:0.1", "radau3:3e-5:0.1",
         "radau1:1e-4", "runge_kutta3:1e-4", "bogacki_shampine3:1e-4", "runge_kutta5:1e-4")


def sweep_cases(duration):
    """(label, config) per case: scenario 1 and 2 with their random delays, and with the sinusoids."""
    cases = []
    for name in ("scenario1", "scenario2"):
        config = load_config(name)
        config.simulation.duration = duration
        cases.append((f"{name} random", config))
        cases.append((f"{name} sinusoid", sinusoid_config(name, duration)))
    return cases


EXPLICIT = ("runge_kutta2", "runge_kutta3", "runge_kutta5", "bogacki_shampine3")


def _stiffness(config):
    from teleop_drake.integrator import stiffness_estimate
    from teleop_drake.station import make_teleop_station

    loaded = with_gains_loaded(config)
    return stiffness_estimate(loaded, make_teleop_station(loaded)[1])


def sweep(duration, settings, ref_accuracy, ref_scheme="runge_kutta5", max_explicit_rate=500.0, only=""):
    """Per case and setting: steps, evaluations, wall time (best of 2), max |q − q_ref|.

    A setting is ``scheme:accuracy`` or ``scheme:accuracy:max_step`` (error control is required:
    config validation).
    Explicit schemes are skipped where the stiffness estimate exceeds ``max_explicit_rate``
    (scenario 1, 1440 s⁻¹: runge_kutta3 needs 37 800 steps for 60 s, 10 s of wall time).
    """
    for label, config in sweep_cases(duration):
        if only not in label:
            continue
        rate = _stiffness(config)
        REFERENCE.update(scheme=ref_scheme, accuracy=ref_accuracy)
        ref = reference_run(config)
        print(f"{label} (stiffness estimate {rate:.0f} 1/s): reference {ref_scheme} accuracy {ref_accuracy:g} "
              f"({ref.stats['steps']} steps, {ref.stats['wall_time']:.2f} s)", flush=True)
        for setting in settings:
            parts = setting.split(":")
            scheme = parts[0]
            if scheme in EXPLICIT and rate > max_explicit_rate:
                continue
            cfg = copy.deepcopy(config)
            sim = cfg.simulation.simulator
            sim.integration_scheme = scheme
            sim.accuracy = float(parts[1])
            what = f"accuracy {float(parts[1]):.0e}"
            if len(parts) > 2:
                sim.max_step_size = float(parts[2])
                what += f" h<={float(parts[2]):g}"
            run = best_of(2, lambda: (lambda r: {"wall_time": r.stats["wall_time"], "run": r})(simulate(copy.deepcopy(cfg))))["run"]
            s = run.stats
            print(f"  {scheme:18s} {what:24s}: {s['steps']:6d} steps {s['derivative_evaluations']:7d} "
                  f"evaluations ({s['derivative_evaluations'] / max(s['steps'], 1):4.1f}/step) {s['wall_time']:6.2f} s "
                  f"max |q − q_ref| {position_error(run, ref):.2e} rad  {run.metrics['verdict']}", flush=True)


# --- --vs-jitcdde: the same loop in JiTCDDE ----------------------------------------------------------

def _piecewise_linear(se, t, times, values):
    """τ0(t) of a ForceConfig table, exactly, as v0 + Σ slope changes · relu(t − t_k) (held outside)."""
    times = [float(x) for x in times]
    values = np.asarray(values, dtype=float)
    n = values.shape[1]
    slopes = [np.zeros(n)] + [(values[k + 1] - values[k]) / (times[k + 1] - times[k])
                              for k in range(len(times) - 1)] + [np.zeros(n)]
    out = []
    for j in range(n):
        expr = float(values[0, j])
        for k, tk in enumerate(times):
            change = float(slopes[k + 1][j] - slopes[k][j])
            if change != 0.0:
                expr = expr + change * (t - tk + se.Abs(t - tk)) / 2
        out.append(expr)
    return out


def jitcdde_model(config, true_masses, tmpdir):
    """Compile eqs. (1)–(2) + (27)–(28) for the config to C; returns a function running it to given times."""
    import jitcdde
    import symengine as se

    y, t = jitcdde.y, jitcdde.t
    arm, n = config.arm, 2
    nominal = (arm.m1, arm.m2)
    preset = load_gains(config.gains)
    T = {name: s.mean + s.amplitude * se.sin(2 * np.pi * s.frequency * t + s.phase) for name, s in SINUSOIDS.items()}
    # state: q_l (0,1), v_l (2,3), q_r (4,5), v_r (6,7), z_l (8,9), z_r (10,11)
    ql, vl, qr, vr, zl, zr = ([y(i) for i in range(k, k + 2)] for k in range(0, 12, 2))
    qr_delayed = [y(4 + i, t - T["backward"]) for i in range(n)]
    ql_delayed = [y(0 + i, t - T["forward"]) for i in range(n)]

    def force(cfg, q, v, sign):
        S, D = as_matrix(cfg.stiffness, n, "stiffness"), as_matrix(cfg.damping, n, "damping")
        tau0 = _piecewise_linear(se, t, cfg.times, cfg.values)
        return [tau0[i] + sign * sum(S[i, j] * q[j] + D[i, j] * v[j] for j in range(n)) for i in range(n)]

    def side(q, v, z, q_other, tau_ext, true_m, gains):
        F = {k: np.asarray(m, dtype=float) for k, m in gains.matrices(n).items()}
        M, C, g = closed_form.arm_terms(q, v, *true_m, arm.l1, arm.l2, trig=se)
        Mb, Cb, gb = closed_form.arm_terms(q, v, *nominal, arm.l1, arm.l2, trig=se)
        e = [q[i] - q_other[i] for i in range(n)]
        Mv = [sum(Mb[i][j] * v[j] for j in range(n)) for i in range(n)]
        tau = [gb[i] - sum(Cb[j][i] * v[j] for j in range(n))
               + sum(F["position"][i, j] * q[j] + F["damping"][i, j] * Mv[j] + F["coupling"][i, j] * e[j]
                     + F["integral"][i, j] * z[j] for j in range(n)) for i in range(n)]
        rhs = [tau[i] + tau_ext[i] - sum(C[i][j] * v[j] for j in range(n)) - g[i] for i in range(n)]
        det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
        acc = [(M[1][1] * rhs[0] - M[0][1] * rhs[1]) / det, (M[0][0] * rhs[1] - M[1][0] * rhs[0]) / det]
        return [v[0], v[1]] + acc + e

    tau_h = force(config.human, ql, vl, -1.0)
    tau_e = force(config.environment, qr, vr, +1.0)
    local = side(ql, vl, zl, qr_delayed, tau_h, true_masses["local"], preset.local)
    remote = side(qr, vr, zr, ql_delayed, [-x for x in tau_e], true_masses["remote"], preset.remote)
    f = local[:4] + remote[:4] + local[4:] + remote[4:]
    max_delay = max(s.mean + s.amplitude for s in SINUSOIDS.values())
    dde = jitcdde.jitcdde(f, max_delay=max_delay, verbose=False)
    dde.compile_C(verbose=False)
    path = dde.save_compiled(os.path.join(tmpdir, f"teleop_{config.name}.so"), overwrite=True)
    init = config.initial
    y0 = np.concatenate([init.q_l, init.v_l, init.q_r, init.v_r, np.zeros(4)]).astype(float)

    def run(times, rtol=1e-6, atol=1e-9):
        start, cpu = time.perf_counter(), time.process_time()
        solver = jitcdde.jitcdde(n=12, module_location=path, max_delay=max_delay, verbose=False)
        solver.set_integration_parameters(rtol=rtol, atol=atol, first_step=1e-3, max_step=0.1)
        solver.constant_past(y0, time=0.0)
        solver.adjust_diff()
        out = np.array([solver.integrate(ti) for ti in times])
        return {"wall_time": time.perf_counter() - start, "cpu_time": time.process_time() - cpu, "y": out}

    return run


def sinusoid_config(name, duration, max_step=None):
    """The scenario with the benchmark's sinusoidal delays, every step logged."""
    config = load_config(name)
    config.simulation.duration = duration
    if max_step:
        config.simulation.simulator.max_step_size = max_step
    config.forward_delay.profile = copy.deepcopy(SINUSOIDS["forward"])
    config.backward_delay.profile = copy.deepcopy(SINUSOIDS["backward"])
    config.gains = load_gains(config.gains)
    return config


def vs_jitcdde(name, duration, tmpdir, max_step=None):
    config = sinusoid_config(name, duration, max_step)
    simulate(copy.deepcopy(config))  # warm-up
    start = time.perf_counter()
    probe = simulate(copy.deepcopy(config))
    build = time.perf_counter() - start - probe.stats["wall_time"]
    compile_start = time.perf_counter()
    run_dde = jitcdde_model(config, probe.true_masses, tmpdir)
    compile_time = time.perf_counter() - compile_start
    times = np.unique(probe.t[probe.t > 0])
    drake_best, dde_best, drake_cpu, dde_cpu = None, None, float("inf"), float("inf")
    for _ in range(3):  # paired: one Diagram run, then one JiTCDDE run, three times
        cpu = time.process_time()
        run = simulate(copy.deepcopy(config))
        drake_cpu = min(drake_cpu, time.process_time() - cpu)  # includes the build (≈ 0.05 s)
        if drake_best is None or run.stats["wall_time"] < drake_best.stats["wall_time"]:
            drake_best = run
        out = run_dde(times)
        dde_cpu = min(dde_cpu, out["cpu_time"])
        if dde_best is None or out["wall_time"] < dde_best["wall_time"]:
            dde_best = out
    ref = reference_run(config)
    keep = drake_best.t > 0
    index = np.searchsorted(times, drake_best.t[keep])
    if len(times) != len(np.unique(drake_best.t[keep])) or not np.array_equal(times[index], drake_best.t[keep]):
        raise RuntimeError("the Diagram's step times differ between repeated runs of the same config")
    diff = max(float(np.max(np.abs(drake_best.q_l[keep] - dde_best["y"][index, 0:2]))),
               float(np.max(np.abs(drake_best.q_r[keep] - dde_best["y"][index, 4:6]))))
    stats = drake_best.stats
    ratio = stats["wall_time"] / dde_best["wall_time"]
    print(f"{name}: {stats['sim_time']:.0f} s simulated, verdict {drake_best.metrics['verdict']}\n"
          f"  Diagram  {stats['wall_time']:7.3f} s  ({stats['integrator']}, accuracy {stats['accuracy']:g}, "
          f"max_step {stats['max_step']:g} s, {stats['steps']} steps, {stats['derivative_evaluations']} "
          f"derivative evaluations; build {build:.3f} s)\n"
          f"  JiTCDDE  {dde_best['wall_time']:7.3f} s  (rtol 1e-6, atol 1e-9; compile {compile_time:.1f} s)\n"
          f"  ratio Diagram / JiTCDDE = {ratio:.2f} (wall); CPU time (best of 3) Diagram {drake_cpu:.3f} s "
          f"(with build), JiTCDDE {dde_cpu:.3f} s, ratio {drake_cpu / dde_cpu:.2f}\n"
          f"  max |q_Diagram − q_JiTCDDE| = {diff:.2e} rad\n"
          f"  max |q − q_ref| = {position_error(drake_best, ref):.2e} rad against the Diagram with "
          f"{REFERENCE['scheme']} at accuracy {REFERENCE['accuracy']:g} ({ref.stats['steps']} steps, {ref.stats['wall_time']:.2f} s)",
          flush=True)
    return ratio


def session_cost(duration):
    """CPU s per simulated s of a headless scripted live session of the 3-DOF arm (best of 3)."""
    from teleop_drake.teleop import SessionOptions, TeleopSession, prepare_config
    here = os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tmp:
        trace = os.path.join(tmp, "operator.csv")
        times = np.arange(0.0, duration + 1.0, 0.1)
        with open(trace, "w") as f:
            f.write("time,q1,q2,q3\n")
            for t in times:   # slow sweeps of the three joint targets
                f.write(f"{t:.3f},{0.4 * np.sin(0.5 * t):.6f},{0.2 + 0.3 * np.sin(0.3 * t):.6f},{-0.3 + 0.2 * np.cos(0.4 * t):.6f}\n")
        best, session = float("inf"), None
        for _ in range(3):
            config = prepare_config(load_config(os.path.join(here, "..", "tests", "stability", "three_link_arm.yaml")),
                                    duration)
            cpu = time.process_time()
            session = TeleopSession(config, None, SessionOptions(duration=duration, operator_file=trace, headless=True,
                                                                 realtime_rate=0.0))
            session.run()
            best = min(best, time.process_time() - cpu)
        steps = session.refresh.steps()
        print(f"session (3-DOF arm, scripted, headless, {duration:g} s, {session.scheme}, {steps} steps, "
              f"end: {session.end_reason}): {best:.2f} CPU s = {best / duration:.3f} CPU s per simulated s "
              f"(best of 3, build included)", flush=True)


def _reason_kind(reason: str) -> str:
    if "growing" in reason:
        return "|q̇| growing (early stop)"
    if "collapsed" in reason:
        return "step size collapsed"
    return reason.split(" at t")[0].split(" =")[0] or "other"


def monte_carlo_rate(n_runs, duration, max_step=None):
    """Runs/s of n_runs scenario-2 draws (random delays, drawn masses) on all cores, per gain set.

    Each gain set runs in its own process pool, so the pool's CPU time (user + system of the
    finished workers, start-up and imports included) is measured too: n_runs / (CPU / cores) is
    the rate an otherwise idle machine would reach.
    """
    import resource
    from teleop_drake.study.montecarlo import monte_carlo
    from teleop_drake.study.runner import make_executor
    from teleop_drake.config import TeleopConfig
    from teleop_drake.study.plan import Plan
    base = load_config("scenario2")
    base.simulation.duration = duration
    if max_step:
        base.simulation.simulator.max_step_size = max_step
    if Plan().mc_accuracy is not None:  # as the study's Monte Carlo draws
        base.simulation.simulator.accuracy = Plan().mc_accuracy
    cores = os.cpu_count() or 1
    for label in (TeleopConfig().gains, "paper"):
        config = copy.deepcopy(base)
        config.gains = label
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        with make_executor() as executor:
            records = monte_carlo({label: config}, n_runs=n_runs, executor=executor, progress=False)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        verdicts = [r["metrics"].get("verdict", "failed") for r in records]
        walls = [r["stats"].get("wall_time", float("nan")) for r in records]
        ends = [r["metrics"].get("end_time", float("nan")) for r in records]
        kinds = [_reason_kind(r["metrics"].get("diverged_reason", "")) for r in records
                 if r["metrics"].get("verdict") == "diverged"]
        print(f"Monte Carlo {label:20s} {n_runs} draws x {duration:g} s on {cores} cores: {wall:6.1f} s wall = "
              f"{n_runs / wall:.2f} runs/s; pool CPU {cpu:.1f} s = {cpu / n_runs:.2f} CPU s/run -> "
              f"{n_runs / (cpu / cores):.2f} runs/s on {cores} idle cores; verdicts "
              f"{ {v: verdicts.count(v) for v in sorted(set(verdicts))} }; per-run wall median "
              f"{np.median(walls):.2f} s; simulated s median {np.median(ends):.1f}"
              + (f"; diverged by { {k: kinds.count(k) for k in sorted(set(kinds))} }" if kinds else ""), flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="scenario2")
    parser.add_argument("--gains", default=None, help="IDA-PBC preset (default: the scenario's)")
    parser.add_argument("--duration", type=float, default=None, help="simulated s (default 60; 80 with --vs-jitcdde)")
    parser.add_argument("--also-scenario1", action="store_true")
    parser.add_argument("--vs-jitcdde", action="store_true", help="the Diagram against JiTCDDE, and Monte Carlo runs/s")
    parser.add_argument("--runs", type=int, default=20, help="Monte Carlo draws per gain set (with --vs-jitcdde)")
    parser.add_argument("--no-monte-carlo", action="store_true")
    parser.add_argument("--only-monte-carlo", action="store_true", help="with --vs-jitcdde: Monte Carlo runs/s only")
    parser.add_argument("--sweep", action="store_true", help="integrator settings against one tight reference")
    parser.add_argument("--session", action="store_true", help="a headless scripted live session's CPU s per simulated s")
    parser.add_argument("--settings", default=",".join(SWEEP), help="with --sweep: scheme:accuracy,...")
    parser.add_argument("--ref-accuracy", type=float, default=1e-8, help="with --sweep: the reference's accuracy")
    parser.add_argument("--cases", default="", help="with --sweep: only the cases whose label contains this")
    parser.add_argument("--ref-scheme", default="runge_kutta5",
                        help="with --sweep: the reference's scheme (radau3 at 1e-7 needs 136 000 steps on scenario 1)")
    parser.add_argument("--max-step", type=float, default=None,
                        help="simulation.simulator.max_step_size for every Diagram run (default: the scenario's)")
    args = parser.parse_args()
    start = time.perf_counter()
    print(f"load: {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} (1/5/15 min), "
          f"{os.cpu_count()} cores", flush=True)
    if args.session:
        session_cost(args.duration or 30.0)
    elif args.sweep:
        sweep(args.duration or 60.0, args.settings.split(","), args.ref_accuracy, args.ref_scheme, only=args.cases)
    elif args.vs_jitcdde:
        with tempfile.TemporaryDirectory() as tmpdir:
            for name in () if args.only_monte_carlo else ("scenario1", "scenario2"):
                vs_jitcdde(name, args.duration or 80.0, tmpdir, args.max_step)
        if not args.no_monte_carlo:
            monte_carlo_rate(args.runs, 60.0, args.max_step)
    else:
        scenarios = [args.scenario] + (["scenario1"] if args.also_scenario1 else [])
        for name in scenarios:
            for controller in ("ida-pbc", "pd"):
                bench(name, controller, args.gains, args.duration or 60.0)
    print(f"total benchmark time {time.perf_counter() - start:.0f} s; load now "
          f"{os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f}")


if __name__ == "__main__":
    main()
