"""The live view (issue 15): Foxglove WebSocket server of the run's topics, without ROS.

A real WebSocket client (launch_scripts.foxglove_probe, speaking the Foxglove protocol through
the ``websockets`` package) subscribes every channel and checks what a viewer gets.
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.topics import ALL_TOPICS, POSE, RECORDED_TOPICS, REF_POSE
from fish_system.bag import read_bag, typestore
from fish_system.core_runner import run_core
from fish_system.foxglove_layout import layout_json
from fish_system.live_view import (
    REFERENCE_PATH,
    TF,
    TRACKING_ERROR,
    TRAIL,
    VIEW_TOPICS,
    LiveView,
    PathPacker,
    reference_xy,
    ros2msg_schema,
    tf_message,
)
from fish_system.ros_params import run_parameters
from fish_system.scenario import load_scenario
from launch_scripts.foxglove_probe import FoxgloveProbe

pytestmark = pytest.mark.unit

ROOT = Path(__file__).resolve().parents[2]
N_CHANNELS = len(RECORDED_TOPICS) + len(VIEW_TOPICS)


def received_n(probe: FoxgloveProbe, topic: str) -> int:
    return probe.received.counts.get(topic, 0)


def test_path_and_tf_bytes_are_what_rosbags_serializes() -> None:
    store = typestore()
    packer = PathPacker()
    elements = b"".join(packer.element(k * 10**8, 0.5 * k, -k, 0.3 * k) for k in range(7))
    raw = packer.message(12_345_678_901, elements)
    path = store.deserialize_cdr(raw, "nav_msgs/msg/Path")
    assert len(path.poses) == 7 and path.header.frame_id == "world"
    assert path.header.stamp.sec == 12 and path.header.stamp.nanosec == 345_678_901
    assert path.poses[3].pose.position.x == 1.5 and path.poses[3].pose.position.y == -3.0
    assert path.poses[3].pose.orientation.z == pytest.approx(math.sin(0.45))
    assert store.serialize_cdr(path, "nav_msgs/msg/Path") == raw
    raw_tf = tf_message(5 * 10**9 + 7, 1.5, 2.5, 0.7)
    tf = store.deserialize_cdr(raw_tf, "tf2_msgs/msg/TFMessage")
    (t,) = tf.transforms
    assert (t.header.frame_id, t.child_frame_id) == ("world", "base_link")
    assert t.transform.translation.x == 1.5 and t.transform.rotation.w == pytest.approx(
        math.cos(0.35)
    )
    assert store.serialize_cdr(tf, "tf2_msgs/msg/TFMessage") == raw_tf


def test_a_client_gets_the_bytes_offered_with_the_ros2_schemas() -> None:
    reference = np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 1.0]])
    view = LiveView(port=0, reference=reference)
    probe = FoxgloveProbe(view.url).start()
    try:
        assert probe.wait_for_channels(N_CHANNELS)
        codecs = {s.name: PlanarCodec(s) for s in ALL_TOPICS}
        sent: dict[str, bytes] = {}
        for k in range(50):
            ns = k * 10_000_000
            for spec in ALL_TOPICS:
                x = 0.01 * k + (0.3 if spec is REF_POSE else 0.0)
                sent[spec.name] = codecs[spec.name].pack(ns, x, 0.2, 0.1)
                view.offer(spec.name, ns, sent[spec.name])
            time.sleep(0.005)
        deadline = time.monotonic() + 10.0  # a loaded machine: wait for the client, then close
        while time.monotonic() < deadline and not (
            all(received_n(probe, s.name) == 50 for s in ALL_TOPICS)
            and TRAIL in probe.received.payloads
            and REFERENCE_PATH in probe.received.payloads
        ):
            time.sleep(0.05)
        time.sleep(0.6)  # one more trail, with every point
        stats = view.close(linger_s=0.5)
    finally:
        received = probe.stop()
    assert probe.error is None
    for spec in ALL_TOPICS:
        ch = received.channels[spec.name]
        assert (ch["encoding"], ch["schemaEncoding"]) == ("cdr", "ros2msg")
        assert ch["schemaName"] == spec.msg_type
        assert ch["schema"] == ros2msg_schema(spec.msg_type).decode()
        assert received.counts[spec.name] == 50
        assert received.payloads[spec.name] == sent[spec.name]  # not re-encoded
        assert received.log_times[spec.name] == [k * 10_000_000 for k in range(50)]
    assert stats.dropped == 0 and stats.offered == 50 * len(ALL_TOPICS)
    store = typestore()
    err = store.deserialize_cdr(
        received.payloads[TRACKING_ERROR], "geometry_msgs/msg/Vector3Stamped"
    )
    assert (err.vector.x, err.vector.y) == pytest.approx((-0.3, 0.0))
    assert err.vector.z == pytest.approx(0.3)
    assert received.counts[TF] == 50
    ref = store.deserialize_cdr(received.payloads[REFERENCE_PATH], "nav_msgs/msg/Path")
    assert [p.pose.position.x for p in ref.poses] == [0.0, 1.0, 2.0]
    trail = store.deserialize_cdr(received.payloads[TRAIL], "nav_msgs/msg/Path")
    assert 1 <= len(trail.poses) <= 50  # one point every 0.1 s of run time: 5 in 0.5 s
    assert trail.poses[-1].pose.position.x == pytest.approx(0.4)


def test_offer_never_blocks_and_a_full_queue_drops_the_oldest() -> None:
    view = LiveView(port=0, max_rate=1000.0, queue_size=500)
    probe = FoxgloveProbe(view.url, keep_payloads=False).start()
    try:
        assert probe.wait_for_channels(N_CHANNELS)
        codec = PlanarCodec(POSE)
        raws = [codec.pack(k * 1_000_000, 0.001 * k, 0.0, 0.0) for k in range(20_000)]
        t0 = time.perf_counter()
        for k, raw in enumerate(raws):
            view.offer(POSE.name, k * 1_000_000, raw)
        per_call = (time.perf_counter() - t0) / len(raws)
        stats = view.close()
    finally:
        received = probe.stop()
    assert per_call < 20e-6  # a deque append, whatever the viewer does
    assert stats.dropped > 10_000  # the budget (1000 messages/s) cannot keep up: dropped
    assert stats.offered == 20_000
    got = received.log_times[POSE.name]
    assert got == sorted(got) and got[-1] == 19_999 * 1_000_000  # the newest survive


def test_a_busy_port_is_refused_with_its_number() -> None:
    view = LiveView(port=0)
    try:
        with pytest.raises(ValueError, match=str(view.port)):
            LiveView(port=view.port)
    finally:
        view.close(linger_s=0.0)


def test_the_core_engine_serves_every_message_of_its_bag(tmp_path: Path) -> None:
    scenario = load_scenario("sine").with_overrides(duration=2.0)
    view = LiveView(port=0, reference=reference_xy(run_parameters(scenario)))
    probe = FoxgloveProbe(view.url, keep_payloads=False).start()
    try:
        assert probe.wait_for_channels(N_CHANNELS)
        run_core(scenario, tmp_path / "bag", progress=False, tap=view.offer)
        stats = view.close(linger_s=0.5)
    finally:
        received = probe.stop()
    data = read_bag(tmp_path / "bag")
    total = data.metadata.message_count
    assert stats.offered == total
    got = sum(received.counts.get(s.name, 0) for s in RECORDED_TOPICS)
    # what was never sent is counted as dropped; the rest reached the client (the close sends
    # the queue at the viewer's budget, within the server's backlog of 1024 per client)
    assert got == total - stats.dropped > 0
    for topic, stamps in received.log_times.items():
        if topic in data.topics:
            bag_ns = set(np.round(data[topic]["t"] * 1e9).astype(np.int64).tolist())
            assert set(stamps) <= bag_ns  # the log time is the bag's header stamp


def test_the_shipped_layout_is_the_generated_one_and_names_real_topics() -> None:
    shipped = (ROOT / "docs" / "foxglove" / "fish_layout.json").read_text()
    assert shipped == layout_json(), "regenerate: python -m fish_system.foxglove_layout"
    doc = json.loads(shipped)
    assert doc["version"] == 1
    text = json.dumps(doc)
    known = {s.name for s in ALL_TOPICS} | set(VIEW_TOPICS)
    used = {t for t in known if t in text}
    for must in (REFERENCE_PATH, TRAIL, TRACKING_ERROR, "/fish/fin/command", POSE.name):
        assert must in used
    for topic in ("/fish/observer/disturbance", "/fish/truth/disturbance"):
        assert topic in used


def test_bag_schemas_equal_the_live_schemas(tmp_path: Path) -> None:
    """A bag opened in Foxglove and the live view describe each topic with the same text."""
    run_core(load_scenario("sine").with_overrides(duration=0.1), tmp_path / "b", progress=False)
    with Reader(tmp_path / "b") as reader:
        for conn in reader.connections:
            assert conn.msgdef.data.encode() == ros2msg_schema(conn.msgtype)


def _connect_into(probes: list[FoxgloveProbe], url: str) -> None:
    probes.append(FoxgloveProbe(url, keep_payloads=False).start(timeout=5))


def test_a_client_connecting_while_the_view_starts_gets_every_topic() -> None:
    """foxglove-sdk 0.30 never advertises a channel created during a client's handshake to it
    (measured: 10 of 30 such starts lost a topic); the view creates every channel first."""
    codecs = [(s.name, PlanarCodec(s)) for s in ALL_TOPICS]
    for trial in range(10):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        probes: list[FoxgloveProbe] = []
        url = f"ws://127.0.0.1:{port}"
        connect = threading.Thread(target=_connect_into, args=(probes, url))
        connect.start()  # retries until the server listens: connects during the start-up
        view = LiveView(port=port)
        connect.join()
        (probe,) = probes
        try:
            assert probe.wait_for_channels(N_CHANNELS, timeout=5)
            for k in range(5):
                for name, codec in codecs:
                    view.offer(name, k, codec.pack(k, 1.0, 2.0, 3.0))
            view.close(linger_s=0.2)
        finally:
            received = probe.stop()
        missing = [name for name, _ in codecs if received.counts.get(name, 0) != 5]
        assert not missing, f"start {trial}: no messages of {missing}"
