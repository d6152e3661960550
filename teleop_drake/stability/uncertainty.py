"""The uncertainty description, computed from the arm model (issue 3 item 1).

* inverse-inertia range theta = M(q)^-1 over the joint range (paper Property 1, docs/errata.md §4),
  by default a rigorous enclosure of the MultibodyPlant mass matrix over the joint box
  (:mod:`.enclosure`, docs/theory.md §5.5), else (``method="sampled"``) from its eigenvalues on a grid
  of configurations (the cross-check);
* the mass mismatch of Section 4 (true masses within +-eps of the nominal ones) and the resulting
  bounds delta_M, delta_C (Assumption 3, eq. (8)) at the speed bound |q_dot_k| <= v_max;
* the beta = (dC^T + f22 Mbar) M^-1 range of eq. (35) under a stated reading of delta_M (docs/errata.md §10);
* the delay bounds (h, mu) per direction (Assumption 4, eqs. (9)–(10));
* the explicit vertex set: the paper's "16 concurrent LMIs" (Remark 2) are the 2^4 corners of the box
  (theta_l, theta_r, beta_l, beta_r).
"""

from __future__ import annotations

import dataclasses as dc
import itertools
import math

import numpy as np

from teleop_drake.errors import ConfigError

#: Table II / Section 4 delay bounds: h_l = 0.8, h_r = 0.79, mu_l = 0.72, mu_r = 0.75.
PAPER_DELAYS = (0.8, 0.79, 0.72, 0.75)


@dc.dataclass(frozen=True)
class DelayBounds:
    """Assumption 4 (eqs. (9)–(10)): 0 <= T_i(t) <= h_i, |dT_i/dt| <= mu_i < 1, i = l (local->remote), r.

    ``T_l`` delays the local signal on its way to the remote side (it appears in e_r), ``T_r`` the
    remote signal (in e_l).
    """

    h_l: float = PAPER_DELAYS[0]
    h_r: float = PAPER_DELAYS[1]
    mu_l: float = PAPER_DELAYS[2]
    mu_r: float = PAPER_DELAYS[3]

    def __post_init__(self):
        for name in ("h_l", "h_r"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f"delays.{name}", f"must be a positive finite number, got {value!r}")
        for name in ("mu_l", "mu_r"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and 0 <= value < 1):
                raise ConfigError(f"delays.{name}", f"must lie in [0, 1), got {value!r}")

    def scaled(self, factor: float) -> "DelayBounds":
        """Same mu, both h multiplied by ``factor`` (the bisection variable of docs/theory.md §2)."""
        return DelayBounds(self.h_l * factor, self.h_r * factor, self.mu_l, self.mu_r)

    def with_mu(self, mu_l: float, mu_r: float) -> "DelayBounds":
        """Same h, other rate bounds."""
        return DelayBounds(self.h_l, self.h_r, mu_l, mu_r)


