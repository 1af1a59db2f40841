"""One layout, three encoders: rclpy's serializer, the nodes' raw codec and the bag writer.

For every topic of the contract and random finite values, the message built by
``fish_nodes.msgs.to_msg`` (setattr along the layout's paths) serializes in rclpy to the bytes
the raw codec packs and the bag writer stores, and each decodes back to the values. rclpy
only, no DDS graph (no Context is needed to serialize).

Fast-CDR leaves the alignment padding after ``header.frame_id`` as it found it in memory
(often bytes of an earlier message), so those 1-7 bytes are compared as zero on the codec's
side only; every other byte is compared exactly.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from rclpy.serialization import deserialize_message, serialize_message

from fish_msgs_py import topics as tp
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.convert import ns_from_seconds
from fish_msgs_py.layouts import LAYOUTS, MessageLayout
from fish_nodes.msgs import (
    MSG_TYPES,
    from_msg,
    from_pose_stamped,
    from_twist_stamped,
    from_vector3_stamped,
    from_wrench_stamped,
    to_msg,
    to_pose_stamped,
    to_twist_stamped,
    to_vector3_stamped,
    to_wrench_stamped,
)
from fish_system.bag import BagRecorder, read_bag

pytestmark = pytest.mark.ros

FINITE = st.floats(allow_nan=False, allow_infinity=False)
YAW = st.floats(-math.pi, math.pi)
#: stamp [s] within a window of WINDOW_S; example k is stamped k * 2 WINDOW_S + that, so the
#: stamps grow with k (the bag's log-time order is the order written) and reach about 1e6 s
TIME = st.floats(0.0, 1e4)
WINDOW_S = 1e4


def _padding(spec: tp.TopicSpec) -> slice:
    """Bytes between the end of ``header.frame_id`` and the first float64 (XCDR1, align 8)."""
    end = 4 + 12 + len(spec.frame_id) + 1
    return slice(end, 4 + -(-(end - 4) // 8) * 8)


def _same(spec: tp.TopicSpec, got: tuple[float, ...], want: tuple[float, ...]) -> bool:
    """Equal values; a pose's yaw equal modulo 2 pi to 1e-15 rad (a quaternion round trip)."""
    if spec.msg_type != tp.POSE_STAMPED:
        return got == want
    dpsi = math.remainder(got[2] - want[2], 2 * math.pi)
    return got[:2] == want[:2] and abs(dpsi) <= 1e-15


def _rclpy_fields(msg: object, prefix: str = "") -> list[tuple[str, str]]:
    """(path, type) of every primitive field of an rclpy message, through its introspection."""
    out: list[tuple[str, str]] = []
    for name, kind in msg.get_fields_and_field_types().items():  # type: ignore[attr-defined]
        if "/" in kind:
            out += _rclpy_fields(getattr(msg, name), f"{prefix}{name}.")
        else:
            out.append((f"{prefix}{name}", {"double": "float64"}.get(kind, kind)))
    return out


@pytest.mark.parametrize("layout", list(LAYOUTS.values()), ids=list(LAYOUTS))
def test_layout_is_the_rclpy_message(layout: MessageLayout) -> None:
    assert _rclpy_fields(MSG_TYPES[layout.msg_type]()) == [
        (f.path, f.dtype) for f in layout.fields
    ]


@pytest.mark.parametrize("spec", tp.ALL_TOPICS, ids=lambda s: s.name)
def test_rclpy_codec_and_bag_bytes_agree(spec: tp.TopicSpec, tmp_path: Path) -> None:
    codec = PlanarCodec(spec)
    cls = MSG_TYPES[spec.msg_type]
    pad = _padding(spec)
    expected: list[tuple[int, bytes]] = []
    values_written: list[tuple[float, tuple[float, float, float]]] = []

    with BagRecorder(tmp_path / "bag", topics=(spec,)) as bag:
        write = {
            tp.POSE_STAMPED: bag.write_pose,
            tp.TWIST_STAMPED: bag.write_twist,
            tp.WRENCH_STAMPED: bag.write_wrench,
            tp.VECTOR3_STAMPED: bag.write_vector3,
        }[spec.msg_type]

        @settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
        @given(u=TIME, a=FINITE, b=FINITE, c=FINITE, psi=YAW)
        def check(u: float, a: float, b: float, c: float, psi: float) -> None:
            if spec.msg_type == tp.POSE_STAMPED:
                c = psi
            t = len(expected) * 2 * WINDOW_S + u
            values = (a, b, c)
            ns = ns_from_seconds(t)
            packed = codec.pack(ns, a, b, c)
            write(spec, t, a, b, c)
            expected.append((ns, packed))
            values_written.append((ns / 1e9, values))
            # rclpy: the layout-driven message serializes to the codec's bytes
            ours = serialize_message(to_msg(spec, t, values))
            assert len(ours) == len(packed)
            assert ours[: pad.start] == packed[: pad.start]
            assert ours[pad.stop :] == packed[pad.stop :]
            assert packed[pad] == bytes(pad.stop - pad.start)
            # and each decodes back to the values
            got_ns, *got = codec.unpack(ours)
            assert got_ns == ns and _same(spec, tuple(got), values)
            back_t, back = from_msg(spec, deserialize_message(packed, cls))
            assert back_t == ns / 1e9 and _same(spec, tuple(back.tolist()), values)

        check()

    with (tmp_path / "bag" / "bag.mcap").open("rb") as stream:
        stored = [
            (m.log_time, bytes(m.data))
            for _, _, m in make_reader(stream).iter_messages(log_time_order=False)
        ]
    assert len(stored) == len(expected) >= 40
    assert stored == expected  # the bag writer stores exactly the codec's bytes
    # and the bag reader gives the values back
    cols = read_bag(tmp_path / "bag")[spec.name]
    names = LAYOUTS[spec.msg_type].columns
    assert cols["t"].tolist() == [t for t, _ in values_written]
    for i, (_, values) in enumerate(values_written):
        got = tuple(float(cols[name][i]) for name in names[1:])
        assert _same(spec, got, values), (i, got, values)


def test_named_helpers_are_to_msg_and_from_msg() -> None:
    pairs = [
        (tp.POSE, to_pose_stamped, from_pose_stamped, (1.0, -2.0, 0.25)),
        (tp.TWIST, to_twist_stamped, from_twist_stamped, (0.3, -0.01, 0.2)),
        (tp.WRENCH, to_wrench_stamped, from_wrench_stamped, (1.0, 2.0, -3.0)),
        (tp.FIN, to_vector3_stamped, from_vector3_stamped, (1.5, 0.1, 0.4)),
    ]
    for spec, to_named, from_named, values in pairs:
        msg = to_named(1.25, values)  # default frame: the contract's
        assert msg == to_msg(spec, 1.25, values)
        t, arr = from_named(msg)
        assert t == 1.25 and _same(spec, tuple(arr.tolist()), values)
        assert msg.header.frame_id == spec.frame_id
    pose = to_pose_stamped(0.0, (0.0, 0.0, 0.0))
    assert (pose.pose.orientation.w, pose.pose.position.z) == (1.0, 0.0)
