"""`fish-run --engine processes|inprocess`: the ROS 2 node graph, recorded, with the metrics.

- ``processes`` (default): every node a child process (``python -m <module>``), the recorder
  in this process. ``inprocess``: every node and the recorder in this process, one
  EventsExecutor.
- Isolation: the run's DDS graph gets its own ROS_DOMAIN_ID (a free one in 1..101 unless
  ``--domain-id``) and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST.
- Start: every node holds its state subscriptions back until its other endpoints are matched;
  the plant publishes step 0 only once all of those are there (fish_nodes.base.FishNode),
  so the first step starts on a fully matched graph.
- End: when the recorder holds every message of the run (lockstep) or the last state plus a
  grace period (real time), every child is stopped (a complete lockstep run: all at once by
  SIGTERM, no acknowledgement wait; otherwise by SIGINT, the plant first, the others once
  the recorder is quiet), then SIGKILL after ``stop_timeout``.
- Failures: a child that exits before the end, a graph that does not start within
  ``start_timeout`` or stops making progress for ``stall_timeout`` raise
  :class:`GraphRunError` naming the node (exit code 1). SIGINT / SIGTERM of this process stop
  the run early (exit code 130 / 143); the bag is closed and complete up to that point.

Exit codes of ``fish-run`` (see ``launch_scripts.run``): 0 done; 1 a node failed (or the bag
misses messages); 2 bad scenario or option; 130 SIGINT; 143 SIGTERM.
"""

from __future__ import annotations

import json
import os
import random
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from fish_controller.registry import REGISTRY
from fish_msgs_py import graph
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.dds import dds_env
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.topics import ALL_TOPICS, ARM, CLOCK, END_OF_RUN, FIN, SAFETY_STOP
from fish_system.bag import read_bag
from fish_system.metrics import compute_metrics
from fish_system.ros_params import BAG_PARAMS_FILE, node_values, run_parameters, write_params_file
from fish_system.safety import LIMITS, stalled_node
from fish_system.scenario import Scenario

EXIT_NODE_FAILED = 1

EXIT_SIGNAL_BASE = 128

#: ROS_DOMAIN_IDs that map onto valid, unprivileged UDP ports on Linux (ROS 2 docs).
DOMAIN_RANGE = range(1, 102)


class GraphRunError(RuntimeError):
    """The graph could not run to its end; ``exit_code`` is what fish-run returns.

    ``reported``: the message was printed already (at once, before the cleanup).
    """

    def __init__(self, message: str, exit_code: int = EXIT_NODE_FAILED) -> None:
        super().__init__(message)
        self.exit_code = exit_code
        self.reported = False


@dataclass
class GraphOptions:
    """How to run the graph (the scenario itself is given apart)."""

    engine: str = "processes"  # "processes" or "inprocess"
    realtime: bool = False
    plant_cmd: str | None = None  # executable (with arguments) replacing fish-plant
    domain_id: int | None = None  # None: a free one in DOMAIN_RANGE
    progress: bool = True
    verbose: bool = False  # forward the nodes' INFO logs
    start_timeout: float = 60.0  # s until the first state
    stall_timeout: float = graph.LOCKSTEP_STALL_TIMEOUT  # s without any new message (lockstep)
    stop_timeout: float = 5.0  # s between SIGINT and SIGKILL
    realtime_grace: float = 0.3  # s after the last state (real time) before stopping
    realtime_stall: float = 1.0  # s without a new state stamp (real time): the plant is named
    #: s without a fin command (real time): the controller is named, the stop goes out
    realtime_command_timeout: float = LIMITS.controller_silence
    poll_period: float = 0.01  # s between checks of the children (docs/safety.md, rule O)
    rt_priority: int | None = None  # real time: SCHED_FIFO priority of every node process
    stream: Any = None  # progress and node output (default stderr)
    tap: Any = None  # hook (issue 15): the recorder's BagRecorder.tap (a LiveView's offer)


# --- DDS isolation -------------------------------------------------------------------------------
def domain_free(domain_id: int) -> bool:
    """True if no DDS participant of this host seems to use ``domain_id``.

    Fast DDS binds the unicast metatraffic ports 7410 + 250 d + 2 i (participant i); a
    port that cannot be bound means the domain is in use. Participants 0-7 are checked: a
    process that holds several contexts (the in-process tests) or a graph whose first
    participants have gone may use higher indices.
    """
    base = 7400 + 250 * domain_id
    for port in (base, *(base + 10 + 2 * i for i in range(8))):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("", port))
            except OSError:
                return False
    return True


def pick_domain_id(rng: random.Random | None = None) -> int:
    """A random free ROS_DOMAIN_ID in :data:`DOMAIN_RANGE` (GraphRunError if none)."""
    ids = list(DOMAIN_RANGE)
    (rng or random.Random()).shuffle(ids)
    for d in ids:
        if domain_free(d):
            return d
    raise GraphRunError(f"no free ROS_DOMAIN_ID in {DOMAIN_RANGE.start}..{DOMAIN_RANGE.stop - 1}")


