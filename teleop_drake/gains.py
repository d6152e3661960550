"""IDA-PBC gain presets (the free parameters f21..f24, f55..f58 of eqs. 22, 25, 27-28).

A preset is a YAML file (``presets/gains/NAME.yaml``, or any path)::

    name: damped
    description: "..."
    local:  {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
    remote: {position: [-1.0], damping: [-50.0], coupling: [-0.5], integral: [-0.01]}
    certificate: ""
    system: nominal

Each gain is a list: one entry = scalar times identity, n entries = diagonal, n*n entries =
row-major n x n matrix.  ``position`` is f21 (local) / f55 (remote), ``damping`` f22 / f56,
``coupling`` f23 / f57, ``integral`` f24 / f58.  ``system`` (metadata, optional) names the mass box the
preset is meant for and that ``teleop-drake stability check`` judges it on by default: ``nominal``
(true masses = nominal), ``uncertain`` (true masses within +-``arm.mass_uncertainty``) or empty
(not stated: the stability commands then use ``nominal`` and say so).
"""


import dataclasses as dc
import math
import os
import typing
from importlib import resources

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from .errors import ConfigError
from .outputs import write_text
from .typed_yaml import load_typed

GAINS_DIR = resources.files("teleop_drake") / "presets" / "gains"
GAIN_FIELDS = ("position", "damping", "coupling", "integral")
PAPER_NAMES = {"local": ("f21", "f22", "f23", "f24"), "remote": ("f55", "f56", "f57", "f58")}


def as_matrix(values: typing.Sequence[float], n: int, field: str) -> np.ndarray:
    """An n x n matrix from the list convention above (scalar, diagonal or row-major full)."""
    values = [float(x) for x in values]
    if not all(math.isfinite(x) for x in values):
        raise ConfigError(field, f"entries must be finite, got {values}")
    if len(values) == 1:
        return values[0] * np.eye(n)
    if len(values) == n:
        return np.diag(values)
    if len(values) == n * n:
        return np.array(values).reshape(n, n)
    raise ConfigError(field, f"needs 1, {n} or {n * n} entries for a {n}-DOF arm, got {len(values)}")


@dc.dataclass
class SideGains:
    """Gains of one side: position (f21/f55), damping (f22/f56), coupling (f23/f57), integral (f24/f58)."""

    position: list[float] = dc.field(default_factory=lambda: [-1.0])
    damping: list[float] = dc.field(default_factory=lambda: [-50.0])
    coupling: list[float] = dc.field(default_factory=lambda: [-0.5])
    integral: list[float] = dc.field(default_factory=lambda: [-0.01])

    def matrix(self, field: str, n: int, prefix: str = "gains") -> np.ndarray:
        """The n x n matrix of one gain field."""
        return as_matrix(getattr(self, field), n, f"{prefix}.{field}")

    def matrices(self, n: int, prefix: str = "gains") -> dict:
        """All four gains as n x n matrices, keyed by field name."""
        return {f: self.matrix(f, n, prefix) for f in GAIN_FIELDS}


@dc.dataclass
class GainPreset:
    """A named IDA-PBC gain set for both sides, with an optional certificate summary and the mass box
    it is meant for (``system``: "nominal", "uncertain" or "" = not stated; module docstring)."""

    name: str = "custom"
    description: str = ""
    local: SideGains = dc.field(default_factory=SideGains)
    remote: SideGains = dc.field(default_factory=SideGains)
    certificate: str = ""
    system: str = ""

    def check_values(self) -> None:
        """Every gain entry a finite number (ConfigError naming the field), whatever the arm."""
        for side in ("local", "remote"):
            for f in GAIN_FIELDS:
                values = getattr(getattr(self, side), f)
                if not isinstance(values, list) or not values or not all(
                        isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in values):
                    raise ConfigError(f"gains.{side}.{f}", f"needs a list of finite numbers, got {values!r}")

    def validate(self, n: int) -> None:
        """Check every gain has a valid shape for an n-DOF arm (ConfigError naming the field)."""
        self.check_values()
        for side in ("local", "remote"):
            getattr(self, side).matrices(n, prefix=f"gains.{side}")

    def paper_table(self) -> dict:
        """The gains under the paper's names (f21..f24, f55..f58), as printed in Table II."""
        table = {}
        for side in ("local", "remote"):
            for paper, field in zip(PAPER_NAMES[side], GAIN_FIELDS):
                table[paper] = list(getattr(getattr(self, side), field))
        return table


def preset_names() -> list[str]:
    """Names of the presets shipped with the package."""
    return sorted(p.name[:-5] for p in GAINS_DIR.iterdir() if p.name.endswith(".yaml"))


def resolve_preset_path(name_or_path: str) -> str:
    """A preset name (``damped``) or a YAML path -> a file path; ConfigError if neither exists."""
    if os.path.isfile(name_or_path):
        return name_or_path
    candidate = GAINS_DIR / f"{name_or_path}.yaml"
    if candidate.is_file():
        return str(candidate)
    raise ConfigError("gains", f"unknown preset or file {name_or_path!r}; presets: {', '.join(preset_names())}")


def load_gains(name_or_path) -> GainPreset:
    """The preset that ``TeleopConfig.gains`` names: a GainPreset passes through (gains in memory),
    a preset name or YAML path is loaded (ConfigError on ``gains`` for any bad file or value)."""
    if isinstance(name_or_path, GainPreset):
        name_or_path.check_values()
        return name_or_path
    if not isinstance(name_or_path, str):
        raise ConfigError("gains", f"must be a preset name, a YAML path or a gain preset, got {name_or_path!r}")
    path = resolve_preset_path(name_or_path)
    preset = load_typed(GainPreset, path, "gains", empty="error")   # an empty preset is no gain set
    preset.check_values()
    return preset


def gains_name(gains) -> str:
    """A label for ``TeleopConfig.gains``: the preset's name, or the name/path given."""
    return gains.name if isinstance(gains, GainPreset) else str(gains)


def save_gains(preset: GainPreset, path: str) -> None:
    """Write a gain preset as YAML atomically (loadable by :func:`load_gains`)."""
    write_text(path, yaml_dump_typed(preset))
