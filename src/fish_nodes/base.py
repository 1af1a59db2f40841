"""rclpy glue shared by the fish nodes (the only fish_msgs_py module that imports rclpy).

- QoS profiles and message classes of the contract: :mod:`fish_nodes.msgs`.
- :class:`ParamSpec` / :func:`declare`: typed parameters with units and ranges; a bad value
  fails at start with a message naming the value and the limit.
- :class:`FishNode`: the base of every node: common parameters, the scenario, raw (CDR)
  publishers and subscriptions through :mod:`fish_msgs_py.cdr`, and the start gate (no
  message before every peer of an endpoint is matched).
- :func:`run_node_main`: ``main()`` of a node process: own SIGINT/SIGTERM handler, the
  EventsExecutor in a ``spin_once`` loop, the Jazzy shutdown idiom.
"""

from __future__ import annotations

import dataclasses
import gc
import math
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any, ClassVar, cast

import rclpy
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
)
from rclpy.clock import Clock as RclClock
from rclpy.clock import ClockType
from rclpy.context import Context
from rclpy.duration import Duration
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.signals import SignalHandlerOptions
from rclpy.subscription import Subscription
from rclpy.task import Future

from fish_controller.registry import REGISTRY
from fish_msgs_py.cdr import ClockCodec, PlanarCodec
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.graph import NAMESPACE, STATE_TOPICS, NodeSpec, readers, relative_name
from fish_msgs_py.lockstep import StepGrid
from fish_msgs_py.topics import (
    CLOCK,
    DIAGNOSTICS,
    TopicSpec,
)
from fish_nodes.msgs import MSG_TYPES, qos_profile, topic_qos_profile
from fish_plant.params import FishParams
from fish_system.ros_params import fish_params_of
from fish_system.safety import REASONS, SAFETY_PARAMS, SafetyLimits, limits_of

# --- parameters ----------------------------------------------------------------------------------
ParamValue = bool | int | float | str | tuple[float, ...] | tuple[bool, ...]


@dataclass(frozen=True)
class ParamSpec:
    """One node parameter: typed default, description, unit and (for numbers) range.

    A tuple default declares an array parameter (``double[]`` or ``bool[]``); ``size`` then
    fixes its length.
    """

    name: str
    default: ParamValue
    description: str
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    size: int | None = None

    def descriptor(self) -> ParameterDescriptor:
        """The rclpy descriptor: type, description with the unit, range (read-only)."""
        unit = f" [{self.unit}]" if self.unit else ""
        d = ParameterDescriptor(
            name=self.name, description=f"{self.description}{unit}", read_only=True
        )
        d.type = _param_type(self.default)
        if isinstance(self.default, int) and not isinstance(self.default, bool):
            if self.lo is not None and self.hi is not None:
                d.integer_range = [
                    IntegerRange(from_value=int(self.lo), to_value=int(self.hi), step=1)
                ]
        elif isinstance(self.default, float) and self.lo is not None and self.hi is not None:
            d.floating_point_range = [
                FloatingPointRange(from_value=self.lo, to_value=self.hi, step=0.0)
            ]
        if self.lo is not None and self.hi is not None:
            unit_text = f" {self.unit}" if self.unit else ""
            d.additional_constraints = f"{self.lo:g} .. {self.hi:g}{unit_text}"
        return d

    @property
    def ros_default(self) -> Any:
        """The default as rclpy declares it (arrays as lists)."""
        return list(self.default) if isinstance(self.default, tuple) else self.default


def _param_type(default: ParamValue) -> int:
    if isinstance(default, bool):
        return int(ParameterType.PARAMETER_BOOL)
    if isinstance(default, int):
        return int(ParameterType.PARAMETER_INTEGER)
    if isinstance(default, float):
        return int(ParameterType.PARAMETER_DOUBLE)
    if isinstance(default, str):
        return int(ParameterType.PARAMETER_STRING)
    if default and all(isinstance(x, bool) for x in default):
        return int(ParameterType.PARAMETER_BOOL_ARRAY)
    return int(ParameterType.PARAMETER_DOUBLE_ARRAY)


