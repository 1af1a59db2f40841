"""A variant plant in the graph (issue 11): the /fish/plant section's own FishParams file.

The in-process lockstep graph with ``plant_params_file`` (the plant node reads the
``fish_params_file`` of its own section, which overrides the ``/**`` one) and an identified
controller side equals the core engine byte for byte, and differs from the nominal plant's run.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from rosbags.rosbag2 import Reader

from fish_plant.variants import variant_path
from fish_system.core_runner import run_core
from fish_system.ros_params import BAG_PARAMS_FILE, read_params_file, section
from fish_system.scenario import load_scenario
from launch_scripts.graph_runner import GraphOptions, pick_domain_id, run_graph

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 4.0  # s of simulated time


def _scenario(plant: str, params: str | None = None) -> Any:
    return load_scenario("sine").with_overrides(
        duration=DURATION,
        plant_params_file=variant_path(plant),
        params_file=None if params is None else variant_path(params),
    )


def _raw(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for conn, log_ns, data in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, bytes(data)))
    return out


def test_variant_plant_graph_equals_core(tmp_path: Path) -> None:
    scenario = _scenario("stiff_x6", params="ct_x1.5")
    core, graph = tmp_path / "core", tmp_path / "graph"
    run_core(scenario, core, progress=False)
    options = GraphOptions(engine="inprocess", domain_id=pick_domain_id(), progress=False)
    run_graph(scenario, graph, options)
    sections = read_params_file(graph / BAG_PARAMS_FILE)
    assert sections[section("plant")]["fish_params_file"] == str(variant_path("stiff_x6"))
    assert sections["/**"]["fish_params_file"] == str(variant_path("ct_x1.5"))
    g, c = _raw(graph), _raw(core)
    assert set(g) == set(c)
    for topic in c:
        assert g[topic] == c[topic], topic
    nominal = tmp_path / "nominal"
    run_core(load_scenario("sine").with_overrides(duration=DURATION), nominal, progress=False)
    assert _raw(nominal)["/fish/state/twist"] != c["/fish/state/twist"]
