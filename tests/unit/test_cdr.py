"""fish_msgs_py.cdr against rosbags' CDR serializer (the reference for the bag bytes)."""

from __future__ import annotations

import math
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from rosbags.typesys.base import Nodetype

from fish_msgs_py import topics as tp
from fish_msgs_py.cdr import (
    CdrError,
    ClockCodec,
    PlanarCodec,
    StampedCodec,
    all_finite,
    stamp_ns,
)
from fish_msgs_py.convert import yaw_to_quaternion
from fish_msgs_py.layouts import LAYOUTS
from fish_system.bag import typestore

pytestmark = pytest.mark.unit

STORE = typestore()
T = STORE.types


def _reference(spec: tp.TopicSpec, ns: int, a: float, b: float, c: float, frame: str) -> bytes:
    """The same message built and serialized by rosbags."""
    sec, nanosec = divmod(ns, 10**9)
    header = T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame
    )
    v3 = T["geometry_msgs/msg/Vector3"]
    if spec.msg_type == tp.POSE_STAMPED:
        qx, qy, qz, qw = yaw_to_quaternion(c)
        msg = T[spec.msg_type](
            header=header,
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=a, y=b, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
            ),
        )
    elif spec.msg_type == tp.TWIST_STAMPED:
        msg = T[spec.msg_type](
            header=header,
            twist=T["geometry_msgs/msg/Twist"](
                linear=v3(x=a, y=b, z=0.0), angular=v3(x=0.0, y=0.0, z=c)
            ),
        )
    elif spec.msg_type == tp.WRENCH_STAMPED:
        msg = T[spec.msg_type](
            header=header,
            wrench=T["geometry_msgs/msg/Wrench"](
                force=v3(x=a, y=b, z=0.0), torque=v3(x=0.0, y=0.0, z=c)
            ),
        )
    else:
        msg = T[spec.msg_type](header=header, vector=v3(x=a, y=b, z=c))
    return bytes(STORE.serialize_cdr(msg, spec.msg_type))


@pytest.mark.parametrize("spec", tp.ALL_TOPICS, ids=lambda s: s.name)
def test_pack_equals_rosbags_bytes(spec: tp.TopicSpec) -> None:
    ns = 12 * 10**9 + 340_000_001
    assert PlanarCodec(spec).pack(ns, 1.25, -0.5, 0.75) == _reference(
        spec, ns, 1.25, -0.5, 0.75, spec.frame_id
    )


@pytest.mark.parametrize("spec", tp.ALL_TOPICS, ids=lambda s: s.name)
@pytest.mark.parametrize("frame", ["", "w", "odom", "a_much_longer_frame_name/x"])
def test_unpack_reads_any_frame_id(spec: tp.TopicSpec, frame: str) -> None:
    raw = _reference(spec, 7_000_000_123, 0.1, 0.2, 0.3, frame)
    ns, a, b, c = PlanarCodec(spec).unpack(raw)
    assert ns == 7_000_000_123
    assert (a, b) == (0.1, 0.2)
    assert c == pytest.approx(0.3, abs=1e-15)


def test_unpack_big_endian_and_xcdr2() -> None:
    codec = StampedCodec(tp.TWIST_STAMPED, "base_link")
    frame = b"base_link\x00"
    be = (
        b"\x00\x00\x00\x00"
        + struct.pack(">iII", 3, 5, len(frame))
        + frame
        + b"\x00\x00"
        + struct.pack(">6d", 1, 2, 3, 4, 5, 6)
    )
    assert codec.unpack(be) == (3 * 10**9 + 5, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    # XCDR2 aligns float64 to 4: 12 + 10 = 22 -> 24 (same here); use a 3-byte frame: 15 -> 16
    frame = b"ab\x00"
    x2 = (
        b"\x00\x07\x00\x00"
        + struct.pack("<iII", 1, 2, len(frame))
        + frame
        + b"\x00"
        + struct.pack("<6d", 1, 2, 3, 4, 5, 6)
    )
    assert codec.unpack(x2) == (10**9 + 2, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0))


def test_pose_yaw_round_trip_and_wrap() -> None:
    codec = PlanarCodec(tp.POSE)
    for psi in (0.0, 0.785, -3.0, math.pi):
        _, _, _, back = codec.unpack(codec.pack(0, 0.0, 0.0, psi))
        assert back == pytest.approx(psi, abs=1e-15)
    _, _, _, wrapped = codec.unpack(codec.pack(0, 0.0, 0.0, 4.0))
    assert wrapped == pytest.approx(4.0 - 2 * math.pi, abs=1e-15)


def test_errors_name_the_problem() -> None:
    codec = PlanarCodec(tp.TWIST)
    with pytest.raises(CdrError, match="too few"):
        codec.unpack(b"\x00\x01\x00\x00")
    with pytest.raises(CdrError, match="encapsulation"):
        codec.unpack(b"\x00\x09" + bytes(80))
    short = codec.pack(0, 1.0, 2.0, 3.0)[:-8]
    with pytest.raises(CdrError, match="end before the fields"):
        codec.unpack(short)
    with pytest.raises(ValueError, match="no CDR codec"):
        StampedCodec("std_msgs/msg/String", "")
    zero_q = StampedCodec(tp.POSE_STAMPED, "world").pack(0, (0.0,) * 7)
    with pytest.raises(ValueError, match="no orientation"):
        PlanarCodec(tp.POSE).unpack(zero_q)