def gain_params(prefix: str, cls: Any) -> tuple[ParamSpec, ...]:
    """One typed parameter ``<prefix>.<field>`` per field of gains dataclass ``cls``."""
    out = []
    for f in dataclasses.fields(cls):
        out.append(
            ParamSpec(
                f"{prefix}.{f.name}",
                cast(ParamValue, f.default),  # every gains field has a typed default
                f"{cls.__name__}.{f.name} (units and source: {cls.__module__})",
            )
        )
    return tuple(out)


_TYPE_NAMES = {bool: "bool", int: "integer", float: "double", str: "string", tuple: "array"}


def declare(node: Node, spec: ParamSpec) -> Any:
    """Declare ``spec`` on ``node`` and return its value.

    Raises:
        FishConfigError: the given value is out of range or of the wrong type; the message names
            the node, the parameter, the value, the limit and the unit.
    """
    try:
        value = node.declare_parameter(spec.name, spec.ros_default, spec.descriptor()).value
    except InvalidParameterValueException:
        given = _override(node, spec.name)
        unit = f" {spec.unit}" if spec.unit else ""
        raise FishConfigError(
            f"{node.get_fully_qualified_name()}: parameter {spec.name} = {given!r}{unit} is "
            f"outside its range: must be within [{spec.lo:g}, {spec.hi:g}]{unit} "
            f"({spec.description})"
        ) from None
    except InvalidParameterTypeException:
        given = _override(node, spec.name)
        want = _TYPE_NAMES[type(spec.default)]
        raise FishConfigError(
            f"{node.get_fully_qualified_name()}: parameter {spec.name} = {given!r} has the wrong "
            f"type: must be a {want} like {spec.default!r} ({spec.description})"
        ) from None
    except ParameterException as exc:
        raise FishConfigError(f"{node.get_fully_qualified_name()}: {exc}") from None
    if spec.size is not None and len(value) != spec.size:
        raise FishConfigError(
            f"{node.get_fully_qualified_name()}: parameter {spec.name} = {list(value)!r} must "
            f"have {spec.size} values ({spec.description})"
        )
    return tuple(value) if isinstance(spec.default, tuple) else value


def _override(node: Node, name: str) -> Any:
    param = getattr(node, "_parameter_overrides", {}).get(name)
    return None if param is None else param.value


def safety_specs(node: str) -> tuple[ParamSpec, ...]:
    """The ``safety.*`` parameters of ``node`` (``"*"``: every node's), with unit and range.

    Values, ranges and their reasons: ``fish_system.safety.SAFETY_PARAMS`` (docs/safety.md).
    """
    return tuple(
        ParamSpec(p.name, p.default, p.why, p.unit, p.lo, p.hi)
        for p in SAFETY_PARAMS
        if p.nodes == node
    )


#: Parameters every fish node declares (the ``/**`` section of the run's parameters file,
#: fish_system.ros_params). Ranges: the scenario schema's (fish_system.scenario).
COMMON_PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec(
        "fish_params_file",
        "",
        "FishParams YAML shared by every node ('' = the packaged fish_params.yaml)",
    ),
    ParamSpec("control_rate", 100.0, "control rate", "Hz", 10.0, 1000.0),
    ParamSpec("duration", 30.0, "run length (the plant stops after it)", "s", 0.0, 3600.0),
    ParamSpec(
        "lockstep",
        True,
        "true: simulated time, step k waits for all its inputs "
        "(joined on header stamps); false: real time, latest inputs",
    ),
    ParamSpec(
        "expect_recorder",
        False,
        "a recorder is part of the graph: writers also wait for its subscriptions before step 0",
    ),
    ParamSpec(
        "controller",
        "dob_asmc",
        f"control law of the graph (decides who reads the pose): one of {', '.join(REGISTRY)}",
    ),
    *safety_specs("*"),  # the state validation's bounds (rule V, T)
)