@dc.dataclass(frozen=True)
class UncertaintySet:
    """Box of the parameters that vary along trajectories, computed by :func:`compute_uncertainty`.

    ``lam_min``, ``lam_max``: eigenvalue range of the nominal M(q) over the joint box (rigorous
    bounds for ``method == "enclosure"``, grid extremes for ``"sampled"``);
    ``theta_nominal``: range of the eigenvalues of M(q)^-1 for the nominal masses;
    ``theta_uncertain``: the same over the mass box (true masses within +-``mass_fraction``);
    ``ratio``: range of the eigenvalues of Mbar M^-1 (relative reading of delta_M, docs/errata.md §10);
    ``delta_M``, ``delta_C``: absolute norm bounds of eq. (8) (2-norm) at |q_dot_k| <= ``v_max``;
    ``method``: "enclosure" (interval arithmetic, docs/theory.md §5.5; ``n_configurations`` is then the
    number of cells) or "sampled"; ``enclosure``: the enclosure's figures (sampled extremes, cells,
    time) when ``method == "enclosure"``.
    """

    n: int
    lam_min: float
    lam_max: float
    theta_nominal: tuple
    theta_uncertain: tuple
    ratio: tuple
    mass_fraction: float
    delta_M: float
    delta_C: float
    v_max: float
    source: str
    n_configurations: int
    gravity_gradient: float = float("nan")
    method: str = "sampled"
    enclosure: dict | None = None

    @property
    def rigorous(self) -> bool:
        """True iff the ranges are a rigorous enclosure (not a sample)."""
        return self.method == "enclosure"

    def theta_range(self, uncertain: bool) -> tuple:
        """(theta_min, theta_max) for the nominal or the uncertain system."""
        return self.theta_uncertain if uncertain else self.theta_nominal

    def summary(self) -> str:
        """Human-readable description of the box (printable, issue 3 item 1)."""
        count = "" if self.rigorous else f", {self.n_configurations} configurations"
        lines = [
            f"inertia (source: {self.source}{count}, n = {self.n}):",
            f"  eig M(q) in [{self.lam_min:.6g}, {self.lam_max:.6g}]  (paper: 0.0006 I < M < 0.031 I)",
            f"  eig M(q)^-1 nominal   in [{self.theta_nominal[0]:.6g}, {self.theta_nominal[1]:.6g}]",
            f"  eig M(q)^-1 uncertain in [{self.theta_uncertain[0]:.6g}, {self.theta_uncertain[1]:.6g}]"
            f"  (masses +-{100 * self.mass_fraction:.3g} %)",
            f"  delta_M = {self.delta_M:.4g} (absolute, paper 0.0028), delta_C = {self.delta_C:.4g} "
            f"(|q_dot_k| <= {self.v_max:g} rad/s, paper 0.0012)",
            f"  relative reading: eig(Mbar M^-1) in [{self.ratio[0]:.5g}, {self.ratio[1]:.5g}]",
            f"  gravity mismatch gradient ||d(g - gbar)/dq|| <= {self.gravity_gradient:.3g} N m/rad "
            f"({'rigorous bound' if self.rigorous else 'sampled'})",
        ]
        if self.rigorous and self.enclosure:
            e = self.enclosure
            lines.append(f"  enclosure vs samples: eig M in [{e['lam'][0]:.6g}, {e['lam'][1]:.6g}] vs sampled "
                         f"[{e['lam_sampled'][0]:.6g}, {e['lam_sampled'][1]:.6g}]; relative tolerance "
                         f"{e['rel_tol']:g}{'' if e['converged'] else ' NOT reached (cell cap)'}")
        return "\n".join(lines)


def _two_link_mass_matrix(q, m1, m2, l1, l2):
    """Closed-form M(q) of Section 4 (point masses at the link ends); used only when no plant is given."""
    c2 = math.cos(q[1])
    m11 = l2 ** 2 * m2 + l1 ** 2 * (m1 + m2) + 2 * l1 * l2 * m2 * c2
    m12 = l2 ** 2 * m2 + l1 * l2 * m2 * c2
    return np.array([[m11, m12], [m12, l2 ** 2 * m2]])


def clipped_limits(plant) -> tuple:
    """The plant's position limits clipped to [-pi, pi] (lower, upper)."""
    return (np.maximum(plant.GetPositionLowerLimits(), -math.pi),
            np.minimum(plant.GetPositionUpperLimits(), math.pi))


def random_configurations(plant, count: int, seed: int) -> list:
    """``count`` configurations drawn uniformly in :func:`clipped_limits` (numpy generator ``seed``)."""
    lower, upper = clipped_limits(plant)
    rng = np.random.default_rng(seed)
    return [lower + (upper - lower) * rng.random(len(lower)) for _ in range(count)]


def _joint_grid(plant, points_per_joint: int):
    n = plant.num_positions()
    lower, upper = clipped_limits(plant)
    # M(q) and C(q, v) of a serial chain do not depend on the first joint (a rigid motion of the whole
    # arm about/along the grounded joint's axis leaves the kinetic energy unchanged): q1 = 0 suffices.
    axes = [np.array([0.0])] + [np.linspace(lo, hi, points_per_joint) for lo, hi in zip(lower[1:], upper[1:])]
    if n <= 3:
        return [np.array(q) for q in itertools.product(*axes)]
    return random_configurations(plant, points_per_joint ** 2, seed=0)


