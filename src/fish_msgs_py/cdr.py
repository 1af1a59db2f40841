"""CDR bytes of the fish topics, packed and unpacked with ``struct`` (no ROS imports).

The nodes publish and subscribe serialized messages (rclpy ``raw=True`` subscriptions and
``Publisher.publish(bytes)``): turning a ``geometry_msgs`` Python object into bytes and back
costs about 35 us per message in rclpy, packing the same bytes here about 2 us. On two cores
that difference decides the speed of a lockstep graph (docs/node_graph.md, "Speed").

Layout (OMG XCDR1, what Fast DDS sends for these plain types; XCDR2 is read too)::

    0  encapsulation  00 01 00 00  (CDR little endian; 00 00 = big endian)
    4  header.stamp.sec      int32
    8  header.stamp.nanosec  uint32
   12  header.frame_id       uint32 length (with the NUL), bytes, NUL
    .  padding to 8 (4 in XCDR2), counted from byte 4
    .  float64 fields in declaration order

Every codec works in the planar quantities of the contract (``fish_msgs_py.topics``): three
numbers per message, the same columns as :data:`fish_system.bag.COLUMNS`:

- PoseStamped: x, y [m], yaw psi [rad] (a quaternion about z on the wire);
- TwistStamped: vx, vy [m/s], wz [rad/s] (linear.z, angular.x, angular.y are 0);
- WrenchStamped: fx, fy [N], tz [N m] (force.z, torque.x, torque.y are 0);
- Vector3Stamped: x, y, z.

Decoding accepts any ``frame_id`` and either byte order, so a plant bridge written with any
client library is read. Encoding writes zero padding, so equal values give equal bytes.
"""

from __future__ import annotations

import math
import struct
from typing import Final

from fish_msgs_py.convert import NS_PER_S, quaternion_to_yaw, yaw_to_quaternion
from fish_msgs_py.topics import (
    CLOCK_MSG,
    POSE_STAMPED,
    TWIST_STAMPED,
    VECTOR3_STAMPED,
    WRENCH_STAMPED,
    TopicSpec,
)

#: float64 fields after the header, per message type.
N_FLOATS: Final[dict[str, int]] = {
    POSE_STAMPED: 7,  # position x y z, orientation x y z w
    TWIST_STAMPED: 6,  # linear x y z, angular x y z
    WRENCH_STAMPED: 6,  # force x y z, torque x y z
    VECTOR3_STAMPED: 3,  # vector x y z
}

_ENCAPSULATION_LE: Final = b"\x00\x01\x00\x00"
#: encapsulation kind (byte 1) -> (struct byte order, alignment of float64)
_KINDS: Final[dict[int, tuple[str, int]]] = {
    0x00: (">", 8), 0x01: ("<", 8),  # CDR (XCDR1) big / little endian
    0x06: (">", 4), 0x07: ("<", 4),  # PLAIN_CDR2 (XCDR2) big / little endian
}  # fmt: skip
_HEAD: Final = {order: struct.Struct(order + "iII") for order in "<>"}
_STAMP: Final = {order: struct.Struct(order + "iI") for order in "<>"}


class CdrError(ValueError):
    """Bytes that are not a message of the expected type (too short, unknown encoding)."""


def stamp_ns(buf: bytes) -> int:
    """Header stamp [ns] of serialized stamped message ``buf`` (also of a Clock message).

    Raises:
        CdrError: ``buf`` is too short or has an unknown encapsulation.
    """
    if len(buf) < 12:
        raise CdrError(f"{len(buf)} bytes are too few for a stamped message (>= 12)")
    kind = _KINDS.get(buf[1])
    if kind is None:
        raise CdrError(f"unknown CDR encapsulation 0x{buf[0]:02x}{buf[1]:02x}")
    sec, nanosec = _STAMP[kind[0]].unpack_from(buf, 4)
    return sec * NS_PER_S + nanosec