def graph_env(domain_id: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """Environment of the run's processes: own domain, discovery limited to this host.

    Also the graph's Fast DDS profile (:mod:`fish_msgs_py.dds`) unless the user names one.
    """
    env = dict(os.environ if base is None else base)
    dds_env(env)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    env["RCUTILS_COLORIZED_OUTPUT"] = "0"
    return env


# --- node parameters -----------------------------------------------------------------------------
def params_file_args(path: Path) -> list[str]:
    """``--ros-args --params-file PATH``: how every node of the run gets its parameters."""
    return ["--ros-args", "--params-file", str(path)]


def plant_env(values: dict[str, Any], params_file: Path) -> dict[str, str]:
    """The plant's parameters as FISH_* environment variables.

    For a plant that parses no ROS arguments (e.g. a serial bridge's launcher): arrays
    comma-separated, nested names joined with ``_``; ``FISH_PARAMS_FILE`` names the whole file.
    """

    def text(v: Any) -> str:
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, (list, tuple)):
            return ",".join(text(x) for x in v)
        return str(v)

    env = {f"FISH_{k.upper().replace('.', '_')}": text(v) for k, v in values.items()}
    env["FISH_PARAMS_FILE"] = str(params_file)
    return env


# --- children ------------------------------------------------------------------------------------
def _load_prctl() -> Any:
    try:
        import ctypes

        return ctypes.CDLL(None, use_errno=True).prctl  # resolved here, not after fork
    except (OSError, AttributeError):
        return None


