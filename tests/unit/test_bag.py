"""rosbag2/MCAP recording and reading of the fish topics (fish_system.bag), through tmp_path."""

from __future__ import annotations

import math
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.rosbag2 import StoragePlugin, Writer

from fish_msgs_py import topics as tp
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.convert import yaw_to_quaternion
from fish_msgs_py.errors import NonFiniteError
from fish_system.bag import COLUMNS, BagRecorder, read_bag, recover_bag, typestore
from fish_system.bag_schemas import generate, schemas

pytestmark = pytest.mark.unit

N_STEPS = 50


def _writer_for(bag: BagRecorder, spec: tp.TopicSpec) -> Callable[..., Any]:
    return {
        tp.POSE_STAMPED: bag.write_pose,
        tp.TWIST_STAMPED: bag.write_twist,
        tp.WRENCH_STAMPED: bag.write_wrench,
        tp.VECTOR3_STAMPED: bag.write_vector3,
    }[spec.msg_type]


def _record_all(path: Path, n_steps: int = N_STEPS, seed: int = 1) -> dict[str, np.ndarray]:
    """Write n_steps control steps of every topic with random values; return what was written."""
    rng = np.random.default_rng(seed)
    written: dict[str, np.ndarray] = {}
    with BagRecorder(path) as bag:
        for spec in tp.ALL_TOPICS:
            written[spec.name] = rng.uniform(-5.0, 5.0, size=(n_steps, 3))
            if spec.msg_type == tp.POSE_STAMPED:
                written[spec.name][:, 2] = rng.uniform(-math.pi, math.pi, n_steps)
        for k in range(n_steps):
            for spec in tp.ALL_TOPICS:
                _writer_for(bag, spec)(spec, k / 100, *map(float, written[spec.name][k]))
    return written


