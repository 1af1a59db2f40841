"""The contract's messages in rclpy: message classes, QoS profiles, numpy <-> geometry_msgs.

- :data:`MSG_TYPES`: the rclpy class of each contract message type.
- :func:`qos_profile`: a contract :class:`~fish_msgs_py.topics.QosSpec` as an rclpy
  ``QoSProfile``.
- numpy <-> geometry_msgs conversions (``to_pose_stamped`` / ``from_pose_stamped`` ...), stamps
  through :mod:`fish_msgs_py.convert`; what a plant bridge written in Python would use.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from fish_msgs_py.convert import (
    NS_PER_S,
    check_finite,
    quaternion_to_yaw,
    seconds_from_stamp,
    stamp_from_seconds,
    yaw_to_quaternion,
)
from fish_msgs_py.topics import (
    BASE_LINK,
    CAUDAL_FIN,
    CLOCK_MSG,
    POSE_STAMPED,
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


# --- numpy <-> geometry_msgs ---------------------------------------------------------------------
def _stamp(header: Any, t: float, frame_id: str) -> None:
    header.stamp.sec, header.stamp.nanosec = stamp_from_seconds(t)
    header.frame_id = frame_id


def _time(header: Any) -> float:
    return seconds_from_stamp(header.stamp.sec, header.stamp.nanosec)


def to_pose_stamped(t: float, eta: Sequence[float], frame_id: str = WORLD) -> PoseStamped:
    """PoseStamped of eta = (x [m], y [m], psi [rad]) at t [s since run start]."""
    check_finite("pose", eta)
    msg = PoseStamped()
    _stamp(msg.header, t, frame_id)
    msg.pose.position.x, msg.pose.position.y = float(eta[0]), float(eta[1])
    q = msg.pose.orientation
    q.x, q.y, q.z, q.w = yaw_to_quaternion(float(eta[2]))
    return msg


def from_pose_stamped(msg: PoseStamped) -> tuple[float, np.ndarray]:
    """(t [s], eta = [x, y, psi]) of a PoseStamped (psi in [-pi, pi])."""
    p, q = msg.pose.position, msg.pose.orientation
    return _time(msg.header), np.array([p.x, p.y, quaternion_to_yaw(q.x, q.y, q.z, q.w)])


def to_twist_stamped(t: float, nu: Sequence[float], frame_id: str = BASE_LINK) -> TwistStamped:
    """TwistStamped of (vx, vy [m/s], wz [rad/s]) at t [s]."""
    check_finite("twist", nu)
    msg = TwistStamped()
    _stamp(msg.header, t, frame_id)
    msg.twist.linear.x, msg.twist.linear.y = float(nu[0]), float(nu[1])
    msg.twist.angular.z = float(nu[2])
    return msg


def from_twist_stamped(msg: TwistStamped) -> tuple[float, np.ndarray]:
    """(t [s], [vx, vy, wz]) of a TwistStamped."""
    lin, ang = msg.twist.linear, msg.twist.angular
    return _time(msg.header), np.array([lin.x, lin.y, ang.z])


def to_wrench_stamped(t: float, w: Sequence[float], frame_id: str = BASE_LINK) -> WrenchStamped:
    """WrenchStamped of (fx, fy [N], tz [N m]) at t [s]."""
    check_finite("wrench", w)
    msg = WrenchStamped()
    _stamp(msg.header, t, frame_id)
    msg.wrench.force.x, msg.wrench.force.y = float(w[0]), float(w[1])
    msg.wrench.torque.z = float(w[2])
    return msg


def from_wrench_stamped(msg: WrenchStamped) -> tuple[float, np.ndarray]:
    """(t [s], [fx, fy, tz]) of a WrenchStamped."""
    f, tq = msg.wrench.force, msg.wrench.torque
    return _time(msg.header), np.array([f.x, f.y, tq.z])


def to_vector3_stamped(t: float, v: Sequence[float], frame_id: str = CAUDAL_FIN) -> Vector3Stamped:
    """Vector3Stamped of (x, y, z) at t [s] (the fin command: f [Hz], bias, amplitude [rad])."""
    check_finite("vector", v)
    msg = Vector3Stamped()
    _stamp(msg.header, t, frame_id)
    msg.vector.x, msg.vector.y, msg.vector.z = float(v[0]), float(v[1]), float(v[2])
    return msg


def from_vector3_stamped(msg: Vector3Stamped) -> tuple[float, np.ndarray]:
    """(t [s], [x, y, z]) of a Vector3Stamped."""
    v = msg.vector
    return _time(msg.header), np.array([v.x, v.y, v.z])


def to_clock(t: float) -> Clock:
    """rosgraph_msgs/Clock at t [s]."""
    msg = Clock()
    msg.clock.sec, msg.clock.nanosec = stamp_from_seconds(t)
    return msg


_TO = {
    POSE_STAMPED: to_pose_stamped, TWIST_STAMPED: to_twist_stamped,
    WRENCH_STAMPED: to_wrench_stamped, VECTOR3_STAMPED: to_vector3_stamped,
}  # fmt: skip
_FROM = {
    POSE_STAMPED: from_pose_stamped, TWIST_STAMPED: from_twist_stamped,
    WRENCH_STAMPED: from_wrench_stamped, VECTOR3_STAMPED: from_vector3_stamped,
}  # fmt: skip


def to_msg(spec: TopicSpec, t: float, values: Sequence[float]) -> Any:
    """The message of topic ``spec`` with the planar values (the columns of bag.COLUMNS)."""
    return _TO[spec.msg_type](t, values, spec.frame_id)


def from_msg(spec: TopicSpec, msg: Any) -> tuple[float, np.ndarray]:
    """(t [s], planar values) of a message of topic ``spec``."""
    return _FROM[spec.msg_type](msg)
