"""Parameter sweeps as a study: a YAML names a grid or a random design over config fields; each point
is a Monte Carlo of ``draws`` draws (masses ±mass_uncertainty, fresh random delays, Section 4) run on
the study's executor and stored per draw (:mod:`teleop_drake.study.store`, resumable).

A field is a dotted path into :class:`teleop_drake.config.TeleopConfig` (``forward_delay.h``,
``backward_delay.mu``, ``arm.m1``, ``arm.mass_uncertainty``, ``gains.local.position`` ...) or one of
the symmetric shorthands of :data:`ALIASES` (``delay.h`` sets both directions' h).  A number field
takes the value; a list field (a gain, ``[f]`` meaning f × I) takes it in every entry.
docs/studies.md describes the file.
"""

import copy
import dataclasses as dc
import itertools
import math

import numpy as np

from ..errors import ConfigError


@dc.dataclass
class SweepField:
    """One swept field: ``name`` (dotted config path or alias), the grid ``values``, or for the random
    design the range ``low``..``high`` (uniform, or log-uniform with ``log``)."""

    name: str = ""
    values: list[float] = dc.field(default_factory=list)
    low: float = math.nan
    high: float = math.nan
    log: bool = False


@dc.dataclass
class SweepSpec:
    """A sweep file: the base run, the design and its fields, the draws per point, the certificate flag.

    ``scenario``: base scenario name or config path; ``controller``/``gains``: override the base's
    ("" keeps it); ``duration`` [s] and ``accuracy``: 0 keeps the base's (the study's Monte Carlo
    uses accuracy 2e-4, :class:`teleop_drake.study.plan.Plan`); ``draws`` per point with seeds
    ``base_seed``, ``base_seed + 1`` ... (the same draws at every point: paired); ``design``: ``grid``
    (every combination of the fields' values) or ``random`` (``points`` points drawn with
    ``design_seed``); ``certificate``: judge every IDA-PBC point with the delay-dependent certificate
    (:func:`teleop_drake.stability.certificate.certify`, ``certificate_strength``), slow.
    """

    scenario: str = "scenario2"
    controller: str = ""
    gains: str = ""
    duration: float = 0.0
    accuracy: float = 2e-4
    draws: int = 20
    base_seed: int = 1000
    design: str = "grid"
    points: int = 0
    design_seed: int = 0
    fields: list[SweepField] = dc.field(default_factory=list)
    certificate: bool = False
    certificate_strength: str = "global"


#: Shorthands for symmetric sweeps: one name, several config fields set to the same value.
ALIASES = {
    "delay.h": ("forward_delay.h", "backward_delay.h"),
    "delay.mu": ("forward_delay.mu", "backward_delay.mu"),
    **{f"gains.{g}": (f"gains.local.{g}", f"gains.remote.{g}") for g in ("position", "damping", "coupling", "integral")},
}
DESIGNS = ("grid", "random")
MAX_POINTS = 10000


def load_sweep(path: str) -> SweepSpec:
    """Read and check a sweep file (ConfigError naming the field on any bad entry)."""
    from ..typed_yaml import load_typed

    spec = load_typed(SweepSpec, path, "sweep", empty="error")
    check_spec(spec)
    return spec