_PRCTL = _load_prctl()
_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # runs in the child between fork and exec: no imports here
    if _PRCTL is not None:
        _PRCTL(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class Child:
    """One node process with its merged stdout/stderr forwarded line by line."""

    name: str
    argv: list[str]
    proc: subprocess.Popen[bytes]
    tail: deque[str] = field(default_factory=lambda: deque(maxlen=30))
    _partial: bytes = b""

    @property
    def pid(self) -> int:
        """Process id of the node."""
        return self.proc.pid

    def pump(self, stream: Any, forward: bool = True) -> None:
        """Forward whatever output is available (non-blocking)."""
        fd = self.proc.stdout.fileno() if self.proc.stdout else None
        if fd is None:
            return
        while True:
            try:
                data = os.read(fd, 65536)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not data:
                if self._partial:
                    self._line(self._partial, stream, forward)
                    self._partial = b""
                return
            lines = (self._partial + data).split(b"\n")
            self._partial = lines.pop()
            for line in lines:
                self._line(line, stream, forward)

    def _line(self, raw: bytes, stream: Any, forward: bool) -> None:
        text = raw.decode(errors="replace").rstrip()
        self.tail.append(text)
        if forward and text:
            print(f"[{self.name}] {text}", file=stream, flush=True)


def process_state(pid: int) -> str | None:
    """The one-letter state of process ``pid`` from ``/proc/PID/stat`` (None if unknown).

    "T" is a process stopped by a signal (SIGSTOP, Ctrl-Z), "t" one stopped by a debugger;
    the field follows the command name's closing parenthesis (the name may hold spaces).
    """
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            text = f.read()
    except OSError:
        return None
    rest = text[text.rfind(")") + 1 :].split()
    return rest[0] if rest else None


#: process_state values of a stopped process (by a signal: T; by a debugger: t)
STOPPED_STATES = ("T", "t")


def spawn(name: str, argv: list[str], env: dict[str, str]) -> Child:
    """Start a node process in its own session, output piped (non-blocking).

    Its own session: the terminal's Ctrl-C reaches only fish-run, which stops the nodes in
    order. The child gets SIGTERM if fish-run dies (PR_SET_PDEATHSIG).
    """
    proc = subprocess.Popen(
        argv,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env=env,
        start_new_session=True,
        preexec_fn=_die_with_parent,
    )
    assert proc.stdout is not None
    os.set_blocking(proc.stdout.fileno(), False)
    return Child(name=name, argv=argv, proc=proc)


# --- the run -------------------------------------------------------------------------------------
class _Run:
    """One graph run: start, supervise, stop. Use :func:`run_graph`."""

    def __init__(self, scenario: Scenario, out: Path, options: GraphOptions) -> None:
        self.out = out
        self.opt = options
        self.stream = options.stream or sys.stderr
        self.scenario = scenario
        self.lockstep = not options.realtime
        self.rate = float(self.scenario.control_rate)
        self.n_steps = int(round(self.scenario.duration * self.rate))
        self.children: list[Child] = []
        self.nodes: list[Any] = []
        self.recorder: Any = None
        self.context: Any = None
        self.executor: Any = None
        self.stop_request: Any = None
        self.stopping = False
        self.t_launch = time.monotonic()
        self.t_done: float | None = None
        self._next_progress = 0.1
        self._last_total = -1
        self._last_change = time.monotonic()
        self._realtime_end: float | None = None
        #: a plant command that ended its own run: when its last state arrived (monotonic)
        self.plant_ended_at: float | None = None
        self._may_exit: set[str] = set()  # children stopped on purpose before the end
        self._neutral_sent = False
        self._last_state_seen: tuple[int | None, float] = (None, time.monotonic())
        self._next_guard = 0.0
        self._fin_index = ALL_TOPICS.index(FIN)
        self._state_index = ALL_TOPICS.index(graph.PLANT.publishes[0])
        self._last_fin: tuple[int, float] = (0, time.monotonic())
        self._params_dir: Path | None = None  # temporary directory of the parameters file

    # --- start ------------------------------------------------------------------------------
    def start(self) -> None:
        """Spawn the node processes, then create the recorder in a private Context.

        The children start before this process starts any DDS thread; with the inprocess
        engine the nodes are created in that Context too.
        """
        import rclpy
        from rclpy.signals import SignalHandlerOptions

        from fish_nodes.base import ShutdownRequest, make_executor

        self.domain_id = self.opt.domain_id if self.opt.domain_id is not None else pick_domain_id()
        env = graph_env(self.domain_id)
        sections = run_parameters(self.scenario, lockstep=self.lockstep, expect_recorder=True)
        self._params_dir = Path(tempfile.mkdtemp(prefix="fish-run-"))
        self.params_file = write_params_file(self._params_dir / BAG_PARAMS_FILE, sections)
        pf_args = params_file_args(self.params_file)
        members = self._members()
        self.stop_request = ShutdownRequest()
        self.stop_request.install()
        child_args = [] if self.opt.verbose else ["--log-level", "warn"]
        if self.opt.rt_priority is not None and not self.lockstep:
            self._set_rt_priority(self.opt.rt_priority)  # inherited by the children
        for spec in members:
            if spec is graph.PLANT and self.opt.plant_cmd:
                argv = [*shlex.split(self.opt.plant_cmd), *pf_args]
                plant_values = node_values(sections, graph.PLANT.name)
                extra = plant_env(plant_values, self.params_file)
                self.children.append(spawn("plant", argv, {**env, **extra}))
            elif self.opt.engine == "processes":
                argv = [sys.executable, "-m", spec.module, *pf_args, *child_args]
                self.children.append(spawn(spec.name, argv, env))
        mode = "lockstep" if self.lockstep else "real time"
        pids = ", ".join(f"{c.name} pid {c.pid}" for c in self.children) or "none"
        self._say(
            f"fish-run: {self.opt.engine} engine, {mode}, ROS_DOMAIN_ID={self.domain_id}; "
            f"node processes: {pids}"
        )
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        os.environ["ROS_DOMAIN_ID"] = str(self.domain_id)
        dds_env(os.environ)  # the recorder's participant too (read when the first one starts)
        self.context = rclpy.Context()
        init_args = None if self.opt.verbose else ["--ros-args", "--log-level", "warn"]
        rclpy.init(
            args=init_args,
            context=self.context,
            domain_id=self.domain_id,
            signal_handler_options=SignalHandlerOptions.NO,
        )
        self.executor = make_executor(self.context)
        from fish_nodes.recorder_node import RecorderNode

        self.recorder = self._make_node(RecorderNode, {"out": str(self.out)})
        self._make_safety_endpoints()
        self.recorder.bag.tap = self.opt.tap  # hook (issue 15): the live view
        shutil.copyfile(self.params_file, self.out / BAG_PARAMS_FILE)  # the bag keeps it
        if self.opt.engine == "inprocess":
            for spec in members:
                if spec is graph.PLANT and self.opt.plant_cmd:
                    continue
                self.nodes.append(self._make_node(_node_class(spec)))
        from fish_nodes.base import freeze_heap

        freeze_heap()

    # --- safety (docs/safety.md, rule O) ----------------------------------------------------
    def _make_safety_endpoints(self) -> None:
        """The stop topic and a fin-command writer, matched before the run needs them."""
        from fish_nodes.msgs import MSG_TYPES, qos_profile, topic_qos_profile

        rec = self.recorder
        self._stop_pub = rec.create_publisher(
            MSG_TYPES[SAFETY_STOP.msg_type], SAFETY_STOP.name, qos_profile(SAFETY_STOP.qos)
        )
        self._stop_msg = MSG_TYPES[SAFETY_STOP.msg_type]
        self._fin_pub = rec.create_publisher(
            MSG_TYPES[FIN.msg_type], FIN.name, qos_profile(FIN.qos, FIN.qos.writer_depth)
        )
        self._fin_codec = PlanarCodec(FIN)
        self._arm_pub = rec.create_publisher(
            MSG_TYPES[ARM.msg_type], ARM.name, topic_qos_profile(ARM, ARM.qos.writer_depth)
        )
        self._arm_msg = MSG_TYPES[ARM.msg_type]
        self.armed_at: float | None = None
        self.time_origin_ns: int | None = 0 if self.lockstep else None

    def _arm_if_ready(self, now: float) -> None:
        """Real time: arm the graph once every state reader listens and a state has come.

        The time origin is the stamp of the latest state (the plant's own time base: any
        clock), for fish-plant its first state (its step 0); nodes step from it on and the
        recorder writes relative to it. The plant needs no handshake: states before the arm
        are simply not part of the run.
        """
        rec = self.recorder
        if self.lockstep or self.armed_at is not None or rec.latest_state_ns is None:
            return
        needs_pose = REGISTRY[self.scenario.controller].needs_pose
        # fish-plant's own start gate waited for every state reader; a bridge waits for none
        for spec in graph.STATE_TOPICS if self.opt.plant_cmd else ():
            want = graph.readers(
                spec, recorder=True, disturbance=not self.opt.plant_cmd, pose_controller=needs_pose
            )
            if rec.count_subscribers(spec.name) < want:
                return
        # fish-plant's start gate makes its first state step 0 of the run (it publishes
        # n_steps states from there): that state is the origin, not whichever state is the
        # latest when this 10 ms poll comes (a poll after the second state made a run of
        # n_steps - 1 states); a bridge's stream has no step 0: its latest state is the origin
        first = rec.first_seen_state_ns
        origin = int(rec.latest_state_ns if self.opt.plant_cmd or first is None else first)
        msg = self._arm_msg()
        msg.clock.sec, msg.clock.nanosec = divmod(origin, 1_000_000_000)
        self._arm_pub.publish(msg)
        self.armed_at = now
        self.time_origin_ns = origin

    def send_neutral(self, reason: str, *, fin: bool = True) -> None:
        """Real time: the stop to every node and a neutral fin command to the plant (once).

        The controller and the plant latch their neutral command on the stop; the fin command
        (f = 0, bias 0, stamped with the last state) reaches a bridge that only follows the
        contract's fin topic. Lockstep: nothing (the simulated fin does not move without steps).
        """
        if self.lockstep or self._neutral_sent or self.recorder is None:
            return
        self._neutral_sent = True
        try:
            self._stop_pub.publish(self._stop_msg(data=reason))
            if fin:  # stamped with the last state, in the plant's time base
                ns = (self.recorder.last_state_ns or 0) + (self.time_origin_ns or 0)
                self._fin_pub.publish(
                    self._fin_codec.pack(ns, LIMITS.neutral_freq, LIMITS.neutral_bias, 0.0)
                )
        except Exception as exc:  # noqa: BLE001 - stopping anyway; say so
            self._say(f"fish-run: warning: the neutral command could not be sent: {exc}")
        else:
            self.neutral_sent_at = time.monotonic()

    def _await_plant_neutral(self, timeout: float = 0.2) -> None:
        """Spin until the plant confirms its neutral (/diagnostics ERROR) or ``timeout``.

        The cleanup stops the plant with SIGINT next: without this wait the signal can end
        its loop before it has handled the stop (then only the bridge's own SIGINT rule or
        its cmd_timeout would make it neutral).
        """
        plant = f"/{graph.NAMESPACE}/{graph.PLANT.name}"
        end = time.monotonic() + timeout
        while plant not in self.recorder.errors_from and time.monotonic() < end:
            try:
                self.executor.spin_once(timeout_sec=0.005)
            except Exception:  # noqa: BLE001 - stopping anyway
                return

    def fail(self, exc: GraphRunError) -> GraphRunError:
        """Neutral command first, the message at once, then the caller cleans up."""
        self.send_neutral(str(exc))
        self._say(f"fish-run: error: {exc}")
        exc.reported = True
        if not self.lockstep:
            self._await_plant_neutral()
        return exc

    def _guard_domain(self) -> None:
        """Refuse a foreign writer on the run's topics (another graph on the same domain)."""
        foreign = []
        for spec in (*ALL_TOPICS, CLOCK):
            try:
                infos = self.recorder.get_publishers_info_by_topic(spec.name)
            except Exception:  # noqa: BLE001 - the graph API is informative here
                return
            allowed = graph.expected_writers(spec)
            plant_topic = spec in graph.PLANT.publishes and bool(self.opt.plant_cmd)
            seen: dict[str, int] = {}
            for info in infos:
                if "_UNKNOWN_" in info.node_name:  # discovery not complete yet: next check
                    continue
                node = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                seen[node] = seen.get(node, 0) + 1
            for node, n in seen.items():
                ours = node in {f"/{graph.NAMESPACE}/{a}" for a in allowed} or plant_topic
                if not ours or n > 1 or (plant_topic and len(seen) > 1):
                    foreign.append(f"{spec.name} by {node}" + (f" ({n} writers)" if n > 1 else ""))
        if foreign:
            raise GraphRunError(
                f"another graph or a foreign node publishes on this run's topics on "
                f"ROS_DOMAIN_ID={self.domain_id}: {'; '.join(sorted(set(foreign)))}; stop it or "
                f"choose another --domain-id (default: a free one)",
                exit_code=2,
            )

    def _set_rt_priority(self, priority: int) -> None:
        """SCHED_FIFO for this process and the node processes it starts (needs CAP_SYS_NICE).

        The nodes sleep in their executors between steps, so they cannot starve the host.
        """
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
        except (OSError, AttributeError, ValueError) as exc:
            self._say(
                f"fish-run: warning: --rt-priority {priority} not applied ({exc}); "
                f"running with normal scheduling"
            )
        else:
            self._say(f"fish-run: real-time scheduling SCHED_FIFO priority {priority}")

    def _members(self) -> list[Any]:
        with_disturbance = not self.opt.plant_cmd  # the real fish has real disturbances
        return list(graph.members(recorder=False, disturbance=with_disturbance))

    def _make_node(self, cls: type, overrides: dict[str, Any] | None = None) -> Any:
        from rclpy.parameter import Parameter  # optional ROS extra

        node = cls(
            context=self.context,
            cli_args=params_file_args(self.params_file),
            parameter_overrides=[Parameter(k, value=v) for k, v in (overrides or {}).items()],
        )
        self.executor.add_node(node)
        return node

    # --- supervise --------------------------------------------------------------------------
    def supervise(self) -> str:
        """Spin until the end; returns "done" or the signal name that stopped the run."""
        from fish_nodes.base import spin_slice

        rec = self.recorder
        executor = self.executor
        last_poll = 0.0
        period = self.opt.poll_period
        # lockstep with the nodes in their own processes: only the recorder spins here, and its
        # queue empties between steps, so a slice ends on time (not so with the whole graph in
        # this executor, the inprocess engine); real time: one event per call (rule O's timing)
        slices = self.lockstep and self.opt.engine == "processes"
        while True:
            try:
                if slices:
                    # one slice of `period` in the executor's own loop, not one event per call
                    # (fish_nodes.base.spin_until); the recorder ends it when the run is
                    # complete, the signal handler when a signal comes
                    spin_slice(executor, period, self.stop_request, rec)
                else:
                    executor.spin_once(timeout_sec=period)
            except Exception as exc:  # a node callback of the inprocess engine failed
                raise self.fail(GraphRunError(f"a node callback failed: {exc!r}")) from exc
            if rec.complete and self.lockstep:
                self.t_done = time.monotonic()
                return "done"
            now = time.monotonic()
            if self.stop_request.requested:
                name = signal.Signals(self.stop_request.signum).name
                self.send_neutral(f"fish-run stopped by {name}")
                if not self.lockstep:
                    self._await_plant_neutral()
                return name
            if now - last_poll >= period:
                last_poll = now
                try:
                    if self._poll(now):
                        return "done"
                except GraphRunError as exc:
                    raise self.fail(exc) from None

    def _poll(self, now: float) -> bool:
        rec = self.recorder
        self._arm_if_ready(now)
        if now >= self._next_guard:  # the domain guard: before step 0, then once a second
            self._next_guard = now + (0.1 if rec.first_state_ns is None else 1.0)
            self._guard_domain()
        for c in self.children:
            rc = c.proc.poll()
            if rc is None:
                c.pump(self.stream)
                continue
            if rc is not None and c.name not in self._may_exit:
                c.pump(self.stream)
                tail = "\n".join(f"    {line}" for line in list(c.tail)[-8:] if line)
                how = (
                    f"was killed by {signal.Signals(-rc).name}"
                    if rc < 0
                    else f"exited with code {rc}"
                )
                raise GraphRunError(
                    f"node '{c.name}' (pid {c.pid}, {shlex.join(c.argv[:3])}) {how} at sim "
                    f"t = {rec.sim_time:.2f} s, before the end of the run"
                    + (f"; its last output:\n{tail}" if tail else "")
                )
        total = sum(rec.counts)
        if total != self._last_total:
            self._last_total = total
            self._last_change = now
        if rec.first_state_ns is None:
            if now - self.t_launch > self.opt.start_timeout:
                missing = rec.missing_publishers()
                what = "; ".join(missing) if missing else "the plant's first state"
                raise GraphRunError(
                    f"the graph did not start within {self.opt.start_timeout:g} s; "
                    f"no publisher yet for: {what}"
                )
            return False
        # issue 11: a plant command that is a simulator with its own run length (fish-plant
        # itself) publishes n_steps states from its own start, before the arm too, then stops:
        # its stream has lasted the run and ended, which is the end of the run, not a fault
        if (
            self.opt.plant_cmd
            and not self.lockstep
            and self._realtime_end is None
            and rec.first_seen_state_ns is not None
            and rec.last_state_ns is not None
            and rec.last_state_ns == self._last_state_seen[0]
            and now - self._last_state_seen[1] >= self.opt.realtime_grace
            and (rec.last_state_ns + (self.time_origin_ns or 0) - rec.first_seen_state_ns) / 1e9
            >= (self.n_steps - 1.5) / self.rate
        ):
            self._realtime_end = now - self.opt.realtime_grace
            self.plant_ended_at = rec.last_seen[self._state_index]
            self.send_neutral(END_OF_RUN, fin=False)
            plant = next((c for c in self.children if c.name == graph.PLANT.name), None)
            if plant is not None and plant.proc.poll() is None:
                self._may_exit.add(plant.name)
                plant.proc.send_signal(signal.SIGINT)
        fins = rec.counts[self._fin_index]
        if fins != self._last_fin[0]:
            self._last_fin = (fins, now)
        elif (
            not self.lockstep
            and fins > 0
            and self._realtime_end is None
            and now - self._last_fin[1] > self.opt.realtime_command_timeout
        ):
            raise self._silent_controller(now)
        seen_ns, seen_at = self._last_state_seen
        if rec.last_state_ns != seen_ns:
            self._last_state_seen = (rec.last_state_ns, now)
        elif not self.lockstep and now - seen_at > self.opt.realtime_stall:
            plant = next((c for c in self.children if c.name == graph.PLANT.name), None)
            who = f"the plant (pid {plant.pid})" if plant else "the plant node"
            raise GraphRunError(
                f"{who} published no new state for {now - seen_at:.1f} s (last state stamped "
                f"{(rec.last_state_ns or 0) / 1e9:.3f} s): it is alive but silent, or its "
                f"stamps stopped advancing"
            )
        if now - self._last_change > self.opt.stall_timeout:
            behind = {n: c for n, c in rec.topic_counts().items() if c < rec.state_count}
            listed = ", ".join(f"{n} ({c})" for n, c in behind.items()) or "none"
            raise GraphRunError(
                f"no message for {self.opt.stall_timeout:g} s at sim t = {rec.sim_time:.2f} s; "
                f"topics behind the state: {listed}; " + self._stalled_in_lockstep(set(behind))
            )
        self._progress(rec.sim_time)
        if not self.lockstep:
            span = (rec.last_state_ns - rec.first_state_ns) / 1e9
            # fish-plant stops after n_steps of its own clock, which the arm's origin is into
            late = (self.time_origin_ns or 0) / 1e9 if not self.opt.plant_cmd else 0.0
            if self._realtime_end is None and span >= (self.n_steps - 1.5) / self.rate - late:
                self._realtime_end = now
                self.send_neutral(END_OF_RUN, fin=False)  # the nodes latch quietly
                for c in self.children:  # a foreign plant runs on: stop it first
                    if c.name == graph.PLANT.name and c.proc.poll() is None:
                        self._may_exit.add(c.name)
                        c.proc.send_signal(signal.SIGINT)
            if (
                self._realtime_end is not None
                and now - self._realtime_end >= self.opt.realtime_grace
            ):
                self.t_done = self._realtime_end
                return True
        return False

    def _stalled_in_lockstep(self, behind: set[str]) -> str:
        """Who stalled a lockstep graph: a stopped node, else the most upstream one that lags.

        A node process that is stopped (state T or t: SIGSTOP, Ctrl-Z, a debugger) is named
        first, in the step order: a node stopped between its sends may have reached the
        recorder but not the next node, and then its own outputs do not lag. Otherwise, in the
        step order (plant -> disturbance, observer -> guidance -> controller) a node
        downstream of a stalled one lags with it, one upstream of it does not; with no topic
        behind the state, the plant published no next state.
        """
        order = {n.name: i for i, n in enumerate(graph.NODES)}
        states = {c.name: process_state(c.pid) for c in self.children}
        stopped = sorted(
            (c for c in self.children if states[c.name] in STOPPED_STATES),
            key=lambda c: order.get(c.name, len(order)),
        )
        if stopped:
            c = stopped[0]
            return (
                f"the {c.name} (pid {c.pid}) is stopped (process state {states[c.name]}: "
                f"SIGSTOP, Ctrl-Z or a debugger): it stalled the step"
            )
        stalled = next(
            (n for n in graph.NODES if any(t.name in behind for t in n.publishes)), graph.PLANT
        )
        child = next((c for c in self.children if c.name == stalled.name), None)
        who = f"the {stalled.name}" + (f" (pid {child.pid})" if child else "")
        if stalled is graph.PLANT and not behind:
            return f"{who} published no next state: it stalled"
        return f"{who} is the first node of the step whose outputs lag: it stalled"

    def _silent_controller(self, now: float) -> GraphRunError:
        """The fin command is silent: name the node that stalled (the controller or upstream).

        A controller starved by a silent input (the guidance or the observer stopped) is not
        the culprit: ``fish_system.safety.stalled_node`` walks up the silent inputs.
        """
        rec = self.recorder
        silence = now - self._last_fin[1]
        seen = {spec.name: t for spec, t in zip(ALL_TOPICS, rec.last_seen, strict=True)}
        node, via = stalled_node(
            graph.CONTROLLER,
            seen,
            now,
            self.opt.realtime_command_timeout / 2.0,
            self._members(),
            pose_controller=REGISTRY[self.scenario.controller].needs_pose,
        )
        child = next((c for c in self.children if c.name == node.name), None)
        who = f"the {node.name} (pid {child.pid})" if child else f"the {node.name} node"
        if via is None:
            return GraphRunError(
                f"{who} published no fin command for {silence:.2f} s at sim "
                f"t = {rec.sim_time:.2f} s: it is alive but not answering (stopped, hung or "
                f"starved)"
            )
        return GraphRunError(
            f"{who} published nothing on {via.name} for {now - seen[via.name]:.2f} s at sim "
            f"t = {rec.sim_time:.2f} s: it is alive but not answering (stopped, hung or "
            f"starved); the controller waits for it (no fin command for {silence:.2f} s)"
        )

    def _progress(self, sim_t: float) -> None:
        if not self.opt.progress:
            return
        duration = self.scenario.duration
        while (
            sim_t + 1.0 / self.rate >= self._next_progress * duration - 1e-9
            and self._next_progress <= 1.0 + 1e-9
        ):
            self._say(f"  sim t = {self._next_progress * duration:6.2f} s / {duration:g} s")
            self._next_progress += 0.1

    # --- stop -------------------------------------------------------------------------------
    def stop(self) -> list[str]:
        """Stop the children, recording meanwhile; SIGKILL what does not stop.

        A complete lockstep run: every child at once (the recorder holds every message).
        Otherwise in two stages: first the plant (no new state), then, once the recorder has
        been quiet for a moment (the answers to the last state are in), every other node.
        Returns warnings (children that had to be killed or exited non-zero after SIGINT).
        """
        self.stopping = True
        notes: list[str] = []
        plant = [c for c in self.children if c.name == graph.PLANT.name]
        others = [c for c in self.children if c.name != graph.PLANT.name]
        deadline = time.monotonic() + self.opt.stop_timeout
        # a stopped node (SIGSTOP, Ctrl-Z) takes no signal until it runs again: resumed
        # before the stop, it catches up with its queue and then ends as the others do (a
        # bridge disarms the fish) instead of being killed after stop_timeout
        for c in self.children:
            if c.proc.poll() is None and process_state(c.pid) in STOPPED_STATES:
                try:
                    c.proc.send_signal(signal.SIGCONT)
                except ProcessLookupError:
                    pass
        for node in self.nodes:  # inprocess: the plant node publishes no further state
            if hasattr(node, "halt"):
                node.halt()
        # issue 13: a complete lockstep run has every answer recorded already, so every node
        # is stopped at once and nothing is drained (one stage instead of two), by SIGTERM:
        # a node ends at once on it, without waiting up to 2 s for the acknowledgements of
        # readers that are stopping too (fish_nodes.base.run_node_main); a foreign plant
        # command still gets SIGINT
        complete = self.lockstep and self.recorder is not None and self.recorder.complete
        for stage in [self.children] if complete else [plant, others]:
            for c in stage:
                foreign = c.name == graph.PLANT.name and bool(self.opt.plant_cmd)
                sig = signal.SIGTERM if complete and not foreign else signal.SIGINT
                if c.proc.poll() is None:
                    try:
                        c.proc.send_signal(sig)
                    except ProcessLookupError:
                        pass
            while time.monotonic() < deadline and any(c.proc.poll() is None for c in stage):
                self._spin_briefly()
            if not complete:
                self._drain(until=min(deadline, time.monotonic() + 3.0))
        for c in self.children:
            if c.proc.poll() is None:
                c.proc.kill()
                c.proc.wait()
                notes.append(
                    f"node '{c.name}' (pid {c.pid}) did not stop within "
                    f"{self.opt.stop_timeout:g} s of SIGINT: killed"
                )
            elif (
                c.proc.returncode not in (0, -signal.SIGINT, -signal.SIGTERM if complete else 0)
                and c.name not in self._may_exit
            ):
                notes.append(
                    f"node '{c.name}' (pid {c.pid}) exited with code "
                    f"{c.proc.returncode} when stopped"
                )
            c.pump(self.stream, forward=self.opt.verbose)
            if c.proc.stdout:
                c.proc.stdout.close()
        return notes

    def _spin_briefly(self, timeout: float = 0.02) -> None:
        if self.executor is not None:
            try:
                self.executor.spin_once(timeout_sec=timeout)
            except Exception:  # noqa: BLE001 - stopping anyway
                time.sleep(timeout)
        else:
            time.sleep(timeout)
        for c in self.children:
            c.pump(self.stream, forward=self.opt.verbose)

    def _drain(self, until: float, quiet: float = 0.5) -> None:
        """Spin until the recorder got nothing new for ``quiet`` seconds (or until ``until``).

        Once every topic has reached the state's count (the last step is complete), a fifth of
        ``quiet`` is enough.
        """
        if self.recorder is None:
            return
        rec = self.recorder
        last, since = sum(rec.counts), time.monotonic()
        while time.monotonic() < until:
            self._spin_briefly()
            total = sum(rec.counts)
            if total != last:
                last, since = total, time.monotonic()
            n = rec.state_count
            complete = all(n - 1 <= c <= n for c in rec.counts)
            if time.monotonic() - since >= (0.2 * quiet if complete else quiet):
                break

    def close(self) -> None:
        """Close the bag, destroy the nodes, shut the context down (idempotent)."""
        if self.recorder is not None:
            self.recorder.close()
        for node in [*self.nodes, self.recorder]:
            if node is not None:
                try:
                    self.executor.remove_node(node)
                except Exception:  # noqa: BLE001
                    pass
                node.destroy_node()
        self.nodes = []
        self.recorder = None
        if self._params_dir is not None:
            shutil.rmtree(self._params_dir, ignore_errors=True)
            self._params_dir = None
        if self.executor is not None:
            try:
                self.executor.shutdown(timeout_sec=1.0)
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self.executor = None
        if self.context is not None:
            self.context.try_shutdown()
            self.context.destroy()  # the DDS participant now, not when Python collects it
            self.context = None
        signal.signal(signal.SIGINT, signal.default_int_handler)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)

    def _say(self, text: str) -> None:
        print(text, file=self.stream, flush=True)


