"""The contract's messages in rclpy: message classes, QoS profiles, numpy <-> geometry_msgs.

- :data:`MSG_TYPES`: the rclpy class of each contract message type.
- :func:`qos_profile`: a contract :class:`~fish_msgs_py.topics.QosSpec` as an rclpy
  ``QoSProfile``.
- numpy <-> geometry_msgs conversions driven by the field layouts of the contract
  (:mod:`fish_msgs_py.layouts`): :func:`to_msg` / :func:`from_msg` of a topic, and
  ``to_pose_stamped`` / ``from_pose_stamped`` ... of a type (:class:`StampedConverter`);
  stamps through :mod:`fish_msgs_py.convert`. What a plant bridge written in Python would use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String

from fish_msgs_py.convert import NS_PER_S, check_finite, seconds_from_stamp, stamp_from_seconds
from fish_msgs_py.layouts import (
    POSE_LAYOUT,
    TWIST_LAYOUT,
    VECTOR3_LAYOUT,
    WRENCH_LAYOUT,
    MessageLayout,
    get_fields,
    set_field,
)
from fish_msgs_py.topics import (
    BASE_LINK,
    CAUDAL_FIN,
    CLOCK_MSG,
    DIAGNOSTIC_ARRAY,
    LATCHED_TOPICS,
    POSE_STAMPED,
    STRING_MSG,
    TWIST_STAMPED,
    VECTOR3_STAMPED,
    WORLD,
    WRENCH_STAMPED,
    QosSpec,
    TopicSpec,
)

#: rclpy message class of each contract type name.
MSG_TYPES: dict[str, type] = {
    POSE_STAMPED: PoseStamped,
    TWIST_STAMPED: TwistStamped,
    WRENCH_STAMPED: WrenchStamped,
    VECTOR3_STAMPED: Vector3Stamped,
    CLOCK_MSG: Clock,
    DIAGNOSTIC_ARRAY: DiagnosticArray,
    STRING_MSG: String,
}


# --- QoS -----------------------------------------------------------------------------------------
def qos_profile(spec: QosSpec, depth: int | None = None) -> QoSProfile:
    """The rclpy profile of a contract QoS (``depth`` replaces the history depth if given)."""
    profile = QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth if depth is not None else spec.depth,
        reliability=(
            ReliabilityPolicy.RELIABLE
            if spec.reliability == "reliable"
            else ReliabilityPolicy.BEST_EFFORT
        ),
        durability=DurabilityPolicy.VOLATILE,
    )
    if spec.deadline_s is not None:
        profile.deadline = Duration(nanoseconds=round(spec.deadline_s * NS_PER_S))
    return profile


def topic_qos_profile(topic: TopicSpec, depth: int | None = None) -> QoSProfile:
    """:func:`qos_profile` of ``topic``'s QoS, transient local for a latched topic (the arm)."""
    profile = qos_profile(topic.qos, depth)
    if topic in LATCHED_TOPICS:
        profile.durability = DurabilityPolicy.TRANSIENT_LOCAL
    return profile


