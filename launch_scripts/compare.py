"""`fish-compare`: every controller on the scored paths, the ablations, tables and figures.

The comparison itself is :mod:`fish_system.comparison`; this is its command line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_msgs_py.errors import FishConfigError
from fish_observer.block import OBSERVER_KINDS
from fish_system.comparison import (
    DEFAULT_ABLATION_SCENARIO,
    DEFAULT_CONTROLLERS,
    DEFAULT_DURATION,
    DEFAULT_OBSERVER,
    DEFAULT_SCENARIOS,
    SWITCH_TIME,
    CompareError,
    Runner,
    compare,
    parse_list,
)


def _graph_runner(engine: str) -> Runner:
    """The graph engine's runner; the ROS stack (an optional extra) loads only when asked."""
    from launch_scripts.graph_runner import scenario_runner  # optional ROS extra

    return scenario_runner(engine)


def build_parser() -> argparse.ArgumentParser:
    """The command line (see :mod:`fish_system.comparison` for what each option does)."""
    p = argparse.ArgumentParser(prog="fish-compare", description=__doc__.splitlines()[0])
    p.add_argument(
        "--controllers",
        default=",".join(DEFAULT_CONTROLLERS),
        help=f"comma-separated (default {','.join(DEFAULT_CONTROLLERS)})",
    )
    p.add_argument(
        "--scenarios",
        default=",".join(DEFAULT_SCENARIOS),
        help=f"comma-separated names or files (default {','.join(DEFAULT_SCENARIOS)})",
    )
    p.add_argument("--engine", choices=("core", "inprocess", "processes"), default="core")
    p.add_argument("--out", type=Path, default=None, help="output directory (new or empty)")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (core engine)")
    p.add_argument(
        "--duration",
        type=float,
        default=DEFAULT_DURATION,
        help=f"every run's duration [s] (default {DEFAULT_DURATION:g}; 0: each scenario's own)",
    )
    p.add_argument(
        "--observer",
        choices=(*OBSERVER_KINDS, "scenario"),
        default=DEFAULT_OBSERVER,
        help=f"observer of every controller that uses one (default {DEFAULT_OBSERVER}; "
        "scenario: each scenario's own)",
    )
    p.add_argument(
        "--fin-phase",
        action="store_true",
        help="internal model on Eq 43 at the servo model's tail phase (observer.fin_phase: "
        "docs/design.md 5a; default: each scenario's own, off in the shipped ones)",
    )
    p.add_argument("--seed", type=int, default=None, help="override every scenario's seed")
    p.add_argument("--no-ablations", action="store_true", help="skip Figs. 4 and 5")
    p.add_argument(
        "--switch-time",
        type=float,
        default=SWITCH_TIME,
        help=f"observer / disturbance switch time of the ablations [s] (default {SWITCH_TIME:g})",
    )
    p.add_argument(
        "--start",
        choices=("scenario", "acquire", "paper"),
        default="acquire",
        help="start mode of every run (default acquire: issue 10's fair start, scored over a "
        "fixed window of the reference clock; scenario: each scenario's own)",
    )
    p.add_argument(
        "--ablation-scenario",
        default=DEFAULT_ABLATION_SCENARIO,
        help=f"scenario of the ablations (default {DEFAULT_ABLATION_SCENARIO})",
    )
    p.add_argument("--no-figures", action="store_true", help="tables only")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the comparison; 0 all runs done, 1 some run failed, 2 bad option."""
    args = build_parser().parse_args(argv)
    try:
        if args.workers < 1:
            raise CompareError(f"--workers {args.workers} must be >= 1")
        summary = compare(
            controllers=parse_list(args.controllers, "controllers"),
            scenarios=parse_list(args.scenarios, "scenarios"),
            out=args.out,
            engine=args.engine,
            workers=args.workers,
            duration=args.duration or None,
            seed=args.seed,
            ablations_on=not args.no_ablations,
            switch_time=args.switch_time,
            ablation_scenario=args.ablation_scenario,
            figures=not args.no_figures,
            runner=None if args.engine == "core" else _graph_runner(args.engine),
            observer=None if args.observer == "scenario" else args.observer,
            start=None if args.start == "scenario" else args.start,
            fin_phase=True if args.fin_phase else None,
        )
    except FishConfigError as exc:
        print(f"fish-compare: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"fish-compare: done in {summary['info']['wall_s']:.1f} s; results in "
        f"{summary['info']['out']}",
        file=sys.stderr,
    )
    for scen, order in summary["ranking"].items():
        print(f"  {scen}: " + " < ".join(order))
    if summary["failed"]:
        print(f"fish-compare: failed runs: {summary['failed']}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