METHODS = ("enclosure", "sampled")
_ARM_CACHE: dict = {}

#: The enclosure's refinement settings for every computation of this process that does not pass its
#: own (``stability check --enclosure-tol --enclosure-cells``, :func:`set_enclosure_options`).
ENCLOSURE_OPTIONS = {"rel_tol": 1e-4, "pd_cells": 400000}


def set_enclosure_options(rel_tol: float | None = None, pd_cells: int | None = None) -> None:
    """Set the enclosure's relative tolerance and its positive-definiteness cell budget
    (:func:`.enclosure.arm_enclosure`) for this process; None keeps a setting.  ConfigError naming
    ``--enclosure-tol`` / ``--enclosure-cells`` for a bad value."""
    if rel_tol is not None:
        if not (isinstance(rel_tol, (int, float)) and 0 < rel_tol < 1):
            raise ConfigError("--enclosure-tol", f"must lie in (0, 1), got {rel_tol!r}")
        ENCLOSURE_OPTIONS["rel_tol"] = float(rel_tol)
    if pd_cells is not None:
        if not (isinstance(pd_cells, int) and 1000 <= pd_cells <= 50_000_000):
            raise ConfigError("--enclosure-cells", f"must be an integer in [1000, 5e7], got {pd_cells!r}")
        ENCLOSURE_OPTIONS["pd_cells"] = pd_cells


def compute_uncertainty(arm_config=None, mass_fraction: float | None = None, v_max: float = 1.5,
                        points_per_joint: int = 37, method: str = "enclosure",
                        rel_tol: float | None = None) -> UncertaintySet:
    """The uncertainty box of an arm (docs/theory.md §2, §5.5), cached per arm and arguments.

    ``method="enclosure"`` (default): rigorous bounds by interval arithmetic over the joint box, the
    gap to the sampled extremes below ``rel_tol`` (None: :data:`ENCLOSURE_OPTIONS`), M(q)'s lower bound
    refined until positive within ``ENCLOSURE_OPTIONS["pd_cells"]`` cells (:func:`_enclosed_uncertainty`);
    ``method="sampled"``: eigenvalues on a joint grid of ``points_per_joint`` points per joint
    (:func:`_compute_uncertainty`, the cross-check).  Runs with single-threaded BLAS (tiny matrices)."""
    import os

    from ._blas import single_thread_blas

    if method not in METHODS:
        raise ConfigError("method", f"must be one of {', '.join(METHODS)}, got {method!r}")
    rel_tol = ENCLOSURE_OPTIONS["rel_tol"] if rel_tol is None else rel_tol
    pd_cells = ENCLOSURE_OPTIONS["pd_cells"]
    if not (isinstance(rel_tol, (int, float)) and 0 < rel_tol < 1):
        raise ConfigError("rel_tol", f"must lie in (0, 1), got {rel_tol!r}")
    model = getattr(arm_config, "model_file", "") if arm_config is not None else ""
    stamp = os.path.getmtime(model) if model and os.path.isfile(model) else None
    # the same file by a relative or an absolute path is the same arm
    same = dc.replace(arm_config, model_file=os.path.abspath(model)) if model else arm_config
    key = (repr(same), stamp, mass_fraction, v_max, points_per_joint, method, rel_tol, pd_cells)
    if key not in _ARM_CACHE:
        with single_thread_blas():
            if method == "enclosure":
                _ARM_CACHE[key] = _enclosed_uncertainty(arm_config, mass_fraction, v_max, rel_tol, pd_cells)
            else:
                _ARM_CACHE[key] = _compute_uncertainty(arm_config, mass_fraction, v_max, points_per_joint)
    return _ARM_CACHE[key]


