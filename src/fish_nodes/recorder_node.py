"""`fish-record`: every topic of the contract, from the DDS graph, into a rosbag2 bag.

Subscribes the eleven topics of ``fish_msgs_py.topics.ALL_TOPICS`` with ``raw=True`` and writes
the CDR bytes as received (``BagRecorder.write_raw``; log time = header stamp); also the
measured tail (``TAIL_STATE``, 10 Hz, ``RECORDED_TOPICS``), written the same way but not
counted in a step's completeness (a plant without a tail leaves it empty). A timer
flushes the bag every ``flush_period`` (0.08 s), so a recorder killed outright loses at most
that much plus the state in flight (0.08 + 0.01 s, under the 0.1 s of issue 12);
``fish_system.bag.recover_bag`` rewrites what it left. SIGINT / SIGTERM close the bag
completely. The recording subscriptions keep ``depth`` samples (1000, not the contract's
10): the recorder is off the control loop and may fall behind a fast lockstep run for a while.

Also measures what the orchestrator and the benchmark report: progress (stamps of the
states), completeness (messages per topic) and, in real time, the state-to-fin-command
latency: receive time of /fish/fin/command stamped t_k minus receive time of
/fish/state/pose stamped t_k, both taken in this process. A command that arrives more than
one control period after its state, or never, is a missed control deadline.

``fish-run`` runs this node inside its own process; ``fish-record`` runs it alone (e.g. next to
the real fish), until Ctrl-C.

Real time: the recording starts at the graph's arm (``/fish/safety/arm``, docs/safety.md time
base): states before it are not part of the run, and every message is written with its stamp
relative to the arm's time origin (``restamp_cdr``), so the bag has the same time axis (time
since the start of the run) whatever clock the plant stamps with. Lockstep: no arm, the bytes
as received.
"""

from __future__ import annotations

import sys
import time
from array import array
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType

from fish_msgs_py import graph
from fish_msgs_py.cdr import ClockCodec, PlanarCodec, stamp_ns
from fish_msgs_py.topics import (
    ALL_TOPICS,
    ARM,
    DIAGNOSTICS,
    FIN,
    POSE,
    RECORD_PROGRESS,
    RECORD_PROGRESS_EVERY,
    TAIL_STATE,
)
from fish_nodes.base import FishNode, ParamSpec, end_slice, run_node_main
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_system.bag import BagRecorder, default_out_dir, restamp_cdr, typestore

_POSE_I = ALL_TOPICS.index(POSE)
_FIN_I = ALL_TOPICS.index(FIN)


