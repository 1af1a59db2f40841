"""`fish-run`: run a scenario through the ROS 2 node graph or the core loop, record a bag.

  fish-run [--engine processes|inprocess|core] [--scenario NAME|FILE] [--out BAG_DIR]
           [--controller NAME] [--trajectory CSV] [--duration S] [--seed N]
           [--realtime [--rt-priority N]] [--plant-cmd "CMD"] [--domain-id N]
           [--quiet] [--verbose]

Exit codes: 0 done; 1 a node failed (died, did not start, stalled; the message names it) or
the bag misses messages; 2 bad scenario or option (the message names value and limit); 3 the
divergence watch fired (the message names the time and the error); 4 acquisition did not
finish within its timeout (core engine; issue 9); 130
stopped by SIGINT (Ctrl-C), 143 by SIGTERM (the bag is closed and holds the run up to there,
the summary covers that part).
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import shlex
import signal
import sys
from pathlib import Path
from typing import Any

from fish_controller.guidance import LINK_POSE_FILTER  # hook (issue 14)
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError, NonFiniteError
from fish_msgs_py.graph import LOCKSTEP_STALL_TIMEOUT as STALL_TIMEOUT_DEFAULT
from fish_plant.variants import variant_path  # issue 11 hook
from fish_system.bag import default_out_dir
from fish_system.closed_loop import retime_scenario  # hook (issue 9)
from fish_system.core_runner import run_core
from fish_system.live_view import DEFAULT_PORT, LiveView, reference_xy  # hook (issue 15)
from fish_system.metrics import format_summary
from fish_system.precheck import check_out_dir, check_plant_cmd, precheck_scenario
from fish_system.ros_params import run_parameters  # hook (issue 15)
from fish_system.scenario import load_scenario

ENGINES = ("processes", "inprocess", "core")
#: Exit codes of the guidance's own ends (issue 9, fish_controller.watch / .acquisition).
EXIT_DIVERGED = 3
EXIT_ACQUISITION_FAILED = 4


def build_parser() -> argparse.ArgumentParser:
    """The ``fish-run`` command line (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fish-run", description=__doc__.splitlines()[0])
    p.add_argument(
        "--engine",
        choices=ENGINES,
        default="processes",
        help="processes: one process per node (default); inprocess: all nodes in "
        "one process; core: the loop without ROS",
    )
    p.add_argument("--scenario", default="sine", help="shipped name or YAML file (default sine)")
    p.add_argument("--out", type=Path, default=None, help="bag directory (must not exist)")
    p.add_argument("--controller", default=None, help="override the scenario's controller")
    p.add_argument("--trajectory", type=Path, default=None, help="CSV reference with t,x,y")
    p.add_argument("--duration", type=float, default=None, help="override duration [s]")
    p.add_argument("--seed", type=int, default=None, help="override the seed")
    # --- issue 11 hook: the controller side's and the simulated plant's FishParams ---
    p.add_argument(
        "--params",
        type=Path,
        default=None,
        metavar="FILE",
        help="FishParams file of the controller side (e.g. from fish-identify); the paper's "
        "law gets its gains rescaled by the gain rule (docs/design.md)",
    )
    p.add_argument(
        "--plant-params",
        type=Path,
        default=None,
        metavar="FILE",
        help="FishParams file of the simulated plant only (a variant fish, "
        "fish_plant/data/variants/; default: the controller side's)",
    )
    # --- end of issue 11 hook ---
    p.add_argument(
        "--realtime",
        action="store_true",
        help="wall clock at the control rate instead of lockstep simulated time",
    )
    p.add_argument(
        "--plant-cmd",
        default=None,
        metavar="CMD",
        help="start CMD instead of fish-plant (gets the parameters as "
        "'--ros-args -p name:=value' and FISH_<NAME> variables)",
    )
    p.add_argument(  # hook (issue 14): the real fish's serial bridge
        "--bridge",
        default=None,
        metavar="PORT|emulator",
        help="with --realtime: the plant is fish-serial-bridge on serial PORT (signing key "
        "from $FISH_SIGNING_KEY_FILE), or on fish-firmware-emulator's pty with 'emulator' "
        "(docs/serial_protocol.md)",
    )
    p.add_argument(
        "--rt-priority",
        type=int,
        default=None,
        metavar="N",
        help="with --realtime: run the nodes with SCHED_FIFO priority N (1..99, "
        "needs CAP_SYS_NICE); shields the control loop from other load",
    )
    p.add_argument(
        "--stall-timeout",
        type=float,
        default=None,
        metavar="S",
        help="graph engines: seconds without any new message before fish-run names the "
        f"stalled node and ends the run (default {STALL_TIMEOUT_DEFAULT:g}, within 0.5..3600; "
        "in real time the plant's and the controller's silence rules come first)",
    )
    p.add_argument(
        "--domain-id",
        type=int,
        default=None,
        help="ROS_DOMAIN_ID of the run (default: a free one in 1..101)",
    )
    p.add_argument(  # hook (issue 15): the live view
        "--foxglove",
        nargs="?",
        type=int,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"serve the run live over the Foxglove WebSocket protocol on ws://127.0.0.1:PORT "
        f"(default {DEFAULT_PORT}); docs/watching.md",
    )
    p.add_argument(  # hook (issue 9)
        "--retime",
        action="store_true",
        help="stretch the time of a path the envelope refuses only on timing, and say by how much",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument("--verbose", action="store_true", help="show the nodes' INFO logs")
    return p


def _print_graph_lines(metrics: dict[str, Any]) -> None:
    for node, fault in (metrics.get("faults") or {}).items():  # issue 12: latched failsafes
        print(f"fish-run: fault reported by {node}: {fault}", file=sys.stderr)
    rt = metrics.get("realtime")
    if rt:

        def ms(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.2f} ms"

        print(
            f"real time: state-to-fin-command latency p50 {ms(rt['latency_p50_ms'])}, "
            f"p99 {ms(rt['latency_p99_ms'])}, max {ms(rt['latency_max_ms'])}; "
            f"missed deadlines {rt['missed_deadlines']} of {rt['states']} states"
        )
    counts = metrics.get("topic_counts")
    if counts:
        print(
            f"recorded {sum(counts.values())} messages on "
            f"{sum(1 for c in counts.values() if c)} topics"
            + (
                f" ({metrics['expected_count']} per topic expected)"
                if metrics.get("expected_count") and not metrics.get("interrupted")
                else ""
            )
            + (
                f", and {metrics['tails_recorded']} measured tails on /fish/fin/state"
                if metrics.get("tails_recorded") is not None
                else ""
            )
        )


def _params_arg(path: Path | None) -> Path | None:
    """Issue 11 hook: a FishParams file option, or a shipped variant's name."""
    if path is None or path.is_file():
        return path
    return variant_path(str(path))


def _bridge_cmd(port: str | None) -> str | None:
    """Hook (issue 14): the plant command of ``--bridge PORT|emulator`` (None without it)."""
    if port is None:
        return None
    return shlex.join([sys.executable, "-m", "launch_scripts.bridge_run", "--port", port])


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fish-run``: run the scenario, record the bag, print the summary.

    Returns:
        The exit code (module docstring): 0 done, 1 a node failed or the bag misses messages,
        2 bad scenario or option, 128 + signal number when stopped by SIGINT / SIGTERM.
    """
    args = build_parser().parse_args(argv)
    try:
        if args.engine == "core" and (args.realtime or args.plant_cmd):
            raise FishConfigError(
                "--realtime and --plant-cmd need a graph engine (processes or inprocess), not core"
            )
        if args.bridge is not None and (not args.realtime or args.plant_cmd):  # issue 14 hook
            raise FishConfigError("--bridge needs --realtime and replaces --plant-cmd")
        if args.rt_priority is not None and not (args.realtime and 1 <= args.rt_priority <= 99):
            raise FishConfigError(
                f"--rt-priority {args.rt_priority} needs --realtime and a value within 1..99"
            )
        if args.stall_timeout is not None and not (
            math.isfinite(args.stall_timeout) and 0.5 <= args.stall_timeout <= 3600.0
        ):
            raise FishConfigError(
                f"--stall-timeout {args.stall_timeout:g} s must be within 0.5..3600 s"
            )
        if args.stall_timeout is not None and args.engine == "core":
            raise FishConfigError(
                "--stall-timeout applies to a graph engine (processes or inprocess), not core"
            )
        if args.domain_id is not None and not 0 <= args.domain_id <= 232:
            raise FishConfigError(f"--domain-id {args.domain_id} must be within 0..232")
        if args.plant_cmd is not None:  # issue 12: parses, names a program that exists
            check_plant_cmd(args.plant_cmd)
        scenario = load_scenario(args.scenario)
        scenario = scenario.with_overrides(
            duration=args.duration,
            seed=args.seed,
            controller=args.controller,
            trajectory_csv=str(args.trajectory) if args.trajectory else None,
            params_file=_params_arg(args.params),  # issue 11 hook
            plant_params_file=_params_arg(args.plant_params),  # issue 11 hook
        )
        if args.bridge is not None and "pose_filter" not in scenario.gains:  # issue 14 hook
            # the serial link carries the pose in whole millimetres (docs/serial_protocol.md):
            # without the filter the fin chatters at its slew limits (docs/design.md 6.2)
            gains = {**scenario.gains, "pose_filter": LINK_POSE_FILTER}
            scenario = scenario.with_overrides(gains=gains)
            print(
                f"fish-run: --bridge: gains.pose_filter = {LINK_POSE_FILTER:g} rad/s (the "
                f"link's 1 mm pose; docs/design.md 6.2)",
                file=sys.stderr,
            )
        if args.retime:  # hook (issue 9)
            scenario, factor = retime_scenario(scenario)
            if factor is not None:
                print(f"fish-run: --retime: the path flown {factor:g} x slower", file=sys.stderr)
        out = args.out or default_out_dir(scenario.name)
        check_out_dir(out)  # issue 12: nothing is created before every check passed
        precheck_scenario(scenario)  # issue 12: every block, step 0, all finite
        out.parent.mkdir(parents=True, exist_ok=True)
        print(
            f"fish-run: scenario '{scenario.name}', controller '{scenario.controller}', "
            f"engine {args.engine}{', real time' if args.realtime else ''}, "
            f"{scenario.duration:g} s -> {out}",
            file=sys.stderr,
        )
        view = None  # hook (issue 15): the live view, for every engine
        if args.foxglove is not None:
            view = LiveView(args.foxglove, reference=reference_xy(run_parameters(scenario)))
            print(f"fish-run: live view on {view.url} (docs/watching.md)", file=sys.stderr)
        tap = None if view is None else view.offer
        if args.engine == "core":
            metrics = run_core(scenario, out, progress=not args.quiet, tap=tap)
        else:
            if importlib.util.find_spec("rclpy") is None:
                raise FishConfigError(
                    f"--engine {args.engine} needs the ROS 2 wheels (rclpy is not installed): "
                    f"pip install -e '.[ros]', or run --engine core"
                )
            from launch_scripts.graph_runner import (  # optional ROS extra
                GraphOptions,
                GraphRunError,
                run_graph,
            )

            options = GraphOptions(
                engine=args.engine,
                realtime=args.realtime,
                plant_cmd=_bridge_cmd(args.bridge) or args.plant_cmd,  # hook (issue 14)
                domain_id=args.domain_id,
                progress=not args.quiet,
                verbose=args.verbose,
                rt_priority=args.rt_priority,
                tap=tap,
                stall_timeout=(
                    STALL_TIMEOUT_DEFAULT if args.stall_timeout is None else args.stall_timeout
                ),
            )
            try:
                metrics = run_graph(scenario, out, options)
            except GraphRunError as exc:
                if not exc.reported:  # a failing node is reported at once, before the cleanup
                    print(f"fish-run: error: {exc}", file=sys.stderr)
                print(f"bag (up to the failure): {out}", file=sys.stderr)
                return exc.exit_code
        if view is not None:  # hook (issue 15)
            stats = view.close()
            metrics["live_view"] = {"url": view.url, **vars(stats)}
            print(f"live view: {stats.sent} sent, {stats.dropped} dropped", file=sys.stderr)
    except (FishConfigError, InfeasibleTrajectoryError, NonFiniteError) as exc:
        print(f"fish-run: error: {exc}", file=sys.stderr)
        return 2
    except UnicodeDecodeError as exc:  # a file named by an option that is not text
        print(f"fish-run: error: an input file is not UTF-8 text: {exc}", file=sys.stderr)
        return 2
    print(format_summary(metrics))
    watch = metrics.get("model_watch") or {}  # issue 11 hook: the model watch's verdict
    if watch.get("fired_at_s") is not None:
        print(f"warning: {watch['message']}")
    _print_graph_lines(metrics)
    rtf = metrics.get("real_time_factor")
    if rtf:
        print(f"wall time {metrics['wall_time_s']:.2f} s ({rtf:.1f}x real time)")
    print(f"bag: {out}")
    # hook (issue 9): divergence watch / failed acquisition (core: the run stopped there;
    # graph engines: the guidance held the safe command, the bag's phase topic says when)
    watch = metrics.get("stopped") or metrics.get("guidance_end")
    if watch:
        print(f"fish-run: {watch['message']}", file=sys.stderr)
        return EXIT_DIVERGED if watch["phase"] == 2 else EXIT_ACQUISITION_FAILED
    stopped = metrics.get("interrupted")
    if stopped:
        print(
            f"fish-run: stopped by {stopped} at sim t = "
            f"{metrics.get('duration_s') or 0.0:.2f} s; the bag holds the run up to there",
            file=sys.stderr,
        )
        return 128 + int(getattr(signal, stopped, signal.SIGINT))
    return 0 if metrics.get("ok", True) else 1


if __name__ == "__main__":
    sys.exit(main())
