"""The nodes one by one in a private Context: parameters, QoS, conversions, NaN handling."""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TwistStamped, Vector3Stamped, WrenchStamped
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock

from fish_controller.model_watch import yaw_drag
from fish_msgs_py import topics as tp
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.errors import FishConfigError
from fish_nodes.base import make_executor
from fish_nodes.controller_node import ControllerNode
from fish_nodes.disturbance_node import DisturbanceNode
from fish_nodes.guidance_node import GuidanceNode
from fish_nodes.msgs import MSG_TYPES, from_msg, qos_profile, to_msg, topic_qos_profile
from fish_nodes.observer_node import ObserverNode
from fish_nodes.plant_node import PlantNode
from fish_nodes.recorder_node import RecorderNode
from fish_plant.params import load_fish_params
from fish_system.ros_params import run_parameters, write_params_file
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.ros

NODE_CLASSES = (PlantNode, DisturbanceNode, ObserverNode, GuidanceNode, ControllerNode)


def test_qos_profile_of_the_contract() -> None:
    p = qos_profile(tp.POSE.qos)
    assert p.reliability == ReliabilityPolicy.RELIABLE
    assert p.durability == DurabilityPolicy.VOLATILE
    assert p.history == HistoryPolicy.KEEP_LAST and p.depth == 10
    best = qos_profile(tp.QosSpec(reliability="best_effort", depth=3, deadline_s=0.1), depth=50)
    assert best.reliability == ReliabilityPolicy.BEST_EFFORT and best.depth == 50
    assert best.deadline.nanoseconds == 100_000_000


@pytest.mark.parametrize("spec", tp.ALL_TOPICS, ids=lambda s: s.name)
def test_codec_matches_rclpy_serialization(spec: tp.TopicSpec) -> None:
    values = (0.5, -1.25, 0.3)
    msg = to_msg(spec, 2.37, values)
    assert msg.header.frame_id == spec.frame_id
    # rclpy's bytes (its padding bytes are not zeroed) decode with the node codec ...
    ns, a, b, c = PlanarCodec(spec).unpack(serialize_message(msg))
    assert ns == 2_370_000_000 and (a, b) == values[:2] and c == pytest.approx(values[2])
    # ... and the node codec's bytes deserialize in rclpy to the same message
    back = deserialize_message(PlanarCodec(spec).pack(ns, *values), MSG_TYPES[spec.msg_type])
    t, arr = from_msg(spec, back)
    assert t == 2.37
    np.testing.assert_allclose(arr, values, atol=1e-15)
    assert back.header.frame_id == spec.frame_id


def test_conversions_refuse_nan() -> None:
    with pytest.raises(ValueError, match="not finite"):
        to_msg(tp.FIN, 0.0, (math.nan, 0.0, 0.7))


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    """The parameters file fish-run writes for the default sine scenario."""
    sections = run_parameters(load_scenario("sine"), expect_recorder=False)
    return write_params_file(tmp_path / "params.yaml", sections)


def _node(cls: type, ctx: rclpy.Context, params_file: Path, **overrides: object) -> Any:
    return cls(
        context=ctx,
        cli_args=["--ros-args", "--params-file", str(params_file)],
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )


@pytest.mark.parametrize(
    ("cls", "name", "value", "expect"),
    [
        (
            PlantNode,
            "control_rate",
            5000.0,
            r"control_rate = 5000\.0 Hz is outside its range: must be within \[10, 1000\] Hz",
        ),
        (
            DisturbanceNode,
            "duration",
            -1.0,
            r"duration = -1\.0 s is outside its range: must be within \[0, 3600\] s",
        ),
        (ObserverNode, "observer_gain", 2000.0, r"observer_gain = 2000\.0 1/s is outside"),
        (DisturbanceNode, "seed", -5, r"seed = -5 is outside its range: must be within \[0, "),
        (ControllerNode, "duration", 5, r"duration = 5 has the wrong type: must be a double"),
        (PlantNode, "stall_warning", 0.0, r"stall_warning = 0\.0 s is outside"),
        (PlantNode, "initial_pose", [0.0, 1.0], r"initial_pose = \[0\.0, 1\.0\] must have 3"),
        (RecorderNode, "flush_period", 60.0, r"flush_period = 60\.0 s is outside"),
        (ControllerNode, "controller", "lqr", r"controller = 'lqr' is not a known control law"),
        (GuidanceNode, "gains.k_x", "x", r"gains\.k_x = 'x' has the wrong type"),
        (ControllerNode, "gains.k_x", 1.0, r"unknown parameter\(s\) gains\.k_x"),
        (GuidanceNode, "trajectory", "{", r"parameter trajectory = '\{' is not JSON"),
    ],
)
def test_bad_parameter_fails_at_start(
    ros_context: rclpy.Context,
    params_file: Path,
    cls: type,
    name: str,
    value: object,
    expect: str,
) -> None:
    with pytest.raises(FishConfigError, match=expect):
        _node(cls, ros_context, params_file, **{name: value})


