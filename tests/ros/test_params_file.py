"""The run's parameters file starts every node the ROS way (``--ros-args --params-file``).

Each node declares typed parameters; the values rcl parses from the file must be exactly the
values the core engine builds its blocks from (``fish_system.ros_params.node_values``).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
import rclpy

from fish_nodes.base import FishNode
from fish_nodes.controller_node import ControllerNode
from fish_nodes.disturbance_node import DisturbanceNode
from fish_nodes.guidance_node import GuidanceNode
from fish_nodes.observer_node import ObserverNode
from fish_nodes.plant_node import PlantNode
from fish_system.ros_params import node_values, read_params_file, run_parameters, write_params_file
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.ros

NODES: tuple[type[FishNode], ...] = (
    PlantNode,
    DisturbanceNode,
    ObserverNode,
    GuidanceNode,
    ControllerNode,
)


@pytest.mark.parametrize("controller", ["dob_asmc", "dob_mpc", "pid"])
def test_every_node_declares_exactly_its_section(
    tmp_path: Path, ros_context: rclpy.Context, controller: str
) -> None:
    scenario = load_scenario("sine").with_overrides(controller=controller, duration=2.0)
    sections = run_parameters(scenario)
    path = write_params_file(tmp_path / "params.yaml", sections)
    parsed = read_params_file(path)
    for name in ("plant", "disturbance", "observer", "guidance", "controller"):
        assert node_values(parsed, name) == node_values(sections, name)
    for cls in NODES:
        node = cls(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])
        try:
            want = node_values(sections, node.get_name())
            got = {k: node.param_values[k] for k in want}
            assert got == {k: tuple(v) if isinstance(v, list) else v for k, v in want.items()}
            undeclared = set(want) - set(node.param_values)
            assert not undeclared, f"{node.get_name()}: not declared: {undeclared}"
        finally:
            node.destroy_node()


def test_a_bad_value_in_the_file_names_node_parameter_and_limit(
    tmp_path: Path, ros_context: rclpy.Context
) -> None:
    sections = run_parameters(load_scenario("sine"))
    sections["/**"]["control_rate"] = 5000.0
    path = write_params_file(tmp_path / "params.yaml", sections)
    with pytest.raises(ValueError, match=r"/fish/observer: parameter control_rate = 5000\.0"):
        ObserverNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(path)])


def test_safety_thresholds_come_from_the_file_and_are_range_checked(
    tmp_path: Path, ros_context: rclpy.Context
) -> None:
    """safety.* (docs/safety.md): typed, ranged ROS parameters that take effect (issue 12)."""
    sections = run_parameters(load_scenario("sine"), lockstep=False, expect_recorder=False)
    assert sections["/fish/controller"]["safety"] == {"state_timeout": 0.1}
    assert sections["/fish/plant"]["safety"] == {"cmd_timeout": 0.5}
    sections["/fish/controller"]["safety"]["state_timeout"] = 0.25
    sections["/fish/plant"]["safety"]["cmd_timeout"] = 1.5
    sections["/**"]["safety"]["position_noise"] = 0.2
    path = write_params_file(tmp_path / "params.yaml", sections)
    args = ["--ros-args", "--params-file", str(path)]
    ctl = ControllerNode(context=ros_context, cli_args=args)
    plant = PlantNode(context=ros_context, cli_args=args)
    try:
        dog, cmd = ctl.watchdog, plant.cmd_watchdog
        assert dog is not None and cmd is not None
        assert dog.limits.state_timeout == 0.25 and ctl.validator.limits.position_noise == 0.2
        dog.fresh(0.0)
        dog.arm(0.0)
        assert dog.check(0.24) is None  # the default 0.1 s would have tripped
        reason = dog.check(0.26)
        assert reason is not None and "state_timeout 0.25 s" in reason
        cmd.command(0.0, (3.0, 0.3))
        assert cmd.output(1.4) == (3.0, 0.3)  # the default 0.5 s would be neutral
        assert cmd.output(1.51) == (0.0, 0.0) and "cmd_timeout 1.5 s" in str(cmd.fault)
    finally:
        ctl.destroy_node()
        plant.destroy_node()
    sections["/fish/plant"]["safety"]["cmd_timeout"] = 50.0
    bad = write_params_file(tmp_path / "bad.yaml", sections)
    with pytest.raises(
        ValueError,
        match=r"/fish/plant: parameter safety\.cmd_timeout = 50\.0 s is outside its range: "
        r"must be within \[0\.02, 5\] s",
    ):
        PlantNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(bad)])
    sections["/fish/plant"]["safety"]["cmd_timeout"] = 0.5
    sections["/fish/controller"]["safety"]["state_timeout"] = 0.015  # < 2 periods at 100 Hz
    short = write_params_file(tmp_path / "short.yaml", sections)
    with pytest.raises(
        ValueError,
        match=r"/fish/controller: parameter safety\.state_timeout = 0\.015 s is shorter than "
        r"2 control periods: must be >= 0\.02 s at control_rate 100 Hz",
    ):
        ControllerNode(context=ros_context, cli_args=["--ros-args", "--params-file", str(short)])
    # the node process itself: exit 2, the message, no traceback
    r = subprocess.run(
        [sys.executable, "-m", "fish_nodes.plant_node", "--ros-args", "--params-file", str(bad)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert r.returncode == 2, r.stderr
    assert "safety.cmd_timeout = 50.0 s is outside its range" in r.stderr
    assert "Traceback" not in r.stderr
