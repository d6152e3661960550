"""The whole Drake diagram against an independent DDE solver (JiTCDDE) on the same closed loop.

JiTCDDE integrates eqs. (1)–(2) with the IDA-PBC laws (27)-(28), written here symbolically from the
closed-form arm (tests/closed_form.py formulas: Christoffel C, gravity with g), constant delays and
constant non-passive forces, with true masses different from the nominal ones.  Both start from a
constant past (the initial state), as the delay block holds the initial value before t = 0.
"""

import closed_form as cf
import numpy as np

import jitcdde  # in the test extra
import symengine as se  # a jitcdde dependency

from teleop_drake.config import load_config
from teleop_drake.delay_profiles import Constant
from teleop_drake.forces import ForceConfig
from teleop_drake.simulate import simulate

L1, L2 = 0.2, 0.18
F = dict(f21=-1.0, f22=-50.0, f23=-0.5, f24=-0.3)
T_L, T_R = 0.3, 0.2                 # forward (local -> remote), backward (remote -> local)
TAU_H, TAU_E = (0.2, 0.1), (0.05, -0.02)


def arm_terms(q, v, m1, m2):
    """The closed form of tests/closed_form.py, symbolically."""
    return cf.arm_terms(q, v, m1, m2, L1, L2, trig=se)


def side_equations(q, v, z, q_other_delayed, tau_ext, true_m, nominal_m):
    """q̇, q̈, ż of one side: M q̈ = τ* + τ_ext − C q̇ − g with τ* of eq. (27)."""
    M, C, g = arm_terms(q, v, *true_m)
    Mb, Cb, gb = arm_terms(q, v, *nominal_m)
    e = [q[i] - q_other_delayed[i] for i in range(2)]
    tau = [gb[i] - sum(Cb[j][i] * v[j] for j in range(2)) + F["f21"] * q[i]
           + F["f22"] * sum(Mb[i][j] * v[j] for j in range(2)) + F["f23"] * e[i] + F["f24"] * z[i]
           for i in range(2)]
    rhs = [tau[i] + tau_ext[i] - sum(C[i][j] * v[j] for j in range(2)) - g[i] for i in range(2)]
    det = M[0][0] * M[1][1] - M[0][1] * M[1][0]
    acc = [(M[1][1] * rhs[0] - M[0][1] * rhs[1]) / det, (M[0][0] * rhs[1] - M[1][0] * rhs[0]) / det]
    return [v[0], v[1]] + acc + e


def test_drake_diagram_matches_jitcdde_on_the_same_closed_loop(tmp_path):
    """Positions agree to 1e-6 rad over 10 s (Drake at accuracy 1e-7 vs JiTCDDE at rtol 1e-9; measured
    agreement ≈ 1e-9 rad, while a 2 % change of f23 in the JiTCDDE model moves them apart by 5e-4)."""
    config = load_config("scenario2")
    config.gains = str(tmp_path / "g.yaml")
    (tmp_path / "g.yaml").write_text(
        "local: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.3]}\n"
        "remote: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.3]}\n")
    config.forward_delay.profile = Constant(value=T_L)
    config.backward_delay.profile = Constant(value=T_R)
    config.human = ForceConfig(times=[0.0], values=[list(TAU_H)])
    config.environment = ForceConfig(times=[0.0], values=[list(TAU_E)])
    config.simulation.duration = 10.0
    config.simulation.simulator.accuracy = 1e-7
    config.simulation.simulator.max_step_size = 0.01
    config.simulation.seed = 7
    drake = simulate(config)
    true_l, true_r = drake.true_masses["local"], drake.true_masses["remote"]
    nominal = (config.arm.m1, config.arm.m2)
    assert not np.allclose(true_l, nominal)

    y, t = jitcdde.y, jitcdde.t
    ql, vl, qr, vr, zl, zr = ([y(i) for i in range(k, k + 2)] for k in range(0, 12, 2))
    qr_delayed = [y(4, t - T_R), y(5, t - T_R)]
    ql_delayed = [y(0, t - T_L), y(1, t - T_L)]
    local = side_equations(ql, vl, zl, qr_delayed, TAU_H, true_l, nominal)
    remote = side_equations(qr, vr, zr, ql_delayed, [-x for x in TAU_E], true_r, nominal)
    f = local[:4] + remote[:4] + local[4:] + remote[4:]
    dde = jitcdde.jitcdde(f, max_delay=max(T_L, T_R), verbose=False)
    dde.set_integration_parameters(rtol=1e-9, atol=1e-12, first_step=1e-3, max_step=0.01)
    y0 = np.array([0, 0, 0, 0, 0.1, 0.1, 0, 0, 0, 0, 0, 0], dtype=float)
    dde.constant_past(y0, time=0.0)
    dde.compile_C(verbose=False)
    dde.adjust_diff()
    times = np.linspace(0.5, 10.0, 20)
    ref = np.array([dde.integrate(ti) for ti in times])
    for key, columns in (("q_l", slice(0, 2)), ("q_r", slice(4, 6))):
        ours = np.column_stack([np.interp(times, drake.t, getattr(drake, key)[:, j]) for j in range(2)])
        np.testing.assert_allclose(ours, ref[:, columns], atol=1e-6)
