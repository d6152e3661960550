"""The sampled, held loop of the rig as a Lyapunov-Krasovskii problem (docs/theory.md §9).

Each arm's controller samples its own state and the signal from the other side at t_k, computes
eqs. (27)-(28) and holds the torque until the next command takes effect: the arm sees its own state
with the age rho(t) = t - t_k in [0, Ts + t_c], a sawtooth of rate 1 (no rate bound below 1).  With the
input-delay approach every sampled quantity is written as its present value minus a sampling error
eta = y(t) - y(t - rho), and eta is bounded by a rate-free channel (:class:`.lkproblem.ChannelTerms`
``rate_free``: an R double integral only).  :func:`add_sampling` appends these terms to the continuous
problem of :func:`.teleop_lk.teleop_problem` (the reduced coordinates of docs/theory.md §1, so the zero
mode stays removed); :func:`rate_free_channel` is the one function that makes such a channel from
per-channel bounds, for the hold here and for a packet channel (held samples of bounded age, a lost
packet being a longer hold) alike.
"""

from __future__ import annotations

import dataclasses as dc
import math

import numpy as np

from teleop_drake.errors import ConfigError

from .lkproblem import ChannelTerms, LKVertex
from .model import IDX, LoopGains

SIDES = ("l", "r")


@dc.dataclass(frozen=True)
class RigSampling:
    """The rig's sampling (docs/theory.md §9): ``control_period`` Ts = 1 / hardware.rate (s),
    ``computation_delay`` t_c (s) from a sample to its torque taking effect, ``remote_period`` the
    period at which the other side's position was sampled before it entered the network (default Ts).
    The own state's age is at most Ts + t_c (:attr:`own_age`)."""

    control_period: float = 1.0 / 200.0
    computation_delay: float = 0.001
    remote_period: float | None = None

    def __post_init__(self):
        if not (isinstance(self.control_period, (int, float)) and math.isfinite(self.control_period)
                and self.control_period > 0):
            raise ConfigError("control_period", f"must be a positive number of seconds, got {self.control_period!r}")
        if not (isinstance(self.computation_delay, (int, float)) and math.isfinite(self.computation_delay)
                and self.computation_delay >= 0):
            raise ConfigError("computation_delay", f"must be a number of seconds >= 0, got {self.computation_delay!r}")
        rp = self.remote_period
        if rp is not None and not (isinstance(rp, (int, float)) and math.isfinite(rp) and rp >= 0):
            raise ConfigError("remote_period", f"must be a number of seconds >= 0, got {rp!r}")

    @property
    def own_age(self) -> float:
        """Largest age Ts + t_c of the own state in the torque applied (the sawtooth's bound)."""
        return self.control_period + self.computation_delay

    def remote_age(self, mu: float) -> float:
        """Largest age, beyond the network delay T(t), of the other side's position in the torque:
        q_o(t_k - T(t_k)) against q_o(t - T(t)) differs by at most (1 + mu) (Ts + t_c) in its argument,
        and the sample entering the network by one remote period more."""
        rp = self.control_period if self.remote_period is None else self.remote_period
        return (1 + mu) * self.own_age + rp


def rate_free_channel(y_dot, eta, bound: float, eta2=None) -> tuple:
    """A delay channel with no rate bound (docs/theory.md §9): the sampled or held value y(t - T(t)) of a
    signal y, 0 <= T(t) <= ``bound`` varying at any rate.  ``y_dot``: rows of y'(t) on xi; ``eta``:
    rows selecting eta = y(t) - y(t - T) in xi; ``eta2`` (optional): y(t - T) - y(t - bound) for the
    reciprocally convex two-window bound.  Returns (ChannelTerms, bound) for LKProblem.vertices/h.
    V gains int_{-bound}^0 int_{t+a}^t y'^T R y' (Jensen: -int_{t-bound}^t y'^T R y' <= -(1/bound)
    eta^T R eta), whose derivative involves no T'."""
    if not (math.isfinite(bound) and bound > 0):
        raise ConfigError("bound", f"a rate-free channel needs a positive finite delay bound, got {bound!r}")
    return ChannelTerms(None, None, y_dot, eta, 0.0, r_int2=eta2, rate_free=True), float(bound)


