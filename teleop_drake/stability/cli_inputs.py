"""What a ``teleop-drake stability`` command judges: gains, delays, mass box and configuration, resolved
and validated before any work starts (one-line errors naming the field or option)."""

from __future__ import annotations

import dataclasses as dc
import math
import os

from teleop_drake.errors import ConfigError


@dc.dataclass
class Inputs:
    """Everything a stability command judges, resolved and validated before any work starts."""

    preset: object
    gains: object
    uncertain: bool
    box_source: str
    delays: object
    unc: object
    n: int
    config_file: str = ""
    config: object = None  # the TeleopConfig of --config / --scenario, if any
    out_of_reach: str = ""  # with ``inner_ok``: why there is no rigorous enclosure (``unc`` is then None)


def _number_list(values, option):
    if values is None:
        return None
    for v in values:
        if not math.isfinite(v):
            raise ConfigError(option, f"must be finite numbers, got {v!r}")
    if len(values) not in (1, 2):
        raise ConfigError(option, "give one value (both directions) or two (local->remote, remote->local)")
    return list(values) * 2 if len(values) == 1 else list(values)


def _load_preset(name_or_path):
    """A gain preset by name, path or object, with every gain entry checked to be a number."""
    from teleop_drake.gains import GAIN_FIELDS, GainPreset, load_gains

    if not isinstance(name_or_path, GainPreset):
        if not isinstance(name_or_path, str) or not name_or_path:
            raise ConfigError("gains", f"must be a preset name or a YAML file, got {name_or_path!r}")
        if os.path.isfile(name_or_path):
            _precheck_yaml(name_or_path)
        try:
            preset = load_gains(name_or_path)
        except ConfigError as exc:
            raise ConfigError("gains", str(exc).splitlines()[0].split(": ", 1)[-1]) from None
        except (UnicodeDecodeError, ValueError, OSError) as exc:
            raise ConfigError("gains", f"{name_or_path}: not a readable YAML gain preset "
                              f"({type(exc).__name__})") from None
        except Exception as exc:  # yaml parser errors and the like: one line, no traceback
            first = str(exc).splitlines()[0] if str(exc) else ""
            raise ConfigError("gains", f"{name_or_path}: not a valid YAML gain preset ({type(exc).__name__}: "
                              f"{first[:80]})") from None
    else:
        preset = name_or_path
    for side in ("local", "remote"):
        for field in GAIN_FIELDS:
            values = getattr(getattr(preset, side), field)
            if not isinstance(values, (list, tuple)) or not values:
                raise ConfigError(f"gains.{side}.{field}", f"must be a list of numbers, got {values!r}")
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"gains.{side}.{field}", f"must be finite numbers, got {v!r}")
    if preset.system not in ("", "nominal", "uncertain"):
        raise ConfigError("gains.system", f"must be 'nominal', 'uncertain' or empty, got {preset.system!r}")
    return preset


def _precheck_yaml(path):
    """Read a gains YAML file and check its gain entries are numbers, naming the field (before the typed load)."""
    import yaml

    from teleop_drake.gains import GAIN_FIELDS

    try:
        with open(path, encoding="utf-8") as f:
            doc = yaml.safe_load(f)
    except UnicodeDecodeError:
        raise ConfigError("gains", f"{path}: not a text file (not UTF-8)") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError("gains", f"{path}: not valid YAML{where}") from None
    except OSError as exc:
        raise ConfigError("gains", f"{path}: cannot read ({exc.strerror})") from None
    if not isinstance(doc, dict):
        raise ConfigError("gains", f"{path}: must be a YAML mapping with local/remote gains")
    for side in ("local", "remote"):
        block = doc.get(side, {})
        if not isinstance(block, dict):
            raise ConfigError(f"gains.{side}", f"must be a mapping of {', '.join(GAIN_FIELDS)}, got {block!r}")
        for field in GAIN_FIELDS:
            if field not in block:
                continue
            values = block[field]
            values = values if isinstance(values, list) else [values]
            for v in values:
                if isinstance(v, bool) or not isinstance(v, (int, float)):
                    raise ConfigError(f"gains.{side}.{field}", f"must be numbers, got {v!r}")


def add_enclosure_options(p) -> None:
    """``--enclosure-tol`` and ``--enclosure-cells``: the inertia enclosure's refinement (docs/theory.md §5.5)."""
    p.add_argument("--enclosure-tol", type=float, default=None,
                   help="the inertia enclosure's relative tolerance to the sampled extremes (default 1e-4)")
    p.add_argument("--enclosure-cells", type=int, default=None,
                   help="cells allowed to refine M(q)'s lower bound until positive definite (default 400000)")


