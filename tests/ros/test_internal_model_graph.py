"""The internal-model observer and the crab feedforward through the lockstep graph (issue 10).

A new observer kind is built by ``fish_system.ros_params.build_observer`` for the node and the
core loop alike, so the in-process lockstep graph must record the same bag, byte for byte (here
with ``fin_phase``: the tail-phase servo model, started by the node's first sample, included).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import Reader

from fish_plant.params import load_fish_params
from fish_system.core_runner import run_core
from fish_system.ros_params import BAG_PARAMS_FILE, read_params_file, section
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict
from launch_scripts import replay
from launch_scripts.graph_runner import GraphOptions, pick_domain_id, run_graph

pytestmark = [pytest.mark.ros, pytest.mark.slow]


def _raw(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for conn, log_ns, data in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, bytes(data)))
    return out


def _slow_servo_offshore(tmp_path: Path, duration: float) -> Scenario:
    """offshore with the tail-phase observer on a fish whose servo slews at half the rates."""
    p = load_fish_params()
    slow = p.replace(f_slew=0.5 * p.f_slew, bias_slew=0.5 * p.bias_slew)
    values = {f.name: getattr(slow, f.name) for f in dataclasses.fields(slow)}
    values = {k: v for k, v in values.items() if not k.startswith("_")}
    values["k_t"] = slow.thrust_efficiency
    plant_file = tmp_path / "slow_servo.yaml"
    plant_file.write_text(yaml.safe_dump(values))
    base = load_scenario("offshore").with_overrides(
        duration=duration, plant_params_file=plant_file
    )
    d = base.to_dict()
    d["observer"]["fin_phase"] = True
    return scenario_from_dict(d, base.path)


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


def test_the_measured_tail_reaches_the_observer_node_as_in_the_core(tmp_path: Path) -> None:
    """A fish whose servo slews at half the model's rate: the tail-phase observer's servo model
    drifts from it, and only the measured tail (/fish/fin/state from the plant node, 10 Hz;
    the core loop hands the same values over) pulls it back. The graph records the core's bag
    byte for byte, so the observer node got every measurement and applied it at the same step
    as the core (fish_plant.fin.TailPhaseModel.measured); without them its estimate differs."""
    s = _slow_servo_offshore(tmp_path, duration=3.0)
    run_core(s, tmp_path / "core", progress=False)
    d = s.to_dict()
    d["observer"]["tail_sync"] = False
    run_core(scenario_from_dict(d, s.path), tmp_path / "open", progress=False)
    opts = GraphOptions(engine="inprocess", domain_id=pick_domain_id(), progress=False)
    run_graph(s, tmp_path / "graph", opts)
    g, c = _raw(tmp_path / "graph"), _raw(tmp_path / "core")
    open_loop = _raw(tmp_path / "open")
    hat = "/fish/observer/disturbance"
    assert open_loop[hat] != c[hat]  # the measurements changed the estimate
    for topic in c:
        assert g[topic] == c[topic], topic


def test_a_rerun_of_the_observer_gets_the_recorded_tail(tmp_path: Path) -> None:
    """The bag records /fish/fin/state; fish-replay's re-run feeds it to a tail-phase observer
    at the steps that recorded it, so on the slow-servo fish the re-run reproduces the recorded
    estimate, and with the tail switched off in its parameters it does not."""
    s = _slow_servo_offshore(tmp_path, duration=2.0)
    run_core(s, tmp_path / "core", progress=False)
    members = [replay.RERUNNABLE[n] for n in ("observer", "guidance", "controller")]
    diffs, _, info = replay.rerun(tmp_path / "core", members, out=tmp_path / "same")
    assert info["tails_fed"] == 20  # 2 s at 10 Hz
    maxima = {d.topic: d.max for d in diffs}
    assert maxima["/fish/observer/disturbance"] <= 1e-9
    doc = yaml.safe_load((tmp_path / "core" / BAG_PARAMS_FILE).read_text())
    doc["/fish/observer"]["ros__parameters"]["observer_tail_sync"] = False
    params = tmp_path / "no_tail.yaml"
    params.write_text(yaml.safe_dump(doc))
    diffs, _, info = replay.rerun(
        tmp_path / "core", members, params=params, out=tmp_path / "no_tail"
    )
    assert info["tails_fed"] == 0
    assert {d.topic: d.max for d in diffs}["/fish/observer/disturbance"] > 1e-6
