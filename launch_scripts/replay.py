"""`fish-replay`: play a bag back onto DDS, or re-run the controller side on a recording.

  fish-replay BAG [--rate R] [--loop] [--topics T ...] [--start S] [--foxglove [PORT]]
              [--no-clock] [--delay S] [--wait-for-subscribers]
  fish-replay BAG --rerun observer,guidance,controller [--params FILE] [--out NEW_BAG]
              [--tolerance TOL] [--domain-id N]

Playback publishes every recorded message (the CDR bytes as recorded, the contract's QoS) at
its recorded time, scaled by ``--rate``, and ``/clock`` with each new stamp, on the
environment's ROS_DOMAIN_ID, like ``ros2 bag play``: any node or tool can consume it.
``--foxglove`` serves the same messages to a Foxglove viewer (docs/watching.md).

Re-run starts fresh nodes of the current code (``--rerun``: any of observer, guidance,
controller, disturbance) in lockstep in one process on a private ROS_DOMAIN_ID, with the
bag's parameters file (``ros_params.yaml``) or ``--params FILE``. A driver node takes the
plant's place: it publishes the recorded state of step k and the recorded inputs no re-run
node writes, waits for every output of the re-run nodes stamped t_k, then goes on. The new
bag (default ``BAG_rerun``) holds the recorded topics and the re-run's outputs as
``/rerun/fish/...``, the parameters file used and ``rerun.json``; the command prints per
output topic the RMS and max difference to the recorded messages and the first divergence.

Exit codes: 0 done; 1 the re-run stalled (names the missing outputs); 2 bad bag, option or
parameter; 130 stopped by SIGINT.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from fish_controller.registry import REGISTRY
from fish_msgs_py import graph
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.topics import ALL_TOPICS, TAIL_STATE, TopicSpec
from fish_system.bag import BagRecorder
from fish_system.live_view import DEFAULT_PORT, LiveView, reference_xy
from fish_system.replay import (
    RERUN_PREFIX,
    BagMessage,
    RerunInputs,
    TopicDifference,
    compare_outputs,
    known_topic,
    playback_offsets,
    read_messages,
    rerun_records,
    summary,
    timing_errors,
)
from fish_system.ros_params import ALL_NODES, BAG_PARAMS_FILE, node_values, read_params_file

EXIT_STALLED = 1
EXIT_BAD_INPUT = 2
#: Nodes a re-run may start (the plant's place is the driver's).
RERUNNABLE = {
    n.name: n for n in (graph.DISTURBANCE, graph.OBSERVER, graph.GUIDANCE, graph.CONTROLLER)
}
#: Seconds without a new step before a re-run is declared stalled.
STALL_S = 15.0


def build_parser() -> argparse.ArgumentParser:
    """The ``fish-replay`` command line (synopsis in the module docstring)."""
    p = argparse.ArgumentParser(prog="fish-replay", description=__doc__.splitlines()[0])
    p.add_argument("bag", type=Path, help="bag directory (metadata.yaml + .mcap)")
    p.add_argument("--rate", type=float, default=1.0, help="playback speed (default 1.0)")
    p.add_argument("--loop", action="store_true", help="play the bag again and again")
    p.add_argument("--topics", nargs="+", default=None, help="play only these topics")
    p.add_argument("--start", type=float, default=0.0, help="start S s into the bag")
    p.add_argument(
        "--foxglove",
        nargs="?",
        type=int,
        const=DEFAULT_PORT,
        default=None,
        metavar="PORT",
        help=f"also serve the playback to Foxglove on ws://127.0.0.1:PORT "
        f"(default {DEFAULT_PORT})",
    )
    p.add_argument("--no-clock", action="store_true", help="do not publish /clock")
    p.add_argument(
        "--delay", type=float, default=0.5, help="wait S s for discovery before the first message"
    )
    p.add_argument(
        "--wait-for-subscribers",
        action="store_true",
        help="start only once every played topic has a subscriber (at most 30 s)",
    )
    p.add_argument(
        "--rerun",
        default=None,
        metavar="NODES",
        help=f"re-run these nodes on the recording (comma-separated: {', '.join(RERUNNABLE)})",
    )
    p.add_argument("--params", type=Path, default=None, help="parameters file of the re-run")
    p.add_argument("--out", type=Path, default=None, help="the re-run's new bag (must not exist)")
    p.add_argument(
        "--tolerance",
        type=float,
        default=1e-9,
        help="difference counted as a divergence (default 1e-9, in the topic's units)",
    )
    p.add_argument("--domain-id", type=int, default=None, help="ROS_DOMAIN_ID of the re-run")
    return p


def _init_ros(domain_id: int | None) -> tuple[Any, Any]:
    """A private rclpy context (and its EventsExecutor) on ``domain_id`` (None: the env's)."""
    import rclpy  # optional ROS extra
    from rclpy.signals import SignalHandlerOptions

    from fish_nodes.base import make_executor

    context = rclpy.Context()
    kwargs: dict[str, Any] = {} if domain_id is None else {"domain_id": domain_id}
    rclpy.init(
        args=["--ros-args", "--log-level", "warn"],
        context=context,
        signal_handler_options=SignalHandlerOptions.NO,
        **kwargs,
    )
    return context, make_executor(context)


class _Stop:
    """SIGINT / SIGTERM set a flag the loops poll."""

    def __init__(self) -> None:
        self.signum: int | None = None
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, _frame: Any) -> None:
        self.signum = signum


