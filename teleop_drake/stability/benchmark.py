"""``teleop-drake stability benchmark``: the literature problems (docs/theory.md §6).

1. The textbook system x' = A x + A_d x(t - T), A = [[-2, 0], [0, -0.9]], A_d = [[-1, 0], [-1, -1]]:
   for a constant delay (mu = 0) the certified h of each functional against the exact limit that the
   project's spectrum computes; for time-varying delays (mu = 0.1, 0.5, 0.8) the certified h of each
   functional (no exact limit is known there; the constant-delay limit bounds them all).
2. The teleoperator at frozen inertia with constant delays: certified round trip h_l + h_r (h_l = h_r)
   against the exact frozen-inertia spectral margin, for the printed Table II gains and for a set whose
   margin is about a second.
"""

from __future__ import annotations

import os
import time

TEXTBOOK_A = [[-2.0, 0.0], [0.0, -0.9]]
TEXTBOOK_AD = [[-1.0, 0.0], [-1.0, -1.0]]
TEXTBOOK_MUS = (0.1, 0.5, 0.8)
#: the printed Table II gains and a set found by scanning (f21, f22, f23, f24) whose frozen-inertia
#: constant-delay margin is about 0.9 s (docs/theory.md §6)
TELEOP_SETS = {"Table II": (-1.0, -12.0, -1.5, -0.01), "seconds margin": (-0.1, -100.0, -0.02, -0.3)}


def machine_note() -> str:
    """One line on the machine's load (timings depend on it)."""
    try:
        load = os.getloadavg()
        return (f"machine: {os.cpu_count()} cores, load average {load[0]:.2f} {load[1]:.2f} {load[2]:.2f} "
                "(shared machine: timings are upper figures)")
    except OSError:
        return f"machine: {os.cpu_count()} cores"


def textbook_rows(functionals, rel_tol: float = 1e-3, log=None):
    """Certified h per functional and mu on the textbook problem; the exact constant-delay limit from
    :func:`.spectrum.single_delay_margin` (docs/theory.md §6)."""
    from .lmi import bisect_h, textbook_problem
    from .spectrum import single_delay_margin

    say = log or (lambda *_: None)
    t0 = time.perf_counter()
    exact = single_delay_margin(TEXTBOOK_A, TEXTBOOK_AD)
    say(f"textbook system: exact constant-delay limit from the spectrum h* = {exact:.5f} "
        f"({time.perf_counter() - t0:.2f} s)")
    say(f"{'functional':20s} {'mu':>4s} {'certified h':>12s} {'share of h*':>12s} {'solves':>7s} {'seconds':>8s}")
    rows = []
    for mu in (0.0,) + TEXTBOOK_MUS:
        for fn in functionals:
            t = time.perf_counter()
            h, res, solves = bisect_h(lambda h: textbook_problem(TEXTBOOK_A, TEXTBOOK_AD, h, mu=mu, functional=fn),
                                      2.0, rel_tol=rel_tol)
            sec = time.perf_counter() - t
            share = h / exact if mu == 0 else None
            rows.append({"problem": "textbook", "functional": fn, "mu": mu,
                         "delay": "constant" if (mu == 0 and fn != "jensen") else "time-varying",
                         "certified_h": h, "exact_h": exact if mu == 0 else None, "share": share,
                         "solves": solves, "seconds": sec})
            say(f"{fn:20s} {mu:4.1f} {h:12.4f} {('%.1f %%' % (100 * share)) if share else '-':>12s} "
                f"{solves:7d} {sec:8.2f}")
    return exact, rows


def teleop_rows(functionals, max_depth: int = 6, rel_tol: float = 0.01, log=None):
    """Frozen-inertia constant-delay margins of the teleoperator (docs/theory.md §4, §6): the exact one
    from :func:`.spectrum.frozen_delay_margin` and the certified round trip per functional."""
    from .certificate import max_certified_h
    from .model import LoopGains
    from .spectrum import frozen_delay_margin
    from .uncertainty import DelayBounds, default_uncertainty

    say = log or (lambda *_: None)
    unc = default_uncertainty()
    a, b = unc.theta_nominal
    rows = []
    for label, g in TELEOP_SETS.items():
        gains = LoopGains.symmetric(*g)
        t = time.perf_counter()
        tau, theta_worst = frozen_delay_margin(gains, a, b, tau_max=8.0)
        say(f"teleoperator {label} {gains.label()}: exact frozen-inertia round-trip margin {1000 * tau:.2f} ms "
            f"(worst theta {theta_worst:.4g}; spectrum {time.perf_counter() - t:.1f} s)")
        for fn in functionals:
            t = time.perf_counter()
            start = DelayBounds(tau / 4, tau / 4, 0.0, 0.0)  # round trip tau/2: the bisection doubles from here
            d, res, solves = max_certified_h(gains, "frozen", start, False, rel_tol=rel_tol, unc=unc,
                                             functional=fn, constant=True, max_depth=max_depth)
            sec = time.perf_counter() - t
            cert = (d.h_l + d.h_r) if d else 0.0
            rows.append({"problem": f"teleoperator {label}", "gains": list(g), "functional": fn,
                         "exact_round_trip": tau, "worst_theta": theta_worst, "certified_round_trip": cert, "share": cert / tau,
                         "cells": len(res.cells) if res else 0, "solves": solves, "seconds": sec})
            say(f"    {fn:20s} certified round trip {1000 * cert:9.2f} ms = {100 * cert / tau:5.1f} % "
                f"({len(res.cells) if res else 0} theta cells, {solves} certificate runs, {sec:.1f} s)")
    return rows