class StampedCodec:
    """Bytes <-> (stamp [ns], float64 fields) of one stamped geometry_msgs type.

    Args:
        msg_type: one of :data:`N_FLOATS`, e.g. ``geometry_msgs/msg/TwistStamped``.
        frame_id: ``header.frame_id`` written by :meth:`pack` (ignored by :meth:`unpack`).
    """

    def __init__(self, msg_type: str, frame_id: str) -> None:
        try:
            self.n_floats = N_FLOATS[msg_type]
        except KeyError:
            raise ValueError(f"no CDR codec for {msg_type!r}; known: {list(N_FLOATS)}") from None
        self.msg_type = msg_type
        self.frame_id = frame_id
        frame = frame_id.encode() + b"\x00"
        self._frame = frame
        body = 12 + len(frame)  # stamp, length, string: bytes after the encapsulation
        pad = (-body) % 8
        self._pack = struct.Struct(f"<4siII{len(frame)}s{pad}x{self.n_floats}d").pack
        self._floats = {order: struct.Struct(f"{order}{self.n_floats}d") for order in "<>"}
        self.size = 4 + body + pad + 8 * self.n_floats

    def pack(self, ns: int, values: tuple[float, ...]) -> bytes:
        """CDR bytes with stamp ``ns`` [ns, >= 0] and the ``n_floats`` float64 ``values``."""
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._pack(_ENCAPSULATION_LE, sec, nanosec, len(self._frame), self._frame, *values)

    def unpack(self, buf: bytes) -> tuple[int, tuple[float, ...]]:
        """(stamp [ns], float64 fields) of CDR bytes ``buf`` (any frame_id, either byte order).

        Raises:
            CdrError: too short for the type, or unknown encapsulation.
        """
        n = len(buf)
        if n < 16:
            raise CdrError(f"{self.msg_type}: {n} bytes are too few (>= 16)")
        kind = _KINDS.get(buf[1])
        if kind is None:
            raise CdrError(f"{self.msg_type}: unknown encapsulation 0x{buf[0]:02x}{buf[1]:02x}")
        order, align = kind
        sec, nanosec, length = _HEAD[order].unpack_from(buf, 4)
        rel = 12 + length  # end of frame_id, counted from byte 4
        rel += (-rel) % align
        off = 4 + rel
        if off + 8 * self.n_floats > n:
            raise CdrError(
                f"{self.msg_type}: {n} bytes end before the fields at {off}..."
                f"{off + 8 * self.n_floats} (frame_id length {length})"
            )
        return sec * NS_PER_S + nanosec, self._floats[order].unpack_from(buf, off)


class PlanarCodec:
    """Bytes <-> (stamp [ns], a, b, c) of one topic, in the contract's planar quantities.

    ``a, b, c`` are x, y, psi for PoseStamped; vx, vy, wz for TwistStamped; fx, fy, tz for
    WrenchStamped; x, y, z for Vector3Stamped (see the module docstring). ``pack`` writes the
    topic's ``frame_id``. Neither method checks finiteness: the nodes check before packing and
    after unpacking, and name the field in their message.
    """

    def __init__(self, spec: TopicSpec) -> None:
        self.spec = spec
        self.msg_type = spec.msg_type
        self._codec = StampedCodec(spec.msg_type, spec.frame_id)
        kind = spec.msg_type
        self._pose = kind == POSE_STAMPED
        self._six = kind in (TWIST_STAMPED, WRENCH_STAMPED)
        self.fields: tuple[str, str, str] = {
            POSE_STAMPED: ("position.x", "position.y", "yaw"),
            TWIST_STAMPED: ("linear.x", "linear.y", "angular.z"),
            WRENCH_STAMPED: ("force.x", "force.y", "torque.z"),
            VECTOR3_STAMPED: ("vector.x", "vector.y", "vector.z"),
        }[kind]

    def pack(self, ns: int, a: float, b: float, c: float) -> bytes:
        """CDR bytes of the message with stamp ``ns`` [ns] and planar values a, b, c."""
        if self._pose:
            qx, qy, qz, qw = yaw_to_quaternion(c)
            return self._codec.pack(ns, (a, b, 0.0, qx, qy, qz, qw))
        if self._six:
            return self._codec.pack(ns, (a, b, 0.0, 0.0, 0.0, c))
        return self._codec.pack(ns, (a, b, c))

    def unpack(self, buf: bytes) -> tuple[int, float, float, float]:
        """(stamp [ns], a, b, c) of CDR bytes ``buf``.

        Raises:
            CdrError: bytes too short or of unknown encoding.
            ValueError: a pose whose quaternion is zero or not finite (no yaw).
        """
        ns, v = self._codec.unpack(buf)
        if self._pose:
            return ns, v[0], v[1], quaternion_to_yaw(v[3], v[4], v[5], v[6])
        if self._six:
            return ns, v[0], v[1], v[5]
        return ns, v[0], v[1], v[2]


class ClockCodec:
    """Bytes of ``rosgraph_msgs/msg/Clock`` (a builtin_interfaces/Time, no header)."""

    msg_type = CLOCK_MSG
    _struct = struct.Struct("<4siI")

    def pack(self, ns: int) -> bytes:
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._struct.pack(_ENCAPSULATION_LE, sec, nanosec)

    def unpack(self, buf: bytes) -> int:
        return stamp_ns(buf)


def all_finite(a: float, b: float, c: float) -> bool:
    """True if the three numbers are finite (the check every node applies to its I/O)."""
    return math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