@dc.dataclass(frozen=True)
class SamplingBounds:
    """Constants of the sampled loop's norm-bounded terms (docs/theory.md §9; :func:`.sampled.sampling_bounds`
    computes them): ``k_gbar`` >= ||d gbar / dq|| (gravity sampled: |gs| <= k_gbar |eta_q|); the Coriolis
    compensation sampled, |cs| <= ``cs_q`` |eta_q| + ``cs_m`` |eta_m|; ``v_e`` >= |q_dot| (the Euclidean speed
    bound under which cs_q, cs_m and c_m hold); ``c_m`` >= ||Mbar' - Mbar M^-1 M'|| / |q_dot| (0 for nominal
    masses); ``eps_rel`` = eps / (1 - eps) (0: nominal)."""

    k_gbar: float
    cs_q: float
    cs_m: float
    v_e: float
    c_m: float = 0.0
    eps_rel: float = 0.0


def _pad(a, cols):
    return None if a is None else np.hstack([a, np.zeros((a.shape[0], cols))])


def add_sampling(problem, gains: LoopGains, n: int, sampling: RigSampling, bounds: SamplingBounds,
                 mu: tuple, uncertain: bool) -> None:
    """Append the sampled, held control of docs/theory.md §9 to every vertex of ``problem`` (and of its
    companion), in place.  ``gains``: the controller's gains (not the spring-shifted ones); ``mu``:
    (mu_l, mu_r) of the network channels.  Per arm i, xi gains eta_q, eta_z, eta_m (own position,
    integral, controller momentum m = Mbar q_dot at the sample), eta_s (the other side's position: its
    sampling beyond the network delay), the gravity and Coriolis sampling errors gs, cs and, for
    uncertain masses, r = (Mbar - M) M^-1 p' and wm = (Mbar' - Mbar M^-1 M') q_dot, so that m' = p' + r + wm.
    The network channels' R windows grow by the remote age and carry eta_s as a disjoint Jensen piece."""
    nblk_arm = 8 if uncertain else 6
    names = ["eq", "ez", "em", "es", "gs", "cs"] + (["r", "wm"] if uncertain else [])
    nx0 = problem.E.shape[1]
    extra = 2 * nblk_arm * n
    problem.E = _pad(problem.E, extra)
    own = sampling.own_age
    rem = [sampling.remote_age(mu[0]), sampling.remote_age(mu[1])]
    h_net = list(problem.h[:2])
    new = []
    for v in problem.vertices:
        F = _pad(v.F, extra)
        cols = nx0 + extra

        def sel(side, name):
            s = np.zeros((n, cols))
            k = nx0 + (SIDES.index(side) * nblk_arm + names.index(name)) * n
            s[:, k:k + n] = np.eye(n)
            return s

        def blk(name):
            s = np.zeros((n, cols))
            s[:, IDX[name] * n:(IDX[name] + 1) * n] = np.eye(n)
            return s

        chans = [dc.replace(c, s_sig=_pad(c.s_sig, extra), s_del=_pad(c.s_del, extra), r_sig=_pad(c.r_sig, extra),
                            r_int=_pad(c.r_int, extra), s_hdel=_pad(c.s_hdel, extra), r_int2=_pad(c.r_int2, extra),
                            y_now=_pad(c.y_now, extra), r_extra=tuple((_pad(m, extra), ln) for m, ln in c.r_extra))
                 for c in v.channels]
        mults = [(name, _pad(L, extra), coef) for name, L, coef in v.multipliers]
        for side, sgn in (("l", 1.0), ("r", -1.0)):
            key = "local" if side == "l" else "remote"
            f21, f22, f23, f24 = (gains.matrix(key, k, n) for k in range(4))
            other_eta = "eta_l" if side == "l" else "eta_r"
            e_now = sgn * blk("d") + blk(other_eta)                       # e_l = d + eta_l, e_r = -d + eta_r
            e_held = e_now - sel(side, "eq") + sel(side, "es")             # the sampled error
            ip, is_ = IDX[f"p_{side}"] * n, IDX[f"s_{side}"] * n
            F[ip:ip + n] += (-(f21 + f23) @ sel(side, "eq") - f24 @ sel(side, "ez") + f23 @ sel(side, "es")
                             - f22 @ sel(side, "em") - sel(side, "gs") + sel(side, "cs"))
            F[is_:is_ + n] += f24 @ (e_held - e_now)                       # z' is the held error
        for k, side in enumerate(SIDES):
            g = chans[k].s_sig                                             # q_dot_i = theta_i p_i
            ip = IDX[f"p_{side}"] * n
            pdot = F[ip:ip + n]
            e_now = (1.0 if side == "l" else -1.0) * blk("d") + blk("eta_l" if side == "l" else "eta_r")
            zdot = e_now - sel(side, "eq") + sel(side, "es")
            mdot = pdot.copy()
            if uncertain:
                mdot = mdot + sel(side, "r") + sel(side, "wm")
            y_dot = np.vstack([g, zdot, mdot])
            eta = np.vstack([sel(side, "eq"), sel(side, "ez"), sel(side, "em")])
            ch, _ = rate_free_channel(y_dot, eta, own)
            chans.append(ch)
            b = bounds
            mults += [(f"gs_{side}", sel(side, "eq"), b.k_gbar ** 2), (f"gs_{side}", sel(side, "gs"), -1.0),
                      (f"cs_{side}", sel(side, "eq"), 2 * b.cs_q ** 2),
                      (f"cs_{side}", sel(side, "em"), 2 * b.cs_m ** 2),
                      (f"cs_{side}", sel(side, "cs"), -1.0)]
            if uncertain:
                root = _sqrt_psd(g[:, ip:ip + n])                          # theta_i^(1/2)
                mults += [(f"r_{side}", root @ pdot, b.eps_rel ** 2), (f"r_{side}", root @ sel(side, "r"), -1.0),
                          (f"wm_{side}", g, (b.c_m * b.v_e) ** 2), (f"wm_{side}", sel(side, "wm"), -1.0)]
        # the network channels: R window [t - h - rem, t], eta1 over [t - T, t], eta_s of the receiving side
        for k, recv in ((0, "r"), (1, "l")):
            chans[k] = dc.replace(chans[k], r_len=h_net[k], r_extra=chans[k].r_extra + ((sel(recv, "es"), rem[k]),))
        new.append(LKVertex(F, chans, v.label, mults))
    problem.vertices = new
    problem.h = [h_net[0] + rem[0], h_net[1] + rem[1]] + list(problem.h[2:]) + [own, own]
    per_arm = np.ones(nblk_arm)
    scal = []
    for s in problem.scalings:
        if s is None:
            scal.append(None)
            continue
        arm = per_arm.copy()
        arm[names.index("em")] = s[IDX["p_l"]]
        scal.append(np.concatenate([s, arm, arm]))
    problem.scalings = scal
    if problem.small is not None:
        add_sampling(problem.small, gains, 1, sampling, bounds, mu, uncertain)


