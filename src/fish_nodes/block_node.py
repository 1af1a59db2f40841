"""The declarative node: inputs with their step offset, outputs, one block call.

A node of the control graph (disturbance injector, observer, guidance, controller) declares:

- :meth:`BlockNode.inlets`: its input topics (:class:`Inlet`: which values it passes on, the
  step offset, the value before the first step, whether real time uses the latest value);
- ``OUTPUTS``: its output topics, in the order they are sent;
- :meth:`BlockNode.step_block`: the block call, ``(t, inputs) -> one (a, b, c) per output``;
- :meth:`BlockNode.initial_outputs`: what it sends before its first valid step.

This base does the rest once for every node: decoding, the finite check of every input and
output, the stamp join (``fish_msgs_py.lockstep.StampJoin``; lockstep: step k runs once all of
k's inputs are in, strictly in order; real time: the joined inputs of one stamp, the others at
their latest value), the continuous yaw of a pose, the hold of the last valid output when an
input is refused or the block fails (logged, counted in ``bad_inputs``), and the send with the
step's stamp.

Safety (docs/safety.md), also done here once for every block node:

- every pose and twist input passes :class:`fish_system.safety.StateValidator` (non-finite,
  implausible, position jump, repeated / backward / jumping stamps): a refused state is counted
  by reason, logged, and the step is answered with the last valid output;
- every node publishes its status on ``/diagnostics`` (once a second, and at once on a fault);
- a node with ``FAILSAFE`` (the controller) in real time runs
  :class:`fish_system.safety.StateWatchdog` on a steady wall-clock timer: no step with valid
  inputs for ``state_timeout`` (dead, frozen or garbage upstream) or the orchestrator's stop
  (``/fish/safety/stop``) -> the neutral outputs at once and for every step after, latched
  until the ``~/arm`` service (``std_srvs/Trigger``) is called. In lockstep (simulated time)
  there is no wall-clock watchdog: the loop waits for its inputs by construction.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, cast

from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from std_srvs.srv import Trigger

from fish_msgs_py.cdr import ClockCodec, PlanarCodec, stamp_ns
from fish_msgs_py.lockstep import StampJoin, YawUnwrap
from fish_msgs_py.topics import ARM, END_OF_RUN, POSE, SAFETY_STOP, TWIST, TopicSpec
from fish_nodes.base import FishNode, Output
from fish_nodes.msgs import MSG_TYPES, qos_profile
from fish_system.safety import (
    MALFORMED,
    NON_FINITE,
    STAMP_REASONS,
    StateValidator,
    StateWatchdog,
)

#: Three planar values of one message (the columns of the contract's field layout).
Triple = tuple[float, float, float]


@dataclass(frozen=True)
class Inlet:
    """One input topic of a block node.

    Attributes:
        topic: the contract topic.
        width: how many of the message's planar values the block gets (the fin command's
            frequency and bias: 2).
        offset: the message stamped t_(k - offset) feeds step k (the fin command that acted over
            the last interval: 1).
        initial: the value of the steps before the first message (needed when ``offset`` > 0).
        latest_in_realtime: in real time, use the latest valid value instead of joining on the
            stamp (the fin command: it answers the state before).
        unwrap_yaw: the third value is a yaw decoded into [-pi, pi]: make it continuous.
    """

    topic: TopicSpec
    width: int = 3
    offset: int = 0
    initial: tuple[float, ...] | None = None
    latest_in_realtime: bool = False
    unwrap_yaw: bool = False


class BlockNode(FishNode):
    """A node that answers every complete step of its inputs with one block call."""

    #: Output topics, in the order they are sent (a downstream node waiting on the first one
    #: finds the others already there).
    OUTPUTS: ClassVar[tuple[TopicSpec, ...]]
    #: Real time: run the latched state watchdog and answer with :meth:`neutral_outputs`.
    FAILSAFE: ClassVar[bool] = False

    def inlets(self) -> tuple[Inlet, ...]:
        """The node's inputs (may depend on its parameters)."""
        raise NotImplementedError

    def initial_outputs(self) -> tuple[Triple, ...]:
        """What the node sends for a step before its first valid one (default: zeros)."""
        return tuple((0.0, 0.0, 0.0) for _ in self.OUTPUTS)

    def step_block(self, t: float, inputs: Sequence[tuple[float, ...]]) -> tuple[Triple, ...]:
        """One control step of the block at t [s]; ``inputs`` in :meth:`inlets` order."""
        raise NotImplementedError

    def neutral_outputs(self) -> tuple[Triple, ...]:
        """What a ``FAILSAFE`` node sends while its fault is latched (default: zeros)."""
        return tuple((0.0, 0.0, 0.0) for _ in self.OUTPUTS)

    def wire(self) -> None:
        """Create the outputs and the subscriptions; call at the end of ``__init__``."""
        self.held: tuple[Triple, ...] = self.initial_outputs()
        self._outputs: list[Output] = [self.add_output(spec) for spec in self.OUTPUTS]
        inlets = self.inlets()
        self._inlets = inlets
        joined = [
            i for i, inlet in enumerate(inlets) if self.lockstep or not inlet.latest_in_realtime
        ]
        self._slot = {i: n for n, i in enumerate(joined)}
        self._join = StampJoin(tuple(inlets[i].topic.name for i in joined), ordered=self.lockstep)
        self._latest: dict[int, tuple[float, ...] | None] = {}
        for i, inlet in enumerate(inlets):
            if inlet.offset and inlet.initial is None:
                raise ValueError(f"inlet {inlet.topic.name}: offset {inlet.offset} needs initial")
            if i in self._slot:
                for k in range(inlet.offset):  # steps before the first message (lockstep)
                    self._join.put(self._slot[i], k, inlet.initial)
            else:
                self._latest[i] = inlet.initial
        self._unwrap = {i: YawUnwrap() for i, inlet in enumerate(inlets) if inlet.unwrap_yaw}
        self.validator = StateValidator(self.fish_params, self.safety_limits)
        self.refusals = self.validator.counts
        self._last_ns = 0
        self.watchdog: StateWatchdog | None = None
        if self.FAILSAFE and not self.lockstep:
            # each joined input keeps its own age: a stale one is named by its topic
            joined_names = tuple(inlets[i].topic.name for i in joined)
            self.watchdog = StateWatchdog(self.safety_limits, inputs=joined_names)
            self.create_timer(
                self.watchdog.check_period,
                self._check_watchdog,
                clock=RclClock(clock_type=ClockType.STEADY_TIME),
            )
            self.create_subscription(
                MSG_TYPES[SAFETY_STOP.msg_type],
                SAFETY_STOP.name,
                self._on_stop,
                qos_profile(SAFETY_STOP.qos),
            )
            self.create_service(Trigger, "~/arm", self._on_arm)
        if not self.lockstep:  # real time: steps start at the graph's arm (its time origin)
            self.origin_ns = None
            self._pre_arm: deque[tuple[Callable[[bytes], None], bytes]] = deque(maxlen=64)
            self._arm_codec = ClockCodec()
            self.add_input(ARM, self._on_arm_topic, wait=False, defer=False)
        for i, inlet in enumerate(inlets):
            self.add_input(inlet.topic, self._callback(i, PlanarCodec(inlet.topic)))
        self.enable_diagnostics()

    # --- the time base (real time) ----------------------------------------------------------
    #: time.monotonic() [s] when the graph's arm set the time origin (real time; None before)
    armed_at: float | None = None

    def _on_arm_topic(self, raw: bytes) -> None:
        """The graph's arm: set the time origin, run what arrived since at or after it."""
        origin = self._arm_codec.unpack(raw)
        if self.origin_ns is not None:
            return  # armed once per run; a re-arm of the failsafe keeps the time base
        self.origin_ns = origin
        self.armed_at = time.monotonic()
        self.get_logger().info(f"armed: time origin {origin / 1e9:.6f} s (plant time base)")
        pending, self._pre_arm = list(self._pre_arm), deque(maxlen=64)
        for callback, msg in pending:
            try:
                if stamp_ns(msg) >= origin:
                    callback(msg)
            except ValueError:
                callback(msg)  # let the inlet count what does not decode

    def diagnostic_values(self) -> dict[str, Any]:
        """The state watchdog's own timing (real time, failsafe nodes), for a latch's review.

        ``watchdog_deferrals``: verdicts deferred once because the check itself came late
        (docs/safety.md, rule C); ``watchdog_worst_check_gap_s``: the longest gap between two
        of its checks, i.e. how long this node's executor was not running.
        """
        dog = getattr(self, "watchdog", None)
        if dog is None:
            return {}
        return {
            "watchdog_deferrals": dog.deferrals,
            "watchdog_worst_check_gap_s": f"{dog.worst_check_gap:.4f}",
        }

    # --- the failsafe (real time) -----------------------------------------------------------
    def _check_watchdog(self) -> None:
        if self.watchdog is not None:
            reason = self.watchdog.check(time.monotonic())
            if reason is not None:
                self._failsafe(reason)

    def _failsafe(self, reason: str, *, quiet: bool = False) -> None:
        """Latched fault: log, /diagnostics error, the neutral outputs at once.

        ``quiet``: the normal end of a run (logged as info; no extra message is sent, the
        plant has stopped already).
        """
        self.fault = reason
        self.fault_at = time.monotonic()
        self.held = self.neutral_outputs()
        log = self.get_logger().info if quiet else self.get_logger().error
        log(f"failsafe: {reason}; sending the neutral command until re-armed")
        self.publish_diagnostics()
        if quiet:
            return
        for output, (a, b, c) in zip(self._outputs, self.held, strict=True):
            output.send(self._last_ns, a, b, c)

    def _on_stop(self, msg: Any) -> None:
        if self.watchdog is not None:
            reason = self.watchdog.trip(
                time.monotonic(), f"stop from the orchestrator: {msg.data}"
            )
            if reason is not None:
                self._failsafe(reason, quiet=msg.data == END_OF_RUN)

    def _on_arm(self, _request: Any, response: Any) -> Any:
        if self.watchdog is None:
            response.success, response.message = False, "no failsafe in lockstep"
            return response
        response.message = self.watchdog.arm(time.monotonic())
        response.success = True
        self.fault = self.fault_at = None
        self.validator.reset_time_base()
        self.get_logger().warning(f"re-armed: {response.message}")
        self.publish_diagnostics()
        return response

    def _callback(self, i: int, codec: PlanarCodec) -> Any:
        inlet = self._inlets[i]
        state = {POSE.name: self.validator.check_pose, TWIST.name: self.validator.check_twist}.get(
            inlet.topic.name
        )

        def on_message(raw: bytes) -> None:
            if self.origin_ns is None:  # real time, before the arm: kept for it
                self._pre_arm.append((on_message, raw))
                return
            ns, v = self.unpack(codec, raw)
            if ns < 0:
                if state is not None:
                    self.validator.counts[MALFORMED] += 1
                return
            if ns < self.origin_ns:  # before the run's time origin: not a step of this run
                return
            dog = self.watchdog if i in self._slot else None
            dog_told = False
            if v is None and state is not None:
                self.validator.counts[NON_FINITE] += 1
            elif v is not None and state is not None:
                why = state(ns, *v)
                if why is not None:
                    if dog is not None:  # named if this input goes stale
                        dog.refused(codec.spec.name, why)
                        dog_told = True
                    stamp_fault = why in STAMP_REASONS
                    self.report(
                        f"{codec.spec.name} at stamp {ns / 1e9:.3f} s refused ({why}: "
                        f"{v}); limits: {self.validator.limit_text()}; "
                        + ("dropped (no step to answer)" if stamp_fault else self.HOLD_ACTION)
                    )
                    if stamp_fault:  # its stamp names no step: it must not enter the join
                        return
                    v = None
            value: tuple[float, ...] | None = None if v is None else v[: inlet.width]
            if dog is not None:
                if value is not None:
                    dog.input_fresh(time.monotonic(), codec.spec.name)
                elif not dog_told:
                    dog.refused(codec.spec.name, NON_FINITE)
            if i in self._latest:  # real time, latest value
                if value is not None:
                    self._latest[i] = value
                return
            try:
                key = self.key_of(ns)
            except ValueError as exc:
                self.report(f"{codec.spec.name}: {exc}")
                return
            if self.lockstep:
                key += inlet.offset
            if value is not None and i in self._unwrap:
                value = (value[0], value[1], self._unwrap[i](value[2]))
            for key_, values in self._join.put(self._slot[i], key, value):
                self._run(key_, values)

        return on_message

    def _run(self, key: int, joined: list[Any]) -> None:
        inputs: list[tuple[float, ...] | None] = [
            joined[self._slot[i]] if i in self._slot else self._latest[i]
            for i in range(len(self._inlets))
        ]
        t = self.time_of(key)
        dog = self.watchdog
        if dog is not None and dog.neutral:
            inputs = [None]  # latched: no block step, the neutral outputs
        if all(v is not None for v in inputs):
            try:
                # every input checked not None just above
                out = self.step_block(t, cast("list[tuple[float, ...]]", inputs))
            except ValueError as exc:
                self.report(
                    f"{self.SPEC.name} step failed at t = {t:.3f} s: {exc}; "
                    f"{self.HOLD_ACTION} {self.held}"
                )
            else:
                if all(math.isfinite(x) for part in out for x in part):
                    self.held = out
                    if dog is not None:
                        dog.fresh(time.monotonic())
                else:
                    self.report(
                        f"{self.SPEC.name} step gave {out} at t = {t:.3f} s; "
                        f"{self.HOLD_ACTION} {self.held}"
                    )
        ns = self._last_ns = self.stamp_of(key)
        for output, (a, b, c) in zip(self._outputs, self.held, strict=True):
            output.send(ns, a, b, c)