def _check_args(arm_config, mass_fraction, v_max):
    from teleop_drake.arm import ArmConfig

    if not (isinstance(v_max, (int, float)) and math.isfinite(v_max) and v_max > 0):
        raise ConfigError("v_max", f"must be a positive finite number, got {v_max!r}")
    arm_config = arm_config or ArmConfig()
    eps = arm_config.mass_uncertainty if mass_fraction is None else mass_fraction
    if not (isinstance(eps, (int, float)) and 0 <= eps < 1):
        raise ConfigError("mass_fraction", f"must lie in [0, 1), got {eps!r}")
    return arm_config, float(eps)


def _enclosed_uncertainty(arm_config=None, mass_fraction: float | None = None, v_max: float = 1.5,
                          rel_tol: float = 1e-4, pd_cells: int = 400000) -> UncertaintySet:
    """The box of docs/theory.md §2 from a rigorous enclosure of the plant's M(q), C, g over the joint
    box (:func:`.enclosure.arm_enclosure`, docs/theory.md §5.5).

    Mass box: M = M_0 + sum_b m_b M_b with PSD pieces and M_0 >= 0 (mass-independent inertia; 0 for
    rigid bodies), so (1 - eps) Mbar <= M <= (1 + eps) Mbar: the uncertain eigenvalue range is
    [(1 - eps) lam_min, (1 + eps) lam_max], eig(Mbar M^-1) lies in [1/(1 + eps), 1/(1 - eps)] and
    ||M - Mbar|| <= eps lam_max (all attained when M_0 = 0).  Every division and product is rounded
    outward."""
    from teleop_drake.arm import make_arm_plant

    from .enclosure import arm_enclosure

    arm_config, eps = _check_args(arm_config, mass_fraction, v_max)
    plant = make_arm_plant(arm_config)
    enc = arm_enclosure(plant, eps, v_max, rel_tol=rel_tol, pd_cells=pd_cells)
    lam_lo, lam_hi = enc.lam
    if enc.mass_independent > 1e-9 * lam_hi:
        # a mass-independent inertia (e.g. reflected rotor inertia) is PSD: the sandwich still holds, say so
        mi = f"; mass-independent inertia ||M_0||_F = {enc.mass_independent:.3g} taken as PSD"
    else:
        mi = ""
    if not lam_lo > 0:
        raise ConfigError("arm.model_file", f"the enclosure of M(q) is not positive definite (lambda_min >= "
                          f"{lam_lo:.3g}); refine it (--enclosure-tol, --enclosure-cells) or check the model")
    down, up = (lambda x: np.nextafter(x, -np.inf)), (lambda x: np.nextafter(x, np.inf))
    th_nom = (down(1 / lam_hi), up(1 / lam_lo))
    th_unc = (down(1 / up(up(1 + eps) * lam_hi)), up(1 / down(down(1 - eps) * lam_lo)))
    ratio = (down(1 / up(1 + eps)), up(1 / down(1 - eps)))
    label = arm_config.model_file or "built-in 2-link arm"
    return UncertaintySet(
        n=enc.n, lam_min=float(lam_lo), lam_max=float(lam_hi), theta_nominal=tuple(map(float, th_nom)),
        theta_uncertain=tuple(map(float, th_unc)), ratio=tuple(map(float, ratio)), mass_fraction=eps,
        delta_M=float(up(up(eps * lam_hi))), delta_C=float(enc.delta_C), v_max=float(v_max),
        source=f"MultibodyPlant ({label}); rigorous enclosure (interval arithmetic, {enc.cells} cells){mi}",
        n_configurations=enc.cells, gravity_gradient=float(enc.gravity_gradient), method="enclosure",
        enclosure=enc.as_dict())


