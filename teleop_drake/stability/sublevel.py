"""What a certificate proves about the state: the sublevel set on which the speed bound holds, and the
assumptions of a verdict as sentences (docs/theory.md §5)."""

from __future__ import annotations

import math

import numpy as np

from .model import IDX, ZETA, LoopGains


def velocity_sublevel(res, gains: LoopGains, unc, n: int, q_r0=(0.1, 0.1), q_l0=(0.0, 0.0)) -> dict:
    """The sublevel set on which the speed bound |q_dot| <= v_max behind delta_C is proved
    (docs/theory.md §5.3).  V >= zeta^T P zeta, |q_dot_i| <= theta_max |p_i| and
    max{|p_i|^2 : zeta^T P zeta <= c} = c lambda_max([P^-1]_{p_i}), so on {V <= c*} with
    c* = v_max^2 / (theta_max^2 max_i lambda_max([P^-1]_{p_i})) the bound holds; V is then
    non-increasing, so trajectories that start there stay there.  A rest history (q_dot = 0 on
    [-h, 0]) has V(0) = zeta0^T P zeta0 with zeta0 = [d0, s_l0 - s_l*, s_r0 - s_r*, 0, ...].
    Reported: c*, V(0) of the scenario start (q_l = ``q_l0``, q_r = ``q_r0``, integrals 0, no force),
    the largest equal offset |q_r - q_l| per joint certified from rest, and the largest constant
    force norm certified from rest at the unforced equilibrium."""
    # full decision matrices (docs/theory.md §3.1) iff the problem was solved with block = 1 for n > 1 joints;
    # the size of P says nothing (Bessel-Legendre moments enlarge the Kronecker P beyond 7n)
    full = n > 1 and int(getattr(res, "block", n)) == 1
    if res.scale is None:
        d = np.ones(res.P.shape[0] * (1 if full else n) + 8 * n)
    else:
        d = np.asarray(res.scale, dtype=float) if full else np.kron(res.scale, np.ones(n))
    nz = res.P.shape[0] * (1 if full else n)
    Pt = np.kron(res.P, np.eye(n)) if (n > 1 and not full) else np.array(res.P)
    Pt = 0.5 * (Pt + Pt.T)
    dz = np.ones(nz)
    dz[:len(ZETA) * n] = d[:len(ZETA) * n]
    Pinv = np.linalg.inv(Pt)
    theta_max = unc.theta_uncertain[1]
    worst = 0.0
    for name in ("p_l", "p_r"):
        i = IDX[name] * n
        blk = Pinv[i:i + n, i:i + n] * np.outer(dz[i:i + n], dz[i:i + n])
        worst = max(worst, float(np.linalg.eigvalsh(blk)[-1]))
    c_star = unc.v_max ** 2 / (theta_max ** 2 * worst)

    def V0(zeta):
        z = np.zeros(nz)
        z[:len(zeta)] = np.asarray(zeta, dtype=float) / dz[:len(zeta)]
        return float(z @ Pt @ z)

    f21, f55 = gains.diagonal("local", 0, n), gains.diagonal("remote", 0, n)
    q_l0 = np.resize(np.asarray(q_l0, dtype=float), n)
    q_r0 = np.resize(np.asarray(q_r0, dtype=float), n)
    zeta0 = np.concatenate([q_l0 - q_r0, f21 * q_l0, f55 * q_r0])
    v_start = V0(zeta0)
    # equal offset per joint: d0 = -r (1..1), s_r0 = f55 r (1..1), q_l = 0
    unit = np.concatenate([-np.ones(n), np.zeros(n), f55 * np.ones(n)])  # f55 per joint
    r_offset = math.sqrt(c_star / V0(unit))
    # constant forces from rest at the unforced equilibrium: zeta0 = [0, tau_h, -tau_e]
    ev = []
    k0 = IDX["s_l"] * n
    blk = Pt[k0:k0 + 2 * n, k0:k0 + 2 * n] / np.outer(dz[k0:k0 + 2 * n], dz[k0:k0 + 2 * n])
    ev = float(np.linalg.eigvalsh(0.5 * (blk + blk.T))[-1])
    r_force = math.sqrt(c_star / ev)
    return {"v_max": unc.v_max, "c_star": c_star, "V0_scenario_start": v_start,
            "scenario_start_certified": bool(v_start <= c_star), "q_l0": list(q_l0), "q_r0": list(q_r0),
            "max_equal_offset_rad": r_offset, "max_constant_force_norm_Nm": r_force}


_MODEL_WORDS = {
    "global": "nonlinear arm through the exact reduced model (docs/theory.md §1: eqs. (32)–(33) in d, s, p, eta, "
              "no linearisation), inverse inertias arbitrarily time-varying in their range; with uncertain masses "
              "regional in the state (the sublevel set below), without them global",
    "global-scalar": "nonlinear arm through the exact reduced model (docs/theory.md §1), per joint",
    "frozen": "linearisation at an equilibrium (eqs. (38)–(39) with the inertia frozen per cell)",
}