def check_spec(spec: SweepSpec) -> None:
    """The design's own fields (the config paths are checked by :func:`point_configs`)."""
    if spec.design not in DESIGNS:
        raise ConfigError("design", f"must be one of {', '.join(DESIGNS)}, got {spec.design!r}")
    if not isinstance(spec.draws, int) or spec.draws < 1:
        raise ConfigError("draws", f"must be an integer >= 1, got {spec.draws!r}")
    if not spec.fields:
        raise ConfigError("fields", "name at least one field to sweep")
    if spec.duration < 0 or not math.isfinite(spec.duration):
        raise ConfigError("duration", f"must be >= 0 (0: the scenario's), got {spec.duration!r}")
    if spec.accuracy < 0 or not math.isfinite(spec.accuracy):
        raise ConfigError("accuracy", f"must be >= 0 (0: the scenario's), got {spec.accuracy!r}")
    if spec.certificate_strength not in ("frozen", "global"):
        raise ConfigError("certificate_strength", f"must be frozen or global, got {spec.certificate_strength!r}")
    names = [f.name for f in spec.fields]
    for i, f in enumerate(spec.fields):
        where = f"fields[{i}]"
        if not f.name:
            raise ConfigError(f"{where}.name", "needs a config field, e.g. forward_delay.h")
        if f.name in names[:i]:
            raise ConfigError(f"{where}.name", f"{f.name!r} is swept twice")
        if spec.design == "grid":
            if not f.values:
                raise ConfigError(f"{where}.values", f"{f.name}: a grid needs a list of values")
            bad = [v for v in f.values if not math.isfinite(v)]
            if bad:
                raise ConfigError(f"{where}.values", f"{f.name}: must be finite numbers, got {bad[0]!r}")
        else:
            if not (math.isfinite(f.low) and math.isfinite(f.high) and f.low < f.high):
                raise ConfigError(f"{where}.low", f"{f.name}: a random design needs finite low < high, "
                                  f"got {f.low!r}, {f.high!r}")
            if f.log and f.low <= 0:
                raise ConfigError(f"{where}.low", f"{f.name}: a log-uniform range needs low > 0, got {f.low!r}")
    if spec.design == "random" and not 1 <= spec.points <= MAX_POINTS:
        raise ConfigError("points", f"a random design needs 1..{MAX_POINTS} points, got {spec.points!r}")
    n = len(design_points(spec))
    if n > MAX_POINTS:
        raise ConfigError("fields", f"the grid has {n} points, more than {MAX_POINTS}")


def design_points(spec: SweepSpec) -> list:
    """The design's points, each a dict field name -> value (grid: the product in file order)."""
    names = [f.name for f in spec.fields]
    if spec.design == "grid":
        return [dict(zip(names, combo)) for combo in itertools.product(*(f.values for f in spec.fields))]
    rng = np.random.default_rng(spec.design_seed)
    points = [{} for _ in range(spec.points)]
    for f in spec.fields:
        u = rng.uniform(size=spec.points)
        vals = (np.exp(np.log(f.low) + u * (np.log(f.high) - np.log(f.low))) if f.log
                else f.low + u * (f.high - f.low))
        for p, v in zip(points, vals):
            p[f.name] = float(v)
    return points


def _set_path(config, path: str, value: float, field: str) -> None:
    """Set the dotted ``path`` of ``config`` to ``value`` (every entry of a list field)."""
    obj = config
    parts = path.split(".")
    for part in parts[:-1]:
        if not dc.is_dataclass(obj) or not hasattr(obj, part):
            raise ConfigError(field, f"no config field {path!r}")
        obj = getattr(obj, part)
    leaf = parts[-1]
    if not dc.is_dataclass(obj) or not hasattr(obj, leaf):
        raise ConfigError(field, f"no config field {path!r}")
    current = getattr(obj, leaf)
    if isinstance(current, bool) or not isinstance(current, (int, float, list)):
        raise ConfigError(field, f"{path} is not a number field (it holds {type(current).__name__})")
    if isinstance(current, list):
        if not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in current):
            raise ConfigError(field, f"{path} is not a list of numbers")
        setattr(obj, leaf, [float(value)] * len(current))
    else:
        setattr(obj, leaf, float(value))