def _compute_uncertainty(arm_config=None, mass_fraction: float | None = None, v_max: float = 1.5,
                         points_per_joint: int = 37) -> UncertaintySet:
    """Compute the box of docs/theory.md §2 from the arm's MultibodyPlant on a joint grid (the sampled
    cross-check of the enclosure; issue 3 item 1).

    The mass matrix of a rigid multibody system is linear in the body masses with PSD terms, so the
    extreme eigenvalues over the mass box (each mass within +-eps) are attained at its vertices; the
    Coriolis matrix is linear in the masses and in q_dot, so ||dC|| is maximal at vertices of the mass
    box and of the speed box |q_dot_k| <= v_max.  Configurations: a grid over each joint's range
    (clipped to [-pi, pi]) of every joint but the first, on which M and C of a serial chain do not
    depend; exact extremes for the Table I arm, whose M depends on cos q2 only.
    """
    if points_per_joint < 3:
        raise ConfigError("points_per_joint", f"must be >= 3, got {points_per_joint!r}")
    from teleop_drake.arm import make_arm_plant, nominal_masses
    from teleop_drake.nominal import NominalModel

    arm_config, eps = _check_args(arm_config, mass_fraction, v_max)
    plant = make_arm_plant(arm_config)
    n = plant.num_velocities()
    nominal = NominalModel(plant)
    m0 = nominal_masses(plant)
    corners = [m0 * (1 + eps * np.array(s)) for s in itertools.product((-1.0, 1.0), repeat=len(m0))]
    true_models = [NominalModel(plant, masses=m) for m in corners]
    speeds = [v_max * np.array(s) for s in itertools.product((-1.0, 1.0), repeat=n)]
    speed_arr = np.array(speeds)
    grid = _joint_grid(plant, points_per_joint)

    lam_lo, lam_hi = math.inf, 0.0
    th_lo_u, th_hi_u = math.inf, 0.0
    r_lo, r_hi = math.inf, 0.0
    d_m, d_c = 0.0, 0.0
    for q in grid:
        mbar = nominal.mass_matrix(q)
        ev = np.linalg.eigvalsh(mbar)
        lam_lo, lam_hi = min(lam_lo, ev[0]), max(lam_hi, ev[-1])
        # C(q, v) is linear in v: C(q, v) = sum_k v_k C(q, e_k), so n evaluations give every speed corner
        cbar_unit = [nominal.coriolis_matrix(q, e) for e in np.eye(n)]
        for model in true_models:
            m_true = model.mass_matrix(q)
            ev_t = np.linalg.eigvalsh(m_true)
            th_lo_u, th_hi_u = min(th_lo_u, 1 / ev_t[-1]), max(th_hi_u, 1 / ev_t[0])
            ratio = np.linalg.eigvals(np.linalg.solve(m_true, mbar)).real
            r_lo, r_hi = min(r_lo, ratio.min()), max(r_hi, ratio.max())
            d_m = max(d_m, np.linalg.norm(m_true - mbar, 2))
            dc_unit = np.array([model.coriolis_matrix(q, e) - cb for e, cb in zip(np.eye(n), cbar_unit)])
            corners = np.einsum("sk,kab->sab", speed_arr, dc_unit)
            d_c = max(d_c, float(np.linalg.svd(corners, compute_uv=False)[:, 0].max()))
    kg = _gravity_gradient(plant, nominal, true_models, points_per_joint)
    return UncertaintySet(
        n=n, lam_min=float(lam_lo), lam_max=float(lam_hi),
        theta_nominal=(float(1 / lam_hi), float(1 / lam_lo)),
        theta_uncertain=(float(th_lo_u), float(th_hi_u)),
        ratio=(float(r_lo), float(r_hi)), mass_fraction=float(eps),
        delta_M=float(d_m), delta_C=float(d_c), v_max=float(v_max),
        source=f"MultibodyPlant ({arm_config.model_file or 'built-in 2-link arm'}); sampled on a joint grid",
        n_configurations=len(grid), gravity_gradient=kg, method="sampled")


