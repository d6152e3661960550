"""Error types of teleop_drake: one line, naming the offending field."""


class ConfigError(ValueError):
    """A configuration value is invalid; the message names the field (e.g. ``arm.m1``)."""

    def __init__(self, field: str, message: str):
        self.field = field
        super().__init__(" ".join(f"{field}: {message}".split()))   # always one line


#: Exit codes of every ``teleop-drake`` command (README, "Exit codes").
EXIT_OK = 0
EXIT_NOT_CERTIFIED = 1     # stability check: not certified / not covered
EXIT_BAD_INPUT = 2
EXIT_OUTPUT = 3            # an output cannot be written (hardware run: also a device fault)
EXIT_DEGRADED = 4          # a degraded hardware run
EXIT_RUNS_FAILED = 5       # a study (reproduce, Monte Carlo) in which runs failed for a reason other
                           # than the controller's own divergence (a worker error): its numbers are incomplete
EXIT_INTERRUPTED = 130
