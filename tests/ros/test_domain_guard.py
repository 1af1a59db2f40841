"""The domain guard (issue 12, docs/safety.md rule D): a foreign writer on the run's topics."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import rclpy
from geometry_msgs.msg import Vector3Stamped

from fish_msgs_py import topics as tp
from fish_nodes.msgs import qos_profile
from fish_system.scenario import load_scenario
from launch_scripts.graph_runner import GraphOptions, GraphRunError, run_graph

pytestmark = pytest.mark.ros


def test_a_foreign_writer_is_refused_before_step_0(
    tmp_path: Path, ros_context: rclpy.Context, domain_id: int
) -> None:
    intruder = rclpy.create_node("intruder", context=ros_context)
    intruder.create_publisher(Vector3Stamped, tp.FIN.name, qos_profile(tp.FIN.qos))
    try:
        t0 = time.monotonic()
        with pytest.raises(GraphRunError) as info:
            run_graph(
                load_scenario("sine").with_overrides(duration=5.0),
                tmp_path / "bag",
                GraphOptions(engine="inprocess", domain_id=domain_id, progress=False),
            )
        took = time.monotonic() - t0
    finally:
        intruder.destroy_node()
    err = info.value
    assert err.exit_code == 2
    assert "/fish/fin/command by /intruder" in str(err) and f"ROS_DOMAIN_ID={domain_id}" in str(
        err
    )
    assert took < 5.0  # refused at start, not after the run