class RecorderNode(FishNode):
    """Records ALL_TOPICS into ``out`` (see module docstring)."""

    SPEC = graph.RECORDER
    EXTRA_PARAMS = (
        ParamSpec(
            "out", "", "bag directory to create (must not exist), '' = bags/<date-time>_record"
        ),
        ParamSpec(
            "flush_period",
            0.08,  # issue 12: <= 0.1 s lost = flush period + one 0.01 s control period in flight
            "flush the bag this often (bounds the loss if the recorder is killed)",
            "s",
            0.01,
            10.0,
        ),
        ParamSpec("depth", 1000, "history depth of the recording subscriptions", "", 10, 100000),
    )

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        out = self.param_values["out"]
        if not out:
            out = str(default_out_dir("record"))
        self.out = Path(out)
        self.out.parent.mkdir(parents=True, exist_ok=True)
        # lockstep: keep the messages, so that the metrics need not read the bag back
        # (BagRecorder.data, issue 13); a real-time recording may be long
        self.bag = BagRecorder(self.out, keep_messages=self.lockstep)
        _warm_up_typestore()
        self.counts = [0] * len(ALL_TOPICS)
        #: per topic: time.monotonic() [s] of its last message (0: none yet); the orchestrator
        #: names the node that stalled from it (fish_system.safety.stalled_node)
        self.last_seen = [0.0] * len(ALL_TOPICS)
        self.rejected = 0
        #: measured tails (/fish/fin/state) recorded: not part of any step's completeness
        self.tails = 0
        self.complete = self.n_steps == 0  # lockstep: every topic has n_steps messages
        #: a future the orchestrator spins on (fish-run's supervise loop); completed with the run
        self.wake: Any = None
        self._remaining = len(ALL_TOPICS)
        self.first_state_ns: int | None = None
        self.last_state_ns: int | None = None
        self.first_state_wall: float | None = None
        # real-time statistics (receive times in ns of time.perf_counter_ns)
        self._pose_recv: dict[int, int] = {}
        self._pose_order: deque[int] = deque()
        self._last_pose_recv: int | None = None
        self.latency_ms = array("d")
        self.latency_stamp_ns = array("q")
        self.period_ms = array("d")
        self.states_without_fin = 0
        self._progress_pub, self._progress_codec = self.add_time_output(RECORD_PROGRESS)
        self._next_progress = RECORD_PROGRESS_EVERY  # complete steps at the next message
        self._flush_ns = int(float(self.param_values["flush_period"]) * 1e9)
        self._last_flush_ns = time.perf_counter_ns()
        #: real time: the time origin of the arm [ns] (None before it); lockstep 0
        self.origin_ns: int | None = 0 if self.lockstep else None
        #: real time, before the arm: stamp of the latest state seen (the arm's origin)
        self.latest_state_ns: int | None = None
        #: real time: the stamp of the first state seen at all, before the arm (issue 11)
        self.first_seen_state_ns: int | None = None
        self._pre_arm: deque[tuple[Any, bytes]] = deque(maxlen=256)
        #: real time: the latched faults the nodes reported on /diagnostics (node -> text)
        self.faults: dict[str, str] = {}
        #: when each of those latched (its ``fault_at_monotonic``, this host's monotonic clock)
        self.fault_times: dict[str, float] = {}
        #: real time: nodes that have reported an ERROR (the orchestrator's stop confirmed)
        self.errors_from: set[str] = set()
        if not self.lockstep:
            self._arm_codec = ClockCodec()
            self.add_input(ARM, self._on_arm, wait=False, defer=False)
            self.create_subscription(
                MSG_TYPES[DIAGNOSTICS.msg_type],
                DIAGNOSTICS.name,
                self._on_diagnostics,
                qos_profile(DIAGNOSTICS.qos),
            )
        depth = int(self.param_values["depth"])
        for i, spec in enumerate(ALL_TOPICS):
            self.add_input(
                spec, self._make_callback(i, spec.name), wait=False, defer=False, depth=depth
            )
        self.add_input(TAIL_STATE, self._on_tail, wait=False, defer=False, depth=depth)
        self._flush_timer = self.create_timer(
            float(self.param_values["flush_period"]),
            self._flush,
            clock=RclClock(clock_type=ClockType.STEADY_TIME),
        )
        self.get_logger().info(f"recording {len(ALL_TOPICS)} topics and the tail into {self.out}")

    def _write_relative(self, name: str, raw: bytes, origin: int) -> int | None:
        """Write ``raw`` at its stamp relative to the run's time origin; that stamp [ns].

        None if the message is older than the origin, or refused (it does not decode, a NaN,
        a negative stamp: counted in ``rejected`` and logged).
        """
        try:
            ns = stamp_ns(raw)
            if origin:
                if ns < origin:
                    return None  # before the run's time origin
                ns -= origin
                raw = restamp_cdr(raw, ns)
            self.bag.write_raw(name, ns, raw)
        except ValueError as exc:
            self.rejected += 1
            self.get_logger().error(f"{name}: not recorded: {exc}", throttle_duration_sec=1.0)
            return None
        return ns

    def _make_callback(self, i: int, name: str) -> Any:
        n = self.n_steps
        counts = self.counts

        def on_message(raw: bytes) -> None:
            recv = time.perf_counter_ns()
            origin = self.origin_ns
            if origin is None:  # real time, before the arm
                if i == _POSE_I:
                    try:
                        self.latest_state_ns = stamp_ns(raw)
                    except ValueError:
                        pass
                    else:  # issue 11: where the plant's own stream began (a plant command)
                        if self.first_seen_state_ns is None:
                            self.first_seen_state_ns = self.latest_state_ns
                self._pre_arm.append((on_message, raw))
                return
            ns = self._write_relative(name, raw, origin)
            if ns is None:
                return
            c = counts[i] = counts[i] + 1
            self.last_seen[i] = time.monotonic()
            if c >= self._next_progress and min(counts) >= self._next_progress:
                self._publish_progress()
            if recv - self._last_flush_ns >= self._flush_ns:  # also when timers starve
                self._flush()
            if c == n:
                self._remaining -= 1
                if self._remaining == 0:
                    self.complete = True
                    end_slice(self)  # the orchestrator's spin slice: return now
            if i == _POSE_I:
                self._on_state(ns, recv)
            elif i == _FIN_I:
                sent = self._pose_recv.pop(ns, None)
                if sent is not None:
                    self.latency_ms.append((recv - sent) * 1e-6)
                    self.latency_stamp_ns.append(ns)

        return on_message

    def _on_tail(self, raw: bytes) -> None:
        """A measured tail: written like a control topic's message, counted apart."""
        origin = self.origin_ns
        if origin is None:  # real time, before the arm
            self._pre_arm.append((self._on_tail, raw))
            return
        if self._write_relative(TAIL_STATE.name, raw, origin) is not None:
            self.tails += 1

    def _on_diagnostics(self, msg: Any) -> None:
        """Keep the first latched fault of each node (not those the orchestrator caused)."""
        for status in msg.status:
            if status.level != DiagnosticStatus.ERROR:
                continue
            self.errors_from.add(status.name)
            if status.name in self.faults:
                continue
            values = {kv.key: kv.value for kv in status.values}
            fault = values.get("fault", status.message)
            if "stop from the orchestrator" not in fault:
                self.faults[status.name] = fault
                try:
                    self.fault_times[status.name] = float(values.get("fault_at_monotonic", "nan"))
                except ValueError:
                    self.fault_times[status.name] = float("nan")

    def _on_arm(self, raw: bytes) -> None:
        """The graph's arm: record from its time origin on (also what came since)."""
        if self.origin_ns is not None:
            return
        self.origin_ns = self._arm_codec.unpack(raw)
        pending, self._pre_arm = list(self._pre_arm), deque(maxlen=256)
        for callback, msg in pending:
            callback(msg)

    def _on_state(self, ns: int, recv: int) -> None:
        if self.first_state_ns is None:
            self.first_state_ns = ns
            self.first_state_wall = time.monotonic()
        self.last_state_ns = ns
        if self._last_pose_recv is not None:
            self.period_ms.append((recv - self._last_pose_recv) * 1e-6)
        self._last_pose_recv = recv
        self._pose_recv[ns] = recv
        self._pose_order.append(ns)
        while len(self._pose_order) > 1000:  # a state whose command never came
            old = self._pose_order.popleft()
            if self._pose_recv.pop(old, None) is not None:
                self.states_without_fin += 1

    def _publish_progress(self) -> None:
        """Stamp of the last step recorded on every topic (RECORD_PROGRESS, flow control)."""
        m = min(self.counts)  # steps 0 .. m-1 are on every topic (each arrives in order)
        self._progress_pub.publish(self._progress_codec.pack(self.grid.ns(m - 1)))
        self._next_progress = (m // RECORD_PROGRESS_EVERY + 1) * RECORD_PROGRESS_EVERY

    def _flush(self) -> None:
        """Flush the bag, ``flush_period`` after the last flush.

        Called by the timer and by the message callback, whichever comes first (a backlog of
        messages can starve the timer).
        """
        self._last_flush_ns = time.perf_counter_ns()
        if not self.bag.closed:
            self.bag.flush()

    # --- reports ----------------------------------------------------------------------------
    @property
    def state_count(self) -> int:
        """Number of states (/fish/state/pose messages) recorded so far."""
        return self.counts[_POSE_I]

    @property
    def sim_time(self) -> float:
        """Stamp of the last state received [s] (0 before the first)."""
        return 0.0 if self.last_state_ns is None else self.last_state_ns / 1e9

    def topic_counts(self) -> dict[str, int]:
        """Messages recorded so far per topic name, every topic of ALL_TOPICS (0 if none)."""
        return {spec.name: c for spec, c in zip(ALL_TOPICS, self.counts)}

    def missing_publishers(self) -> list[str]:
        """Topics no publisher is matched with yet, with the node that should publish them."""
        out = []
        for sub in self.subscriptions:
            name = "/" + sub.topic_name.lstrip("/")
            if name == TAIL_STATE.name:  # optional: a plant may have no tail to report
                continue
            if sub.get_publisher_count() == 0:
                spec = next((s for s in ALL_TOPICS if s.name == name), None)
                writer = graph.writer_of(spec) if spec is not None else None
                out.append(f"{name} ({writer.name if writer else '?'})")
        return out

    def realtime_stats(self) -> dict[str, Any]:
        """Latency and deadline figures of a real-time run (module docstring)."""
        lat = np.frombuffer(self.latency_ms, dtype=np.float64) if self.latency_ms else None
        per = np.frombuffer(self.period_ms, dtype=np.float64) if self.period_ms else None
        dt_ms = self.dt * 1e3
        pending = max(0, len(self._pose_recv) - 1)  # the last state's command may be in flight
        late = int(np.sum(lat > dt_ms)) if lat is not None else 0
        worst = int(np.argmax(lat)) if lat is not None else None
        late_at = (
            [round(self.latency_stamp_ns[i] / 1e9, 3) for i in np.flatnonzero(lat > dt_ms)[:20]]
            if lat is not None
            else []
        )
        return {
            "states": self.state_count,
            "commands_matched": 0 if lat is None else int(lat.size),
            "latency_p50_ms": None if lat is None else float(np.percentile(lat, 50)),
            "latency_p99_ms": None if lat is None else float(np.percentile(lat, 99)),
            "latency_max_ms": None if lat is None else float(np.max(lat)),
            "latency_max_at_s": None if worst is None else self.latency_stamp_ns[worst] / 1e9,
            "late_commands_at_s": late_at,
            "missed_deadlines": late + self.states_without_fin + pending,
            "deadline_ms": dt_ms,
            "state_period_p01_ms": None if per is None else float(np.percentile(per, 1)),
            "state_period_p99_ms": None if per is None else float(np.percentile(per, 99)),
        }

    def close(self) -> None:
        """Finish the bag (idempotent)."""
        if not self.bag.closed:
            self._flush_timer.cancel()
            self.bag.close()

    def destroy_node(self) -> None:
        """Finish the bag, then destroy the node and its endpoints."""
        self.close()
        # untyped in rclpy; untyped_calls_exclude misses super() calls (python/mypy#16653)
        super().destroy_node()  # type: ignore[no-untyped-call]


def _warm_up_typestore() -> None:
    """Make rosbags generate its CDR (de)serializers now, not on a run's first messages.

    rosbags builds the code for a type on first use (tens of ms); done inside the first
    callback it would delay the recorder's receive times of step 0 and so its latency figures.
    """
    store = typestore()
    for spec in ALL_TOPICS:
        raw = PlanarCodec(spec).pack(0, 0.0, 0.0, 0.0)
        store.serialize_cdr(store.deserialize_cdr(raw, spec.msg_type), spec.msg_type)


def main(args: list[str] | None = None) -> None:
    """Entry point of ``fish-record`` (records until SIGINT / SIGTERM)."""
    sys.exit(run_node_main(RecorderNode, "fish-record", args))


if __name__ == "__main__":
    main()