def certificate_assumptions(strength: str, uncertain: bool, unc, reading: str = "relative",
                            uncertainty: str = "norm-bounded", sublevel: dict | None = None,
                            gravity: bool = False) -> list:
    """The assumptions a verdict rests on, as sentences (docs/theory.md §5); listed in every output."""
    th = unc.theta_range(uncertain)
    if getattr(unc, "rigorous", False):
        enc = unc.enclosure or {}
        tol = enc.get("rel_tol", float("nan"))
        how = (f"{unc.source}, docs/theory.md §5.5; over the joint box, within {tol:g} relative of the sampled "
               "extremes" + ("" if enc.get("converged", True) else " NOT reached: cell cap hit, the bound is looser"))
        out = [f"{_MODEL_WORDS[strength]}; inertia range from the plant's mass matrix: eig M(q)^-1 "
               f"in [{th[0]:.5g}, {th[1]:.5g}] ({how})"]
    else:
        out = [f"{_MODEL_WORDS[strength]}; inertia range from the plant's mass matrix: eig M(q)^-1 "
               f"in [{th[0]:.5g}, {th[1]:.5g}] over {unc.n_configurations} configurations ({unc.source}); "
               + ("exact for the built-in 2-link arm (M depends on cos q2 only, the grid holds q2 = 0 and pi)"
                  if unc.n == 2 and "built-in" in unc.source else "sampled on a grid, not an enclosure")]
    if strength == "frozen":
        out.append("frozen inertia: theta_l = theta_r inside each cell (slow inertia variation, "
                   "linearisation at every equilibrium), not arbitrary motion")
        if uncertain and unc.n > 1:
            out.append("per-joint scalar analysis: with uncertain masses the two arms' inverse inertias differ at an "
                       "equilibrium and need not commute (a stated simplification; exact for the nominal system)")
    elif strength == "global-scalar":
        out.append("per-joint scalar analysis: the n x n inverse inertias are treated as scalars")
    elif strength == "global" and unc.n > 2:
        out.append(f"n = {unc.n} joints: scalar-times-identity gains and decision matrices P (x) I_n; the "
                   f"non-commuting {unc.n} x {unc.n} inverse inertias reduce to 1- and 2-joint blocks by the "
                   "two-subspace theorem (docs/theory.md §3), so the 2-joint check covers them")
    if not uncertain:
        out.append("true masses equal the nominal ones (Mbar = M, beta = f22, Remark 1)")
        return out
    eps = unc.mass_fraction
    out.append(f"true masses within +-{100 * eps:.3g} % of the nominal ones, each body's mass and rotational inertia "
               f"scaled together, so (1 - eps) Mbar <= M <= (1 + eps) Mbar (relative reading, docs/errata.md §10)")
    if uncertainty == "scalar-beta":
        out.append("beta treated as a scalar times I on its interval (per joint): not proved for the "
                   "non-symmetric 2x2 beta")
    else:
        out.append(f"matrix-valued damping mismatch f22 (Mbar - M) q_dot as a norm-bounded input "
                   f"u^T M^-1 u <= ({eps / (1 - eps):.4g})^2 q_dot^T M q_dot (no scalar-beta reading)")
    if sublevel:
        out.append(f"Coriolis mismatch |dC^T q_dot| <= delta_C |q_dot|, delta_C = {unc.delta_C:.4g}, valid for "
                   f"|q_dot_k| <= {unc.v_max:g} rad/s: proved on the sublevel set V <= c* = {sublevel['c_star']:.3g} "
                   f"(from rest: equal offsets |q_r - q_l| <= {sublevel['max_equal_offset_rad']:.3g} rad per joint, "
                   f"or constant forces of norm <= {sublevel['max_constant_force_norm_Nm']:.3g} N m"
                   + (", the gravity mismatch at the start counted in that force (docs/theory.md §5.4)" if gravity else "")
                   + f"; the scenario start{' (gravity mismatch aside)' if gravity else ''} has "
                   f"V(0) = {sublevel['V0_scenario_start']:.3g}: "
                   f"{'inside' if sublevel['scenario_start_certified'] else 'OUTSIDE'})")
    else:
        out.append(f"Coriolis mismatch bound delta_C = {unc.delta_C:.4g} assumes |q_dot_k| <= {unc.v_max:g} rad/s "
                   "(not proved by this certificate)")
    kg = getattr(unc, "gravity_gradient", float("nan"))
    kind = "rigorous bound" if getattr(unc, "rigorous", False) else "sampled"
    if gravity:
        out.append(f"gravity mismatch g - gbar covered as a norm-bounded input |K_g(q) q_dot| <= {kg:.3g} |q_dot| in "
                   f"s_i = F21 q_i + F24 z_i - dg_i(q_i) (docs/theory.md §5.4); the gradient bound: {kind}")
        return out
    out.append(f"NOT covered by this verdict: the gravity mismatch g - gbar (gradient up to ||K_g|| = {kg:.3g} N m/rad, "
               f"{kind}); it is covered by the uncertain norm-bounded certificate of scalar gains (docs/theory.md §5.4)")
    return out
