"""Error types of teleop_drake: one line, naming the offending field."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field (e.g. ``arm.m1``)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(" ".join(f"{field}: {message}".split()))   # always one line