def _msg(msgtype: str, sec: int, nanosec: int, frame_id: str, *values: float) -> object:
    """A typestore message of one of the stamped types (independent of BagRecorder)."""
    types = typestore().types
    vec = types["geometry_msgs/msg/Vector3"]
    header = types["std_msgs/msg/Header"](
        stamp=types["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id
    )
    a, b, c = values
    if msgtype == tp.POSE_STAMPED:
        qx, qy, qz, qw = yaw_to_quaternion(c)
        body = types["geometry_msgs/msg/Pose"](
            position=types["geometry_msgs/msg/Point"](x=a, y=b, z=0.0),
            orientation=types["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
        )
        return types[msgtype](header=header, pose=body)
    if msgtype == tp.TWIST_STAMPED:
        body = types["geometry_msgs/msg/Twist"](
            linear=vec(x=a, y=b, z=0.0), angular=vec(x=0.0, y=0.0, z=c)
        )
        return types[msgtype](header=header, twist=body)
    if msgtype == tp.WRENCH_STAMPED:
        body = types["geometry_msgs/msg/Wrench"](
            force=vec(x=a, y=b, z=0.0), torque=vec(x=0.0, y=0.0, z=c)
        )
        return types[msgtype](header=header, wrench=body)
    return types[msgtype](header=header, vector=vec(x=a, y=b, z=c))


def _cdr(msgtype: str, *args: object) -> bytes:
    return bytes(typestore().serialize_cdr(_msg(msgtype, *args), msgtype))  # type: ignore[arg-type]


# --- round trip ------------------------------------------------------------------------------
def test_round_trip_every_topic(tmp_path: Path) -> None:
    path = tmp_path / "run"
    written = _record_all(path)
    data = read_bag(path)
    assert data.skipped == ()
    t = np.arange(N_STEPS) / 100
    for spec in tp.ALL_TOPICS:
        assert data.has(spec.name)
        cols = data[spec.name]
        assert tuple(cols) == COLUMNS[spec.msg_type]
        assert all(col.dtype == np.float64 for col in cols.values())
        np.testing.assert_array_equal(cols["t"], t)
        values = np.column_stack([cols[c] for c in COLUMNS[spec.msg_type][1:]])
        if spec.msg_type == tp.POSE_STAMPED:
            np.testing.assert_array_equal(values[:, :2], written[spec.name][:, :2])
            np.testing.assert_allclose(values[:, 2], written[spec.name][:, 2], rtol=0, atol=1e-15)
        else:
            np.testing.assert_array_equal(values, written[spec.name])


def test_metadata(tmp_path: Path) -> None:
    path = tmp_path / "run"
    _record_all(path)
    meta_file = path / "metadata.yaml"
    assert meta_file.is_file()
    info = yaml.safe_load(meta_file.read_text())["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap"
    assert info["message_count"] == N_STEPS * len(tp.ALL_TOPICS)
    by_topic = {x["topic_metadata"]["name"]: x for x in info["topics_with_message_count"]}
    for spec in tp.ALL_TOPICS:
        meta = by_topic[spec.name]
        assert meta["message_count"] == N_STEPS
        assert meta["topic_metadata"]["type"] == spec.msg_type
        (qos,) = meta["topic_metadata"]["offered_qos_profiles"]
        assert (qos["reliability"], qos["durability"], qos["depth"]) == (
            "reliable",
            "volatile",
            1000,  # offered: the publisher's writer_depth
        )
    data = read_bag(path)
    assert data.metadata.message_count == N_STEPS * len(tp.ALL_TOPICS)
    # the measured tail is recorded beside the control topics; this bag wrote none
    assert data.metadata.topic_counts == {
        **{s.name: N_STEPS for s in tp.ALL_TOPICS},
        tp.TAIL_STATE.name: 0,
    }
    assert data.metadata.topic_types == {s.name: s.msg_type for s in tp.RECORDED_TOPICS}
    assert data.metadata.duration_s == pytest.approx((N_STEPS - 1) / 100, abs=1e-12)
    assert data.metadata.start_s == 0.0


def test_mcap_reader_sees_ros2_schemas_and_stamps(tmp_path: Path) -> None:
    path = tmp_path / "run"
    written = _record_all(path, n_steps=5)
    (mcap_file,) = path.glob("*.mcap")
    with mcap_file.open("rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None
        schemas = {s.name: s for s in summary.schemas.values()}
        assert set(schemas) == {s.msg_type for s in tp.ALL_TOPICS}
        assert all(s.encoding == "ros2msg" for s in schemas.values())
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == {s.name for s in tp.RECORDED_TOPICS}
        assert all(c.message_encoding == "cdr" for c in channels.values())
        count = 0
        for schema, channel, message in reader.iter_messages():
            assert schema is not None
            spec = tp.topic_by_name(channel.topic)
            msg = typestore().deserialize_cdr(message.data, schema.name)
            stamp = msg.header.stamp  # type: ignore[attr-defined]
            assert msg.header.frame_id == spec.frame_id  # type: ignore[attr-defined]
            assert message.log_time == stamp.sec * 10**9 + stamp.nanosec
            # the bytes are exactly what typestore.serialize_cdr makes of the same values
            k = round(message.log_time / 1e7)
            expected = _cdr(
                schema.name, 0, k * 10_000_000, spec.frame_id, *written[spec.name][k].tolist()
            )
            assert bytes(message.data) == expected
            count += 1
        assert count == 5 * len(tp.ALL_TOPICS)


def test_write_raw_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "raw"
    raw = {
        tp.POSE.name: _cdr(tp.POSE_STAMPED, 2, 500_000_000, "world", 1.5, -2.25, 0.5),
        tp.TWIST.name: _cdr(tp.TWIST_STAMPED, 2, 500_000_000, "base_link", 0.3, -0.01, 0.2),
        tp.WRENCH.name: _cdr(tp.WRENCH_STAMPED, 2, 500_000_000, "base_link", 1.0, 2.0, -3.0),
        tp.FIN.name: _cdr(tp.VECTOR3_STAMPED, 2, 500_000_000, "caudal_fin", 1.5, 0.1, 0.4),
    }
    with BagRecorder(path) as bag:
        for name, data in raw.items():
            bag.write_raw(name, 2_500_000_000, data)
    data = read_bag(path)
    assert data[tp.POSE.name]["t"].tolist() == [2.5]
    assert data[tp.POSE.name]["x"].tolist() == [1.5]
    assert data[tp.POSE.name]["y"].tolist() == [-2.25]
    assert data[tp.POSE.name]["psi"][0] == pytest.approx(0.5, abs=1e-15)
    assert [data[tp.TWIST.name][c][0] for c in ("vx", "vy", "wz")] == [0.3, -0.01, 0.2]
    assert [data[tp.WRENCH.name][c][0] for c in ("fx", "fy", "tz")] == [1.0, 2.0, -3.0]
    assert [data[tp.FIN.name][c][0] for c in ("x", "y", "z")] == [1.5, 0.1, 0.4]
    assert not data.has(tp.REF_POSE.name)
    with (path / "raw.mcap").open("rb") as stream:
        stored = {c.topic: bytes(m.data) for _, c, m in make_reader(stream).iter_messages()}
    assert stored == raw  # no re-encoding


def test_write_raw_clock(tmp_path: Path) -> None:
    types = typestore().types
    clock = types[tp.CLOCK_MSG](clock=types["builtin_interfaces/msg/Time"](sec=3, nanosec=10))
    cdr = bytes(typestore().serialize_cdr(clock, tp.CLOCK_MSG))
    with BagRecorder(tmp_path / "c", topics=(tp.CLOCK,)) as bag:
        bag.write_raw(tp.CLOCK.name, 3_000_000_010, cdr)
    assert read_bag(tmp_path / "c")[tp.CLOCK.name]["t"].tolist() == [3.00000001]


# --- refusals --------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("spec", "args", "field"),
    [
        (tp.POSE, (1.0, math.nan, 0.0), "y"),
        (tp.REF_POSE, (1.0, 2.0, math.inf), "psi"),
        (tp.TWIST, (math.nan, 0.0, 0.0), "vx"),
        (tp.REF_TWIST, (0.0, 0.0, -math.inf), "wz"),
        (tp.WRENCH, (0.0, math.nan, 0.0), "fy"),
        (tp.DIST_HAT, (0.0, 0.0, math.nan), "tz"),
        (tp.FIN, (math.nan, 0.1, 0.2), "x"),
        (tp.FIN, (1.0, 0.1, math.inf), "z"),
    ],
)
def test_non_finite_refused_with_field_named(
    tmp_path: Path, spec: tp.TopicSpec, args: tuple[float, float, float], field: str
) -> None:
    path = tmp_path / "nan"
    with BagRecorder(path) as bag:
        with pytest.raises(NonFiniteError, match=rf"{spec.name}: field {field} = -?(nan|inf)"):
            _writer_for(bag, spec)(spec, 0.1, *args)
        assert bag.message_count == 0
    assert not read_bag(path).topics


def test_non_finite_or_negative_stamp_refused(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "t") as bag:
        with pytest.raises(NonFiniteError, match="header stamp time t = nan s is not finite"):
            bag.write_vector3(tp.FIN, math.nan, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match=r"t = -0\.01"):
            bag.write_vector3(tp.FIN, -0.01, 1.0, 0.0, 0.0)
        with pytest.raises(ValueError, match="t_ns"):
            bag.write_raw(tp.FIN.name, -1, b"")
        assert bag.message_count == 0


def test_write_raw_refuses_nan_and_garbage(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "r") as bag:
        bad = _cdr(tp.WRENCH_STAMPED, 0, 0, "base_link", 1.0, math.nan, 0.0)
        with pytest.raises(NonFiniteError, match=r"/fish/control/wrench: field wrench\.force\.y"):
            bag.write_raw(tp.WRENCH.name, 0, bad)
        with pytest.raises(ValueError, match="do not decode"):
            bag.write_raw(tp.WRENCH.name, 0, b"\x00\x01\x00\x00\x01")
        assert bag.message_count == 0


def test_existing_path_refused(tmp_path: Path) -> None:
    path = tmp_path / "run"
    _record_all(path, n_steps=2)
    before = sorted(p.name for p in path.iterdir())
    with pytest.raises(FileExistsError, match="run"):
        BagRecorder(path)
    (tmp_path / "file").write_text("x")
    with pytest.raises(FileExistsError, match="file"):
        BagRecorder(tmp_path / "file")
    assert sorted(p.name for p in path.iterdir()) == before
    assert read_bag(path).metadata.message_count == 2 * len(tp.ALL_TOPICS)


def test_wrong_type_and_unknown_topic(tmp_path: Path) -> None:
    with BagRecorder(tmp_path / "w", topics=(tp.POSE,)) as bag:
        with pytest.raises(TypeError, match="PoseStamped"):
            bag.write_twist(tp.POSE, 0.0, 0.0, 0.0, 0.0)
        with pytest.raises(KeyError, match="/fish/fin/command"):
            bag.write_vector3(tp.FIN, 0.0, 1.0, 0.0, 0.0)
        with pytest.raises(KeyError, match="/nope"):
            bag.write_raw("/nope", 0, b"")


def test_duplicate_topics_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="twice"):
        BagRecorder(tmp_path / "d", topics=(tp.POSE, tp.POSE))
    assert not (tmp_path / "d").exists()


# --- reading partial and foreign bags --------------------------------------------------------
def test_read_bag_lacking_topics(tmp_path: Path) -> None:
    path = tmp_path / "part"
    with BagRecorder(path, topics=(tp.POSE, tp.FIN)) as bag:
        bag.write_pose(tp.POSE, 0.0, 1.0, 2.0, 0.3)
        bag.write_pose(tp.POSE, 0.01, 1.1, 2.0, 0.3)
    data = read_bag(path)
    assert data.has(tp.POSE.name)
    assert data[tp.POSE.name]["x"].tolist() == [1.0, 1.1]
    assert not data.has(tp.FIN.name)  # connection without messages
    assert not data.has(tp.WRENCH.name)  # not in the bag at all
    assert data.metadata.topic_counts == {tp.POSE.name: 2, tp.FIN.name: 0}
    with pytest.raises(KeyError, match="/fish/control/wrench"):
        data[tp.WRENCH.name]


def test_unknown_types_skipped(tmp_path: Path) -> None:
    path = tmp_path / "foreign"
    store = typestore()
    string = store.types["std_msgs/msg/String"](data="hello")
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conn = writer.add_connection("/chatter", "std_msgs/msg/String", typestore=store)
        writer.write(conn, 5, bytes(store.serialize_cdr(string, "std_msgs/msg/String")))
        conn = writer.add_connection(tp.FIN.name, tp.VECTOR3_STAMPED, typestore=store)
        writer.write(conn, 7, _cdr(tp.VECTOR3_STAMPED, 0, 7, "caudal_fin", 1.0, 2.0, 3.0))
    data = read_bag(path)
    assert len(data.skipped) == 1 and "/chatter" in data.skipped[0]
    assert "std_msgs/msg/String" in data.skipped[0]
    assert not data.has("/chatter")
    assert data[tp.FIN.name]["z"].tolist() == [3.0]
    assert data[tp.FIN.name]["t"].tolist() == [7e-9]
    assert data.metadata.message_count == 2


def test_read_missing_bag(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="nothing"):
        read_bag(tmp_path / "nothing")


# --- closing, exceptions, flushing and recovery ----------------------------------------------
def test_close_idempotent_and_write_after_close(tmp_path: Path) -> None:
    bag = BagRecorder(tmp_path / "c")
    bag.write_vector3(tp.FIN, 0.0, 1.0, 0.0, 0.0)
    bag.close()
    bag.close()
    assert bag.closed
    with pytest.raises(RuntimeError, match="closed"):
        bag.write_vector3(tp.FIN, 0.01, 1.0, 0.0, 0.0)
    with pytest.raises(RuntimeError, match="closed"):
        bag.flush()
    assert read_bag(tmp_path / "c").metadata.message_count == 1


def test_bag_of_failed_run_stays_readable(tmp_path: Path) -> None:
    path = tmp_path / "failed"
    with pytest.raises(ZeroDivisionError), BagRecorder(path) as bag:
        bag.write_pose(tp.POSE, 0.0, 1.0, 2.0, 0.0)
        _ = 1 / 0
    assert read_bag(path)[tp.POSE.name]["x"].tolist() == [1.0]


def _simulate_kill(bag: BagRecorder, dst: Path) -> Path:
    """Copy the bag directory as a SIGKILL would leave it now (OS-visible bytes only)."""
    shutil.copytree(bag.path, dst)
    return dst


def test_flush_then_kill_loses_only_pending(tmp_path: Path) -> None:
    bag = BagRecorder(tmp_path / "live")
    assert bag.flush() is False  # nothing pending yet
    for k in range(30):
        bag.write_twist(tp.TWIST, k / 100, 0.1 * k, 0.0, 0.0)
    assert bag.flush() is True
    for k in range(30, 40):
        bag.write_twist(tp.TWIST, k / 100, 0.1 * k, 0.0, 0.0)
    assert bag.flush() is True
    for k in range(40, 45):  # pending, not flushed: lost on a kill
        bag.write_twist(tp.TWIST, k / 100, 0.1 * k, 0.0, 0.0)
    killed = _simulate_kill(bag, tmp_path / "killed")
    bag.close()
    assert not (killed / "metadata.yaml").exists()
    with pytest.raises(ValueError, match="recover_bag"):
        read_bag(killed)

    assert recover_bag(killed, tmp_path / "recovered") == 40
    data = read_bag(tmp_path / "recovered")
    np.testing.assert_array_equal(data[tp.TWIST.name]["t"], np.arange(40) / 100)
    np.testing.assert_array_equal(data[tp.TWIST.name]["vx"], 0.1 * np.arange(40))
    meta = yaml.safe_load((tmp_path / "recovered" / "metadata.yaml").read_text())
    (topic,) = meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    assert topic["topic_metadata"]["offered_qos_profiles"][0]["reliability"] == "reliable"
    # the live bag, closed normally, has everything, also for mcap's indexed reader
    assert read_bag(tmp_path / "live").metadata.message_count == 45
    with (tmp_path / "live" / "live.mcap").open("rb") as stream:
        assert sum(1 for _ in make_reader(stream).iter_messages()) == 45


def test_recover_truncated_mid_chunk(tmp_path: Path) -> None:
    bag = BagRecorder(tmp_path / "live")
    for k in range(20):
        bag.write_vector3(tp.FIN, k / 100, 1.0, 0.0, float(k))
    bag.flush()
    size_after_first_chunk = bag.mcap_path.stat().st_size
    for k in range(20, 40):
        bag.write_vector3(tp.FIN, k / 100, 1.0, 0.0, float(k))
    bag.flush()
    killed = _simulate_kill(bag, tmp_path / "killed")
    bag.close()
    mcap_file = killed / "live.mcap"
    mcap_file.write_bytes(mcap_file.read_bytes()[: size_after_first_chunk + 100])
    assert recover_bag(killed, tmp_path / "recovered") == 20
    assert read_bag(tmp_path / "recovered")[tp.FIN.name]["z"].tolist() == [
        float(k) for k in range(20)
    ]
    with pytest.raises(FileExistsError):
        recover_bag(killed, tmp_path / "recovered")


def test_flush_interval_flushes_while_writing(tmp_path: Path) -> None:
    bag = BagRecorder(tmp_path / "live", flush_interval_s=1e-9)  # every write flushes
    for k in range(12):
        bag.write_wrench(tp.WRENCH, k / 100, float(k), 0.0, 0.0)
    killed = _simulate_kill(bag, tmp_path / "killed")
    bag.close()
    assert recover_bag(killed, tmp_path / "recovered") == 12
    with pytest.raises(ValueError, match="flush_interval_s"):
        BagRecorder(tmp_path / "x", flush_interval_s=0.0)


# --- the typed writer writes the nodes' codec bytes -------------------------------------------
def test_typed_writer_bytes_are_the_codec_bytes(tmp_path: Path) -> None:
    """A core bag (typed writer) and a graph bag (write_raw of node bytes) hold the same bytes."""
    typed, raw = tmp_path / "typed", tmp_path / "raw"
    written = _record_all(typed, n_steps=20, seed=7)
    with BagRecorder(raw) as bag:
        for k in range(20):
            for spec in tp.ALL_TOPICS:
                cdr = PlanarCodec(spec).pack(k * 10_000_000, *map(float, written[spec.name][k]))
                bag.write_raw(spec.name, k * 10_000_000, cdr)
    stored = {}
    for path in (typed, raw):
        with next(path.glob("*.mcap")).open("rb") as stream:
            stored[path] = [
                (c.topic, m.log_time, bytes(m.data))
                for _, c, m in make_reader(stream).iter_messages(log_time_order=False)
            ]
    assert len(stored[typed]) == 20 * len(tp.ALL_TOPICS)
    assert stored[typed] == stored[raw]


def test_columns_are_the_layouts() -> None:
    assert COLUMNS == {
        tp.POSE_STAMPED: ("t", "x", "y", "psi"),
        tp.TWIST_STAMPED: ("t", "vx", "vy", "wz"),
        tp.WRENCH_STAMPED: ("t", "fx", "fy", "tz"),
        tp.VECTOR3_STAMPED: ("t", "x", "y", "z"),
        tp.CLOCK_MSG: ("t",),
    }


# --- the fast appender writes what rosbags' Writer.write writes (issue 13) --------------------
def _mixed_bag(path: Path, *, fast: bool) -> BagRecorder:
    """Typed steps, raw messages out of time order and flushes; > 1 MiB, so several chunks."""
    bag = BagRecorder(path)
    if not fast:
        bag._appender = None  # every message through rosbags' own Writer.write
    rng = np.random.default_rng(13)
    planar = [s for s in tp.ALL_TOPICS if s.name in bag._codecs]
    for k in range(2500):
        rows = [(s, *map(float, rng.uniform(-3.0, 3.0, 3))) for s in planar]
        bag.write_planar_step(k / 100, rows)
        if k % 97 == 0:  # a late raw message (log time before the last one) and a flush
            spec = planar[k % len(planar)]
            ns = max(0, k * 10_000_000 - 35_000_000)
            bag.write_raw(spec.name, ns, PlanarCodec(spec).pack(ns, 1.0, -2.0, 0.5))
            bag.flush()
    bag.close()
    return bag


def _rosbags_add_connection(writer: Any, topic: str, msgtype: str, qos: Any, **schema: Any) -> Any:
    """rosbags' own ``Writer.add_connection`` (ruamel's QoS YAML), for the comparisons."""
    return writer.add_connection(topic, msgtype, offered_qos_profiles=list(qos), **schema)


def test_fast_appender_is_byte_identical_to_rosbags_writer(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The appender, the connections' QoS YAML and the close against rosbags' own calls."""
    from fish_system import bag as bag_module

    fast, slow = tmp_path / "fast" / "bag", tmp_path / "slow" / "bag"  # the name is in the file
    probe = BagRecorder(tmp_path / "probe")
    assert probe._appender is not None  # the installed rosbags is supported: the path is used
    probe.close()
    _mixed_bag(fast, fast=True)
    with monkeypatch.context() as m:
        m.setattr(bag_module, "_add_connection", _rosbags_add_connection)
        m.setattr(bag_module, "_close_writer", lambda writer: writer.close())
        _mixed_bag(slow, fast=False)
    blob = (fast / "bag.mcap").read_bytes()
    assert len(blob) > 3 * 2**20  # several chunks closed by the 1 MiB limit
    assert blob == (slow / "bag.mcap").read_bytes()
    assert (fast / "metadata.yaml").read_text() == (slow / "metadata.yaml").read_text()
    assert read_bag(fast).metadata.message_count == 2500 * len(tp.ALL_TOPICS) + 26


def test_write_planar_step_equals_the_typed_writers(tmp_path: Path) -> None:
    typed, step = tmp_path / "typed" / "bag", tmp_path / "step" / "bag"
    written = _record_all(typed, n_steps=20, seed=3)
    with BagRecorder(step) as bag:
        for k in range(20):
            bag.write_planar_step(
                k / 100, [(s, *map(float, written[s.name][k])) for s in tp.ALL_TOPICS]
            )
        with pytest.raises(NonFiniteError, match=tp.WRENCH.name):
            bag.write_planar_step(0.2, [(tp.WRENCH, 1.0, math.nan, 0.0)])
    assert (typed / "bag.mcap").read_bytes() == (step / "bag.mcap").read_bytes()


def test_write_planar_values_equals_write_planar_step(tmp_path: Path) -> None:
    """The flattened writer stores the same bytes (and keeps the same messages) as the
    row writer, refuses the same non-finite value after writing the rows before it, and
    checks its value count."""
    specs = tuple(tp.ALL_TOPICS)
    rng = np.random.default_rng(8)
    steps = [rng.uniform(-3.0, 3.0, 3 * len(specs)).tolist() for _ in range(25)]
    bad = [*steps[0][:7], math.inf, *steps[0][8:]]  # row 2 (REF_POSE) refused
    for how in ("rows", "values"):
        with BagRecorder(tmp_path / how / "bag", keep_messages=True) as bag:
            for k, vals in enumerate(steps):
                if how == "rows":
                    it = iter(vals)
                    bag.write_planar_step(k / 100, list(zip(specs, it, it, it)))
                else:
                    bag.write_planar_values(k / 100, specs, vals)
            with pytest.raises(NonFiniteError, match=tp.REF_POSE.name):
                if how == "rows":
                    it = iter(bad)
                    bag.write_planar_step(0.25, list(zip(specs, it, it, it)))
                else:
                    bag.write_planar_values(0.25, specs, bad)
            if how == "values":
                with pytest.raises(ValueError, match="3 per topic"):
                    bag.write_planar_values(0.26, specs, steps[0][:-1])
        assert bag.message_count == 25 * len(specs) + 2
    rows, values = tmp_path / "rows" / "bag", tmp_path / "values" / "bag"
    assert (rows / "bag.mcap").read_bytes() == (values / "bag.mcap").read_bytes()
    assert (rows / "metadata.yaml").read_text() == (values / "metadata.yaml").read_text()


def test_shipped_schemas_equal_the_typestore() -> None:
    """bag_schemas.json is what rosbags' Jazzy typestore generates (regenerate: python -m
    fish_system.bag_schemas), for every message type of the contract."""
    shipped = schemas()
    assert shipped == generate()
    assert {s.msg_type for s in tp.ALL_TOPICS} <= set(shipped)


def test_recording_does_not_build_the_typestore(tmp_path: Path) -> None:
    """Typed writes and read_bag of the planar topics never import the Jazzy store (0.1 s);
    write_raw, which checks its bytes by deserializing them, does."""
    bag = str(tmp_path / "bag")
    code = (
        "import sys\n"
        "from fish_msgs_py import topics as tp\n"
        "from fish_msgs_py.cdr import PlanarCodec\n"
        "from fish_system.bag import BagRecorder, read_bag\n"
        "store = 'rosbags.typesys.stores.ros2_jazzy'\n"
        f"with BagRecorder({bag!r}) as bag:\n"
        "    bag.write_twist(tp.TWIST, 0.0, 1.0, 2.0, 3.0)\n"
        f"assert read_bag({bag!r})[tp.TWIST.name]['vx'].tolist() == [1.0]\n"
        "print(store in sys.modules, end=' ')\n"
        f"with BagRecorder({bag + '_raw'!r}) as bag:\n"
        "    bag.write_raw(tp.TWIST.name, 10, PlanarCodec(tp.TWIST).pack(10, 4.0, 5.0, 6.0))\n"
        "print(store in sys.modules)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]


def test_read_bag_decodes_as_rosbags_deserializer(tmp_path: Path) -> None:
    """read_bag's codec path gives, column by column and bit for bit, what rosbags'
    deserializer plus the layout's read gives (poses through their quaternion; a Clock)."""
    from rosbags.rosbag2 import Reader

    from fish_msgs_py.cdr import ClockCodec
    from fish_msgs_py.layouts import LAYOUTS

    path = tmp_path / "bag"
    with BagRecorder(path, topics=[*tp.ALL_TOPICS, tp.CLOCK]) as bag:
        rng = np.random.default_rng(11)
        for k in range(40):
            for spec in tp.ALL_TOPICS:
                _writer_for(bag, spec)(spec, k / 100, *map(float, rng.uniform(-4.0, 4.0, 3)))
            bag.write_raw(tp.CLOCK.name, k * 10_000_000, ClockCodec().pack(k * 10_000_000))
    data = read_bag(path)
    store = typestore()
    expected: dict[str, list[tuple[float, ...]]] = {}
    with Reader(path) as reader:
        for conn, _, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)
            layout = LAYOUTS[conn.msgtype]
            row = (layout.stamp_ns(msg) / 1e9, *layout.read(msg))
            expected.setdefault(conn.topic, []).append(row)
    assert set(data.topics) == set(expected) and tp.CLOCK.name in expected
    for topic, rows in expected.items():
        names = COLUMNS[data.metadata.topic_types[topic]]
        got = list(zip(*(data[topic][n].tolist() for n in names)))
        assert got == rows, topic


def test_data_in_memory_equals_read_bag(tmp_path: Path) -> None:
    """BagRecorder.data() (keep_messages) is read_bag of the closed bag: every column, the
    metadata and the skipped list; raw messages out of log-time order are sorted as there."""
    path = tmp_path / "bag"
    with BagRecorder(path, topics=[*tp.ALL_TOPICS, tp.CLOCK], keep_messages=True) as bag:
        rng = np.random.default_rng(4)
        for k in range(30):
            bag.write_planar_step(
                k / 100, [(s, *map(float, rng.uniform(-3.0, 3.0, 3))) for s in tp.ALL_TOPICS[:-2]]
            )
        late = PlanarCodec(tp.FIN).pack(5_000_000, 1.0, 0.1, 0.3)
        bag.write_raw(tp.FIN.name, 5_000_000, late)  # between steps 0 and 1
    mem, disk = bag.data(), read_bag(path)
    assert mem.metadata == disk.metadata and mem.skipped == disk.skipped
    assert set(mem.topics) == set(disk.topics)
    for topic, cols in disk.topics.items():
        assert set(mem.topics[topic]) == set(cols)
        for name, values in cols.items():
            assert mem.topics[topic][name].tolist() == values.tolist(), (topic, name)
    with BagRecorder(tmp_path / "plain") as plain, pytest.raises(RuntimeError, match="keep"):
        plain.data()


# --- the bag's close writes what rosbags' Writer.close writes (issue 13) ----------------------
@pytest.mark.parametrize(
    "name",
    [
        "bag",
        "a_bag_directory_name_long_enough_that_its_mcap_file_name_passes_column_eighty_x",
        "b\u00e4g #1: 'x'",  # not a plain word: the ruamel path
    ],
)
def test_close_is_byte_identical_to_rosbags_close(
    tmp_path: Path, name: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """metadata.yaml and the .mcap (its channels' QoS and its metadata record) of a
    BagRecorder equal those of rosbags' own add_connection and Writer.close (ruamel's
    emitter): all topics, a subset, and no message."""
    from fish_system import bag as bag_module

    cases = {"all": tp.ALL_TOPICS, "two": (tp.POSE, tp.FIN), "empty": tp.ALL_TOPICS}
    for case, topics in cases.items():
        paths = {}
        for how in ("fast", "rosbags"):
            path = tmp_path / case / how / name
            with monkeypatch.context() as m:
                if how == "rosbags":
                    m.setattr(bag_module, "_add_connection", _rosbags_add_connection)
                rec = BagRecorder(path, topics=topics)
            if case != "empty":
                for k in range(30):
                    rec.write_planar_step(k / 100, [(s, 0.1 * k, -0.2, 0.3) for s in topics])
            if how == "rosbags":
                assert rec._writer is not None
                writer, rec._writer = rec._writer, None
                writer.close()
            else:
                rec.close()
            paths[how] = path
        fast, slow = paths["fast"], paths["rosbags"]
        assert (fast / "metadata.yaml").read_text() == (slow / "metadata.yaml").read_text()
        mcap = f"{name}.mcap"
        assert (fast / mcap).read_bytes() == (slow / mcap).read_bytes(), case
    # the libyaml path is the one taken for the project's bags (the ruamel fallback only for
    # what it does not cover): a dump of a QoS-like structure with a long hash matches ruamel
    data = {"k": [{"type_description_hash": "RIHS01_" + "ab" * 40, "depth": 10, "x": ""}]}
    assert bag_module._safe_dump(data) == bag_module._ruamel_dump(data)


def _rosbags_verdict(spec: tp.TopicSpec, raw: bytes) -> str:
    """What the recorder's check said before its fast path: rosbags decodes, then finite."""
    try:
        msg = typestore().deserialize_cdr(raw, spec.msg_type)
    except Exception:  # noqa: BLE001 - any refusal of rosbags
        return "undecodable"
    from fish_msgs_py.layouts import get_fields, layout_of

    floats = get_fields(msg, layout_of(spec.msg_type).floats)
    return "ok" if all(math.isfinite(v) for v in floats) else "non-finite"


def test_raw_check_fast_path_agrees_with_rosbags_on_mutated_messages(tmp_path: Path) -> None:
    """The recorder's fast check of raw CDR (issue 13) never accepts what rosbags refuses:
    valid messages, bit flips, truncations, extensions, NaN payloads, other frame ids."""
    from fish_system.bag import _check_cdr

    rng = np.random.default_rng(5)
    samples = [
        (tp.POSE, _cdr(tp.POSE_STAMPED, 1, 2, "world", 1.0, 2.0, 0.3)),
        (tp.TWIST, _cdr(tp.TWIST_STAMPED, 1, 2, "base_link", 0.1, -0.2, 0.03)),
        (tp.WRENCH, _cdr(tp.WRENCH_STAMPED, 3, 4, "b", 1.0, math.nan, 0.0)),
        (tp.FIN, _cdr(tp.VECTOR3_STAMPED, 5, 6, "", 2.0, 0.1, 0.0)),
    ]
    seen: dict[str, int] = {}
    for spec, good in samples:
        cases = [good, good[:-1], good + b"\x00" * 3, good + b"\x00" * 9, good[:12]]
        for _ in range(400):
            b = bytearray(good)
            for i in rng.integers(0, len(b), size=int(rng.integers(1, 3))):
                b[i] = int(rng.integers(0, 256))
            cases.append(bytes(b))
        for raw in cases:
            want = _rosbags_verdict(spec, raw)
            try:
                _check_cdr(typestore(), spec, raw)
                got = "ok"
            except NonFiniteError:
                got = "non-finite"
            except ValueError:
                got = "undecodable"
            assert got == want, (spec.name, raw.hex(), got, want)
            seen[got] = seen.get(got, 0) + 1
    assert seen.get("ok", 0) > 100 and seen.get("non-finite", 0) > 10
    assert seen.get("undecodable", 0) > 10


def test_uniform_table_equals_the_per_message_reader(tmp_path: Path) -> None:
    """The vectorised read-back (issue 13) gives the per-message reader's values bit for bit
    on every topic of a real core run, and falls back to it for a topic of mixed frames."""
    from fish_system.bag import _cdr_reader, _uniform_table
    from fish_system.core_runner import run_core
    from fish_system.scenario import load_scenario

    bag = tmp_path / "run"
    run_core(load_scenario("offshore").with_overrides(duration=3.0), bag, progress=False)
    from rosbags.rosbag2 import Reader

    with Reader(bag) as reader:
        by_topic: dict[str, tuple[str, list[bytes]]] = {}
        for conn, _ns, raw in reader.messages():
            by_topic.setdefault(conn.topic, (conn.msgtype, []))[1].append(bytes(raw))
    decoded = 0
    for topic, (msgtype, raws) in by_topic.items():
        if msgtype not in COLUMNS:
            continue
        fast = _uniform_table(msgtype, raws)
        assert fast is not None, topic
        slow = np.array([_cdr_reader(msgtype)(r) for r in raws], dtype=np.float64)
        assert fast.tolist() == slow.tolist(), topic
        decoded += 1
    assert decoded >= 10
    mixed = [
        PlanarCodec(tp.POSE).pack(10, 1.0, 2.0, 0.5),
        _cdr(tp.POSE_STAMPED, 0, 20, "another_frame", 1.5, 2.5, -0.5),
    ]
    assert _uniform_table(tp.POSE_STAMPED, mixed) is None
