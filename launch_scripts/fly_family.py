"""`python -m launch_scripts.fly_family`: fly the path family, one line per path (issue 9).

  python -m launch_scripts.fly_family [--out DIR] [--base SCENARIO] [--random N]
                                      [--only NAME ...] [--no-bags]

Core engine, acquisition start, the base scenario's disturbances. Exit code 0 when every
accepted path met its targets and none diverged, 1 otherwise.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_system.family import fly_family, summary


def main(argv: list[str] | None = None) -> int:
    """Entry point (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fly_family", description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("bags/family"), help="bag directory")
    p.add_argument("--base", default="sine", help="scenario giving the disturbances")
    p.add_argument("--random", type=int, default=20, help="number of random paths")
    p.add_argument("--only", nargs="*", default=None, help="fly only these members")
    p.add_argument("--no-bags", action="store_true", help="delete each bag after its line")
    args = p.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    results = fly_family(
        args.out,
        args.base,
        args.random,
        args.only,
        echo=lambda line: print(line, flush=True),
        keep_bags=not args.no_bags,
    )
    print(summary(results))
    flown = [r for r in results if r.metrics is not None]
    return 0 if all(r.meets() for r in flown) else 1


if __name__ == "__main__":
    sys.exit(main())
