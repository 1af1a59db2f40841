"""Fly the shipped paths on the variant fish, nominal and identified (issue 11).

  python -m launch_scripts.variant_bench [--variants A B ...] [--controllers dob_asmc dob_mpc]
      [--sides nominal identified] [--paths sine spiral cloverleaf] [--duration 60]
      [--work DIR] [--out ROWS.jsonl] [--retime] [--without wave ...]

One line per flight (fish_system.variant_bench); the identified parameters of each variant are
written to WORK/identified/<variant>-<params>-<code>.yaml first (core engine, the shipped
programme), keyed by the fingerprints of the variant and of the identifying code, so a file of
another tree is never reused.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_plant.params import load_fish_params
from fish_plant.variants import list_variants
from fish_system.variant_bench import (
    BenchRow,
    fly,
    format_rows,
    identified_path,
    identify_variant,
    rows_json,
)


def main(argv: list[str] | None = None) -> int:
    """Entry point: fly every combination, print the table, write the JSON lines."""
    p = argparse.ArgumentParser(prog="variant_bench", description=__doc__.splitlines()[0])
    p.add_argument("--variants", nargs="+", default=None)
    p.add_argument("--controllers", nargs="+", default=["dob_asmc"])
    p.add_argument("--sides", nargs="+", default=["nominal", "identified"])
    p.add_argument("--paths", nargs="+", default=["sine", "spiral", "cloverleaf"])
    p.add_argument("--duration", type=float, default=60.0)
    p.add_argument("--work", type=Path, default=Path("/tmp/fish_variant_bench"))
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--start", choices=("acquire", "paper"), default=None)
    p.add_argument(
        "--retime",
        action="store_true",
        help="fly a path outside the envelope slower (fish-run --retime), not refuse it",
    )
    p.add_argument(
        "--without",
        nargs="+",
        default=[],
        metavar="TYPE",
        help="remove the scenarios' disturbance components of these types (e.g. wave: tells "
        "a bias swing forced by the wave from a limit cycle of the loop)",
    )
    args = p.parse_args(argv)
    variants = {v.name: v for v in list_variants()}
    names = args.variants or list(variants)
    args.work.mkdir(parents=True, exist_ok=True)
    (args.work / "identified").mkdir(exist_ok=True)
    rows: list[BenchRow] = []
    for name in names:
        v = variants[name]
        ident = None
        if "identified" in args.sides:
            plant = load_fish_params(v.path)
            ident = identified_path(args.work, name, plant)  # keyed: never a stale one
            if not ident.exists():
                identify_variant(plant, ident)
        for ctl in args.controllers:
            for side in args.sides:
                for path in args.paths:
                    row = fly(
                        name,
                        v.path,
                        v.max_deviation(),
                        ctl,
                        side,
                        ident if side == "identified" else None,
                        path,
                        args.duration,
                        args.work,
                        args.start,
                        args.retime,
                        tuple(args.without),
                    )
                    rows.append(row)
                    print(format_rows([row]).splitlines()[1], flush=True)
                    if args.out:
                        args.out.write_text(rows_json(rows) + "\n")
    print(format_rows(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
