"""Benchmark: what the packet channel costs in a scenario-2 run at 1 kHz (docs/network.md §6).

Three runs of scenario 2 (IDA-PBC, default gains, the paper's random delays, ``--duration`` s), paired in
one process, best of ``--repeat``:

* ``continuous 1 kHz``: today's continuous channel with ``max_step_size`` = 1 ms (a run that steps at 1 kHz);
* ``packet 1 kHz``: the same delays sent as packets every 1 ms (no jitter, no loss), the same integrator;
* ``packet wan``: the ``wan`` preset (±25 ms jitter, 0.1 % loss) at 1 kHz.

It prints each run's wall time and steps, the ratio packet / continuous, and the share of each packet run's
wall time spent inside the channel's own callbacks (its tick and its outputs, timed around the calls):
that share is the channel's cost, the issue's target being at most 20 %.

    python benchmarks/bench_packet.py [--duration 10] [--repeat 2]
"""

import argparse
import os
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

from teleop_drake import packet  # noqa: E402
from teleop_drake.config import load_config  # noqa: E402
from teleop_drake.packet import Packet  # noqa: E402
from teleop_drake.simulate import simulate  # noqa: E402

_SPENT = [0.0]


def _timed(method):
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return method(*args, **kwargs)
        finally:
            _SPENT[0] += time.perf_counter() - start
    return wrapper


def _instrument():
    """Time every PacketChannel callback (tick, initialisation, outputs) into _SPENT."""
    cls = packet.PacketChannel
    for name in ("_tick", "_initialize", "_calc_both", "_calc_one"):
        setattr(cls, name, _timed(getattr(cls, name)))


def _run(channel, duration, max_step=None):
    config = load_config("scenario2")
    config.simulation.duration = duration
    config.channel = channel
    if max_step is not None:
        config.simulation.simulator.max_step_size = max_step
    _SPENT[0] = 0.0
    start = time.perf_counter()
    result = simulate(config)
    wall = time.perf_counter() - start
    return wall, _SPENT[0], result.stats["steps"], result.stats["integrator"]


def main(argv=None) -> None:
    """Run the three cases and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--repeat", type=int, default=2)
    args = parser.parse_args(argv)
    _instrument()
    cases = {"continuous 1 kHz": ("continuous", 1e-3), "packet 1 kHz": (Packet(period=1e-3), 1e-3),
             "packet wan": ("wan", 1e-3)}
    best = {}
    for _ in range(args.repeat):
        for name, (channel, step) in cases.items():
            row = _run(channel, args.duration, step)
            if name not in best or row[0] < best[name][0]:
                best[name] = row
    base = best["continuous 1 kHz"][0]
    print(f"scenario 2, IDA-PBC, {args.duration:g} s, best of {args.repeat}")
    print(f"{'case':<18} {'wall s':>8} {'steps':>7} {'integrator':>13} {'/ continuous':>13} {'channel share':>14}")
    for name, (wall, spent, steps, scheme) in best.items():
        share = f"{100 * spent / wall:.1f} %" if name != "continuous 1 kHz" else "-"
        print(f"{name:<18} {wall:8.2f} {steps:7d} {scheme:>13} {wall / base:13.2f} {share:>14}")


if __name__ == "__main__":
    main()
