"""The internal-model observer and the crab feedforward through the lockstep graph (issue 10).

A new observer kind is built by ``fish_system.ros_params.build_observer`` for the node and the
core loop alike, so the in-process lockstep graph must record the same bag, byte for byte (here
with ``fin_phase``: the tail-phase servo model, started by the node's first sample, included).
"""

from __future__ import annotations

from pathlib import Path

import pytest
from rosbags.rosbag2 import Reader

from fish_system.core_runner import run_core
from fish_system.ros_params import BAG_PARAMS_FILE, read_params_file, section
from fish_system.scenario import load_scenario, scenario_from_dict
from launch_scripts.graph_runner import GraphOptions, pick_domain_id, run_graph

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _raw(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for conn, log_ns, data in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, bytes(data)))
    return out


def test_offshore_internal_model_graph_equals_core(tmp_path: Path) -> None:
    base = load_scenario("offshore").with_overrides(duration=3.0)
    d = base.to_dict()
    d["observer"]["fin_phase"] = True  # the servo model runs in the node as in the core loop
    s = scenario_from_dict(d, base.path)
    assert s.observer_options["kind"] == "internal_model"
    run_core(s, tmp_path / "core", progress=False)
    opts = GraphOptions(engine="inprocess", domain_id=pick_domain_id(), progress=False)
    run_graph(s, tmp_path / "graph", opts)
    obs = read_params_file(tmp_path / "graph" / BAG_PARAMS_FILE)[section("observer")]
    assert obs["observer_kind"] == "internal_model"
    assert obs["observer_frequencies"] == [0.314]
    assert obs["observer_fin_phase"] is True
    g, c = _raw(tmp_path / "graph"), _raw(tmp_path / "core")
    assert set(g) == set(c)
    for topic in c:
        assert g[topic] == c[topic], topic
