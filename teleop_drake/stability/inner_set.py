"""Verdicts no finer enclosure can change: the certificate's inertia set tested from the inside
(docs/theory.md §5.6).

Every certificate of docs/theory.md §2-§3 takes the inverse inertias as any matrices in
{a I <= M^-1 <= b I}, with [a, b] an enclosure of eig M(q)^-1 over the joint box.  Whatever the
enclosure, it contains the eigenvalues sampled at real configurations, so the *sampled* range
[a_s, b_s] is inside every [a, b] it could give.  If the set built on [a_s, b_s] already holds a
constant inverse inertia at which the loop linearised at rest (eqs. (38)-(39), :func:`.model.full_dde`)
has a root with positive real part at constant delays T <= h (|T'| = 0 <= mu: inside every delay
bound the certificate takes), then no certificate of any kind exists for that set: the verdict is
"not certified" whatever the enclosure, and the failing condition is the set, not its bound.

The members tried are the diagonal ones, M^-1 = diag(theta_1, ..., theta_n) with theta_j in
{a_s, b_s}: with diagonal or scalar gains the loop then splits into n one-joint loops, so joint j's
scalar spectrum at (theta_l, theta_r) in {a_s, b_s}^2 is the spectrum of an n-joint member.

The arm's own linearisation at a pose (M(q0)^-1 as a full matrix, :func:`arm_pose_spectrum`) is
printed beside it: it says whether the refuted set's unstable member is one the arm can be.
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError

#: A root counts as unstable when its real part exceeds this (1/s) and the characteristic matrix is
#: singular there to :data:`SINGULAR_TOL` relative to its norm (the Newton-refined root checked again).
UNSTABLE_ABSCISSA = 1e-3
SINGULAR_TOL = 1e-8

#: The constant delays tried, as fractions of the bounds h_l, h_r.
DELAY_FRACTIONS = (0.25, 0.5, 0.75, 1.0)


@dc.dataclass
class InnerRange:
    """Sampled range of eig M(q)^-1 for the nominal masses (nominal masses are in every mass box, and
    there beta = f22 exactly, Remark 1: so the range's members belong to the nominal and the uncertain
    system alike)."""

    theta: tuple
    samples: int
    q_min_eig: np.ndarray
    q_max_eig: np.ndarray

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"theta": list(self.theta), "samples": self.samples,
                "q_at_theta_max": self.q_min_eig.tolist(), "q_at_theta_min": self.q_max_eig.tolist()}


def sampled_inverse_inertia(plant, samples: int = 2000, seed: int = 0) -> InnerRange:
    """[1 / max eig M(q), 1 / min eig M(q)] over ``samples`` uniform configurations of the joint box
    (position limits clipped to [-pi, pi]) from Drake's ``CalcMassMatrix`` at the nominal masses
    (docs/theory.md §5.6)."""
    if not (isinstance(samples, int) and samples >= 1):
        raise ConfigError("samples", f"must be a positive integer, got {samples!r}")
    from .uncertainty import random_configurations

    ctx = plant.CreateDefaultContext()
    lam_lo, lam_hi, q_lo, q_hi = math.inf, 0.0, None, None
    for q in random_configurations(plant, samples, seed):
        plant.SetPositions(ctx, q)
        ev = np.linalg.eigvalsh(plant.CalcMassMatrix(ctx))
        if ev[0] < lam_lo:
            lam_lo, q_lo = float(ev[0]), q
        if ev[-1] > lam_hi:
            lam_hi, q_hi = float(ev[-1]), q
    if not lam_lo > 0:
        raise ConfigError("arm.model_file", f"M(q) is not positive definite at a sampled configuration "
                          f"(min eig {lam_lo:.3g}): check the model's inertias")
    return InnerRange((1.0 / lam_hi, 1.0 / lam_lo), samples, q_lo, q_hi)


@dc.dataclass
class Refutation:
    """An unstable member of the certificate's inertia set: joint ``joint``'s loop at constant delays
    (T_l, T_r) and inverse inertias (theta_l, theta_r) has the root ``root`` (Re > 0)."""

    joint: int
    theta_l: float
    theta_r: float
    T_l: float
    T_r: float
    root: complex
    residual: float

    def as_dict(self) -> dict:
        """JSON-ready summary."""
        return {"joint": self.joint + 1, "theta_l": self.theta_l, "theta_r": self.theta_r, "T_l": self.T_l,
                "T_r": self.T_r, "root": [self.root.real, self.root.imag], "residual": self.residual}


def _confirmed(gains, theta_l, theta_r, T_l, T_r, root) -> float:
    """Smallest singular value of the characteristic matrix at ``root`` over its norm (a true root: ~0)."""
    from .model import full_dde
    from .spectrum import char_matrix

    a0, a_tl, a_tr = full_dde(gains, theta_l, theta_r)
    D, _ = char_matrix(a0, [(a_tl, T_l), (a_tr, T_r)], root)
    s = np.linalg.svd(D, compute_uv=False)
    return float(s[-1] / max(s[0], 1e-300))


def spectral_refutation(gains, delays, theta: tuple) -> Refutation | None:
    """The most unstable diagonal member of {theta[0] I <= M^-1 <= theta[1] I} (module docstring): for
    each joint (every joint's gains for diagonal gains, once for scalar ones), constant delays
    :data:`DELAY_FRACTIONS` x (h_l, h_r) and (theta_l, theta_r) in {a, b}^2, the rightmost root of the
    one-joint loop (eqs. (38)-(39)); None if no root has Re > :data:`UNSTABLE_ABSCISSA` there."""
    from .spectrum import loop_spectrum

    a, b = theta
    joints = [gains] if gains.is_scalar else [gains.joint(j) for j in range(gains.n_joints)]
    worst = None
    for j, g in enumerate(joints):
        for frac in DELAY_FRACTIONS:
            T_l, T_r = frac * delays.h_l, frac * delays.h_r
            for tl, tr in itertools.product((a, b), (a, b)):
                sp = loop_spectrum(g, T_l, T_r, tl, tr)
                if sp.abscissa > UNSTABLE_ABSCISSA and (worst is None or sp.abscissa > worst.root.real):
                    root = complex(sp.roots[0])
                    res = _confirmed(g, tl, tr, T_l, T_r, root)
                    if res < SINGULAR_TOL:
                        worst = Refutation(j, float(tl), float(tr), T_l, T_r, root, res)
    return worst


def arm_pose_spectrum(gains, delays, plant, q) -> float:
    """Abscissa of the n-joint loop linearised at rest at pose ``q`` of the arm itself (theta_l =
    theta_r = M(q)^-1 as a full matrix, nominal masses) at constant delays (h_l, h_r)."""
    from .spectrum import loop_spectrum

    ctx = plant.CreateDefaultContext()
    plant.SetPositions(ctx, np.asarray(q, dtype=float))
    theta = np.linalg.inv(plant.CalcMassMatrix(ctx))
    n = plant.num_velocities()
    return float(loop_spectrum(gains, delays.h_l, delays.h_r, theta, theta, n=n).abscissa)


def describe(ref: Refutation, inner: InnerRange, n: int) -> str:
    """The failing condition in one sentence."""
    a, b = inner.theta
    diag = ", ".join("theta" if k == ref.joint else "..." for k in range(n))
    return (f"the certificate's inertia set {{a I <= M^-1 <= b I}} on the sampled range [a, b] = [{a:.4g}, {b:.4g}] "
            f"of eig M(q)^-1 ({inner.samples} configurations; inside every enclosure) holds the constant "
            f"M_l^-1 = diag({diag}) with theta = {ref.theta_l:.4g} (M_r^-1 likewise, theta = {ref.theta_r:.4g}), at "
            f"which joint {ref.joint + 1}'s loop at constant delays T = {ref.T_l:.3g}/{ref.T_r:.3g} s has the root "
            f"s = {ref.root.real:.4g} +- {abs(ref.root.imag):.4g}j: no certificate exists for that set, whatever its "
            f"enclosure")


def _reason(inp) -> str:
    return inp.out_of_reach.removeprefix("arm.model_file: ")


def inner_check(args, inp, doc: dict, lines: list) -> tuple:
    """``stability check`` for an arm past the rigorous enclosure's reach (``inp.unc is None``): the
    verdict "not certified" when the sampled inertia set holds an unstable member
    (:func:`spectral_refutation`; exit 1), else the one-line reason there is no verdict (exit 2).
    ``doc``, ``lines``: the command's header (JSON, text), extended.  Returns (doc, lines, exit code)."""
    from teleop_drake.arm import make_arm_plant

    if args.rig or args.channel is not None:
        raise ConfigError("arm.model_file", _reason(inp))
    plant = make_arm_plant(inp.config.arm)
    inner = sampled_inverse_inertia(plant)
    ref = spectral_refutation(inp.gains, inp.delays, inner.theta)
    if ref is None:
        a, b = inner.theta
        raise ConfigError("arm.model_file", f"{_reason(inp)}; and the sampled inertia set [{a:.4g}, {b:.4g}] "
                          "has no unstable diagonal member at constant delays, so no verdict either way")
    q0 = np.asarray(inp.config.initial.q_l, dtype=float)
    pose = arm_pose_spectrum(inp.gains, inp.delays, plant, q0)
    doc["certificate"] = {"global": {"verdict": "not certified", "inner_set": inner.as_dict(),
                                     "refutation": ref.as_dict(), "enclosure": _reason(inp),
                                     "start_pose_abscissa": pose}}
    doc["scenario"] = {"covered": False, "reason": "no certificate"}
    lines += [f"inertia (sampled, {inner.samples} configurations): eig M(q)^-1 in [{inner.theta[0]:.6g}, "
              f"{inner.theta[1]:.6g}] (nominal masses: members of the nominal and the uncertain system)",
              f"global certificate: NOT certified - {describe(ref, inner, inp.n)} (docs/theory.md §5.6)",
              f"    the arm itself, linearised at rest at its start pose (M(q0)^-1 full, constant T = "
              f"{inp.delays.h_l:g}/{inp.delays.h_r:g} s): abscissa {pose:.4g} 1/s - the unstable member above is "
              f"{'not one the arm is at that pose' if pose < 0 else 'close to the arm at that pose'}",
              f"    {_reason(inp)}",
              "scenario: NOT covered (no certificate)"]
    doc["ok"], doc["exit_code"] = False, 1
    return doc, lines, 1
