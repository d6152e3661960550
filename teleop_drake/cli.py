"""Command line: ``teleop-drake simulate | stability | hardware | reproduce``."""

import argparse
import importlib
import os
import sys

from . import controllers
from .controllers import names as controller_names
from .errors import ConfigError

# Subcommand modules; each provides register(subparsers).
SUBCOMMAND_MODULES = (
    "teleop_drake.stability.cli",
    "teleop_drake.hardware.cli",
    "teleop_drake.reproduce",
    "teleop_drake.teleop_cli",
)


def _simulate(args) -> int:
    from .config import load_config
    from .plots import plot_run
    from .simulate import save_run, simulate

    config = load_config(args.config or args.scenario)
    if args.controller:
        config.controller = args.controller
    if args.gains:
        config.gains = args.gains
    if args.duration is not None:
        config.simulation.duration = args.duration
    if args.seed is not None:
        config.simulation.seed = args.seed
    if args.realtime:
        if not (args.meshcat or args.replay):
            raise ConfigError("--realtime", "paces the 3-D view: give it with --meshcat (or --replay)")
        config.simulation.simulator.target_realtime_rate = 1.0
    config.validate()
    label = controllers.get(config.controller).describe(config)
    meshcat = None
    if args.meshcat or args.replay:
        from .visualization import start_meshcat

        meshcat = start_meshcat()
        print(f"Meshcat: {meshcat.web_url()}")
    print(f"simulating {config.name}: {label}, {config.simulation.duration:g} s, seed {config.simulation.seed}")
    result = simulate(config, progress=not args.quiet, meshcat=meshcat, record=args.replay)
    paths = save_run(result, args.out)
    if args.replay:
        from .visualization import write_replay

        replay = os.path.join(args.out, "replay.html")
        size = write_replay(meshcat, replay)
        print(f"wrote {replay} ({size / 1e6:.1f} MB; open it in any browser)")
    m = result.metrics
    print(f"verdict: {m['verdict']}" + (f" ({m['diverged_reason']})" if m["diverged"] else ""))
    for k, (mse, mx) in enumerate(zip(m["mse"], m["max_abs_error"])):
        print(f"  joint {k + 1}: MSE(e) = {mse:.4g} rad², max|e| = {mx:.4g} rad, "
              f"final |e| = {m['final_abs_error'][k]:.3g} rad")
    print(f"  final max |q̇| = {m['final_speed_max']:.3g} rad/s; "
          f"{result.stats['sim_time']:.1f} sim s in {result.stats['wall_time']:.1f} s "
          f"({result.stats['realtime_factor']:.1f}x real time)")
    print(f"wrote {paths['trajectory']}, {paths['metrics']}")
    if args.plot:
        figures = plot_run(result, args.out, label=label)
        print("figures: " + ", ".join(os.path.basename(p) for p in figures))
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser with every available subcommand."""
    parser = argparse.ArgumentParser(prog="teleop-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate a teleoperation scenario with Drake")
    source = sim.add_mutually_exclusive_group()
    source.add_argument("--scenario", default="scenario2", help="scenario1 | scenario2 | payload (default scenario2)")
    source.add_argument("--config", help="a scenario YAML file (TeleopConfig schema)")
    sim.add_argument("--controller", choices=controller_names(),
                     help="a registered controller (teleop_drake/controllers/); default: the scenario's (ida-pbc)")
    sim.add_argument("--gains", help="IDA-PBC gain preset name or YAML file (default: the scenario's)")
    sim.add_argument("--duration", type=float, help="simulated seconds")
    sim.add_argument("--seed", type=int, help="seed for true masses and random delays")
    sim.add_argument("--out", default=os.path.join("out", "simulate"), help="output directory")
    sim.add_argument("--plot", action="store_true", help="write PNG figures like Figs. 3-10")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.add_argument("--meshcat", action="store_true", help="show the run in a Meshcat 3-D view (prints its URL)")
    sim.add_argument("--realtime", action="store_true", help="pace the run to real time (with --meshcat)")
    sim.add_argument("--replay", action="store_true",
                     help="record the run and write OUT/replay.html (Meshcat's self-contained page)")
    sim.set_defaults(func=_simulate)
    for name in SUBCOMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def main(argv=None) -> int:
    """Entry point of the ``teleop-drake`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as exc:
        print(f"teleop-drake: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("teleop-drake: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
