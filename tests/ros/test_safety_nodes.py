"""The failsafe of the nodes in a private Context (real time): watchdog, stop, arm, fuzz.

Figures measured here (docs/safety.md): time from the last state to the neutral command
(target 0.2 s), from the first frozen stamp to the neutral command (target 0.5 s), and a fuzz
of 10^4 state messages into observer, guidance and controller.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Vector3Stamped
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from std_srvs.srv import Trigger

from fish_msgs_py import topics as tp
from fish_msgs_py.cdr import PlanarCodec
from fish_nodes.base import make_executor
from fish_nodes.controller_node import ControllerNode
from fish_nodes.guidance_node import GuidanceNode
from fish_nodes.msgs import MSG_TYPES, qos_profile, topic_qos_profile
from fish_nodes.observer_node import ObserverNode
from fish_plant.params import load_fish_params
from fish_system.ros_params import run_parameters, write_params_file
from fish_system.safety import LIMITS, MALFORMED, REASONS, StateValidator
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.ros


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    """The parameters file of the sine scenario, real time, no recorder."""
    sections = run_parameters(load_scenario("sine"), lockstep=False, expect_recorder=False)
    return write_params_file(tmp_path / "params.yaml", sections)


def _node(cls: type, ctx: rclpy.Context, params_file: Path, **overrides: object) -> Any:
    return cls(
        context=ctx,
        cli_args=["--ros-args", "--params-file", str(params_file)],
        parameter_overrides=[Parameter(k, value=v) for k, v in overrides.items()],
    )


def _spin(executor: Any, until: Callable[[], bool], timeout: float = 10.0) -> None:
    end = time.monotonic() + timeout
    while not until() and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.005)
    assert until(), "timed out"


class Peer:
    """Stands in for the plant and the recorder: publishes states, receives commands."""

    def __init__(self, ctx: rclpy.Context, topics: tuple[tp.TopicSpec, ...]) -> None:
        self.node = rclpy.create_node("peer", namespace="fish", context=ctx)
        self.fins: list[tuple[float, int, float, float]] = []  # (recv, stamp, f, bias)
        self.diag: dict[str, Any] = {}
        for i in range(3):  # the controller's gate waits for plant, observer, guidance
            self.node.create_subscription(
                Vector3Stamped,
                "fin/command",
                self._on_fin if i == 0 else (lambda m: None),
                qos_profile(tp.FIN.qos),
            )
        self.node.create_subscription(
            DiagnosticArray, tp.DIAGNOSTICS.name, self._on_diag, qos_profile(tp.DIAGNOSTICS.qos)
        )
        self.pub = {
            s.name: self.node.create_publisher(
                MSG_TYPES[s.msg_type], s.name, qos_profile(s.qos, s.qos.writer_depth)
            )
            for s in topics
        }
        self.stop_pub = self.node.create_publisher(
            String, tp.SAFETY_STOP.name, qos_profile(tp.SAFETY_STOP.qos)
        )
        self.codec = {s.name: PlanarCodec(s) for s in topics}
        self.arm_pub = self.node.create_publisher(
            Clock, tp.ARM.name, topic_qos_profile(tp.ARM, tp.ARM.qos.writer_depth)
        )

    def arm(self, origin_ns: int = 0) -> None:
        """What fish-run does once every state reader listens: the run's time origin."""
        m = Clock()
        m.clock.sec, m.clock.nanosec = divmod(origin_ns, 1_000_000_000)
        self.arm_pub.publish(m)

    def _on_fin(self, m: Vector3Stamped) -> None:
        ns = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        self.fins.append((time.monotonic(), ns, m.vector.x, m.vector.y))

    def _on_diag(self, m: DiagnosticArray) -> None:
        for s in m.status:
            self.diag[s.name] = s

    def send(self, spec: tp.TopicSpec, ns: int, values: tuple[float, float, float]) -> None:
        if spec is tp.POSE and not math.isfinite(values[2]):  # the codec refuses a NaN yaw
            m = PoseStamped()
            m.header.stamp.sec, m.header.stamp.nanosec = divmod(ns, 1_000_000_000)
            m.pose.position.x, m.pose.position.y = values[0], values[1]
            m.pose.orientation.z = m.pose.orientation.w = values[2]
            self.pub[spec.name].publish(m)
            return
        self.pub[spec.name].publish(self.codec[spec.name].pack(ns, *values))


