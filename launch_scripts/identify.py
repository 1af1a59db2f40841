"""`fish-identify`: fly the excitation programme on a fish and fit its agent model (issue 11).

  fish-identify [--engine core] [--plant-params FILE|VARIANT] [--record BAG] --out FILE
  fish-identify --engine processes|inprocess [--realtime [--rt-priority N]] [--plant-cmd CMD]
                [--plant-params FILE|VARIANT] [--record BAG] --out FILE
  fish-identify --bag DIR [DIR ...] --out FILE
  fish-identify --list-variants

``--engine core`` flies the documented programme (fish_controller.excitation,
docs/bringing_up_a_fish.md) open loop on the exact plant of ``--plant-params`` (default: the
packaged fish; a shipped variant by name). ``--engine processes|inprocess`` flies the same
programme through the node graph (the registry's open-loop law ``excitation``, the normal
``fish-run`` orchestrator): against the graph's own ``fish-plant`` or, with ``--plant-cmd``,
against any plant process (the bridge to the real fish), in lockstep or ``--realtime``; the
run's bag is what the fit reads (kept with ``--record BAG``). ``--bag`` fits recorded runs
instead (their /fish/state/twist and /fish/fin/command). ``--time-scale`` stretches every
segment of the programme (1: the documented 152 s).

The fit writes a FishParams file (each identified value with its 1-sigma confidence as a
comment, ``FILE.fit.json`` beside it), prints the table and the steady maps against the plant
when the plant is known, and plots measured against identified motion (``--plot``). Then
``fish-run --params FILE`` flies the identified fish, the paper's law with gains from the gain
rule (fish_controller.gain_rule), which this command prints too.

Exit codes: 0 done; 1 the graph run failed (a node died or stalled: the message names it);
2 bad option or data (the message names it).
"""

from __future__ import annotations

import argparse
import importlib.util
import shutil
import sys
import tempfile
from pathlib import Path

from fish_controller.excitation import TIME_SCALE_RANGE, excitation_programme, programme_duration
from fish_controller.gain_rule import capped_switching_gains, fish_properties, gain_rule_table
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params
from fish_plant.variants import list_variants, variant_path
from fish_system.identify import (
    EXCITATION_MARGIN_S,
    Record,
    excitation_scenario,
    fit_agent_model,
    format_fit,
    plot_fit,
    programme_flown,
    record_from_bag,
    run_core_excitation,
    steady_maps,
    weighed_base,
    write_params_file,
    write_record_bag,
)
from fish_system.precheck import check_plant_cmd