def _sqrt_psd(t):
    t = np.atleast_2d(np.asarray(t, dtype=float))
    w, v = np.linalg.eigh(0.5 * (t + t.T))
    return (v * np.sqrt(np.maximum(w, 0.0))) @ v.T


def sampled_feedback_problem(A, B, K, h: float, two_windows: bool = True):
    """The literature's sampled-data problem x' = A x + B K x(t_k), t - t_k in [0, h] (any sampling with
    intervals <= h), by the input-delay approach (docs/theory.md §9): x' = (A + B K) x - B K eta1,
    eta1 = x(t) - x(t_k), through :func:`rate_free_channel` on y = x.  ``two_windows``: also
    eta2 = x(t_k) - x(t - h), an S integral of x over [t - h, t] (x(t - h) = x - eta1 - eta2) and the
    reciprocally convex bound; else the one-window Jensen bound.  Returns an LKProblem."""
    from .lkproblem import LKProblem

    A, B, K = (np.atleast_2d(np.asarray(m, dtype=float)) for m in (A, B, K))
    n = A.shape[0]
    nx = (3 if two_windows else 2) * n
    E = np.hstack([np.eye(n), np.zeros((n, nx - n))])
    F = np.zeros((n, nx))
    F[:, :n] = A + B @ K
    F[:, n:2 * n] = -B @ K
    eta1 = np.zeros((n, nx))
    eta1[:, n:2 * n] = np.eye(n)
    eta2 = None
    if two_windows:
        eta2 = np.zeros((n, nx))
        eta2[:, 2 * n:] = np.eye(n)
    ch, hb = rate_free_channel(F, eta1, h, eta2)
    if two_windows:
        ch = dc.replace(ch, s_sig=E, s_hdel=E - eta1 - eta2)
    return LKProblem(E=E, vertices=[LKVertex(F, [ch])], h=[hb], name="sampled-feedback")