def _controller_rig(ctx: rclpy.Context, params_file: Path) -> tuple[Any, Peer, Any]:
    ctl = _node(ControllerNode, ctx, params_file)
    peer = Peer(ctx, (tp.TWIST, tp.REF_TWIST, tp.DIST_HAT))
    ex = make_executor(ctx)
    ex.add_node(ctl)
    ex.add_node(peer.node)
    _spin(ex, lambda: ctl.ready and peer.pub[tp.TWIST.name].get_subscription_count() > 0)
    peer.arm(0)
    _spin(ex, lambda: ctl.origin_ns is not None)
    return ctl, peer, ex


def _step(peer: Peer, ns: int, u: float = 0.05) -> None:
    peer.send(tp.REF_TWIST, ns, (0.1, 0.0, 0.0))
    peer.send(tp.DIST_HAT, ns, (0.0, 0.0, 0.0))
    peer.send(tp.TWIST, ns, (u, 0.0, 0.0))


def _stream(ex: Any, peer: Peer, n: int, t0_ns: int, stamp: Callable[[int], int]) -> float:
    """n steps at 100 Hz of wall time; returns the wall time of the last one."""
    last = time.monotonic()
    for k in range(n):
        _step(peer, t0_ns + stamp(k))
        last = time.monotonic()
        end = last + 0.01
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.002)
    return last


def _neutral_after(peer: Peer, since: float) -> float | None:
    for recv, _, f, bias in peer.fins:
        if recv >= since and f == 0.0 and bias == 0.0:
            return recv - since
    return None


def _close(ex: Any, *nodes: Any) -> None:
    for n in nodes:
        ex.remove_node(n)
        n.destroy_node()