def build_parser() -> argparse.ArgumentParser:
    """The ``fish-identify`` command line (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fish-identify", description=__doc__.splitlines()[0])
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="core",
        help="core: the exact plant in this process (default); processes / inprocess: the "
        "node graph of fish-run (a plant process, --plant-cmd, --realtime)",
    )
    p.add_argument(
        "--realtime", action="store_true", help="graph engine: wall clock at the control rate"
    )
    p.add_argument(
        "--plant-cmd",
        default=None,
        metavar="CMD",
        help="graph engine: the plant process (e.g. the real fish's bridge) instead of fish-plant",
    )
    p.add_argument(
        "--time-scale",
        type=float,
        default=1.0,
        help=f"every segment's duration times this, within {TIME_SCALE_RANGE} (default 1)",
    )
    p.add_argument("--domain-id", type=int, default=None, help="graph engine: ROS_DOMAIN_ID")
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="with --realtime: the nodes with SCHED_FIFO priority N (1..99, as fish-run)",
    )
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


ENGINES = ("core", "processes", "inprocess")


class RunFailed(RuntimeError):
    """The programme did not run to its end through the graph (exit code 1)."""


def _plant_path(spec: str | None) -> Path | None:
    if spec is None:
        return None
    path = Path(spec)
    return path if path.is_file() else variant_path(spec)


def _plant(spec: str | None) -> FishParams:
    return load_fish_params(_plant_path(spec))


def _check_options(args: argparse.Namespace) -> None:
    """Refuse contradictory options before anything runs (FishConfigError naming them)."""
    graph_only = [
        o for o, v in (("--realtime", args.realtime), ("--plant-cmd", args.plant_cmd)) if v
    ]
    if args.engine == "core" and graph_only:
        raise FishConfigError(
            f"{' and '.join(graph_only)} need a graph engine (--engine processes or inprocess), "
            f"not core"
        )
    if args.plant_cmd and not args.realtime:
        raise FishConfigError(
            "--plant-cmd needs --realtime: a plant command is a real-time process (the bridge "
            "to the fish); the lockstep graph runs its own fish-plant (--engine processes)"
        )
    if args.bag and (graph_only or args.engine != "core" or args.record is not None):
        raise FishConfigError("--bag fits recorded runs: it takes no engine, plant or --record")
    lo, hi = TIME_SCALE_RANGE
    if not lo <= args.time_scale <= hi:
        raise FishConfigError(f"--time-scale {args.time_scale:g} must be within [{lo:g}, {hi:g}]")
    if args.rt_priority is not None and not (args.realtime and 1 <= args.rt_priority <= 99):
        raise FishConfigError(
            f"--rt-priority {args.rt_priority} needs --realtime and a value within 1..99"
        )
    if args.domain_id is not None and not 0 <= args.domain_id <= 232:
        raise FishConfigError(f"--domain-id {args.domain_id} must be within 0..232")
    if args.plant_cmd is not None:
        check_plant_cmd(args.plant_cmd)
    if args.record is not None and args.record.exists():
        raise FishConfigError(f"--record {args.record} exists already; choose another directory")
    if args.engine != "core" and importlib.util.find_spec("rclpy") is None:
        raise FishConfigError(
            f"--engine {args.engine} needs the ROS 2 wheels (rclpy is not installed): "
            f"pip install -e '.[ros]', or use --engine core"
        )


def _graph_record(args: argparse.Namespace) -> Record:
    """The programme flown through the node graph (fish-run's orchestrator); its bag's record.

    Raises:
        GraphRunError: a node failed or the graph stalled (exit code 1).
    """
    from launch_scripts.graph_runner import (  # optional ROS extra
        GraphOptions,
        GraphRunError,
        run_graph,
    )

    margin = EXCITATION_MARGIN_S if args.realtime else 0.0
    scenario = excitation_scenario(
        args.base, _plant_path(args.plant_params), args.time_scale, margin=margin
    )
    programme = excitation_programme(load_fish_params(args.base), args.time_scale)
    tmp = None
    if args.record is not None:
        bag = args.record
        bag.parent.mkdir(parents=True, exist_ok=True)
    else:
        tmp = Path(tempfile.mkdtemp(prefix="fish-identify-"))
        bag = tmp / "excitation"
    mode = "real time" if args.realtime else "lockstep"
    plant = f"plant command {args.plant_cmd!r}" if args.plant_cmd else "fish-plant"
    print(
        f"fish-identify: {programme_duration(programme):g} s programme through the node graph "
        f"({args.engine} engine, {mode}, {plant})",
        file=sys.stderr,
    )
    options = GraphOptions(
        engine=args.engine,
        realtime=args.realtime,
        plant_cmd=args.plant_cmd,
        domain_id=args.domain_id,
        progress=True,
        rt_priority=args.rt_priority,
    )
    try:
        problems: list[str] = []
        try:
            metrics = run_graph(scenario, bag, options)
        except GraphRunError as exc:  # the bag is closed and holds the run up to the failure
            if not (bag / "metadata.yaml").exists():
                raise
            problems.append(f"the run ended with: {exc}")
            metrics = {}
        rt = metrics.get("realtime")
        if rt:
            print(
                f"fish-identify: real time: state-to-command latency p50 "
                f"{rt['latency_p50_ms']:.2f} ms, p99 {rt['latency_p99_ms']:.2f} ms, missed "
                f"deadlines {rt['missed_deadlines']} of {rt['states']} states",
                file=sys.stderr,
            )
        if metrics.get("interrupted"):
            raise RunFailed(f"the run was stopped by {metrics['interrupted']}: no fit")
        faults = metrics.get("faults") or {}
        plant_faults = [
            f"{node}: {text}" for node, text in faults.items() if node.endswith("/plant")
        ]
        if plant_faults:  # the fin held neutral while the record shows the programme's commands
            raise RunFailed(
                f"the plant latched its neutral command ({'; '.join(plant_faults)}): the fish did "
                f"not fly the programme as recorded, no fit. Re-run on an unloaded machine (or "
                f"check the plant's link)"
            )
        problems += [f"failsafe of {node}: {text}" for node, text in faults.items()]
        # the criterion: the record holds the whole programme as commanded (a failsafe after
        # the programme's end, in the held release, costs nothing)
        record, departure = programme_flown(record_from_bag(bag), programme)
        if departure:
            kept = f"; the bag is kept in {args.record}" if args.record else ""
            raise RunFailed(
                f"{departure}: the programme was not flown whole, no fit"
                + (f" ({'; '.join(problems)})" if problems else "")
                + f". Re-run on an unloaded machine (or check the plant's link){kept}"
            )
        for problem in problems:
            print(f"fish-identify: warning: after the programme's end: {problem}", file=sys.stderr)
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    return record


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
        _check_options(args)
        base = load_fish_params(args.base)
        truth: FishParams | None = None
        if args.bag:
            if args.plant_params:
                truth = _plant(args.plant_params)  # to report errors on a simulated bag
            records = [record_from_bag(b) for b in args.bag]
        elif args.engine != "core":
            # a simulated plant is known: --plant-params, or fish-plant on the base file; a
            # plant command is the real fish unless --plant-params says what it simulates
            if args.plant_params or not args.plant_cmd:
                truth = _plant(args.plant_params) if args.plant_params else base
            records = [_graph_record(args)]
        else:
            truth = _plant(args.plant_params)
            prog = excitation_programme(base, args.time_scale)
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
    except RunFailed as exc:
        print(f"fish-identify: error: {exc}", file=sys.stderr)
        return 1
    except Exception as exc:  # noqa: BLE001 - the graph's own failure (GraphRunError)
        if type(exc).__name__ != "GraphRunError":
            raise
        if not getattr(exc, "reported", False):
            print(f"fish-identify: error: {exc}", file=sys.stderr)
        return int(getattr(exc, "exit_code", 1))
    print(format_fit(result, maps))
    print("gain rule (fish_controller.gain_rule) for the identified fish:")
    for name, old, new in gain_rule_table(result.params, load_fish_params()):
        print(f"  {name:<10} {old:10.4g} -> {new:10.4g}")
    delay = fish_properties(result.params).beat_delay
    for name, uncapped in capped_switching_gains(result.params, load_fish_params()).items():
        print(
            f"  ({name}: {uncapped:.4g} by the fin's authority, capped by the beat-delay bound "
            f"phi / T_beat with T_beat = {delay:.3g} s, half a beat at 0.08 m/s: "
            "docs/design.md 12)"
        )
    print(f"identified parameters: {args.out} (confidences in {args.out}.fit.json); plot: {plot}")
    print(f"fly it: fish-run --params {args.out} --scenario sine")
    return 0


if __name__ == "__main__":
    sys.exit(main())
