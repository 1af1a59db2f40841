"""fish_msgs_py.cdr against rosbags' CDR serializer (the reference for the bag bytes)."""

from __future__ import annotations

import math
import struct

import pytest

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