# --- the node base -------------------------------------------------------------------------------
class Output:
    """A raw publisher of one topic: ``send(ns, a, b, c)`` packs the planar values."""

    __slots__ = ("codec", "pack", "pub", "spec")

    def __init__(self, pub: Publisher, spec: TopicSpec) -> None:
        self.pub = pub
        self.spec = spec
        self.codec = PlanarCodec(spec)
        self.pack = self.codec.pack

    def send(self, ns: int, a: float, b: float, c: float) -> None:
        """Publish planar values (a, b, c) stamped ``ns`` [ns] as one CDR message."""
        self.pub.publish(self.pack(ns, a, b, c))


class FishNode(Node):
    """Common parameters, the scenario, raw endpoints and the start gate.

    Start gate: every publisher waits until it is matched with all the subscriptions the graph
    table gives it (:func:`fish_msgs_py.graph.readers`), every other subscription until it is
    matched with its publisher. Only then does a node create its subscriptions of the state
    topics (pose, twist). The plant, whose own gate counts exactly those state subscriptions,
    therefore publishes step 0 only once every endpoint of the graph is matched (the plant's
    own inputs included): no sample of the run is published into an unmatched writer.

    Subclasses set ``SPEC``, create their endpoints with :meth:`add_output` /
    :meth:`add_input` in ``__init__`` and override :meth:`on_ready`.

    Keyword arguments go to ``rclpy.node.Node`` (``context=``, ``parameter_overrides=`` ...).
    """

    SPEC: ClassVar[NodeSpec]
    #: Node-specific parameters (declared after the common ones).
    EXTRA_PARAMS: ClassVar[tuple[ParamSpec, ...]] = ()
    #: How long the start gate waits before it logs what it still waits for.
    GATE_WARN_S: ClassVar[float] = 10.0
    #: What the node does with a step whose input was refused (for the error message).
    HOLD_ACTION: ClassVar[str] = "holding the last valid output"

    def __init__(
        self, node_name: str | None = None, *, namespace: str = NAMESPACE, **kwargs: Any
    ) -> None:
        """Declare the common and the node's parameters; set up the start gate."""
        super().__init__(node_name or self.SPEC.name, namespace=namespace, **kwargs)
        values = {s.name: declare(self, s) for s in COMMON_PARAMS}
        controller = str(values["controller"])
        if controller not in REGISTRY:
            raise FishConfigError(
                f"{self.get_fully_qualified_name()}: parameter controller = {controller!r} is "
                f"not a known control law: must be one of {', '.join(REGISTRY)}"
            )
        for s in (*self.EXTRA_PARAMS, *self.extra_params(controller)):
            values[s.name] = declare(self, s)
        unknown = sorted(n for n in self._parameter_overrides if not self.has_parameter(n))
        if unknown:
            raise FishConfigError(
                f"{self.get_fully_qualified_name()}: unknown parameter(s) {', '.join(unknown)} "
                f"(a typo, or meant for another node); this node declares: "
                f"{', '.join(sorted(values))}"
            )
        self.param_values: dict[str, Any] = values
        self.lockstep: bool = bool(values["lockstep"])
        self.expect_recorder: bool = bool(values["expect_recorder"])
        #: the control law reads the pose (a baseline): the controller joins pose topics too
        self.pose_controller = REGISTRY[controller].needs_pose
        self.rate = float(values["control_rate"])
        self.grid = StepGrid(self.rate)
        self.dt = self.grid.dt
        self.n_steps = int(round(float(values["duration"]) * self.rate))
        self.ready = False
        self.bad_inputs = 0
        self._gate_pubs: list[tuple[Publisher, int, TopicSpec]] = []
        self._gate_subs: list[tuple[Subscription, TopicSpec]] = []
        self._deferred: list[tuple[TopicSpec, Callable[[bytes], None], int | None]] = []
        self._gate_t0 = time.monotonic()
        self._gate_warned = False
        self._gate_timer = self.create_timer(
            0.01, self._check_gate, clock=RclClock(clock_type=ClockType.STEADY_TIME)
        )

    def extra_params(self, controller: str) -> tuple[ParamSpec, ...]:
        """Parameters that depend on the control law (the gains of the controller node)."""
        return ()

    @property
    def safety_limits(self) -> SafetyLimits:
        """The safety numbers of this node: the defaults with its ``safety.*`` parameters.

        Raises:
            FishConfigError: a timeout shorter than 2 control periods (real time).
        """
        if self._safety_limits is None:
            rate = None if self.lockstep else self.rate
            try:
                self._safety_limits = limits_of(self.param_values, rate)
            except ValueError as exc:
                raise FishConfigError(f"{self.get_fully_qualified_name()}: {exc}") from None
        return self._safety_limits

    _safety_limits: SafetyLimits | None = None

    @property
    def fish_params(self) -> FishParams:
        """The shared FishParams of ``fish_params_file`` (loaded on first use)."""
        if self._fish_params is None:
            self._fish_params = fish_params_of(self.param_values)
        return self._fish_params

    _fish_params: FishParams | None = None

    # --- endpoints --------------------------------------------------------------------------
    def add_output(self, spec: TopicSpec, *, wait: bool = True) -> Output:
        """A raw publisher of ``spec``; with ``wait`` the start gate counts its readers."""
        pub = self._create_writer(spec)
        if wait:
            n = readers(
                spec,
                recorder=self.expect_recorder,
                disturbance=self.lockstep,
                pose_controller=self.pose_controller,
            )
            self._gate_pubs.append((pub, n, spec))
        return Output(pub, spec)

    def _create_writer(self, spec: TopicSpec) -> Publisher:
        """The publisher of ``spec``, with the contract's writer history (QosSpec.writer_depth)."""
        return self.create_publisher(
            MSG_TYPES[spec.msg_type],
            relative_name(spec),
            topic_qos_profile(spec, spec.qos.writer_depth),
        )

    def add_time_output(self, spec: TopicSpec) -> tuple[Publisher, ClockCodec]:
        """A publisher of a ``rosgraph_msgs/Clock``-typed topic (no start gate)."""
        return self._create_writer(spec), ClockCodec()

    def add_clock_output(self) -> tuple[Publisher, ClockCodec]:
        """The /clock publisher (nobody waits for it: nodes join on stamps, not on /clock)."""
        return self.add_time_output(CLOCK)

    def add_input(
        self,
        spec: TopicSpec,
        callback: Callable[[bytes], None],
        *,
        wait: bool = True,
        defer: bool | None = None,
        depth: int | None = None,
    ) -> None:
        """A raw subscription of ``spec`` (callback gets CDR bytes).

        State topics are subscribed only once the gate opens (``defer``, default: the topic is
        pose or twist); other inputs at once, and with ``wait`` the gate waits for their writer.
        """
        if defer is None:
            defer = spec in STATE_TOPICS
        if defer:
            self._deferred.append((spec, callback, depth))
            return
        sub = self._subscribe(spec, callback, depth)
        if wait:
            self._gate_subs.append((sub, spec))

    def _subscribe(
        self, spec: TopicSpec, callback: Callable[[bytes], None], depth: int | None
    ) -> Subscription:
        return self.create_subscription(
            MSG_TYPES[spec.msg_type],
            relative_name(spec),
            callback,
            topic_qos_profile(spec, depth),
            raw=True,
        )

    # --- the start gate ---------------------------------------------------------------------
    def gate_missing(self) -> list[str]:
        """What the start gate still waits for, one phrase per endpoint."""
        out = []
        for pub, n, spec in self._gate_pubs:
            have = pub.get_subscription_count()
            if have < n:
                out.append(f"{spec.name}: {have} of {n} subscribers")
        for sub, spec in self._gate_subs:
            if sub.get_publisher_count() < 1:
                out.append(f"{spec.name}: no publisher")
        return out

    def _check_gate(self) -> None:
        if self.ready:
            return
        missing = self.gate_missing()
        if missing:
            if not self._gate_warned and time.monotonic() - self._gate_t0 > self.GATE_WARN_S:
                self._gate_warned = True
                self.get_logger().warning("still waiting for peers: " + "; ".join(missing))
            return
        self.ready = True
        self._gate_timer.cancel()
        for spec, callback, depth in self._deferred:
            self._subscribe(spec, callback, depth)
        self._deferred.clear()
        self.on_ready()

    def on_ready(self) -> None:
        """Called once when every endpoint of this node is matched (state topics subscribed)."""

    # --- keys: the step index in lockstep, the stamp in real time ----------------------------
    def key_of(self, ns: int) -> int:
        """Join key of stamp ``ns``: the step k in lockstep (ValueError off the grid), else ns."""
        return self.grid.k(ns) if self.lockstep else ns

    def stamp_of(self, key: int) -> int:
        """Stamp [ns] of join key ``key``."""
        return self.grid.ns(key) if self.lockstep else key

    #: Real time: the run's time origin [ns] in the plant's time base (the graph's arm,
    #: fish_msgs_py.topics.ARM); None until armed. Lockstep: 0.
    origin_ns: int | None = 0

    def time_of(self, key: int) -> float:
        """Time [s] the blocks get for key ``key``.

        Lockstep: k * dt as in the core loop; real time: the time since the arm's origin,
        (ns - origin) / 1e9.
        """
        return key * self.dt if self.lockstep else (key - (self.origin_ns or 0)) / 1e9

    # --- input checks -----------------------------------------------------------------------
    def unpack(
        self, codec: PlanarCodec, raw: bytes
    ) -> tuple[int, tuple[float, float, float] | None]:
        """(stamp [ns], (a, b, c)) of a received message; values None if not finite.

        A message that does not decode at all gives stamp -1 (the caller drops it). Either
        case logs an error (at most once a second) naming the topic, field and value.
        """
        try:
            ns, a, b, c = codec.unpack(raw)
        except ValueError as exc:
            self.bad_inputs += 1
            self.get_logger().error(
                f"{codec.spec.name}: dropped a message that does not decode: {exc}",
                throttle_duration_sec=1.0,
            )
            return -1, None
        if ns < 0:
            self.bad_inputs += 1
            self.get_logger().error(
                f"{codec.spec.name}: dropped a message stamped {ns} ns (< 0)",
                throttle_duration_sec=1.0,
            )
            return -1, None
        if math.isfinite(a) and math.isfinite(b) and math.isfinite(c):
            return ns, (a, b, c)
        self.bad_inputs += 1
        field = next(
            f"{name} = {v!r}" for name, v in zip(codec.fields, (a, b, c)) if not math.isfinite(v)
        )
        self.get_logger().error(
            f"{codec.spec.name} at t = {ns / 1e9:.3f} s: {field} is not finite; "
            f"{self.HOLD_ACTION}",
            throttle_duration_sec=1.0,
        )
        return ns, None

    def report(self, what: str) -> None:
        """Log a refused step (at most once a second)."""
        self.bad_inputs += 1
        self.get_logger().error(what, throttle_duration_sec=1.0)

    # --- /diagnostics -----------------------------------------------------------------------
    #: The node's refusals by reason (fish_system.safety.REASONS), set by nodes that validate.
    refusals: dict[str, int] | None = None
    #: The node's latched fault (docs/safety.md), None while healthy.
    fault: str | None = None
    #: When it latched (time.monotonic() [s]), None while healthy.
    fault_at: float | None = None

    def enable_diagnostics(self, period: float = 1.0) -> None:
        """Publish its DiagnosticStatus on /diagnostics every ``period`` s (and on faults)."""
        self._diag_pub = self.create_publisher(
            MSG_TYPES[DIAGNOSTICS.msg_type], DIAGNOSTICS.name, qos_profile(DIAGNOSTICS.qos)
        )
        self._diag_timer = self.create_timer(
            period, self.publish_diagnostics, clock=RclClock(clock_type=ClockType.STEADY_TIME)
        )

    def publish_diagnostics(self) -> None:
        """One DiagnosticArray with this node's status: fault, refusals by reason, counters."""
        pub = getattr(self, "_diag_pub", None)
        if pub is None:
            return
        refusals = self.refusals or {}
        values = {r: int(refusals.get(r, 0)) for r in REASONS}
        values["bad_inputs"] = self.bad_inputs
        values.update(self.diagnostic_values())
        if self.fault is not None:
            level, message = DiagnosticStatus.ERROR, f"failsafe: {self.fault}"
        elif self.bad_inputs:
            level, message = DiagnosticStatus.WARN, f"{self.bad_inputs} inputs refused"
        else:
            level, message = DiagnosticStatus.OK, "ok"
        status = DiagnosticStatus(
            level=level,
            name=self.get_fully_qualified_name(),
            message=message,
            hardware_id="fish",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()]
            + [
                KeyValue(key="fault", value=self.fault or ""),
                # when the fault latched, time.monotonic() of this host [s] ("" if none)
                KeyValue(
                    key="fault_at_monotonic",
                    value="" if self.fault_at is None else repr(self.fault_at),
                ),
            ],
        )
        msg = MSG_TYPES[DIAGNOSTICS.msg_type]()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [status, *self.extra_statuses()]
        try:
            pub.publish(msg)
        except Exception:  # noqa: BLE001 - the context may be shutting down
            pass

    def diagnostic_values(self) -> dict[str, Any]:
        """Counters a node adds to its own status's values (default none)."""
        return {}

    def extra_statuses(self) -> list[DiagnosticStatus]:
        """Statuses a node adds to its diagnostics (a watch that fired); default none."""
        return []

    def watch_status(self, level: bytes, watch: str, message: str) -> DiagnosticStatus:
        """A status named ``<node>/<watch>`` with ``message`` (for :meth:`extra_statuses`)."""
        return DiagnosticStatus(
            level=level,
            name=f"{self.get_fully_qualified_name()}/{watch}",
            message=message,
            hardware_id="fish",
        )


