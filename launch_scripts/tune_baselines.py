"""`python -m launch_scripts.tune_baselines`: the baselines' gain sweep on the tuning scenario.

The sweep itself is :mod:`fish_system.tuning`; this is its command line.
"""

from __future__ import annotations

import argparse
import sys
import time

from fish_controller.registry import BASELINES
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_system.tuning import TUNING_DURATION, check_tuning_run, markdown, tune


def main(argv: list[str] | None = None) -> int:
    """Tune the baselines named by ``--kinds``; return the exit code (2 on a bad kind)."""
    p = argparse.ArgumentParser(prog="tune_baselines", description=__doc__.splitlines()[0])
    p.add_argument(
        "--kinds",
        default=",".join(BASELINES),
        help=f"comma-separated baselines (default {','.join(BASELINES)})",
    )
    p.add_argument("--passes", type=int, default=6, help="coordinate-descent passes")
    p.add_argument("--workers", type=int, default=2, help="parallel runs (processes)")
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        help=f"tuning run length [s] (default {TUNING_DURATION:g})",
    )
    p.add_argument("--out", default=None, help="write the tables as Markdown here")
    p.add_argument(
        "--from-defaults",
        action="store_true",
        help="resume: start from the current defaults, skip the paper/scale stages",
    )
    args = p.parse_args(argv)
    kinds = [k.strip() for k in args.kinds.split(",") if k.strip()]
    bad = [k for k in kinds if k not in BASELINES]
    if bad:
        print(
            f"tune_baselines: error: unknown baseline(s) {bad}; known: {list(BASELINES)}",
            file=sys.stderr,
        )
        return 2
    t0 = time.perf_counter()
    try:
        for k in kinds:  # a refused tuning run is named before any sweep starts
            check_tuning_run(k, args.duration)
    except (FishConfigError, InfeasibleTrajectoryError) as exc:
        print(
            f"tune_baselines: error: the tuning scenario cannot be flown: {exc}", file=sys.stderr
        )
        return 2
    results = {
        k: tune(k, args.passes, args.workers, args.duration, from_defaults=args.from_defaults)
        for k in kinds
    }
    print(f"sweep wall time {time.perf_counter() - t0:.0f} s")
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(markdown(results) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