# --- playback ------------------------------------------------------------------------------------
def play(
    messages: list[BagMessage],
    node: Any,
    rate: float,
    *,
    loop: bool = False,
    clock: bool = True,
    view: LiveView | None = None,
    stop: _Stop | None = None,
) -> dict[str, Any]:
    """Publish ``messages`` at their recorded times / ``rate``; returns the timing figures.

    Each message is published when due (``time.sleep`` until then: no busy wait); ``/clock``
    goes out before the first message of each new stamp. The figures compare the publish
    times with the schedule (:func:`fish_system.replay.timing_errors`), first pass only.
    """
    due = playback_offsets(messages, rate)
    actual = np.empty(len(messages))
    published = 0
    passes = 0
    i = 0
    while True:
        t0 = time.perf_counter()
        last_ns = -1
        for i, m in enumerate(messages):
            if stop is not None and stop.signum is not None:
                break
            wait = t0 + due[i] - time.perf_counter()
            if wait > 0.0:
                time.sleep(wait)
            if clock and m.log_ns != last_ns:
                node.publish_clock(m.log_ns)
                last_ns = m.log_ns
            if node.publish(m.topic, m.data):
                published += 1
            if view is not None:
                view.offer(m.topic, m.log_ns, m.data)
            if passes == 0:
                actual[i] = time.perf_counter() - t0
        passes += 1
        if not loop or (stop is not None and stop.signum is not None):
            break
    n_first = len(messages) if passes > 1 or stop is None or stop.signum is None else i
    figures = timing_errors(due[:n_first], actual[:n_first]) if n_first else {}
    return {"published": published, "passes": passes, "publish_timing": figures}


def _playback(args: argparse.Namespace, stop: _Stop) -> int:
    messages = read_messages(args.bag, topics=args.topics, start_s=args.start)
    playback_offsets(messages[:1], args.rate)  # refuses a bad --rate before ROS starts
    types = {m.topic: m.msg_type for m in messages}
    view = _view(args) if args.foxglove is not None else None
    context, _executor = _init_ros(None)
    from fish_nodes.replay_node import PlaybackNode  # optional ROS extra

    node = PlaybackNode(types, clock=not args.no_clock, context=context)
    try:
        for line in node.skipped:
            print(f"fish-replay: warning: not played (no message class): {line}", file=sys.stderr)
        time.sleep(max(0.0, args.delay))
        if args.wait_for_subscribers:
            deadline = time.monotonic() + 30.0
            while min(node.subscriber_counts().values(), default=1) < 1:
                if time.monotonic() > deadline or stop.signum is not None:
                    break
                time.sleep(0.05)
        span = (messages[-1].log_ns - messages[0].log_ns) / 1e9 if messages else 0.0
        print(
            f"fish-replay: {len(messages)} messages on {len(node.topics)} topics, "
            f"{span:.2f} s of recording at {args.rate:g}x"
            f"{', looping' if args.loop else ''} (ROS_DOMAIN_ID "
            f"{os.environ.get('ROS_DOMAIN_ID', '0')})",
            file=sys.stderr,
        )
        result = play(
            messages,
            node,
            args.rate,
            loop=args.loop,
            clock=not args.no_clock,
            view=view,
            stop=stop,
        )
    finally:
        if view is not None:
            view.close()
        node.destroy_node()
        context.try_shutdown()
    timing = result["publish_timing"]
    if timing:
        print(
            f"published {result['published']} messages; timing error against the recording "
            f"p50 {timing['p50_ms']:.3f} ms, p99 {timing['p99_ms']:.3f} ms, "
            f"max {timing['max_ms']:.3f} ms"
        )
    return 128 + stop.signum if stop.signum is not None else 0


