"""Real time with a plant that is not fish-plant (``fish-run --realtime --plant-cmd``).

This file is also that plant: run as a script it is a small, independent ROS 2 node, as the
real fish's bridge will be. With ``--ros-clock`` it stamps with the ROS clock (epoch, as every
ROS driver does) and publishes from the moment it starts, before the graph listens (no
handshake: the graph arms on its states, docs/safety.md rule T); it holds the fish at rest
until the first fin command (a fish in the hand), so both variants start tracking from the
same state. It integrates the control-oriented agent model (tail-beat averaged
fin wrench, Euler steps) rather than the exact plant, uses typed geometry_msgs messages and
rclpy's own spin and signal handling, and stamps its states with its own clock (time since it
started publishing, so the stamps are not on the control grid). It knows nothing of the
lockstep protocol: it publishes at the control rate and applies the latest fin command.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from fish_msgs_py import topics as tp
from fish_system.bag import read_bag
from fish_system.scenario import load_scenario


# --- the test plant (runs in its own process) ----------------------------------------------------
def plant_main(ros_clock: bool = False) -> None:
    import rclpy
    from geometry_msgs.msg import PoseStamped, TwistStamped, Vector3Stamped
    from rclpy.executors import ExternalShutdownException
    from rclpy.node import Node

    from fish_nodes.msgs import qos_profile, to_pose_stamped, to_twist_stamped
    from fish_plant.agent_model import AgentModel
    from fish_system.ros_params import fish_params_of

    class AveragedFishPlant(Node):
        def __init__(self) -> None:
            super().__init__("plant", namespace="fish")
            # the plant's section of the run's parameters file (--ros-args --params-file)
            self.dt = 1.0 / self.declare_parameter("control_rate", 100.0).value
            file = self.declare_parameter("fish_params_file", "").value
            self.params = fish_params_of({"fish_params_file": file})
            self.model = AgentModel(self.params)
            eta = self.declare_parameter("initial_pose", [0.0, 0.0, 0.0]).value
            nu = self.declare_parameter("initial_twist", [0.0, 0.0, 0.0]).value
            self.x = np.concatenate([np.asarray(eta, float), np.asarray(nu, float)])
            self.fin = (0.0, 0.0)
            self.pose_pub = self.create_publisher(
                PoseStamped, "state/pose", qos_profile(tp.POSE.qos)
            )
            self.twist_pub = self.create_publisher(
                TwistStamped, "state/twist", qos_profile(tp.TWIST.qos)
            )
            self.create_subscription(
                Vector3Stamped, "fin/command", self.on_fin, qos_profile(tp.FIN.qos)
            )
            self.t0: float | None = None
            self.got_command = False
            self.create_timer(self.dt, self.tick)

        def integrate(self) -> None:
            tau = self.model.fin_wrench(*self.fin)
            h = self.dt / 10
            for _ in range(10):
                psi, nu = self.x[2], self.x[3:]
                c, s = math.cos(psi), math.sin(psi)
                eta_dot = [c * nu[0] - s * nu[1], s * nu[0] + c * nu[1], nu[2]]
                self.x = self.x + h * np.concatenate(
                    [eta_dot, self.model.acceleration(nu, tau, np.zeros(3))]
                )

        def on_fin(self, msg: Vector3Stamped) -> None:
            self.got_command = True
            f, b = msg.vector.x, msg.vector.y
            if math.isfinite(f) and math.isfinite(b):
                self.fin = (
                    min(max(f, 0.0), self.params.f_max),
                    min(max(b, -self.params.bias_max), self.params.bias_max),
                )

        def tick(self) -> None:
            if ros_clock:  # no handshake: publish at once, stamped with the ROS clock
                if self.got_command:
                    self.integrate()
                now = self.get_clock().now().nanoseconds / 1e9
                self.pose_pub.publish(to_pose_stamped(now, self.x[:3]))  # type: ignore[arg-type]
                self.twist_pub.publish(to_twist_stamped(now, self.x[3:]))  # type: ignore[arg-type]
                return
            if self.t0 is None:  # start the clock once the graph listens (docs: bridge rules)
                if (
                    self.twist_pub.get_subscription_count() < 4
                    or self.pose_pub.get_subscription_count() < 2
                ):
                    return
                self.t0 = time.monotonic()
            else:
                self.integrate()
            t = time.monotonic() - self.t0
            # to_msg is typed Sequence[float]; it reads an array as well (float(values[i]))
            self.pose_pub.publish(to_pose_stamped(t, self.x[:3]))  # type: ignore[arg-type]
            self.twist_pub.publish(to_twist_stamped(t, self.x[3:]))  # type: ignore[arg-type]

    rclpy.init()
    node: Node = AveragedFishPlant()  # typed as rclpy's Node: untyped_calls_exclude (rclpy)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


# --- the test ------------------------------------------------------------------------------------
@pytest.mark.integration
@pytest.mark.slow
def test_realtime_graph_drives_a_foreign_plant(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    out = tmp_path / "bag"
    r = fish_run(
        [
            "--realtime",
            "--plant-cmd",
            f"{sys.executable} {Path(__file__).resolve()}",
            "--duration",
            "4",
            "--out",
            str(out),
            "--domain-id",
            str(domain_id),
            "--quiet",
        ],
        fish_env,
    )
    assert r.returncode == 0, r.stderr
    assert "disturbance pid" not in r.stderr  # no injector next to a real plant
    data = read_bag(out)
    # the truth topics are absent, everything else is there
    assert set(data.topics) == {s.name for s in tp.ALL_TOPICS} - {
        tp.DIST_TRUE.name,
        tp.CURRENT_TRUE.name,
    }
    assert "missing: observer error" in r.stdout
    pose = data[tp.POSE.name]
    assert 370 <= len(pose["t"]) <= 460  # 4 s at 100 Hz, and the stop takes a moment
    # the stamps are the foreign plant's clock (not the control grid) ...
    assert np.any(np.abs(np.diff(pose["t"]) - 0.01) > 1e-6)
    # ... and every command carries the stamp of the state it was computed from
    fin = data[tp.FIN.name]
    assert len(fin["t"]) >= 0.95 * len(pose["t"])
    assert np.isin(np.round(fin["t"] * 1e9), np.round(pose["t"] * 1e9)).all()
    assert np.all((fin["x"] >= 0.0) & (fin["x"] <= 3.3 + 1e-9))
    assert np.all(np.abs(fin["y"]) <= math.pi / 4 + 1e-9)
    # the fish follows the reference
    ref = data[tp.REF_POSE.name]
    common, ia, ib = np.intersect1d(
        np.round(pose["t"] * 1e9), np.round(ref["t"] * 1e9), return_indices=True
    )
    assert len(common) >= 0.95 * len(pose["t"])
    err = np.hypot(pose["x"][ia] - ref["x"][ib], pose["y"][ia] - ref["y"][ib])
    assert err.max() < 0.1, f"max tracking error {err.max():.3f} m"  # start transient ~50 mm


def _fin_phase_sine(tmp_path: Path) -> Path:
    """The shipped sine with the tail-phase observer (internal model, ``fin_phase``), as a file."""
    spec = load_scenario("sine").to_dict()
    spec["observer"].update(kind="internal_model", fin_phase=True)
    scenario = tmp_path / "sine_fin_phase.yaml"
    scenario.write_text(yaml.safe_dump(spec))
    return scenario


def _tracking_rms(out: Path) -> tuple[float, int]:
    """RMS of the position error over the run (pose vs reference pose at common stamps)."""
    data = read_bag(out)
    pose, ref = data[tp.POSE.name], data[tp.REF_POSE.name]
    common, ia, ib = np.intersect1d(
        np.round(pose["t"] * 1e9), np.round(ref["t"] * 1e9), return_indices=True
    )
    err = np.hypot(pose["x"][ia] - ref["x"][ib], pose["y"][ia] - ref["y"][ib])
    return float(np.sqrt(np.mean(err**2))), len(common)


@pytest.mark.integration
@pytest.mark.slow
def test_ros_clock_plant_without_handshake_tracks_like_the_handshake_plant(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    """Issue 12 target: same scenario and seed, tracking RMS within 10 %."""
    rms = {}
    for variant, extra in (("handshake", ""), ("ros_clock", " --ros-clock")):
        out = tmp_path / variant
        r = fish_run(
            [
                "--realtime",
                "--plant-cmd",
                f"{sys.executable} {Path(__file__).resolve()}{extra}",
                "--duration",
                "8",
                "--seed",
                "3",
                "--out",
                str(out),
                "--domain-id",
                str(domain_id),
                "--quiet",
            ],
            fish_env,
        )
        assert r.returncode == 0, r.stderr
        rms[variant], n = _tracking_rms(out)
        assert n >= 700, (variant, n)  # 8 s at 100 Hz from the arm
        data = read_bag(out)
        assert data[tp.POSE.name]["t"][0] < 0.05  # the bag's time axis starts at the arm
    print(
        f"tracking RMS: handshake {rms['handshake'] * 1e3:.2f} mm, ROS clock "
        f"{rms['ros_clock'] * 1e3:.2f} mm"
    )
    assert abs(rms["ros_clock"] - rms["handshake"]) <= 0.1 * rms["handshake"], rms


if __name__ == "__main__":
    plant_main(ros_clock="--ros-clock" in sys.argv[1:])


@pytest.mark.integration
@pytest.mark.slow
def test_a_plant_command_that_ends_its_own_run_ends_it_cleanly(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    """fish-plant as --plant-cmd stops its states after the run's length by its own clock.

    The controller's watchdog (state_timeout 0.1 s) sees the stream end before the
    orchestrator's end of run (0.3 s grace) reaches it; that latch is the end of the stream,
    reported as a note, not a fault that fails a good run (exit 1 before the fix).
    """
    out = tmp_path / "bag"
    plant = Path(sys.executable).with_name("fish-plant")
    # the internal model with the tail-phase fin: fish-run says where its tail comes from
    scenario = _fin_phase_sine(tmp_path)
    r = fish_run(
        ["--realtime", "--plant-cmd", str(plant), "--duration", "4", "--out", str(out)]
        + ["--scenario", str(scenario), "--domain-id", str(domain_id), "--quiet"],
        fish_env,
    )
    assert r.returncode == 0, r.stderr
    assert "observer fin_phase corrects its tail-phase servo model by" in r.stderr, r.stderr
    assert "no measured tail" not in r.stderr, r.stderr  # fish-plant publishes its tail
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["ok"] is True and "/fish/controller" not in metrics["faults"], metrics
    # whether rule C latches before the end of run reaches the controller is a race of 0.1 s
    # against the 0.3 s grace: when it does, it is the note, never a fault
    if "[fish.controller]: failsafe" in r.stderr:
        assert "after the plant command ended its own run" in r.stderr, r.stderr
    data = read_bag(out)
    assert 380 <= len(data[tp.POSE.name]["t"]) <= 410  # 4 s at 100 Hz of the plant's own clock


@pytest.mark.integration
@pytest.mark.slow
def test_a_foreign_plant_without_a_tail_is_named_by_the_tail_phase_observer(
    tmp_path: Path,
    fish_env: dict[str, str],
    domain_id: int,
    fish_run: Callable[..., subprocess.CompletedProcess[str]],
) -> None:
    """The foreign plant above publishes no /fish/fin/state (a bridge to a fish that sends no
    FISH_TAIL): the tail-phase observer says, within TAIL_SILENCE_S (1 s) of the arm plus a
    diagnostics period, that its servo model runs open loop; the run itself is not failed."""
    scenario = _fin_phase_sine(tmp_path)
    out = tmp_path / "bag"
    r = fish_run(
        ["--realtime", "--plant-cmd", f"{sys.executable} {Path(__file__).resolve()}"]
        + ["--scenario", str(scenario), "--duration", "4", "--out", str(out)]
        + ["--domain-id", str(domain_id), "--quiet"],
        fish_env,
    )
    assert r.returncode == 0, r.stderr
    line = next((x for x in r.stderr.splitlines() if "no measured tail yet" in x), "")
    assert "[fish.observer]" in line and "/fish/fin/state" in line, r.stderr
    waited = float(line.split(" for ")[1].split(" s ")[0])
    assert 1.0 < waited <= 2.5, line