def run_benchmark(quick: bool = False, log=None):
    """Both parts (module docstring); returns (JSON document, printed lines)."""
    lines = []

    def say(s):
        lines.append(s)
        if log:
            log(s)

    say(machine_note())
    fns = ("jensen", "wirtinger", "bessel-legendre:2") if quick else ("jensen", "wirtinger", "bessel-legendre:2",
                                                                     "bessel-legendre:3")
    exact, tb = textbook_rows(fns, rel_tol=5e-3 if quick else 1e-3, log=say)
    tele = teleop_rows(("jensen", "wirtinger"), max_depth=4 if quick else 6, rel_tol=0.02 if quick else 0.01,
                       log=say)
    doc = {"machine": machine_note(), "textbook": {"exact_constant_delay_limit": exact, "rows": tb},
           "teleoperator_frozen_constant_delay": tele}
    return doc, lines


def gravity_mismatch_roots(gains, q2_values=(0.0, 0.5 * 3.141592653589793, 3.141592653589793),
                           q1_values=(0.0, 0.5 * 3.141592653589793), T_l: float = 0.8, T_r: float = 0.79,
                           mass_fraction: float = 0.1, step: float = 1e-6, N: int = 48,
                           all_corners: bool = False) -> list:
    """docs/theory.md §5.4: the 2-joint linearisation at equilibria q0 = (q1, q2) of the built-in arm with
    each arm's true masses at a corner of the +-``mass_fraction`` box (local and remote independently), its
    gravity-mismatch gradient K_i = d(g_true - gbar)/dq (central differences) and inverse inertia
    theta_i = M_true,i(q0)^-1, beta nominal (f22), constant delays (T_l, T_r).  Per configuration: max ||K||,
    the number of roots at s = 0 (structural, expected n = 2 for every K) and the rightmost non-structural
    root with and without the mismatch (worst over the corner pairs).  By default the two corners with all
    masses low or all high (where ||K|| is largest: Delta g is linear in the masses); ``all_corners``: every
    corner of the mass box for each arm (slow)."""
    import itertools

    import numpy as np

    from teleop_drake.arm import ArmConfig, make_arm_plant, nominal_masses
    from teleop_drake.nominal import NominalModel

    from .model import full_dde, gravity_mismatch_dde
    from .spectrum import dde_spectrum

    plant = make_arm_plant(ArmConfig())
    nominal = NominalModel(plant)
    m0 = nominal_masses(plant)
    signs = itertools.product((-1.0, 1.0), repeat=len(m0)) if all_corners else ((-1.0,) * len(m0), (1.0,) * len(m0))
    models = [NominalModel(plant, masses=m0 * (1 + mass_fraction * np.array(s))) for s in signs]
    rows = []
    for q1, q2 in itertools.product(q1_values, q2_values):
        q0 = np.array([q1, q2])
        per_model = []
        for model in models:
            K = np.zeros((2, 2))
            for j in range(2):
                e = np.zeros(2)
                e[j] = step
                K[:, j] = ((model.gravity(q0 + e) - nominal.gravity(q0 + e))
                           - (model.gravity(q0 - e) - nominal.gravity(q0 - e))) / (2 * step)
            per_model.append((K, np.linalg.inv(model.mass_matrix(q0))))
        worst, worst0, n_zero, kmax = -np.inf, -np.inf, set(), 0.0
        for (K_l, th_l), (K_r, th_r) in itertools.product(per_model, per_model):
            kmax = max(kmax, np.linalg.norm(K_l, 2))
            scale = np.ones(12)
            scale[4:6] = scale[10:12] = 1.0 / np.sqrt(max(np.linalg.eigvalsh(th_l)[-1], 1.0))
            a0, al, ar = gravity_mismatch_dde(gains, th_l, th_r, K_l, K_r, n=2)
            sp = dde_spectrum(a0, [(al, T_l), (ar, T_r)], N=N, balance_scale=scale)
            a0n, aln, arn = full_dde(gains, th_l, th_r, n=2)
            sp0 = dde_spectrum(a0n, [(aln, T_l), (arn, T_r)], N=N, balance_scale=scale)
            worst, worst0 = max(worst, sp.abscissa), max(worst0, sp0.abscissa)
            n_zero.add(len(sp.structural))
        rows.append({"q0": (float(q1), float(q2)), "max_norm_K": float(kmax), "structural_zeros": sorted(n_zero),
                     "abscissa_with_mismatch": float(worst), "abscissa_without": float(worst0)})
    return rows