def _view(args: argparse.Namespace) -> LiveView:
    params = args.bag / BAG_PARAMS_FILE
    reference = None
    if params.exists():
        try:
            reference = reference_xy(read_params_file(params))
        except (FishConfigError, KeyError, ValueError):
            reference = None  # a bag of the real fish without a reference: no path
    view = LiveView(args.foxglove, reference=reference)
    print(f"fish-replay: live view on {view.url}", file=sys.stderr)
    return view


# --- re-run --------------------------------------------------------------------------------------
def _members(text: str) -> list[graph.NodeSpec]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in RERUNNABLE]
    if bad or not names:
        raise FishConfigError(
            f"--rerun {text!r}: {', '.join(bad) or 'no node'} is not a node that can be re-run; "
            f"choose from {', '.join(RERUNNABLE)}"
        )
    return [RERUNNABLE[n] for n in RERUNNABLE if n in names]  # graph order


def _node_class(spec: graph.NodeSpec) -> type:
    from fish_nodes.controller_node import ControllerNode  # optional ROS extra
    from fish_nodes.disturbance_node import DisturbanceNode
    from fish_nodes.guidance_node import GuidanceNode
    from fish_nodes.observer_node import ObserverNode

    classes: dict[str, type] = {
        graph.DISTURBANCE.name: DisturbanceNode,
        graph.OBSERVER.name: ObserverNode,
        graph.GUIDANCE.name: GuidanceNode,
        graph.CONTROLLER.name: ControllerNode,
    }
    return classes[spec.name]


def rerun(
    bag: Path,
    members: list[graph.NodeSpec],
    *,
    params: Path | None = None,
    out: Path | None = None,
    tolerance: float = 1e-9,
    domain_id: int | None = None,
    stop: _Stop | None = None,
) -> tuple[list[TopicDifference], Path, dict[str, Any]]:
    """Re-run ``members`` on the recording ``bag``; returns the differences, the new bag, info.

    Raises:
        FishConfigError: no parameters file, a bad bag, or ``out`` exists.
        RuntimeError: the re-run stalled (the message names the missing outputs).
    """
    params = params or bag / BAG_PARAMS_FILE
    if not params.exists():
        raise FishConfigError(
            f"no parameters file {params}: give the run's parameters with --params FILE"
        )
    out = out or bag.parent / f"{bag.name}_rerun"
    if out.exists():
        raise FishConfigError(f"output directory {out} exists already; choose another --out")
    sections = read_params_file(params)
    common = sections.get(ALL_NODES, {})
    law = str(common.get("controller", "dob_asmc"))
    if law not in REGISTRY:
        raise FishConfigError(f"{params}: controller {law!r} is not a known control law")
    pose_controller = REGISTRY[law].needs_pose
    rate = float(common.get("control_rate", 100.0))
    # what the nodes of the current code send (a block node's OUTPUTS), else the graph's table
    published = {s for m in members for s in getattr(_node_class(m), "OUTPUTS", m.publishes)}
    outputs = [s for s in ALL_TOPICS if s in published]
    reads = [
        s
        for s in ALL_TOPICS
        if any(graph.reads(m, s, pose_controller=pose_controller) for m in members)
    ]
    fed = [s for s in reads if s not in outputs]
    messages = read_messages(bag)
    # the measured tail (recorded, 10 Hz) reaches a re-run observer that reads it, at the
    # steps that recorded it (outside the graph's table: no start gate waits for it)
    obs = node_values(sections, "observer")
    tail_fed = (
        [TAIL_STATE]
        if graph.OBSERVER in members
        and bool(obs.get("observer_fin_phase", False))
        and bool(obs.get("observer_tail_sync", True))
        else []
    )
    inputs = RerunInputs(messages, fed, rate, sparse=tail_fed)

    from rclpy.parameter import Parameter  # optional ROS extra

    from fish_nodes.replay_node import RerunDriverNode
    from launch_scripts.graph_runner import params_file_args, pick_domain_id

    domain = pick_domain_id() if domain_id is None else domain_id
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    os.environ["ROS_DOMAIN_ID"] = str(domain)
    context, executor = _init_ros(domain)
    overrides = [Parameter("lockstep", value=True), Parameter("expect_recorder", value=False)]
    nodes: list[Any] = []
    t_wall = time.monotonic()
    try:
        for spec in members:
            node = _node_class(spec)(
                context=context, cli_args=params_file_args(params), parameter_overrides=overrides
            )
            nodes.append(node)
            executor.add_node(node)
        driver = RerunDriverNode(
            inputs,
            [*fed, *tail_fed],
            outputs,
            members,
            pose_controller=pose_controller,
            readers={s.name: 1 for s in tail_fed},
            context=context,
        )
        nodes.append(driver)
        executor.add_node(driver)
        last_k, last_change = -1, time.monotonic()
        while not driver.done:
            executor.spin_once(timeout_sec=0.05)
            if stop is not None and stop.signum is not None:
                raise KeyboardInterrupt
            if driver.k != last_k:
                last_k, last_change = driver.k, time.monotonic()
            elif time.monotonic() - last_change > STALL_S:
                what = driver.missing_outputs() if driver.started else driver.missing_subscribers()
                raise RuntimeError(
                    f"the re-run stalled at step {driver.k} "
                    f"(t = {driver.grid.t(driver.k):.3f} s); waiting for: {', '.join(what)}"
                )
        received = driver.received
    finally:
        for node in nodes:
            executor.remove_node(node)
            node.destroy_node()
        context.try_shutdown()
    wall = time.monotonic() - t_wall

    recorded: dict[str, list[bytes]] = {}
    for m in messages:
        recorded.setdefault(m.topic, []).append(m.data)
    diffs = [
        compare_outputs(
            spec, recorded.get(spec.name, []), received[spec.name], inputs.state_ns, tolerance
        )
        for spec in outputs
    ]
    _write_rerun_bag(out, messages, rerun_records(outputs, received, inputs.state_ns))
    shutil.copyfile(params, out / BAG_PARAMS_FILE)
    info = {
        "bag": str(bag),
        "params": str(params),
        "rerun": [m.name for m in members],
        "fed": [s.name for s in fed],
        "tails_fed": inputs.sparse_fed.get(TAIL_STATE.name, 0),
        "steps": inputs.n_steps,
        "restamped_inputs": inputs.restamped,
        "held_inputs": inputs.held,
        "tolerance": tolerance,
        "wall_time_s": wall,
        "differences": summary(diffs),
    }
    (out / "rerun.json").write_text(json.dumps(info, indent=2))
    return diffs, out, info