def test_stamp_and_clock() -> None:
    raw = PlanarCodec(tp.FIN).pack(2_500_000_000, 1.0, 0.1, 0.7)
    assert stamp_ns(raw) == 2_500_000_000
    clock = ClockCodec()
    c = clock.pack(1_010_000_000)
    msg = STORE.deserialize_cdr(c, tp.CLOCK_MSG)
    assert (msg.clock.sec, msg.clock.nanosec) == (1, 10_000_000)
    assert clock.unpack(c) == 1_010_000_000


def test_all_finite() -> None:
    assert all_finite(1.0, 2.0, 3.0)
    assert not all_finite(1.0, math.nan, 3.0)
    assert not all_finite(math.inf, 0.0, 0.0)


# --- generated from the layouts ----------------------------------------------------------------
def _rosbags_fields(msgtype: str, prefix: str = "") -> list[tuple[str, str]]:
    """(path, CDR type) of every primitive field of ``msgtype`` in rosbags' Jazzy definitions."""
    out: list[tuple[str, str]] = []
    for name, (kind, desc) in STORE.fielddefs[msgtype][1]:
        if kind == Nodetype.NAME:
            out += _rosbags_fields(desc, f"{prefix}{name}.")
        else:
            assert kind == Nodetype.BASE, (msgtype, name)
            out.append((f"{prefix}{name}", desc[0]))
    return out


@pytest.mark.parametrize("msgtype", list(LAYOUTS))
def test_layout_is_the_ros_definition(msgtype: str) -> None:
    layout = LAYOUTS[msgtype]
    assert [(f.path, f.dtype) for f in layout.fields] == _rosbags_fields(msgtype)
    assert set(layout.carried) | set(layout.constants) == set(layout.floats)
    assert not set(layout.carried) & set(layout.constants)


def test_layout_planar_values_and_constants() -> None:
    pose = LAYOUTS[tp.POSE_STAMPED]
    assert pose.carried == ("pose.position.x", "pose.position.y", *_q("pose.orientation"))
    assert pose.constants == ("pose.position.z",)
    twist = LAYOUTS[tp.TWIST_STAMPED]
    assert twist.carried == ("twist.linear.x", "twist.linear.y", "twist.angular.z")
    assert twist.constants == ("twist.linear.z", "twist.angular.x", "twist.angular.y")
    wrench = LAYOUTS[tp.WRENCH_STAMPED]
    assert wrench.carried == ("wrench.force.x", "wrench.force.y", "wrench.torque.z")
    assert LAYOUTS[tp.VECTOR3_STAMPED].constants == ()
    assert LAYOUTS[tp.CLOCK_MSG].planar == () and LAYOUTS[tp.CLOCK_MSG].frame_id is None
    assert [PlanarCodec(s).fields for s in (tp.POSE, tp.TWIST, tp.WRENCH, tp.FIN)] == [
        ("position.x", "position.y", "yaw"),
        ("linear.x", "linear.y", "angular.z"),
        ("force.x", "force.y", "torque.z"),
        ("vector.x", "vector.y", "vector.z"),
    ]


def _q(prefix: str) -> tuple[str, ...]:
    return tuple(f"{prefix}.{axis}" for axis in "xyzw")


FINITE = st.floats(allow_nan=False, allow_infinity=False)
YAW = st.floats(-math.pi, math.pi)
NS = st.integers(0, (2**31 - 1) * 10**9 + 999_999_999)


def _same_angle(a: float, b: float) -> bool:
    return abs(math.remainder(a - b, 2 * math.pi)) <= 1e-15


@pytest.mark.parametrize("spec", tp.ALL_TOPICS, ids=lambda s: s.name)
@settings(max_examples=60, deadline=None)
@given(ns=NS, a=FINITE, b=FINITE, c=FINITE, psi=YAW)
def test_codec_round_trips_the_layout(
    spec: tp.TopicSpec, ns: int, a: float, b: float, c: float, psi: float
) -> None:
    layout = LAYOUTS[spec.msg_type]
    if spec.msg_type == tp.POSE_STAMPED:
        c = psi
    codec = PlanarCodec(spec)
    raw = codec.pack(ns, a, b, c)
    assert raw == _reference(spec, ns, a, b, c, spec.frame_id)
    back = codec.unpack(raw)
    assert back[:3] == (ns, a, b)
    assert _same_angle(back[3], c) if spec.msg_type == tp.POSE_STAMPED else back[3] == c
    # every float64 field: the carried ones hold layout.encode(a, b, c), the constants +0.0
    _, every = StampedCodec(spec.msg_type, "").unpack(raw)
    by_path = dict(zip(layout.floats, every, strict=True))
    assert tuple(by_path[p] for p in layout.carried) == layout.encode((a, b, c))
    assert all(struct.pack("<d", by_path[p]) == bytes(8) for p in layout.constants)  # +0.0
    # big-endian bytes of the same message decode to the same values
    be = b"\x00\x00\x00\x00" + struct.pack(
        f">iII{len(spec.frame_id) + 1}s", *divmod(ns, 10**9), len(spec.frame_id) + 1,
        spec.frame_id.encode() + b"\x00",
    )  # fmt: skip
    be += bytes((-(len(be) - 4)) % 8) + struct.pack(f">{len(every)}d", *every)
    assert codec.unpack(be) == back
    # received(): what unpack(pack()) gives, without the bytes (issue 13), bit for bit
    assert [struct.pack("<d", v) for v in codec.received(a, b, c)] == [
        struct.pack("<d", v) for v in back[1:]
    ]


def test_planar_codec_needs_planar_values() -> None:
    with pytest.raises(ValueError, match="not a header"):
        PlanarCodec(tp.CLOCK)
    with pytest.raises(ValueError, match="no CDR codec"):
        StampedCodec(tp.CLOCK_MSG, "")