def test_an_infeasible_trajectory_fails_at_start(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    fast = json.dumps({"type": "sine", "amplitude": 2.0, "speed": 0.5, "tau0": 0.0})
    with pytest.raises(ValueError, match="speed"):
        _node(GuidanceNode, ros_context, params_file, trajectory=fast)


@pytest.mark.parametrize("cls", NODE_CLASSES, ids=lambda c: c.__name__)
def test_every_parameter_is_typed_with_units_and_range(
    ros_context: rclpy.Context, params_file: Path, cls: type
) -> None:
    node = _node(cls, ros_context, params_file)
    try:
        assert node.get_namespace() == "/fish"
        names = list(node.param_values)
        for name, d in zip(names, node.describe_parameters(names), strict=True):
            assert d.description, name
            assert d.read_only, name
            value = node.get_parameter(name).value
            if isinstance(value, float) and not name.startswith("gains."):
                assert d.floating_point_range, name
                assert "[" in d.description, f"{name}: no unit in {d.description!r}"
            if isinstance(value, int) and not isinstance(value, bool):
                assert d.integer_range or name.startswith("gains."), name
        sine = load_scenario("sine")
        assert node.get_parameter("duration").value == sine.duration  # a double, as typed
        assert isinstance(node.get_parameter("duration").value, float)
        assert node.n_steps == sine.n_steps and node.rate == 100.0
    finally:
        node.destroy_node()


def _spin(executor: object, until: Callable[[], bool], timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not until() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.02)  # type: ignore[attr-defined]
    assert until(), "timed out"


def test_publishers_keep_the_writer_depth(ros_context: rclpy.Context, params_file: Path) -> None:
    """Writers keep 1000 samples (a slow recorder catches up), readers the contract's 10."""
    ctl = _node(ControllerNode, ros_context, params_file, lockstep=False)
    try:
        pubs = {
            p.topic_name: p.qos_profile.depth
            for p in ctl.publishers
            if p.topic_name.startswith("/fish/")
        }
        subs = {
            s.topic_name: s.qos_profile.depth
            for s in ctl.subscriptions
            if s.topic_name != tp.ARM.name  # the arm: transient local, the last one only
        }
    finally:
        ctl.destroy_node()
    assert pubs and set(pubs.values()) == {tp.FIN.qos.writer_depth} == {1000}, pubs
    assert subs and set(subs.values()) == {10}, subs


def _controller_rig(
    ctx: rclpy.Context, params_file: Path
) -> tuple[Any, Any, list[Vector3Stamped], dict[str, Any], Any]:
    """(controller, peer, fins, publishers by topic, executor): the controller node alone,
    started and armed, with a peer that publishes its inputs and records its fin command."""
    ctl = _node(ControllerNode, ctx, params_file, lockstep=False)
    peer = rclpy.create_node("peer", namespace="fish", context=ctx)
    fins: list[Vector3Stamped] = []
    # the controller's start gate waits for every reader of its fin command (plant, observer,
    # guidance): this peer stands in for all three
    for i in range(3):
        peer.create_subscription(
            Vector3Stamped,
            "fin/command",
            fins.append if i == 0 else (lambda m: None),
            qos_profile(tp.FIN.qos),
        )
    pub = {
        spec.name: peer.create_publisher(
            MSG_TYPES[spec.msg_type], spec.name, qos_profile(spec.qos)
        )
        for spec in (tp.TWIST, tp.REF_TWIST, tp.DIST_HAT)
    }
    executor = make_executor(ctx)
    executor.add_node(ctl)
    executor.add_node(peer)
    _spin(executor, lambda: ctl.ready and pub[tp.TWIST.name].get_subscription_count() > 0)
    arm = peer.create_publisher(Clock, tp.ARM.name, topic_qos_profile(tp.ARM))
    arm.publish(Clock())  # the graph's arm, time origin 0 (fish-run does this)
    _spin(executor, lambda: ctl.origin_ns == 0)
    return ctl, peer, fins, pub, executor


def _close_rig(ctl: Any, peer: Any, executor: Any) -> None:
    executor.remove_node(ctl)
    executor.remove_node(peer)
    ctl.destroy_node()
    peer.destroy_node()


def test_controller_holds_the_last_valid_command_on_nan(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    ctl, peer, fins, pub, executor = _controller_rig(ros_context, params_file)
    try:

        def step(t: float, nu: tuple[float, float, float]) -> None:
            pub[tp.REF_TWIST.name].publish(to_msg(tp.REF_TWIST, t, (0.08, 0.0, 0.0)))
            pub[tp.DIST_HAT.name].publish(to_msg(tp.DIST_HAT, t, (0.0, 0.0, 0.0)))
            msg = TwistStamped()
            msg.header.stamp.sec, msg.header.stamp.nanosec = 0, round(t * 1e9)
            msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = nu
            pub[tp.TWIST.name].publish(msg)  # to_msg would refuse the NaN

        step(0.01, (math.nan, 0.0, 0.0))
        _spin(executor, lambda: len(fins) >= 1)
        held = fins[0].vector
        c0 = ctl.block.initial_command
        assert (held.x, held.y, held.z) == (c0.freq, c0.bias, c0.amplitude)
        assert fins[0].header.stamp.nanosec == 10_000_000
        assert ctl.bad_inputs == 1
        step(0.02, (0.05, 0.01, 0.01))
        _spin(executor, lambda: len(fins) >= 2)
        v = fins[1].vector
        assert all(math.isfinite(x) for x in (v.x, v.y, v.z))
        assert fins[1].header.stamp.nanosec == 20_000_000
    finally:
        _close_rig(ctl, peer, executor)


def test_controller_reports_the_yaw_drag_error_on_diagnostics(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    """The controller node's model watch reads the measured velocity (issue 11): fed the
    estimate of a fish with half the model's yaw damping while it weaves, it publishes a WARN
    status naming the yaw drag error and the advice, once, within 20 s of stamps."""
    ctl, peer, fins, pub, executor = _controller_rig(ros_context, params_file)
    statuses: list[Any] = []
    peer.create_subscription(
        DiagnosticArray,
        tp.DIAGNOSTICS.name,
        lambda m: statuses.extend(m.status),
        topic_qos_profile(tp.DIAGNOSTICS),
    )
    p = load_fish_params()
    try:
        for k in range(1, 1801):  # 18 s at 100 Hz
            t = k / 100.0
            nu = (0.08, 0.003 * math.sin(0.05 * t), 0.04 * math.sin(0.05 * t))
            drag = yaw_drag(p, nu[1], nu[2])
            pub[tp.REF_TWIST.name].publish(to_msg(tp.REF_TWIST, t, (0.08, 0.0, 0.0)))
            pub[tp.DIST_HAT.name].publish(to_msg(tp.DIST_HAT, t, (0.0, 0.0, 0.5 * drag)))
            pub[tp.TWIST.name].publish(to_msg(tp.TWIST, t, nu))
            _spin(executor, lambda k=k: len(fins) >= k)
        state = ctl.model_watch_state
        assert state.fired_at is not None and state.fired_at <= 18.0, state
        assert "yaw drag error" in state.message and "fish-identify" in state.message
        _spin(executor, lambda: any(s.name.endswith("/model_watch") for s in statuses))
        warn = [s for s in statuses if s.name.endswith("/model_watch")]
        assert warn[0].level == DiagnosticStatus.WARN and warn[0].message == state.message
    finally:
        _close_rig(ctl, peer, executor)


def test_guidance_warns_on_diagnostics_while_acquisition_is_slow(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    """The guidance node alone, in real time (issue 11): a fish that holds still off the path
    never acquires; from two thirds of the acquisition timeout its status carries a WARN named
    ``guidance/acquisition`` with the unmet condition and the advice, and its values the
    phase and the reason."""
    g = _node(
        GuidanceNode, ros_context, params_file, lockstep=False, **{"gains.acq_timeout": 10.0}
    )
    peer = rclpy.create_node("peer", namespace="fish", context=ros_context)
    refs: list[TwistStamped] = []
    statuses: list[Any] = []
    for spec in (tp.REF_POSE, tp.REF_TWIST, tp.CURRENT_HAT, tp.REF_PHASE):
        for i in range(3):  # as many readers as the start gate may count
            cb = refs.append if (spec is tp.REF_TWIST and i == 0) else (lambda m: None)
            peer.create_subscription(
                MSG_TYPES[spec.msg_type], spec.name, cb, qos_profile(spec.qos)
            )
    peer.create_subscription(
        DiagnosticArray,
        tp.DIAGNOSTICS.name,
        lambda m: statuses.extend(m.status),
        topic_qos_profile(tp.DIAGNOSTICS),
    )
    pub = {
        spec.name: peer.create_publisher(
            MSG_TYPES[spec.msg_type], spec.name, qos_profile(spec.qos)
        )
        for spec in (tp.POSE, tp.TWIST, tp.FIN, tp.DIST_HAT)
    }
    executor = make_executor(ros_context)
    executor.add_node(g)
    executor.add_node(peer)
    try:
        _spin(executor, lambda: g.ready)
        arm = peer.create_publisher(Clock, tp.ARM.name, topic_qos_profile(tp.ARM))
        arm.publish(Clock())
        _spin(executor, lambda: g.origin_ns == 0)
        pub[tp.FIN.name].publish(to_msg(tp.FIN, 0.0, (0.0, 0.0, 0.0)))
        pub[tp.DIST_HAT.name].publish(to_msg(tp.DIST_HAT, 0.0, (0.0, 0.0, 0.0)))
        for k in range(1, 701):  # 7 s at 100 Hz, at rest 0.3 m beside the path's start
            t = k / 100.0
            pub[tp.POSE.name].publish(to_msg(tp.POSE, t, (0.0, 0.3, 0.0)))
            pub[tp.TWIST.name].publish(to_msg(tp.TWIST, t, (0.0, 0.0, 0.0)))
            _spin(executor, lambda k=k: len(refs) >= k)
        g.publish_diagnostics()
        _spin(executor, lambda: any(s.name.endswith("guidance/acquisition") for s in statuses))
        warn = [s for s in statuses if s.name.endswith("guidance/acquisition")][-1]
        assert warn.level == DiagnosticStatus.WARN
        assert warn.message.startswith("still acquiring at t = "), warn.message
        assert "(gives up at 10 s)" in warn.message and "fish-identify" in warn.message
        own = [s for s in statuses if s.name.endswith("/guidance")][-1]
        values = {kv.key: kv.value for kv in own.values}
        assert values["phase"] == "acquiring" and values["acquisition"], values
        assert values["clock_started_at_s"] == ""
    finally:
        executor.remove_node(g)
        executor.remove_node(peer)
        g.destroy_node()
        peer.destroy_node()


def test_recorder_refuses_nan_and_records_raw(
    ros_context: rclpy.Context, tmp_path: object
) -> None:
    from fish_system.bag import read_bag

    out = tmp_path / "bag"  # type: ignore[operator]
    rec = RecorderNode(
        context=ros_context,
        parameter_overrides=[Parameter("out", value=str(out)), Parameter("duration", value=1.0)],
    )
    peer = rclpy.create_node("peer", namespace="fish", context=ros_context)
    fin_pub = peer.create_publisher(Vector3Stamped, "fin/command", qos_profile(tp.FIN.qos))
    w_pub = peer.create_publisher(WrenchStamped, "control/wrench", qos_profile(tp.WRENCH.qos))
    executor = make_executor(ros_context)
    executor.add_node(rec)
    executor.add_node(peer)
    try:
        _spin(
            executor,
            lambda: fin_pub.get_subscription_count() > 0 and w_pub.get_subscription_count() > 0,
        )
        fin_pub.publish(to_msg(tp.FIN, 0.01, (2.0, 0.1, 0.78)))
        bad = Vector3Stamped()
        bad.vector.x = math.nan
        fin_pub.publish(bad)
        w_pub.publish(to_msg(tp.WRENCH, 0.02, (0.01, 0.0, -0.001)))
        _spin(executor, lambda: sum(rec.counts) + rec.rejected >= 3)
        assert rec.rejected == 1
    finally:
        executor.remove_node(rec)
        executor.remove_node(peer)
        rec.destroy_node()  # closes the bag
        peer.destroy_node()
    data = read_bag(out)
    assert data.metadata.topic_counts[tp.FIN.name] == 1
    assert data[tp.FIN.name]["x"][0] == 2.0 and data[tp.FIN.name]["t"][0] == 0.01
    assert data[tp.WRENCH.name]["tz"][0] == -0.001