def test_controller_goes_neutral_when_states_stop_then_rearms(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    ctl, peer, ex = _controller_rig(ros_context, params_file)
    epoch = time.time_ns()  # ROS-clock stamps: any time base works
    try:
        last = _stream(ex, peer, 30, epoch, lambda k: k * 10_000_000)
        assert peer.fins and peer.fins[-1][2] > 0.0  # swimming
        _spin(ex, lambda: _neutral_after(peer, last) is not None, timeout=2.0)
        delay = _neutral_after(peer, last)
        print(f"state stream stopped -> neutral command after {delay * 1e3:.1f} ms")
        assert delay is not None and delay <= 0.2
        assert ctl.fault is not None
        name = ctl.get_fully_qualified_name()
        _spin(ex, lambda: name in peer.diag and peer.diag[name].level == b"\x02", timeout=2.0)
        assert "failsafe" in peer.diag[name].message
        values = {kv.key: kv.value for kv in peer.diag[name].values}
        assert ctl.watchdog is not None
        assert int(values["watchdog_deferrals"]) == ctl.watchdog.deferrals
        assert float(values["watchdog_worst_check_gap_s"]) > 0.0  # its checks ran, with gaps
        # latched: fresh states keep the neutral command
        n0 = len(peer.fins)
        _stream(ex, peer, 10, epoch, lambda k: (40 + k) * 10_000_000)
        assert all(f == 0.0 and b == 0.0 for _, _, f, b in peer.fins[n0:])
        # the arm service clears it
        client = peer.node.create_client(Trigger, "/fish/controller/arm")
        assert client.wait_for_service(timeout_sec=2.0)
        fut = client.call_async(Trigger.Request())
        _spin(ex, fut.done)
        assert fut.result().success and "cleared" in fut.result().message
        n1 = len(peer.fins)
        _stream(ex, peer, 10, epoch, lambda k: (60 + k) * 10_000_000)
        assert any(f > 0.0 for _, _, f, _ in peer.fins[n1:])
        assert ctl.fault is None
    finally:
        _close(ex, ctl, peer.node)


def test_controller_detects_a_frozen_stamp(ros_context: rclpy.Context, params_file: Path) -> None:
    ctl, peer, ex = _controller_rig(ros_context, params_file)
    try:
        _stream(ex, peer, 20, 5_000_000_000, lambda k: k * 10_000_000)
        frozen_from = time.monotonic()
        _stream(ex, peer, 60, 5_000_000_000, lambda k: 190_000_000)  # the stamp stops
        delay = _neutral_after(peer, frozen_from)
        print(f"frozen stamp -> neutral command after {delay and delay * 1e3:.1f} ms")
        assert delay is not None and delay <= 0.5
        assert ctl.validator.counts["stamp_repeated"] >= 1
    finally:
        _close(ex, ctl, peer.node)


def test_orchestrator_stop_latches_the_neutral_command(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    ctl, peer, ex = _controller_rig(ros_context, params_file)
    try:
        _stream(ex, peer, 10, 0, lambda k: k * 10_000_000)
        _spin(ex, lambda: peer.stop_pub.get_subscription_count() > 0)
        sent = time.monotonic()
        peer.stop_pub.publish(String(data="node 'observer' died"))
        _spin(ex, lambda: _neutral_after(peer, sent) is not None, timeout=1.0)
        delay = _neutral_after(peer, sent)
        assert delay is not None and delay <= LIMITS.stop_reaction
        assert ctl.fault is not None and "observer" in ctl.fault
    finally:
        _close(ex, ctl, peer.node)


def _fuzz_states(n: int, rng: np.random.Generator) -> list[tuple[int, tuple[float, ...]]]:
    """n (stamp, 6 values) samples: a swimming fish with NaN, inf, 1e12, jumps, bad stamps."""
    out = []
    ns = 1_000_000_000
    x = y = 0.0
    for i in range(n):
        kind = rng.integers(0, 10) if i >= 10 else 0  # a good start: the time base
        ns_k = ns + 10_000_000
        state = [x + 0.001, y, 0.1, 0.1, 0.0, 0.2]
        if kind == 1:
            state[rng.integers(0, 6)] = float(rng.choice([math.nan, math.inf, -math.inf]))
        elif kind == 2:
            state[rng.integers(0, 6)] = float(rng.choice([1e12, -1e12, 1e6]))
        elif kind == 3:
            state[0] += float(rng.uniform(1.0, 100.0))  # a position jump
        elif kind == 4:
            ns_k = ns  # repeated stamp
        elif kind == 5:
            ns_k = ns - int(rng.integers(1, 50)) * 10_000_000  # reordered (backwards)
        elif kind == 6:
            ns_k = ns + int(rng.integers(2, 10)) * 1_000_000_000  # jump ahead
        out.append((ns_k, tuple(state)))
        if kind in (0, 1, 2, 3, 7, 8, 9):  # a sample of a new time (good or garbage)
            ns = ns_k
        if kind in (0, 7, 8, 9):  # a good sample moves the fish on
            x = state[0]
    return out


@pytest.mark.slow
def test_fuzz_10k_states_into_observer_guidance_controller(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    nodes = [
        _node(c, ros_context, params_file) for c in (ObserverNode, GuidanceNode, ControllerNode)
    ]
    obs, gui, ctl = nodes
    peer = Peer(ros_context, (tp.POSE, tp.TWIST))
    ex = make_executor(ros_context)
    for n in (*nodes, peer.node):
        ex.add_node(n)
    try:
        _spin(
            ex,
            lambda: (
                all(n.ready for n in nodes)
                and peer.pub[tp.TWIST.name].get_subscription_count() >= 3
                and peer.pub[tp.POSE.name].get_subscription_count() >= 1
            ),
        )
        peer.arm(0)
        _spin(ex, lambda: all(n.origin_ns == 0 for n in nodes))
        samples = _fuzz_states(5000, np.random.default_rng(12))

        def seen(n: Any) -> int:
            return int(n.validator.accepted + n.validator.rejected)

        for i, (ns, s) in enumerate(samples):  # 5000 poses + 5000 twists = 10^4 messages
            peer.send(tp.POSE, ns, (s[0], s[1], s[2]))
            peer.send(tp.TWIST, ns, (s[3], s[4], s[5]))
            # one sample at a time through all three (a reader keeps only 10: no drops)
            ok = lambda i=i: seen(obs) > i and seen(ctl) > i and seen(gui) > 2 * i + 1  # noqa: E731
            end = time.monotonic() + 5.0
            while not ok() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.005)
            assert ok(), (i, ns, s, seen(obs), seen(ctl), seen(gui))
        # what a pure validator says of the same sequence
        params = load_fish_params()
        ref_twist, ref_both = StateValidator(params), StateValidator(params)
        for ns, s in samples:
            ref_twist.check_twist(ns, s[3], s[4], s[5])
            if math.isfinite(s[2]):
                ref_both.check_pose(ns, s[0], s[1], s[2])
            else:  # a non-finite quaternion does not decode
                ref_both.counts[MALFORMED] += 1
            ref_both.check_twist(ns, s[3], s[4], s[5])
        assert dict(obs.validator.counts) == dict(ref_twist.counts)
        assert dict(ctl.validator.counts) == dict(ref_twist.counts)
        assert dict(gui.validator.counts) == dict(ref_both.counts)
        assert ref_both.rejected > 2000  # the fuzz is mostly garbage
        # every rejection is counted in /diagnostics
        peer.diag.clear()
        for n in nodes:
            n.publish_diagnostics()
        names = [n.get_fully_qualified_name() for n in nodes]
        _spin(ex, lambda: all(name in peer.diag for name in names))
        for n, name in zip(nodes, names, strict=True):
            values = {kv.key: kv.value for kv in peer.diag[name].values}
            for reason in REASONS:
                assert int(values[reason]) == n.validator.counts[reason], (name, reason)
        # no fin command non-finite or out of limits; nobody died
        p = load_fish_params()
        assert len(peer.fins) > 100
        for _, _, f, bias in peer.fins:
            assert math.isfinite(f) and math.isfinite(bias)
            assert p.f_min <= f <= p.f_max + 1e-12 and abs(bias) <= p.bias_max + 1e-12
        assert ros_context.ok()
        print(
            f"fuzz: {2 * len(samples)} messages, refused (guidance) {ref_both.rejected}: "
            f"{dict(ref_both.counts)}; {len(peer.fins)} fin commands, all finite and in limits"
        )
    finally:
        _close(ex, *nodes, peer.node)


def test_plant_goes_neutral_without_commands_latched_until_armed(
    ros_context: rclpy.Context, params_file: Path
) -> None:
    from geometry_msgs.msg import PoseStamped as Pose
    from geometry_msgs.msg import TwistStamped

    from fish_nodes.plant_node import PlantNode

    plant = _node(PlantNode, ros_context, params_file)
    peer = rclpy.create_node("peer", namespace="fish", context=ros_context)
    states: list[int] = []
    for i in range(3):  # observer, guidance, controller
        peer.create_subscription(
            TwistStamped,
            "state/twist",
            (lambda m: states.append(m.header.stamp.nanosec)) if i == 0 else (lambda m: None),
            qos_profile(tp.TWIST.qos),
        )
    peer.create_subscription(Pose, "state/pose", lambda m: None, qos_profile(tp.POSE.qos))
    fin = peer.create_publisher(Vector3Stamped, "fin/command", qos_profile(tp.FIN.qos))
    codec = PlanarCodec(tp.FIN)
    ex = make_executor(ros_context)
    ex.add_node(plant)
    ex.add_node(peer)
    dog = plant.cmd_watchdog
    try:
        assert dog is not None
        _spin(ex, lambda: plant.ready and len(states) > 2)
        last = 0.0
        for _ in range(30):  # answer every state with a swimming command
            n = len(states)
            _spin(ex, lambda n=n: len(states) > n)
            fin.publish(codec.pack(plant.grid.ns(plant.driver.k), 3.0, 0.3, 0.78))
            last = time.monotonic()
        assert plant.driver.fin == (3.0, 0.3)
        _spin(ex, lambda: dog.fault is not None, timeout=2.0)
        assert dog.fault_at is not None and dog.last_at is not None
        delay = dog.fault_at - dog.last_at  # last command received -> neutral applied
        print(f"commands stopped -> plant neutral after {delay * 1e3:.0f} ms")
        assert LIMITS.cmd_timeout - 0.05 <= delay <= LIMITS.cmd_timeout
        assert time.monotonic() - last < LIMITS.cmd_timeout + 0.1
        n = len(states)
        _spin(ex, lambda: len(states) > n + 2)
        assert plant.driver.fin == (0.0, 0.0)
        fin.publish(codec.pack(plant.grid.ns(plant.driver.k), 3.0, 0.3, 0.78))  # latched
        n = len(states)
        _spin(ex, lambda: len(states) > n + 2)
        assert plant.driver.fin == (0.0, 0.0)
        client = peer.create_client(Trigger, "/fish/plant/arm")
        assert client.wait_for_service(timeout_sec=2.0)
        fut = client.call_async(Trigger.Request())
        _spin(ex, fut.done)
        assert fut.result().success
        fin.publish(codec.pack(plant.grid.ns(plant.driver.k), 3.0, 0.3, 0.78))
        n = len(states)
        _spin(ex, lambda: len(states) > n + 2)
        assert plant.driver.fin == (3.0, 0.3)
    finally:
        _close(ex, plant, peer)
