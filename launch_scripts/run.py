"""`fish-run`: run a scenario through the core loop or the ROS 2 node graph, record a bag.

  fish-run [--engine core|inprocess|processes] [--scenario NAME|FILE] [--out BAG_DIR]
           [--controller NAME] [--trajectory CSV] [--duration S] [--seed N]
"""

from __future__ import annotations

import argparse
import datetime as _dt
import sys
from pathlib import Path

from fish_plant.errors import FishConfigError, InfeasibleTrajectoryError, NonFiniteError
from launch_scripts.metrics import format_summary
from launch_scripts.scenario import load_scenario

ENGINES = ("core", "inprocess", "processes")


def default_out_dir(scenario_name: str, root: Path | None = None) -> Path:
    """bags/<date-time>_<scenario>/ (never an existing directory)."""
    root = root or Path("bags")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    out = root / f"{stamp}_{scenario_name}"
    k = 1
    while out.exists():
        out = root / f"{stamp}_{scenario_name}_{k}"
        k += 1
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="fish-run", description=__doc__.splitlines()[0])
    p.add_argument("--engine", choices=ENGINES, default="core")
    p.add_argument("--scenario", default="sine", help="shipped name or YAML file (default sine)")
    p.add_argument("--out", type=Path, default=None, help="bag directory (must not exist)")
    p.add_argument("--controller", default=None, help="override the scenario's controller")
    p.add_argument("--trajectory", type=Path, default=None, help="CSV reference with t,x,y")
    p.add_argument("--duration", type=float, default=None, help="override duration [s]")
    p.add_argument("--seed", type=int, default=None, help="override the seed")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        scenario = load_scenario(args.scenario)
        scenario = scenario.with_overrides(
            duration=args.duration, seed=args.seed, controller=args.controller,
            trajectory_csv=str(args.trajectory) if args.trajectory else None,
        )
        out = args.out or default_out_dir(scenario.name)
        if out.exists():
            raise FishConfigError(f"output directory {out} exists already; choose another --out")
        out.parent.mkdir(parents=True, exist_ok=True)
        print(f"fish-run: scenario '{scenario.name}', controller '{scenario.controller}', "
              f"engine {args.engine}, {scenario.duration:g} s -> {out}", file=sys.stderr)
        if args.engine == "core":
            from launch_scripts.core_runner import run_core

            metrics = run_core(scenario, out, progress=not args.quiet)
        else:
            from launch_scripts.graph_runner import run_graph

            metrics = run_graph(scenario, out, engine=args.engine, progress=not args.quiet,
                                argv=args)
    except (FishConfigError, InfeasibleTrajectoryError, NonFiniteError) as exc:
        print(f"fish-run: error: {exc}", file=sys.stderr)
        return 2
    print(format_summary(metrics))
    rtf = metrics.get("real_time_factor")
    if rtf:
        print(f"wall time {metrics['wall_time_s']:.2f} s ({rtf:.1f}x real time)")
    print(f"bag: {out}")
    return 0 if metrics.get("ok", True) else 1


if __name__ == "__main__":
    sys.exit(main())
