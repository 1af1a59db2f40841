"""`fish-identify`: fly the excitation programme on a fish and fit its agent model (issue 11).

  fish-identify [--engine core] [--plant-params FILE|VARIANT] [--record BAG] --out FILE
  fish-identify --bag DIR [DIR ...] --out FILE
  fish-identify --list-variants

``--engine core`` flies the documented programme (fish_system.identify.excitation_programme,
docs/bringing_up_a_fish.md) open loop on the exact plant of ``--plant-params`` (default: the
packaged fish; a shipped variant by name); ``--bag`` fits recorded runs instead (their
/fish/state/twist and /fish/fin/command). The fit writes a FishParams file (each identified
value with its 1-sigma confidence as a comment, ``FILE.fit.json`` beside it), prints the table
and the steady maps against the plant when the plant is known, and plots measured against
identified motion (``--plot``). Then ``fish-run --params FILE`` flies the identified fish, the
paper's law with gains from the gain rule (fish_controller.gain_rule), which this command
prints too.

Exit codes: 0 done; 2 bad option or data (the message names it).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from fish_controller.gain_rule import gain_rule_table
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params
from fish_plant.variants import list_variants, variant_path
from fish_system.identify import (
    excitation_programme,
    fit_agent_model,
    format_fit,
    plot_fit,
    programme_duration,
    record_from_bag,
    run_core_excitation,
    steady_maps,
    weighed_base,
    write_params_file,
    write_record_bag,
)


def build_parser() -> argparse.ArgumentParser:
    """The ``fish-identify`` command line (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fish-identify", description=__doc__.splitlines()[0])
    p.add_argument("--engine", choices=("core",), default="core", help="core: the exact plant")
    p.add_argument(
        "--plant-params",
        default=None,
        metavar="FILE|VARIANT",
        help="the simulated plant's FishParams (a file or a shipped variant's name)",
    )
    p.add_argument("--bag", type=Path, nargs="+", default=None, help="fit recorded bags instead")
    p.add_argument(
        "--base",
        type=Path,
        default=None,
        help="FishParams of what is not fitted (geometry, fin limits, servo; default packaged)",
    )
    p.add_argument("--mass", type=float, default=None, help="weighed mass [kg]")
    p.add_argument("--izz", type=float, default=None, help="yaw inertia of the body [kg m^2]")
    p.add_argument("--out", type=Path, default=None, help="identified FishParams file to write")
    p.add_argument(
        "--record", type=Path, default=None, help="core engine: also write the run as a bag"
    )
    p.add_argument("--plot", type=Path, default=None, help="PNG of the fit (default OUT.png)")
    p.add_argument("--no-maps", action="store_true", help="skip the steady maps (~10 s)")
    p.add_argument("--list-variants", action="store_true", help="list the shipped variant fish")
    return p


def _plant(spec: str | None) -> FishParams:
    if spec is None:
        return load_fish_params()
    path = Path(spec)
    return load_fish_params(path if path.is_file() else variant_path(spec))


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fish-identify`` (module docstring); returns the exit code."""
    args = build_parser().parse_args(argv)
    try:
        if args.list_variants:
            for v in list_variants():
                print(f"{v.name:14s} {v.description}")
            return 0
        if args.out is None:
            raise FishConfigError("--out FILE is required (the identified FishParams file)")
        base = load_fish_params(args.base)
        truth: FishParams | None = None
        if args.bag:
            if args.plant_params:
                truth = _plant(args.plant_params)  # to report errors on a simulated bag
            records = [record_from_bag(b) for b in args.bag]
        else:
            truth = _plant(args.plant_params)
            prog = excitation_programme(base)
            print(
                f"fish-identify: {len(prog)} segments, {programme_duration(prog):g} s of "
                f"swimming on the core exact plant",
                file=sys.stderr,
            )
            records = [run_core_excitation(truth, prog)]
            if args.record is not None:
                write_record_bag(args.record, records[0])
        # a simulated plant is "weighed" by reading its mass and body inertia
        mass = args.mass if args.mass is not None else (truth.mass if truth else None)
        izz = args.izz if args.izz is not None else (truth.izz if truth else None)
        base = weighed_base(base, mass, izz)
        result = fit_agent_model(records, base, truth)
        maps = None if (truth is None or args.no_maps) else steady_maps(result.params, truth)
        write_params_file(args.out, result, maps)
        plot = args.plot or args.out.with_suffix(".png")
        plot_fit(plot, records, result)
    except (FishConfigError, OSError) as exc:
        print(f"fish-identify: error: {exc}", file=sys.stderr)
        return 2
    print(format_fit(result, maps))
    print("gain rule (fish_controller.gain_rule) for the identified fish:")
    for name, old, new in gain_rule_table(result.params, load_fish_params()):
        print(f"  {name:<10} {old:10.4g} -> {new:10.4g}")
    print(f"identified parameters: {args.out} (confidences in {args.out}.fit.json); plot: {plot}")
    print(f"fly it: fish-run --params {args.out} --scenario sine")
    return 0


if __name__ == "__main__":
    sys.exit(main())
