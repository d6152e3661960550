"""Resources a run needs, checked before it starts: the memory of its logs and delay profiles."""

from .errors import ConfigError


#: Memory the logs may take at most, as a fraction of the memory available at start.
LOG_MEMORY_FRACTION = 0.5


def log_memory_estimate(config, n: int) -> float:
    """A lower bound on the bytes the run's logs (and random delay profiles) take: at least one sample per ``max_step_size``
    (or per ``log_period``), eight loggers of [q; q̇] x 2, τ x 4 and T x 2 plus their times, with
    the loggers' doubling growth."""
    sim = config.simulation
    spacing = sim.log_period if sim.log_period > 0 else sim.simulator.max_step_size
    samples = sim.duration / spacing + 1
    columns = 2 * (2 * n) + 4 * n + 2 + 8
    knots = 0.0
    for delay in (config.forward_delay, config.backward_delay):
        segment = getattr(delay.profile, "segment", None)   # a random profile stores a knot per segment
        if segment:
            knots += (sim.duration + delay.h) / segment
    return 2.0 * samples * columns * 8 + 100.0 * knots


def available_memory() -> float:
    """Bytes of memory available now (MemAvailable), or +inf if unknown."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024
    except OSError:
        pass
    return float("inf")


def check_resources(config, n: int) -> None:
    """ConfigError on ``simulation.duration`` if the logs could not fit in memory (checked before the run)."""
    need, have = log_memory_estimate(config, n), available_memory()
    if need > LOG_MEMORY_FRACTION * have:
        raise ConfigError("simulation.duration",
                          f"{config.simulation.duration:g} s needs at least {need / 2**30:.3g} GiB of logs "
                          f"({have / 2**30:.3g} GiB available); shorten the run or set simulation.log_period")