# --- numpy <-> geometry_msgs ---------------------------------------------------------------------
class StampedConverter:
    """numpy <-> rclpy message of one stamped type, ``setattr`` / ``getattr`` along its layout.

    The planar values (a, b, c) and the fields carrying them are those of the type's
    :class:`~fish_msgs_py.layouts.MessageLayout`, the same the raw codec and the bag writer
    use, so ``serialize_message(converter.to_msg(...))`` holds the codec's bytes.

    Args:
        layout: layout of a type with planar values (not Clock).
        frame_id: ``header.frame_id`` :meth:`to_msg` writes unless given another.

    Raises:
        ValueError: the layout has no planar values.
    """

    def __init__(self, layout: MessageLayout, frame_id: str) -> None:
        """Bind the converter to ``layout`` and its default frame."""
        frame_path = layout.frame_id
        if not layout.planar or frame_path is None:
            msg = f"{layout.msg_type} carries no stamped planar values (a, b, c)"
            raise ValueError(msg)
        self._frame_path = frame_path
        self.layout = layout
        self.frame_id = frame_id
        self.msg_class = MSG_TYPES[layout.msg_type]

    def to_msg(self, t: float, values: Sequence[float], frame_id: str | None = None) -> Any:
        """The message at t [s since run start] with planar ``values`` (a, b, c).

        Raises:
            NonFiniteError: a value is not finite (named ``pose[i]``, ``twist[i]`` ...).
            ValueError: ``t`` < 0 or beyond an int32 of seconds.
        """
        layout = self.layout
        check_finite(layout.body, values)
        msg = self.msg_class()
        stamp = get_fields(msg, (layout.stamp,))[0]
        stamp.sec, stamp.nanosec = stamp_from_seconds(t)
        set_field(msg, self._frame_path, self.frame_id if frame_id is None else frame_id)
        fields = layout.encode([float(values[i]) for i in range(len(layout.planar))])
        for path, value in zip(layout.carried, fields, strict=True):
            set_field(msg, path, value)
        for path in layout.constants:
            set_field(msg, path, 0.0)
        return msg

    def from_msg(self, msg: Any) -> tuple[float, np.ndarray]:
        """(t [s], planar values [a, b, c]) of a message (a pose's psi in [-pi, pi])."""
        stamp = get_fields(msg, (self.layout.stamp,))[0]
        return seconds_from_stamp(stamp.sec, stamp.nanosec), np.array(self.layout.read(msg))


_POSE = StampedConverter(POSE_LAYOUT, WORLD)
_TWIST = StampedConverter(TWIST_LAYOUT, BASE_LINK)
_WRENCH = StampedConverter(WRENCH_LAYOUT, BASE_LINK)
_VECTOR3 = StampedConverter(VECTOR3_LAYOUT, CAUDAL_FIN)
_CONVERTERS = {c.layout.msg_type: c for c in (_POSE, _TWIST, _WRENCH, _VECTOR3)}

#: PoseStamped <-> (t [s], eta = (x [m], y [m], psi [rad])), frame ``world`` by default.
to_pose_stamped, from_pose_stamped = _POSE.to_msg, _POSE.from_msg
#: TwistStamped <-> (t [s], (vx, vy [m/s], wz [rad/s])), frame ``base_link`` by default.
to_twist_stamped, from_twist_stamped = _TWIST.to_msg, _TWIST.from_msg
#: WrenchStamped <-> (t [s], (fx, fy [N], tz [N m])), frame ``base_link`` by default.
to_wrench_stamped, from_wrench_stamped = _WRENCH.to_msg, _WRENCH.from_msg
#: Vector3Stamped <-> (t [s], (x, y, z)), frame ``caudal_fin`` by default (the fin command:
#: f [Hz], bias delta0, amplitude deltaA [rad]).
to_vector3_stamped, from_vector3_stamped = _VECTOR3.to_msg, _VECTOR3.from_msg


def _converter(spec: TopicSpec) -> StampedConverter:
    try:
        return _CONVERTERS[spec.msg_type]
    except KeyError:
        msg = f"{spec.name}: {spec.msg_type} carries no planar values; known: {list(_CONVERTERS)}"
        raise ValueError(msg) from None


def to_msg(spec: TopicSpec, t: float, values: Sequence[float]) -> Any:
    """The message of topic ``spec`` at t [s] with the planar values (bag.COLUMNS but t).

    Raises:
        NonFiniteError: a value is not finite.
        ValueError: ``t`` < 0, or a type without planar values.
    """
    return _converter(spec).to_msg(t, values, spec.frame_id)


def from_msg(spec: TopicSpec, msg: Any) -> tuple[float, np.ndarray]:
    """(t [s], planar values) of a message of topic ``spec`` (a pose's psi in [-pi, pi])."""
    return _converter(spec).from_msg(msg)


def to_clock(t: float) -> Clock:
    """rosgraph_msgs/Clock at t [s]."""
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = stamp_from_seconds(t)
    return msg
