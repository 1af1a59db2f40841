"""`fish-bag info DIR` / `fish-bag recover DIR`: look at a bag, repair one left by a crash.

A recorder killed outright (SIGKILL, power loss) leaves its bag without metadata.yaml and its
MCAP file without a summary; rosbags and ``fish-analyze`` cannot open it. ``recover`` rewrites
the readable part (everything up to the last flush, at most 0.1 s lost) into a complete bag
in the same directory, keeping the original as ``<name>.mcap.crashed``.

Exit codes: 0 done (info: the bag is complete); 1 info: the bag needs ``recover`` (or does not
open); 2 not a bag directory, or ``recover`` of a complete bag.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_system.bag import bag_status, recover_in_place


def build_parser() -> argparse.ArgumentParser:
    """The command line: ``info DIR`` or ``recover DIR``."""
    p = argparse.ArgumentParser(prog="fish-bag", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)
    for name, text in (
        ("info", "what the bag holds and whether it is complete"),
        ("recover", "repair a bag left by a crash, in place"),
    ):
        sp = sub.add_parser(name, help=text, description=text)
        sp.add_argument("bag_dir", type=Path, metavar="DIR", help="rosbag2 bag directory")
    return p


def info(path: Path) -> int:
    """Print the bag's state and counts; 0 complete, 1 needs recovery or does not open."""
    st = bag_status(path)
    state = "complete" if st.complete else ("crashed (recoverable)" if st.crashed else "broken")
    print(f"bag: {st.path}")
    print(f"state: {state}")
    if st.start_s is not None and st.end_s is not None:
        print(f"time: {st.start_s:.3f} .. {st.end_s:.3f} s ({st.end_s - st.start_s:.3f} s)")
    total = sum(st.topic_counts.values())
    print(f"messages: {total}")
    for topic, n in sorted(st.topic_counts.items()):
        print(f"  {topic}: {n}")
    if st.problem:
        print(f"fish-bag: {st.problem}", file=sys.stderr)
        if st.crashed:
            print(f"fish-bag: run: fish-bag recover {st.path}", file=sys.stderr)
    return 0 if st.complete else 1


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fish-bag``."""
    args = build_parser().parse_args(argv)
    try:
        if args.command == "info":
            return info(args.bag_dir)
        count = recover_in_place(args.bag_dir)
    except FileNotFoundError as exc:
        print(f"fish-bag: error: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    except FileExistsError as exc:
        print(f"fish-bag: {exc.filename}: {exc.strerror}", file=sys.stderr)
        return 2
    print(f"fish-bag: recovered {count} messages into {args.bag_dir} (complete now)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