def _gravity_gradient(plant, nominal, true_models, points_per_joint: int, step: float = 1e-6) -> float:
    """max ||d(g_true - gbar)/dq||_2 over sampled configurations (gravity depends on every joint,
    the first included) and the mass-box corners, by central differences (docs/theory.md §5.4)."""
    n = plant.num_positions()
    if n <= 2:
        k = points_per_joint
        axes = [np.linspace(lo, hi, k) for lo, hi in zip(*clipped_limits(plant))]
        qs = [np.array(q) for q in itertools.product(*axes)]
    else:
        qs = random_configurations(plant, 300, seed=1)
    worst = 0.0
    eye = np.eye(n)
    for q in qs:
        for model in true_models:
            J = np.zeros((n, n))
            for j in range(n):
                dg_p = model.gravity(q + step * eye[j]) - nominal.gravity(q + step * eye[j])
                dg_m = model.gravity(q - step * eye[j]) - nominal.gravity(q - step * eye[j])
                J[:, j] = (dg_p - dg_m) / (2 * step)
            worst = max(worst, float(np.linalg.norm(J, 2)))
    return worst


_CACHE: dict = {}


def default_uncertainty() -> UncertaintySet:
    """:func:`compute_uncertainty` for the Table I arm (rigorous enclosure), cached (about 0.1 s)."""
    if "default" not in _CACHE:
        _CACHE["default"] = compute_uncertainty()
    return _CACHE["default"]


def beta_bounds(f22: float, unc: UncertaintySet, uncertain: bool, reading: str = "relative") -> tuple:
    """Interval of the scalar beta of eq. (35), beta = (dC^T + f22 Mbar) M^-1, per joint.

    Nominal (Remark 1): beta = f22.  Uncertain, ``reading="relative"`` (the one used, docs/errata.md §10):
    eig(Mbar M^-1) in ``unc.ratio`` from the mass box, plus |dC^T M^-1| <= delta_C * theta_max.
    ``reading="absolute"``: ||Mbar - M|| <= delta_M taken literally, so Mbar M^-1 = I + dM M^-1 spans
    1 +- delta_M theta_max, which admits an indefinite Mbar (beta > 0: not certifiable).
    The per-joint scalar treatment of the matrix beta is a stated simplification.
    """
    if not math.isfinite(f22):
        raise ConfigError("gains.damping", f"must be finite, got {f22!r}")
    if not uncertain:
        return (float(f22), float(f22))
    theta_max = unc.theta_uncertain[1]
    c_term = unc.delta_C * theta_max
    if reading == "relative":
        lo_r, hi_r = unc.ratio
    elif reading == "absolute":
        lo_r, hi_r = 1 - unc.delta_M * theta_max, 1 + unc.delta_M * theta_max
    else:
        raise ConfigError("reading", f"must be 'relative' or 'absolute', got {reading!r}")
    ends = [f22 * lo_r, f22 * hi_r]
    return (float(min(ends) - c_term), float(max(ends) + c_term))


@dc.dataclass(frozen=True)
class Vertex:
    """One corner of the parameter box: inverse inertias and beta of each side (eqs. (38)–(39))."""

    theta_l: float
    theta_r: float
    beta_l: float
    beta_r: float


def enumerate_vertices(gains, unc: UncertaintySet, uncertain: bool, reading: str = "relative") -> list:
    """The paper's 16 vertices (Remark 2): theta_l, theta_r, beta_l, beta_r each at its two bounds.

    pi_x of eq. (40) depends only on (theta_l, beta_l) and pi_y of eq. (41) on (theta_r, beta_r); the
    16 corners are the 2^4 combinations (in the nominal case beta is fixed, the corners coincide
    pairwise).
    """
    th = unc.theta_range(uncertain)
    bl = beta_bounds(gains.local[1], unc, uncertain, reading)
    br = beta_bounds(gains.remote[1], unc, uncertain, reading)
    return [Vertex(a, b, c, d) for a, b, c, d in itertools.product(th, th, bl, br)]


def format_vertices(vertices) -> str:
    """A printable table of the vertex set."""
    lines = [f"{'#':>3} {'theta_l':>10} {'theta_r':>10} {'beta_l':>10} {'beta_r':>10}"]
    for k, v in enumerate(vertices, 1):
        lines.append(f"{k:>3} {v.theta_l:>10.4g} {v.theta_r:>10.4g} {v.beta_l:>10.4g} {v.beta_r:>10.4g}")
    return "\n".join(lines)