def resolve_inputs(args, need_gains: bool = True, inner_ok: bool = False) -> Inputs:
    """Gains, mass box, delays and arm of a stability command (module docstring), all validated.
    ``inner_ok``: an arm past the rigorous enclosure's reach gives ``unc = None`` and the reason in
    ``out_of_reach`` (``stability check`` then tests the inertia set from the inside, :mod:`.inner_set`)
    instead of the enclosure's one-line error."""
    from teleop_drake.config import TeleopConfig, load_config

    from .model import LoopGains
    from .uncertainty import DelayBounds, compute_uncertainty, default_uncertainty, set_enclosure_options

    set_enclosure_options(getattr(args, "enclosure_tol", None), getattr(args, "enclosure_cells", None))

    cfg = None
    if getattr(args, "config", None) and getattr(args, "scenario", None):
        raise ConfigError("--scenario", "give --scenario NAME or --config FILE, not both")
    if getattr(args, "scenario", None):
        from teleop_drake.config import scenario_names

        if args.scenario not in scenario_names():
            raise ConfigError("--scenario", f"unknown scenario {args.scenario!r}; scenarios: {', '.join(scenario_names())}")
        cfg = load_config(args.scenario)
    elif getattr(args, "config", None):
        if not os.path.isfile(args.config):
            raise ConfigError("--config", f"no such file {args.config!r}")
        try:
            cfg = load_config(args.config)
        except ConfigError:
            raise
        except Exception as exc:
            raise ConfigError("--config", f"{args.config}: not a valid TeleopConfig YAML ({type(exc).__name__})") from None
    if cfg is not None and need_gains and not args.gains:
        from teleop_drake import controllers

        spec = controllers.get(cfg.controller)
        if spec.certificate_gains is None:   # the registry says whether the certificate covers the law
            raise ConfigError("controller", f"{spec.name}: the certificate covers IDA-PBC (eqs. (27)–(28)) "
                              f"only; there is no stability verdict for this law")
    gains_name = args.gains or (cfg.gains if cfg is not None else TeleopConfig().gains)
    preset = _load_preset(gains_name) if need_gains else None
    # delays: options, else the config, else the paper's
    if cfg is not None:
        h0 = [cfg.forward_delay.h, cfg.backward_delay.h]
        mu0 = [cfg.forward_delay.mu, cfg.backward_delay.mu]
    else:
        d0 = DelayBounds()
        h0, mu0 = [d0.h_l, d0.h_r], [d0.mu_l, d0.mu_r]
    h = _number_list(args.h, "--h") or h0
    mu = _number_list(args.mu, "--mu") or mu0
    if getattr(args, "constant_delay", False):
        mu = [0.0, 0.0]
    from teleop_drake.delay_profiles import MAX_DELAY

    for k, v in enumerate(h):
        if not 0 < v <= MAX_DELAY:
            raise ConfigError("--h", f"delay bounds must lie in (0, {MAX_DELAY:g}] s, got {v!r}")
    for v in mu:
        if not 0 <= v < 1:
            raise ConfigError("--mu", f"delay-rate bounds must lie in [0, 1), got {v!r}")
    delays = DelayBounds(h[0], h[1], mu[0], mu[1])
    # mass box: flag > config > preset metadata > nominal
    system = getattr(args, "system", None)
    if system in ("nominal", "uncertain"):
        uncertain, source = system == "uncertain", "--system"
    elif cfg is not None:
        uncertain = bool(cfg.simulation.true_masses) and cfg.arm.mass_uncertainty > 0
        source = (f"--config (simulation.true_masses = {cfg.simulation.true_masses}, "
                  f"arm.mass_uncertainty = {cfg.arm.mass_uncertainty:g})")
    elif preset is not None and preset.system:
        uncertain, source = preset.system == "uncertain", "the preset's system metadata"
    else:
        uncertain, source = False, "default (the preset states no system; use --system)"
    from .enclosure import EnclosureOutOfReach

    reason = ""
    if cfg is not None and (cfg.arm.model_file or cfg.arm != type(cfg.arm)()):
        try:
            unc = compute_uncertainty(cfg.arm)
        except EnclosureOutOfReach as exc:
            if not inner_ok:
                raise
            unc, reason = None, str(exc)
    else:
        unc = default_uncertainty()
    if unc is None:
        from teleop_drake.config import arm_dof

        n = arm_dof(cfg.arm)
    else:
        n = unc.n
    gains = LoopGains.from_preset(preset, n) if preset is not None else None
    return Inputs(preset, gains, uncertain, source, delays, unc, n,
                  getattr(args, "config", "") or getattr(args, "scenario", "") or "", cfg, reason)
