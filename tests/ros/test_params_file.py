"""The run's parameters file starts every node the ROS way (``--ros-args --params-file``).

Each node declares typed parameters; the values rcl parses from the file must be exactly the
values the core engine builds its blocks from (``fish_system.ros_params.node_values``).
"""

from __future__ import annotations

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
