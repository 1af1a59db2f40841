"""The topic contract: names, message types, frames, QoS, content and units of every topic.

Defined once here and imported by both ends of every topic (publisher node, subscriber node,
bag recorder, bag reader, plots). Plain data only: no rclpy import; a ``*_node.py`` module turns
a :class:`QosSpec` into an ``rclpy.qos.QoSProfile``.

Conventions shared by all topics:

- Every header stamp is the time since the start of the run (simulated time) in lockstep; in
  real time the plant's own clock (any that advances), made the run's time base by the
  graph's arm (:data:`ARM`; docs/safety.md).
- All messages of one control step carry the same stamp, so consumers join on stamps.
- All topics are reliable, volatile, keep-last depth 10 for readers and 1000 for writers, also
  the sensor-style state topics: a lockstep simulation and its recording must not drop a
  sample.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

#: Inertial frame: x, y span the horizontal plane; yaw psi is the rotation about its z axis.
WORLD = "world"
#: Body frame at the fish's centre, x forward (surge u), y sideways (sway v).
BASE_LINK = "base_link"
#: Caudal-fin frame: the fin command is expressed there.
CAUDAL_FIN = "caudal_fin"

#: Message type names (ROS 2 interface names, as used by rosbag2 and rosidl).
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST_STAMPED = "geometry_msgs/msg/TwistStamped"
WRENCH_STAMPED = "geometry_msgs/msg/WrenchStamped"
VECTOR3_STAMPED = "geometry_msgs/msg/Vector3Stamped"
CLOCK_MSG = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
STRING_MSG = "std_msgs/msg/String"

Reliability = Literal["reliable", "best_effort"]
Durability = Literal["volatile"]


@dataclass(frozen=True)
class QosSpec:
    """QoS of a topic as plain data (turned into an rclpy ``QoSProfile`` by the nodes).

    Attributes:
        reliability: ``"reliable"`` or ``"best_effort"``.
        durability: only ``"volatile"`` is used in this project (the one latched topic, the
            graph's arm, is named in :data:`LATCHED_TOPICS`).
        depth: keep-last history depth of the subscribers, >= 1.
        deadline_s: expected maximum period between messages [s], or ``None`` for no deadline.
        writer_depth: keep-last history depth of the publishers, >= 1. A reliable keep-last
            writer drops its oldest sample when its history is full, acknowledged or not, so
            this bounds how far a reader that falls behind (the recorder, off the control loop)
            can catch up without losing a sample (see ``DEFAULT_QOS``).
    """

    reliability: Reliability = "reliable"
    durability: Durability = "volatile"
    depth: int = 10
    deadline_s: float | None = None
    writer_depth: int = 1000

    def __post_init__(self) -> None:
        """Reject values no ROS QoS profile can hold."""
        if self.reliability not in ("reliable", "best_effort"):
            msg = f"reliability {self.reliability!r} must be 'reliable' or 'best_effort'"
            raise ValueError(msg)
        if self.durability != "volatile":
            msg = f"durability {self.durability!r} must be 'volatile'"
            raise ValueError(msg)
        for name in ("depth", "writer_depth"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                msg = f"{name} {value!r} must be an integer >= 1"
                raise ValueError(msg)
        if self.deadline_s is not None and not (0.0 < self.deadline_s < float("inf")):
            msg = f"deadline_s {self.deadline_s!r} must be None or a finite value > 0 s"
            raise ValueError(msg)


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract.

    Attributes:
        name: absolute topic name, e.g. ``/fish/state/pose``.
        msg_type: ROS 2 interface name, e.g. ``geometry_msgs/msg/PoseStamped``.
        frame_id: ``header.frame_id`` every message on the topic carries (``""`` if no header).
        qos: QoS offered by the publisher and requested by the subscribers.
        content: which message fields carry which quantity.
        units: units of those quantities.
    """

    name: str
    msg_type: str
    frame_id: str
    qos: QosSpec
    content: str
    units: str

    def __post_init__(self) -> None:
        """Reject names that are not absolute ROS topic names."""
        if not self.name.startswith("/") or self.name.endswith("/") or " " in self.name:
            msg = f"topic name {self.name!r} must be absolute, without trailing '/' or spaces"
            raise ValueError(msg)
        if self.msg_type.count("/") != 2:
            msg = f"msg_type {self.msg_type!r} must look like 'pkg/msg/Type'"
            raise ValueError(msg)


#: QoS of every topic of the fish graph: reliable, volatile, readers keep the last 10,
#: writers the last 1000. With writers at 10, a lockstep run on the 2-core machine under load
#: (two busy-loop processes beside the graph) lost 11 % of every topic in the bag and then
#: stalled: the recorder fell more than 10 samples behind, and Fast DDS's keep-last writer
#: overwrote the samples it had not acknowledged yet. 1000 samples are 1.7 s of a lockstep run
#: at 6x real time and 10 s in real time; the history is allocated as it fills.
DEFAULT_QOS = QosSpec(
    reliability="reliable", durability="volatile", depth=10, writer_depth=1000, deadline_s=None
)

POSE = TopicSpec(
    name="/fish/state/pose",
    msg_type=POSE_STAMPED,
    frame_id=WORLD,
    qos=DEFAULT_QOS,
    content="position.x = x, position.y = y, orientation = yaw psi as a quaternion about z",
    units="m, m, rad",
)
TWIST = TopicSpec(
    name="/fish/state/twist",
    msg_type=TWIST_STAMPED,
    frame_id=BASE_LINK,
    qos=DEFAULT_QOS,
    content="linear.x = u (surge), linear.y = v (sway), angular.z = r (yaw rate); "
    "velocity through the water",
    units="m/s, m/s, rad/s",
)
REF_POSE = TopicSpec(
    name="/fish/reference/pose",
    msg_type=POSE_STAMPED,
    frame_id=WORLD,
    qos=DEFAULT_QOS,
    content="position.x = x_d, position.y = y_d, orientation = psi_d as a quaternion about z",
    units="m, m, rad",
)
REF_TWIST = TopicSpec(
    name="/fish/reference/twist",
    msg_type=TWIST_STAMPED,
    frame_id=BASE_LINK,
    qos=DEFAULT_QOS,
    content="linear.x = u_r (reference surge), angular.z = r_r (reference yaw rate)",
    units="m/s, rad/s",
)
WRENCH = TopicSpec(
    name="/fish/control/wrench",
    msg_type=WRENCH_STAMPED,
    frame_id=BASE_LINK,
    qos=DEFAULT_QOS,
    content="virtual control tau: force.x = tau_u, force.y = tau_v, torque.z = tau_r",
    units="N, N, N m",
)
FIN = TopicSpec(
    name="/fish/fin/command",
    msg_type=VECTOR3_STAMPED,
    frame_id=CAUDAL_FIN,
    qos=DEFAULT_QOS,
    content="vector.x = frequency f, vector.y = bias delta0, vector.z = amplitude deltaA",
    units="Hz, rad, rad",
)
DIST_HAT = TopicSpec(
    name="/fish/observer/disturbance",
    msg_type=WRENCH_STAMPED,
    frame_id=BASE_LINK,
    qos=DEFAULT_QOS,
    content="disturbance estimate d_hat: force.x, force.y, torque.z",
    units="N, N, N m",
)
CURRENT_HAT = TopicSpec(
    name="/fish/observer/current",
    msg_type=TWIST_STAMPED,
    frame_id=WORLD,
    qos=DEFAULT_QOS,
    content="water-current estimate: linear.x, linear.y",
    units="m/s, m/s",
)
DIST_TRUE = TopicSpec(
    name="/fish/truth/disturbance",
    msg_type=WRENCH_STAMPED,
    frame_id=BASE_LINK,
    qos=DEFAULT_QOS,
    content="injected disturbance d: force.x, force.y, torque.z",
    units="N, N, N m",
)
CURRENT_TRUE = TopicSpec(
    name="/fish/truth/current",
    msg_type=TWIST_STAMPED,
    frame_id=WORLD,
    qos=DEFAULT_QOS,
    content="injected water current: linear.x, linear.y",
    units="m/s, m/s",
)
#: Issue 9 (acquisition): the guidance's phase and reference clock, one message per step.
REF_PHASE = TopicSpec(
    name="/fish/reference/phase",
    msg_type=VECTOR3_STAMPED,
    frame_id=WORLD,
    qos=DEFAULT_QOS,
    content="vector.x = phase (0 acquiring, 1 tracking, 2 diverged, 3 acquisition failed), "
    "vector.y = time the reference clock started t_c (-1 until it starts), "
    "vector.z = reference (path) time t_ref",
    units="-, s, s",
)
#: The tail as the fin servo measures it (FISH_TAIL of the serial link, docs/serial_protocol.md;
#: the simulated plant publishes its servo's), at TAIL_STATE_RATE, stamped with the time of the
#: measurement in the state's time base. Read by the tail-phase observer (``observer_fin_phase``,
#: docs/design.md 5a), which corrects its servo model by it. Not a control step's topic (not in
#: ALL_TOPICS: no start gate waits for it, no step's completeness counts it), but recorded
#: (RECORDED_TOPICS) as it comes, so a bag keeps the servo's tail for fish-identify's servo fit.
TAIL_STATE = TopicSpec(
    name="/fish/fin/state",
    msg_type=VECTOR3_STAMPED,
    frame_id=CAUDAL_FIN,
    qos=DEFAULT_QOS,
    content="vector.x = tail phase phi (Eq 36) in [0, 2 pi), vector.y = frequency f, "
    "vector.z = bias delta0 the servo is at",
    units="rad, Hz, rad",
)
#: Rate of TAIL_STATE [Hz]: FISH_TAIL's rate on the serial link (docs/serial_protocol.md).
TAIL_STATE_RATE = 10.0


def tail_state_every(rate: float) -> int:
    """Control steps at ``rate`` [Hz] between two measured tails (TAIL_STATE_RATE)."""
    return max(1, round(rate / TAIL_STATE_RATE))


#: Simulated time. Not in ALL_TOPICS. Published reliable: a reliable publisher also matches
#: rclpy's own best-effort /clock subscription.
CLOCK = TopicSpec(
    name="/clock",
    msg_type=CLOCK_MSG,
    frame_id="",
    qos=DEFAULT_QOS,
    content="clock = time since run start (no header)",
    units="s",
)

#: Flow control of a lockstep run with a recorder (not recorded itself): the recorder
#: publishes the stamp of the last control step it has written on every topic, every
#: ``RECORD_PROGRESS_EVERY`` steps, and the lockstep plant does not run more than
#: ``RECORD_MAX_AHEAD`` steps ahead of it. Without it the recorder, off the control loop, fell
#: more than the writers' 1000 samples behind on a loaded 2-core machine and the bag lost steps.
RECORD_PROGRESS = TopicSpec(
    name="/fish/record/progress",
    msg_type=CLOCK_MSG,
    frame_id="",
    qos=DEFAULT_QOS,
    content="clock = stamp of the last control step recorded on every topic (no header)",
    units="s",
)
#: Steps between two progress messages of the recorder.
RECORD_PROGRESS_EVERY = 20
#: Steps the lockstep plant may run ahead of the recorder's progress: half the writers' history
#: (DEFAULT_QOS.writer_depth), so no sample is overwritten before the recorder has it.
RECORD_MAX_AHEAD = 500

#: Health of every node (ROS convention: absolute ``/diagnostics``, one DiagnosticStatus per
#: node named after it): level OK / WARN / ERROR, the latched fault, the refused inputs by
#: reason (fish_system.safety.REASONS). Published once a second and at once on a fault. Not
#: recorded (not in ALL_TOPICS): the bag keeps the control topics, metrics.json the faults.
DIAGNOSTICS = TopicSpec(
    name="/diagnostics",
    msg_type=DIAGNOSTIC_ARRAY,
    frame_id="",
    qos=DEFAULT_QOS,
    content="status[]: name = node, level, message, values = counters and the fault",
    units="-",
)
#: The orchestrator's stop (fish-run on a node failure or a signal, docs/safety.md rule O):
#: data = the reason. The controller latches its failsafe (neutral command) and the plant its
#: neutral on it; a bridge should do the same. Not recorded.
SAFETY_STOP = TopicSpec(
    name="/fish/safety/stop",
    msg_type=STRING_MSG,
    frame_id="",
    qos=DEFAULT_QOS,
    content="data = why the graph is being stopped",
    units="-",
)

#: The graph's arm (docs/safety.md, time base): fish-run publishes it once, in real time, when
#: every node listens to the state and a first state has arrived; clock = the stamp of that
#: state, the run's time origin in the plant's own time base (ROS-clock epoch, sim time or a
#: bridge's monotonic clock). Real-time nodes start stepping then, with t = stamp - origin;
#: the recorder writes stamps relative to it. Latched (transient local, LATCHED_TOPICS): a
#: node that starts late still gets it. Not recorded; lockstep has no arm (origin 0).
ARM = TopicSpec(
    name="/fish/safety/arm",
    msg_type=CLOCK_MSG,
    frame_id="",
    qos=QosSpec(depth=1, writer_depth=1),
    content="clock = the time origin (stamp of the first state of the run) (no header)",
    units="s",
)

#: Topics whose writer keeps its last sample for readers that match later (transient local
#: durability, on top of their QosSpec).
LATCHED_TOPICS: tuple[TopicSpec, ...] = (ARM,)

#: SAFETY_STOP's data at the normal end of a real-time run (nodes latch without an error).
END_OF_RUN = "end of run"

#: Every topic of the fish graph, in contract order (CLOCK excluded).
ALL_TOPICS: tuple[TopicSpec, ...] = (
    POSE,
    TWIST,
    REF_POSE,
    REF_TWIST,
    WRENCH,
    FIN,
    DIST_HAT,
    CURRENT_HAT,
    DIST_TRUE,
    CURRENT_TRUE,
    REF_PHASE,
)

#: What a bag holds: every control topic, and the measured tail at its own 10 Hz (recorded as
#: it arrives; a plant that sends none leaves that topic empty).
RECORDED_TOPICS: tuple[TopicSpec, ...] = (*ALL_TOPICS, TAIL_STATE)

_BY_NAME: dict[str, TopicSpec] = {
    spec.name: spec
    for spec in (*ALL_TOPICS, CLOCK, RECORD_PROGRESS, DIAGNOSTICS, SAFETY_STOP, ARM, TAIL_STATE)
}


def topic_by_name(name: str) -> TopicSpec:
    """Return the spec of topic ``name`` (any of ALL_TOPICS or CLOCK).

    Raises:
        KeyError: ``name`` is not part of the contract; the message lists the known names.
    """
    try:
        return _BY_NAME[name]
    except KeyError:
        msg = f"unknown topic {name!r}; known topics: {', '.join(_BY_NAME)}"
        raise KeyError(msg) from None
