"""CDR bytes of the fish topics, packed and unpacked with ``struct`` (no ROS imports).

The nodes publish and subscribe serialized messages (rclpy ``raw=True`` subscriptions and
``Publisher.publish(bytes)``): turning a ``geometry_msgs`` Python object into bytes and back
costs about 35 us per message in rclpy, packing or unpacking the same bytes here under 1 us.
On two cores that difference decides the speed of a lockstep graph (docs/node_graph.md,
"Speed").

Every codec is generated from the message's field layout
(:mod:`fish_msgs_py.layouts`): one precomputed ``struct`` format per topic and byte order.
The bytes (OMG XCDR1, what Fast DDS sends for these plain types; XCDR2 is read too)::

    0  encapsulation  00 01 00 00  (CDR little endian; 00 00 = big endian)
    4  header.stamp.sec      int32
    8  header.stamp.nanosec  uint32
   12  header.frame_id       uint32 length (with the NUL), bytes, NUL
    .  padding to 8 (4 in XCDR2), counted from byte 4
    .  float64 fields in declaration order

A :class:`PlanarCodec` works in the planar quantities of a topic, the values ``a, b, c`` of the
layout and the columns of :data:`fish_system.bag.COLUMNS`: x, y [m], yaw psi [rad] of a pose
(a quaternion about z on the wire); vx, vy [m/s], wz [rad/s] of a twist; fx, fy [N], tz [N m]
of a wrench; x, y, z of a Vector3Stamped. The layout's constant fields are written as 0.0
(zero bytes) and skipped when read.

Decoding accepts any ``frame_id`` and either byte order, so a plant bridge written with any
client library is read. Encoding writes zero padding, so equal values give equal bytes.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from typing import Final

from fish_msgs_py.convert import NS_PER_S, quaternion_to_yaw, yaw_to_quaternion
from fish_msgs_py.layouts import CLOCK_LAYOUT, Field, MessageLayout, layout_of
from fish_msgs_py.topics import TopicSpec

_ENCAPSULATION_LE: Final = b"\x00\x01\x00\x00"
#: encapsulation kind (byte 1) -> (struct byte order, alignment of float64)
_KINDS: Final[dict[int, tuple[str, int]]] = {
    0x00: (">", 8), 0x01: ("<", 8),  # CDR (XCDR1) big / little endian
    0x06: (">", 4), 0x07: ("<", 4),  # PLAIN_CDR2 (XCDR2) big / little endian
}  # fmt: skip
_HEAD: Final = {order: struct.Struct(order + "iII") for order in "<>"}
_STAMP: Final = {order: struct.Struct(order + "iI") for order in "<>"}
#: struct code of a float64 field: read or written ("d"), or 8 zero bytes skipped ("8x"),
#: which is how a constant 0.0 is written (+0.0 is all zero bytes in IEEE 754).
_FLOAT, _ZERO = "d", "8x"
_INT_CODES: Final = {"int32": "i", "uint32": "I"}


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
    ns: int = sec * NS_PER_S + nanosec
    return ns


def _stamped_layout(msg_type: str) -> MessageLayout:
    """The layout of ``msg_type``, checked to be what these codecs handle.

    That is a header (stamp sec, nanosec, frame_id) followed by float64 fields only.

    Raises:
        ValueError: no layout for the type, or a layout of another shape.
    """
    try:
        layout = layout_of(msg_type)
    except ValueError as exc:
        raise ValueError(f"no CDR codec: {exc}") from None
    stamp = (Field(f"{layout.stamp}.sec", "int32"), Field(f"{layout.stamp}.nanosec", "uint32"))
    dtypes = tuple(f.dtype for f in layout.fields)
    if layout.fields[:2] != stamp or dtypes[2:3] != ("string",) or set(dtypes[3:]) - {"float64"}:
        msg = (
            f"no CDR codec for {msg_type!r}: its fields {dtypes} are not a header "
            "(stamp sec, nanosec, frame_id) followed by float64 fields"
        )
        raise ValueError(msg)
    return layout


class StampedCodec:
    """Bytes <-> (stamp [ns], float64 fields) of one stamped type, from its field layout.

    Args:
        msg_type: a type of :data:`fish_msgs_py.layouts.LAYOUTS` with a header, e.g.
            ``geometry_msgs/msg/TwistStamped``.
        frame_id: ``header.frame_id`` written by :meth:`pack` (ignored by :meth:`unpack`).
        skip: float64 field paths written as 0.0 by :meth:`pack` and left out of both the
            values :meth:`pack` takes and those :meth:`unpack` returns.

    Raises:
        ValueError: no layout for ``msg_type``, or not a header and float64 fields.
    """

    def __init__(self, msg_type: str, frame_id: str, skip: Sequence[str] = ()) -> None:
        """Precompute the struct formats of the message on ``frame_id``."""
        self.layout = _stamped_layout(msg_type)
        self.msg_type = msg_type
        self.frame_id = frame_id
        floats = self.layout.floats
        self.n_floats = len(floats)
        codes = "".join(_ZERO if path in skip else _FLOAT for path in floats)
        frame = frame_id.encode() + b"\x00"
        self._frame = frame
        body = 12 + len(frame)  # stamp, length, string: bytes after the encapsulation
        pad = (-body) % 8
        self._pack = struct.Struct(f"<4siII{len(frame)}s{pad}x{codes}").pack
        self._floats = {order: struct.Struct(order + codes) for order in "<>"}
        self.size = 4 + body + pad + 8 * self.n_floats

    def pack(self, ns: int, values: Sequence[float]) -> bytes:
        """CDR bytes with stamp ``ns`` [ns, >= 0] and the float64 ``values`` (not skipped)."""
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._pack(_ENCAPSULATION_LE, sec, nanosec, len(self._frame), self._frame, *values)

    def unpack(self, buf: bytes) -> tuple[int, tuple[float, ...]]:
        """(stamp [ns], float64 fields not skipped) of ``buf`` (any frame_id and byte order).

        Raises:
            CdrError: too short for the type, or unknown encapsulation.
        """
        order, ns, off = self._locate(buf)
        return ns, self._floats[order].unpack_from(buf, off)

    def locate(self, buf: bytes) -> tuple[str, int, int]:
        """(byte order ``<`` or ``>``, stamp [ns], offset of the first float64) of ``buf``.

        Raises:
            CdrError: too short for the type, or unknown encapsulation.
        """
        return self._locate(buf)

    def floats_at(self, buf: bytes, order: str, off: int) -> tuple[float, ...]:
        """The float64 fields (not skipped) of ``buf`` in byte order ``order`` from ``off``."""
        values: tuple[float, ...] = self._floats[order].unpack_from(buf, off)
        return values

    def _locate(self, buf: bytes) -> tuple[str, int, int]:
        """(byte order, stamp [ns], offset of the first float64) of ``buf``, length checked."""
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
        return order, sec * NS_PER_S + nanosec, off


class PlanarCodec:
    """Bytes <-> (stamp [ns], a, b, c) of one topic, in the contract's planar quantities.

    ``a, b, c`` and the fields carrying them come from the topic type's layout
    (:mod:`fish_msgs_py.layouts`): x, y, psi for PoseStamped; vx, vy, wz for TwistStamped;
    fx, fy, tz for WrenchStamped; x, y, z for Vector3Stamped. ``pack`` writes the topic's
    ``frame_id`` and the layout's constant fields as 0.0. Neither method checks finiteness
    (but a pose's yaw needs a finite quaternion): the nodes check before packing and after
    unpacking, and name the field (:attr:`fields`) in their message.

    Attributes:
        spec: the topic.
        msg_type: its message type.
        fields: names of a, b, c in error messages, e.g. ``("position.x", "position.y", "yaw")``.

    Raises:
        ValueError: the topic's type has no planar values (e.g. Clock) or no stamped layout.
    """

    def __init__(self, spec: TopicSpec) -> None:
        """Generate the codec of topic ``spec`` from its type's layout."""
        self.spec = spec
        self.msg_type = spec.msg_type
        layout = _stamped_layout(spec.msg_type)
        if len(layout.planar) != 3:
            msg = f"{spec.name}: {spec.msg_type} carries no planar values (a, b, c)"
            raise ValueError(msg)
        a, b, c = (value.label for value in layout.planar)
        self.fields: tuple[str, str, str] = (a, b, c)
        core = StampedCodec(spec.msg_type, spec.frame_id, skip=layout.constants)
        self._core = core
        self._pack = core._pack
        self._frame = core._frame
        self._direct = all(encode is None for encode in layout.encoders)  # fields = a, b, c
        self._encoders = layout.encoders
        self._decoders = layout.decoders
        # a pose: a, b as they are, c a yaw as its quaternion (the fields' order): the
        # generic coders' work without their tuples (the same calls on the same values)
        self._yaw_c = (
            layout.encoders == (None, None, yaw_to_quaternion)
            and [v.encoding for v in layout.planar] == ["float", "float", "yaw"]
            and [len(v.paths) for v in layout.planar] == [1, 1, 4]
        )

    def pack(self, ns: int, a: float, b: float, c: float) -> bytes:
        """CDR bytes of the message with stamp ``ns`` [ns] and planar values a, b, c.

        Raises:
            NonFiniteError: a pose's yaw ``c`` is not finite (no quaternion).
        """
        sec, nanosec = divmod(ns, NS_PER_S)
        return self.pack_split(sec, nanosec, a, b, c)

    def pack_split(self, sec: int, nanosec: int, a: float, b: float, c: float) -> bytes:
        """:meth:`pack` with the stamp given as ``divmod(ns, 10**9)`` (converted once per step).

        Raises:
            NonFiniteError: a pose's yaw ``c`` is not finite (no quaternion).
        """
        frame = self._frame
        if self._direct:
            return self._pack(_ENCAPSULATION_LE, sec, nanosec, len(frame), frame, a, b, c)
        if self._yaw_c:
            q = yaw_to_quaternion(c)
            return self._pack(_ENCAPSULATION_LE, sec, nanosec, len(frame), frame, a, b, *q)
        ea, eb, ec = self._encoders
        return self._pack(
            _ENCAPSULATION_LE,
            sec,
            nanosec,
            len(frame),
            frame,
            *((a,) if ea is None else ea(a)),
            *((b,) if eb is None else eb(b)),
            *((c,) if ec is None else ec(c)),
        )

    def received(self, a: float, b: float, c: float) -> tuple[float, float, float]:
        """(a, b, c) as a node decodes them from this topic's message: ``unpack(pack(.))``.

        Without the bytes: every field crosses as a float64, so encoding and decoding the
        values directly gives the same floats (a pose's yaw through its quaternion).

        Raises:
            NonFiniteError: a pose's yaw ``c`` is not finite (no quaternion).
        """
        if self._direct:
            return float(a), float(b), float(c)
        if self._yaw_c:
            return float(a), float(b), quaternion_to_yaw(*yaw_to_quaternion(c))
        ea, eb, ec = self._encoders
        v = (
            *((float(a),) if ea is None else ea(a)),
            *((float(b),) if eb is None else eb(b)),
            *((float(c),) if ec is None else ec(c)),
        )
        da, db, dc = self._decoders
        return da(v), db(v), dc(v)

    def unpack(self, buf: bytes) -> tuple[int, float, float, float]:
        """(stamp [ns], a, b, c) of CDR bytes ``buf``.

        Raises:
            CdrError: bytes too short or of unknown encoding.
            ValueError: a pose whose quaternion is zero or not finite (no yaw).
        """
        core = self._core
        order, ns, off = core._locate(buf)
        v = core._floats[order].unpack_from(buf, off)
        if self._direct:
            return ns, v[0], v[1], v[2]
        da, db, dc = self._decoders
        return ns, da(v), db(v), dc(v)


class ClockCodec:
    """Bytes <-> stamp [ns] of ``rosgraph_msgs/msg/Clock`` (a builtin_interfaces/Time only)."""

    msg_type = CLOCK_LAYOUT.msg_type
    #: encapsulation, then the layout's fields (clock.sec int32, clock.nanosec uint32)
    _struct = struct.Struct("<4s" + "".join(_INT_CODES[f.dtype] for f in CLOCK_LAYOUT.fields))

    def pack(self, ns: int) -> bytes:
        """CDR bytes of the clock at ``ns`` [ns, >= 0]."""
        sec, nanosec = divmod(ns, NS_PER_S)
        return self._struct.pack(_ENCAPSULATION_LE, sec, nanosec)

    def unpack(self, buf: bytes) -> int:
        """Time [ns] of a Clock message.

        Raises:
            CdrError: too short, or unknown encapsulation.
        """
        return stamp_ns(buf)


def all_finite(a: float, b: float, c: float) -> bool:
    """True if the three numbers are finite (the check every node applies to its I/O)."""
    return math.isfinite(a) and math.isfinite(b) and math.isfinite(c)