#: /diagnostics names of the graph's own nodes (whose latched faults fail a run).
_GRAPH_NODE_NAMES = {f"/{graph.NAMESPACE}/{n.name}" for n in graph.NODES}


def _node_class(spec: graph.NodeSpec) -> type:
    if spec is graph.PLANT:
        from fish_nodes.plant_node import PlantNode

        return PlantNode
    if spec is graph.DISTURBANCE:
        from fish_nodes.disturbance_node import DisturbanceNode

        return DisturbanceNode
    if spec is graph.OBSERVER:
        from fish_nodes.observer_node import ObserverNode

        return ObserverNode
    if spec is graph.GUIDANCE:
        from fish_nodes.guidance_node import GuidanceNode

        return GuidanceNode
    if spec is graph.CONTROLLER:
        from fish_nodes.controller_node import ControllerNode

        return ControllerNode
    raise ValueError(f"no node class for {spec.name}")


def run_graph(
    scenario: Scenario, out: Path, options: GraphOptions | None = None
) -> dict[str, Any]:
    """Run the graph of ``scenario`` into bag ``out``; return the metrics.

    Returns:
        The core runner's metrics plus ``engine``, ``wall_time_s``, ``real_time_factor``,
        ``startup_s``, ``topic_counts``, ``complete``, ``interrupted`` and, in real time,
        ``realtime``.

    Raises:
        GraphRunError: a node failed, the graph did not start or stalled (bag closed first).
        FishConfigError: bad scenario or parameter (before anything starts).
    """
    opt = options or GraphOptions()
    if opt.engine not in ("processes", "inprocess"):
        raise FishConfigError(f"engine {opt.engine!r} must be 'processes' or 'inprocess'")
    if out.exists():
        raise FishConfigError(f"output directory {out} exists already; choose another --out")
    run = _Run(scenario, out, opt)
    if opt.plant_cmd and scenario.observer_options.get("fin_phase"):
        run._say(
            "fish-run: note: observer fin_phase corrects its tail-phase servo model by "
            "/fish/fin/state (fish-plant and fish-serial-bridge publish it, FISH_TAIL); a "
            "--plant-cmd plant that does not leaves the model open loop on the fin commands, "
            "which a real servo may not follow (docs/design.md 5a; /diagnostics of "
            "/fish/observer counts tail_received)"
        )
    outcome = "failed"
    notes: list[str] = []
    try:
        run.start()
        outcome = run.supervise()
    except BaseException:
        kill_notes = run.stop()  # a node killed in the cleanup of a failed run is said too
        run.close()
        for note in kill_notes:
            run._say(f"fish-run: warning: {note}")
        raise
    if outcome == "done":
        run._progress(run.scenario.duration)
    t_stop = time.monotonic()
    notes = run.stop()
    t_stopped = time.monotonic()
    rec = run.recorder
    counts = rec.topic_counts()
    realtime = None if run.lockstep else rec.realtime_stats()
    first_wall, last_ns = rec.first_state_wall, rec.last_state_ns
    rejected = rec.rejected
    faults = dict(rec.faults)  # latched failsafes the nodes reported (real time)
    if run.plant_ended_at is not None and outcome == "done":
        # a plant command that ends its own run (fish-plant) stops its states before the
        # orchestrator's end of run reaches the nodes: a watchdog that latched after that last
        # state saw the end of the stream, not a fault of the run (a NaN time counts as a fault)
        for node in [n for n, at in rec.fault_times.items() if at >= run.plant_ended_at]:
            run._say(
                f"fish-run: note: {node} latched '{faults.pop(node)}' after the plant command "
                f"ended its own run (its last state); not a fault of the run"
            )
    run.close()
    t_closed = time.monotonic()
    for note in notes:
        run._say(f"fish-run: warning: {note}")

    t_end = run.t_done or time.monotonic()
    wall = (t_end - first_wall) if first_wall is not None else None
    sim = (
        run.scenario.duration
        if outcome == "done"
        else ((last_ns or 0) / 1e9 + 1.0 / run.rate if last_ns is not None else 0.0)
    )
    bag = rec.bag
    # the recorder's kept messages when it has them (lockstep): what read_bag(out) returns
    bag_data = bag.data() if bag.keeps_messages else read_bag(out)
    metrics = compute_metrics(bag_data, run.scenario.fish_params())
    t_metrics = time.monotonic()
    expected = run.n_steps if run.lockstep else None
    complete = (
        all(c == run.n_steps for c in counts.values())
        if run.lockstep
        else counts[graph.PLANT.publishes[0].name] > 0
    )
    metrics.update(
        engine=opt.engine,
        mode="lockstep" if run.lockstep else "realtime",
        controller=run.scenario.controller,
        scenario=run.scenario.name,
        domain_id=run.domain_id,
        plant_cmd=opt.plant_cmd,
        wall_time_s=wall,
        real_time_factor=(sim / wall) if wall else None,
        startup_s=(first_wall - run.t_launch) if first_wall is not None else None,
        topic_counts=counts,
        tails_recorded=rec.tails,  # /fish/fin/state: recorded, not in topic_counts' steps
        expected_count=expected,
        complete=complete,
        rejected_messages=rejected,
        time_origin_ns=run.time_origin_ns,
        interrupted=None if outcome == "done" else outcome,
        faults=faults,
        # a failsafe latched by a node of this graph spoils the run (neutral from then on);
        # other nodes' reports (a bridge's own link status) are kept as warnings
        ok=(complete and not (set(faults) & _GRAPH_NODE_NAMES)) or outcome != "done",
    )
    if realtime is not None:
        metrics["realtime"] = realtime
    # issue 13: where a run's wall time goes (launch -> first state -> end -> children
    # stopped -> bag closed and nodes destroyed -> bag read and metrics computed)
    metrics["phases_s"] = {
        "startup": metrics["startup_s"],
        "loop": wall,
        "stop": t_stopped - t_stop,
        "close": t_closed - t_stopped,
        "metrics": t_metrics - t_closed,
    }
    if run.lockstep and outcome == "done" and not complete:
        short = {k: v for k, v in counts.items() if v != run.n_steps}
        metrics.setdefault("missing", []).append(
            f"bag incomplete: expected {run.n_steps} messages per topic, got {short}"
        )
    (out / "metrics.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def scenario_runner(engine: str) -> Callable[[Scenario, Path], dict[str, Any]]:
    """A ``fish_system.comparison.Runner`` through the graph engine ``engine`` (lockstep)."""

    def run(scenario: Scenario, out: Path) -> dict[str, Any]:
        out.parent.mkdir(parents=True, exist_ok=True)
        return run_graph(scenario, out, GraphOptions(engine=engine, progress=False))

    return run