def base_config(spec: SweepSpec):
    """The base run of the sweep: the scenario with the overrides, gains resolved in memory."""
    from ..config import load_config, with_gains_loaded

    try:
        config = copy.deepcopy(load_config(spec.scenario))
    except ConfigError as exc:
        raise ConfigError("scenario", str(exc)) from None
    if spec.controller:
        from .. import controllers

        if spec.controller not in controllers.names():
            raise ConfigError("controller", f"unknown controller {spec.controller!r}; "
                              f"controllers: {', '.join(controllers.names())}")
        config.controller = spec.controller
    if spec.gains:
        config.gains = spec.gains
    if spec.duration:
        config.simulation.duration = float(spec.duration)
    if spec.accuracy:
        config.simulation.simulator.accuracy = float(spec.accuracy)
    try:
        return with_gains_loaded(config)
    except ConfigError as exc:
        raise ConfigError("gains", str(exc)) from None


def point_label(point: dict) -> str:
    """A point's label: ``field=value`` pairs (values to 6 significant digits)."""
    return ", ".join(f"{k}={v:.6g}" for k, v in point.items())


def point_configs(spec: SweepSpec) -> list:
    """(point, config) for every design point, every config validated (ConfigError on the swept
    field, naming the config field that it broke) before any run starts."""
    from ..config import arm_dof

    base = base_config(spec)
    scenario = str(base.name).split("/")[0] or "custom"
    out = []
    n = arm_dof(base.arm)
    for point in design_points(spec):
        config = copy.deepcopy(base)
        for i, (name, value) in enumerate(point.items()):
            for path in ALIASES.get(name, (name,)):
                _set_path(config, path, value, f"fields[{i}].name")
        try:
            config.validate(n)
            if hasattr(config.gains, "validate"):
                config.gains.validate(n)
        except ConfigError as exc:
            i = next((k for k, name in enumerate(point) if any(str(exc).startswith(p) for p in
                                                                ALIASES.get(name, (name,)))), 0)
            raise ConfigError(f"fields[{i}]", f"{spec.fields[i].name} = {point[spec.fields[i].name]:.6g}: {exc}") from None
        config.name = f"{scenario}/sweep"
        out.append((point, config))
    return out


def sweep_tasks(spec: SweepSpec, points: list) -> list:
    """The tasks of a sweep: every point × the same ``draws`` seeds (paired), the point's values as fields."""
    from .runner import Task, seeds_for

    return [Task(label=point_label(point), config=config, seed=seed, name=f"{point_label(point)} seed {seed}",
                 fields=dict(point))
            for point, config in points for seed in seeds_for(spec.draws, spec.base_seed)]


def certificate_verdict(config, strength: str = "global") -> dict:
    """The delay-dependent certificate's verdict for one point (docs/theory.md §5): IDA-PBC gains,
    the config's delay bounds (h, μ) and mass box, via :func:`teleop_drake.stability.certificate.certify`.
    ``{"verdict": "n/a"}`` for a controller the certificate does not cover."""
    from .. import controllers

    spec = controllers.get(config.controller)
    if spec.certificate_gains is None:
        return {"verdict": "n/a", "certified": None, "reason": f"{spec.name}: no certificate for this law"}
    from ..stability.certificate import certify
    from ..stability.model import LoopGains
    from ..stability.uncertainty import DelayBounds, compute_uncertainty, default_uncertainty

    unc = compute_uncertainty(config.arm) if config.arm != type(config.arm)() else default_uncertainty()
    uncertain = bool(config.simulation.true_masses) and config.arm.mass_uncertainty > 0
    delays = DelayBounds(config.forward_delay.h, config.backward_delay.h, config.forward_delay.mu,
                         config.backward_delay.mu)
    gains = LoopGains.from_preset(config.gains, unc.n)
    try:
        r = certify(gains, strength, delays, uncertain, unc=unc)
    except Exception as exc:  # noqa: BLE001 -- a numerical failure is reported, not a verdict
        return {"verdict": "error", "certified": None, "reason": f"{type(exc).__name__}: {str(exc)[:120]}"}
    return {"verdict": r.verdict, "certified": bool(r.certified), "reason": r.summary().splitlines()[0]}
