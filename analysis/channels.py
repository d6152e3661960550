"""The comparison over channels (docs/network.md §5): IDA-PBC, P+d, wave variables and TDPA in scenarios 1 and
2, over the paper's delays and the packet presets; medians over seeds, one figure per metric, a REPORT.md.

    python analysis/channels.py [--seeds 2] [--duration 10] [--workers N] [--out analysis/out/channels]
                                [--controllers ida-pbc,pd,wave,tdpa] [--scenarios scenario1,scenario2]
                                [--channels continuous,lan,wan,bursty]
"""

import argparse
import sys

from teleop_drake.study.channels import CHANNELS, CONTROLLERS, SCENARIOS, ChannelPlan, run_plan, write_outputs


def main(argv=None) -> int:
    """Run the plan and write channels.json, REPORT.md and the figures."""
    parser = argparse.ArgumentParser(prog="analysis/channels.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("--seeds", type=int, default=2)
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--out", default="analysis/out/channels")
    parser.add_argument("--controllers", default=",".join(CONTROLLERS))
    parser.add_argument("--scenarios", default=",".join(SCENARIOS))
    parser.add_argument("--channels", default=",".join(CHANNELS))
    args = parser.parse_args(argv)
    if args.seeds < 1:
        parser.error("--seeds: must be at least 1")
    if not args.duration > 0:
        parser.error("--duration: must be > 0")
    from teleop_drake import controllers
    from teleop_drake.channel import load_channel
    from teleop_drake.config import load_config
    from teleop_drake.errors import ConfigError

    plan = ChannelPlan(controllers=tuple(args.controllers.split(",")), scenarios=tuple(args.scenarios.split(",")),
                       channels=tuple(args.channels.split(",")), seeds=args.seeds, duration=args.duration)
    try:   # every name checked before any run
        for name in plan.controllers:
            controllers.get(name, "--controllers")
        for name in plan.channels:
            load_channel(name, "--channels")
        for name in plan.scenarios:
            load_config(name)
    except ConfigError as exc:
        parser.error(str(exc))
    records = run_plan(plan, args.workers)
    out = write_outputs(plan, records, args.out)
    print(f"wrote {args.out}/REPORT.md, channels.json and {len(out['figures'])} figures")
    return 0


if __name__ == "__main__":
    sys.exit(main())
