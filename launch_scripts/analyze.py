"""`fish-analyze BAG_DIR`: metrics, figures and an HTML report of a recorded run.

The analysis itself is :mod:`fish_system.analysis`; this is its command line.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_system.analysis import AnalysisInputError, analyze_bag
from fish_system.bag import bag_status, recover_in_place  # hook (issue 12)
from fish_system.metrics import format_summary


# --- CLI --------------------------------------------------------------------------------------
def build_parser() -> argparse.ArgumentParser:
    """The command line: BAG_DIR, --out, --params."""
    p = argparse.ArgumentParser(prog="fish-analyze", description=__doc__.splitlines()[0])
    p.add_argument("bag_dir", type=Path, metavar="BAG_DIR", help="rosbag2 bag directory")
    p.add_argument(
        "--out", type=Path, default=None, help="output directory (default BAG_DIR/analysis)"
    )
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        help="fish parameter YAML (default: the packaged fish_params.yaml)",
    )
    p.add_argument(  # hook (issue 12): a bag left by a crash
        "--recover",
        action="store_true",
        help="repair a bag left by a crash first (as fish-bag recover BAG_DIR)",
    )
    return p


def _offer_recovery(bag_dir: Path, recover: bool) -> bool:
    """Hook (issue 12): a crashed bag -> recover it (``--recover`` or yes at a terminal)."""
    try:
        status = bag_status(bag_dir)
    except FileNotFoundError:
        return False
    if not status.crashed:
        return False
    print(f"fish-analyze: {bag_dir}: {status.problem}", file=sys.stderr)
    if not recover and sys.stdin.isatty():
        answer = input(f"recover {bag_dir} now (fish-bag recover)? [y/N] ")
        recover = answer.strip().lower() in ("y", "yes")
    if not recover:
        print(
            f"fish-analyze: repair it with: fish-bag recover {bag_dir} (or fish-analyze "
            f"--recover {bag_dir})",
            file=sys.stderr,
        )
        return False
    count = recover_in_place(bag_dir)
    print(f"fish-analyze: recovered {count} messages into {bag_dir}", file=sys.stderr)
    return True


def main(argv: list[str] | None = None) -> int:
    """Analyse one bag; 0 report written, 2 bad input (one line on stderr naming the path)."""
    args = build_parser().parse_args(argv)
    try:
        _offer_recovery(args.bag_dir, args.recover)  # hook (issue 12)
        result = analyze_bag(args.bag_dir, args.out, params=args.params)
    except AnalysisInputError as exc:
        print(f"fish-analyze: error: {exc}", file=sys.stderr)
        return 2
    for line in result["missing"]:
        print(f"fish-analyze: missing: {line}", file=sys.stderr)
    for line in result["notes"]:
        print(f"fish-analyze: note: {line}", file=sys.stderr)
    print(format_summary({**result, "missing": []}))
    print(f"figures: {len(result['figures'])} in {result['out_dir']}")
    print(f"report: {result['report']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