def _write_rerun_bag(
    out: Path, messages: list[BagMessage], rerun_msgs: list[tuple[TopicSpec, int, bytes]]
) -> None:
    """The recorded messages (contract topics) and the re-run's, in log-time order."""
    specs: list[TopicSpec] = []
    for m in messages:
        spec = known_topic(m.topic)
        if spec is not None and spec not in specs:
            specs.append(spec)
    renamed = []
    for spec, _, _ in rerun_msgs:
        if spec not in renamed:
            renamed.append(spec)
    rows = [(m.log_ns, 0, m.topic, m.data) for m in messages if known_topic(m.topic)]
    rows += [(ns, 1, spec.name, raw) for spec, ns, raw in rerun_msgs]
    rows.sort(key=lambda r: (r[0], r[1]))
    with BagRecorder(out, topics=[*specs, *renamed]) as bag:
        for ns, _, topic, raw in rows:
            bag.write_raw(topic, ns, raw)


def _rerun(args: argparse.Namespace, stop: _Stop) -> int:
    members = _members(args.rerun)
    if not (args.tolerance >= 0.0):
        raise FishConfigError(f"--tolerance {args.tolerance} must be >= 0")
    if args.start or args.loop or args.topics or args.foxglove is not None:
        raise FishConfigError("--start, --loop, --topics and --foxglove are playback options")
    try:
        diffs, out, info = rerun(
            args.bag,
            members,
            params=args.params,
            out=args.out,
            tolerance=args.tolerance,
            domain_id=args.domain_id,
            stop=stop,
        )
    except RuntimeError as exc:
        print(f"fish-replay: error: {exc}", file=sys.stderr)
        return EXIT_STALLED
    except KeyboardInterrupt:
        return 128 + (stop.signum or signal.SIGINT)
    print(
        f"re-ran {', '.join(info['rerun'])} on {info['steps']} recorded steps "
        f"({info['wall_time_s']:.2f} s; fed {', '.join(info['fed'])}"
        + (f" and {info['tails_fed']} measured tails" if info["tails_fed"] else "")
        + (f"; {info['restamped_inputs']} inputs restamped" if info["restamped_inputs"] else "")
        + ")"
    )
    print(f"difference to the recorded outputs (tolerance {args.tolerance:g}):")
    for d in diffs:
        print("  " + d.line())
    print(
        f"bag: {out} (the re-run's outputs as {RERUN_PREFIX}/fish/..., beside the recorded ones)"
    )
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``fish-replay`` (module docstring)."""
    args = build_parser().parse_args(argv)
    stop = _Stop()
    try:
        if args.rerun is not None:
            return _rerun(args, stop)
        return _playback(args, stop)
    except FishConfigError as exc:
        print(f"fish-replay: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