# --- processes -----------------------------------------------------------------------------------
class ShutdownRequest:
    """SIGINT / SIGTERM -> a flag the spin loop polls (rclpy's own handlers are not installed).

    A second signal raises KeyboardInterrupt, so a hung shutdown can still be interrupted.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        #: the spin slice to end when a signal comes (``spin_until(slices=True)``)
        self.wake: Future | None = None

    def install(self, signals: Iterable[int] = (signal.SIGINT, signal.SIGTERM)) -> None:
        """Make ``signals`` set the flag (replaces their handlers in this process)."""
        for s in signals:
            signal.signal(s, self._handle)

    def _handle(self, signum: int, _frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum
        end_slice(self)  # the spin slice returns now, not at its timeout

    @property
    def requested(self) -> bool:
        """True once a signal has arrived."""
        return self.signum is not None


def spin_until(
    executor: Any,
    context: Context,
    stop: Callable[[], bool],
    *,
    slices: bool = False,
    request: ShutdownRequest | None = None,
) -> None:
    """``while rclpy.ok(): executor.spin_once(timeout_sec=0.1)`` until ``stop()``.

    (The EventsExecutor's ``spin()`` does not return on an external shutdown; this loop does.)

    ``slices`` (lockstep, where nothing in this process runs on the wall clock): spin in slices
    of 0.1 s instead, each one ``spin_until_future_complete`` on a fresh future, in which the
    executor runs the slice's events in its own loop where ``spin_once`` comes back to Python
    after every one (~25 events a step in the graph, ~10 us of CPU each; issue 13). rclpy
    7.1.5's EventsExecutor ends such a slice at its timeout only once its queue is empty
    (measured: with one executor for the whole graph, the inprocess engine, a 10 ms slice ran a
    0.46 s run), so slices are for a process whose queue empties between steps, and
    ``request`` (this process's signal flag) ends the current slice from the signal handler.
    Real time keeps one event per call: its safety timers (docs/safety.md) must not wait.
    """
    while context.ok() and not stop():
        if slices:
            spin_slice(executor, 0.1, *([request] if request is not None else []))
        else:
            executor.spin_once(timeout_sec=0.1)


def spin_slice(executor: Any, timeout_sec: float, *holders: Any) -> None:
    """One slice of ``spin_until(slices=True)``: spin on a fresh future for ``timeout_sec``.

    Each of ``holders`` gets the future as its ``wake``; :func:`end_slice` on any of them
    ends the slice at once.
    """
    wake = Future()
    for holder in holders:
        holder.wake = wake
    executor.spin_until_future_complete(wake, timeout_sec=timeout_sec)


def end_slice(holder: Any) -> None:
    """End the spin slice whose future ``holder.wake`` is (if one is running)."""
    wake = holder.wake
    if wake is not None and not wake.done():
        wake.set_result(True)


def make_executor(context: Context | None = None) -> Any:
    """The EventsExecutor (the MultiThreadedExecutor of rclpy 7.1.6 must not be used)."""
    return EventsExecutor(context=context)


def freeze_heap() -> None:
    """Collect once, then move every object alive to the GC's permanent generation.

    With numpy, scipy and rclpy loaded a full (generation 2) collection takes about 14 ms;
    Python starts one now and then on its own, which in real time shows up as a missed
    control deadline. After start-up nothing of that heap is garbage: freezing it leaves the
    collector only the young objects of the control loop (microseconds).
    """
    gc.collect()
    gc.freeze()


def run_node_main(
    factory: Callable[[], Node],
    prog: str,
    args: list[str] | None = None,
    on_stop: Callable[[Any], None] | None = None,
) -> int:
    """Body of a node's ``main()``: init, spin until SIGINT/SIGTERM, shut down.

    ``on_stop(node)`` runs first when the node stops, before the publishers are flushed (the
    serial bridge stops the fish there); a second signal during it or the flush ends at once.

    Returns the exit code: 0 after a signal, 2 if a parameter or the scenario is invalid (the
    message names value and limit), 1 on any other error (with its traceback).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    stop = ShutdownRequest()
    stop.install()
    node = None
    code = 0
    try:
        try:
            node = factory()
        except ValueError as exc:  # FishConfigError, InfeasibleTrajectoryError, NonFiniteError
            print(f"{prog}: error: {exc}", file=sys.stderr, flush=True)
            return 2
        executor = make_executor()
        executor.add_node(node)
        freeze_heap()
        spin_until(
            executor,
            rclpy.get_default_context(),
            lambda: stop.requested,
            slices=bool(getattr(node, "lockstep", False)),
            request=stop,
        )
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # noqa: BLE001 - report, exit non-zero
        traceback.print_exc()
        code = 1
    finally:
        if node is not None:
            try:
                if on_stop is not None:
                    on_stop(node)
                if stop.signum == signal.SIGINT:  # an orderly stop (fish-run's); SIGTERM,
                    flush_publishers(node)  # also the parent-death signal, ends at once
            except KeyboardInterrupt:  # a second signal: stop now
                pass
            finally:
                node.destroy_node()
        rclpy.try_shutdown()
    return code


#: Longest wait for the readers' acknowledgements when a node stops [s] (below the
#: orchestrator's 5 s between SIGINT and SIGKILL, GraphOptions.stop_timeout).
FLUSH_TIMEOUT_S = 2.0


def flush_publishers(node: Node, timeout_s: float = FLUSH_TIMEOUT_S) -> bool:
    """Wait until every reliable reader acknowledged what ``node`` published (or timeout).

    A publisher destroyed with samples not yet acknowledged drops them: a recorder that is
    behind would lose the last steps of the run. True if everything was acknowledged.
    """
    deadline = time.monotonic() + timeout_s
    done = True
    for pub in list(node.publishers):
        left = deadline - time.monotonic()
        try:
            done = pub.wait_for_all_acked(Duration(seconds=max(left, 0.0))) and done
        except Exception:  # noqa: BLE001 - stopping anyway (context gone, publisher destroyed)
            return False
    return done
