"""The whole graph in one process (``--engine inprocess``), both time modes, against the core.

Every node class is created with a private Context and spun by one EventsExecutor
(``launch_scripts.graph_runner`` does that), the recorder included; runs are short (5 s of
simulated time in lockstep, 3 s of wall time in real time).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from fish_msgs_py import topics as tp
from fish_system.bag import read_bag
from fish_system.core_runner import run_core
from fish_system.ros_params import BAG_PARAMS_FILE, read_params_file
from fish_system.scenario import load_scenario
from launch_scripts.graph_runner import GraphOptions, pick_domain_id, run_graph

pytestmark = [pytest.mark.ros, pytest.mark.slow]

DURATION = 5.0  # s of simulated time
N = 500


def _scenario(duration: float = DURATION) -> Any:
    return load_scenario("sine").with_overrides(duration=duration)


def _graph(out: Path, *, realtime: bool = False, duration: float = DURATION) -> dict[str, Any]:
    s = _scenario(duration)
    return run_graph(
        s,
        out,
        GraphOptions(
            engine="inprocess", realtime=realtime, domain_id=pick_domain_id(), progress=False
        ),
    )


@pytest.fixture(scope="module")
def core_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("core") / "bag"
    run_core(_scenario(), out, progress=False)
    return out


@pytest.fixture(scope="module")
def lockstep_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    out = tmp_path_factory.mktemp("inproc") / "bag"
    return out, _graph(out)


def _raw(path: Path) -> dict[str, list[tuple[int, bytes]]]:
    out: dict[str, list[tuple[int, bytes]]] = {}
    with Reader(path) as reader:
        for conn, log_ns, data in reader.messages():
            out.setdefault(conn.topic, []).append((log_ns, bytes(data)))
    return out


def _tracking_error(data: Any) -> np.ndarray:
    pose, ref = data[tp.POSE.name], data[tp.REF_POSE.name]
    np.testing.assert_array_equal(pose["t"], ref["t"])
    return np.hypot(pose["x"] - ref["x"], pose["y"] - ref["y"])


def _assert_sane(data: Any, max_error: float) -> None:
    for topic, cols in data.topics.items():
        for name, col in cols.items():
            assert np.all(np.isfinite(col)), f"{topic}.{name} has a non-finite value"
    err = _tracking_error(data)
    assert err.max() < max_error, f"fish left the reference: max error {err.max():.3f} m"
    fin = data[tp.FIN.name]
    assert np.all((fin["x"] >= 0.0) & (fin["x"] <= 3.3 + 1e-9)), "fin frequency off limits"
    assert np.all(np.abs(fin["y"]) <= np.pi / 4 + 1e-9), "fin bias off limits"


def test_lockstep_tracks_and_records_every_topic(lockstep_run: tuple[Path, dict]) -> None:
    out, metrics = lockstep_run
    assert metrics["complete"] and metrics["interrupted"] is None
    assert metrics["topic_counts"] == {spec.name: N for spec in tp.ALL_TOPICS}
    assert metrics["real_time_factor"] > 1.0
    assert metrics["fin_within_limits"]
    data = read_bag(out)
    assert set(data.topics) == {spec.name for spec in tp.RECORDED_TOPICS}
    stamps = np.array([round(k * (1.0 / 100.0) * 1e9) for k in range(N)]) / 1e9  # t_k as ns
    for spec in tp.ALL_TOPICS:
        np.testing.assert_array_equal(data[spec.name]["t"], stamps, err_msg=spec.name)
    # the plant's measured tail, every tenth state, recorded beside the control topics
    np.testing.assert_array_equal(data[tp.TAIL_STATE.name]["t"], stamps[::10])
    _assert_sane(data, max_error=0.15)


def test_lockstep_equals_core(lockstep_run: tuple[Path, dict], core_bag: Path) -> None:
    """Same blocks, same call order per step: the same trajectory to within 1e-9."""
    graph_data, core_data = read_bag(lockstep_run[0]), read_bag(core_bag)
    assert set(graph_data.topics) == set(core_data.topics)
    for topic, cols in core_data.topics.items():
        for name, col in cols.items():
            np.testing.assert_allclose(
                graph_data[topic][name], col, rtol=0.0, atol=1e-9, err_msg=f"{topic}.{name}"
            )
    # byte for byte: one field layout per message type, and the core loop hands its blocks
    # the values the nodes decode (fish_system.closed_loop), so the bags are the same
    g, c = _raw(lockstep_run[0]), _raw(core_bag)
    assert set(g) == set(c)
    for topic in c:
        assert g[topic] == c[topic], topic


def test_lockstep_is_deterministic(lockstep_run: tuple[Path, dict], tmp_path: Path) -> None:
    """Same scenario and seed: the same bag contents, byte for byte, topic by topic."""
    _graph(tmp_path / "again")
    assert _raw(tmp_path / "again") == _raw(lockstep_run[0])


def test_realtime_inprocess(tmp_path: Path) -> None:
    metrics = _graph(tmp_path / "rt", realtime=True, duration=3.0)
    counts = metrics["topic_counts"]
    n = counts[tp.POSE.name]
    assert n == 300  # the plant publishes duration * rate states, then stops
    # (the bounds below hold on a loaded 2-core machine; the benchmark measures the figures)
    for spec in tp.ALL_TOPICS:  # (nearly) every state answered on every topic
        assert counts[spec.name] >= 0.95 * n, spec.name
    rt = metrics["realtime"]
    assert rt["commands_matched"] >= 0.95 * n
    assert rt["latency_p50_ms"] < 20.0
    assert 0.7 < metrics["real_time_factor"] < 1.1
    data = read_bag(tmp_path / "rt")
    _assert_sane(data, max_error=0.15)
    # stamps are the plant's: one control period apart, every downstream message carries
    # the stamp of its state
    t = data[tp.POSE.name]["t"]
    np.testing.assert_allclose(np.diff(t), 0.01, atol=1e-12)
    np.testing.assert_array_equal(data[tp.FIN.name]["t"], t)


def test_baseline_law_through_the_graph_equals_core(tmp_path: Path) -> None:
    """A baseline law also joins pose and reference pose in the controller node."""
    s = load_scenario("sine").with_overrides(duration=2.0, controller="dob_pid")
    run_core(s, tmp_path / "core", progress=False)
    metrics = run_graph(
        s,
        tmp_path / "graph",
        GraphOptions(engine="inprocess", domain_id=pick_domain_id(), progress=False),
    )
    assert metrics["complete"] and metrics["controller"] == "dob_pid"
    g, c = _raw(tmp_path / "graph"), _raw(tmp_path / "core")
    assert set(g) == set(c)
    for topic in c:
        assert g[topic] == c[topic], topic
    # the bag keeps the parameters file the nodes were started with, the core bag the same
    graph_params = read_params_file(tmp_path / "graph" / BAG_PARAMS_FILE)
    assert graph_params == read_params_file(tmp_path / "core" / BAG_PARAMS_FILE)
    assert graph_params["/fish/controller"]["gains.kp_x"] > 0.0


def test_compare_through_the_inprocess_engine_equals_core(tmp_path: Path, domain_id: int) -> None:
    """``fish-compare --engine inprocess`` runs each job through the node graph; in lockstep
    its table equals the core engine's (the same code paths, DDS in between)."""
    import csv

    from launch_scripts import compare

    tables = {}
    for engine in ("inprocess", "core"):
        out = tmp_path / engine
        assert (
            compare.main(
                [
                    "--engine",
                    engine,
                    "--controllers",
                    "dob_asmc,dob_mpc",
                    "--scenarios",
                    "sine",
                    "--duration",
                    "7",
                    "--start",
                    "paper",  # 7 s end before an acquisition would
                    "--no-ablations",
                    "--no-figures",
                    "--out",
                    str(out),
                ]
            )
            == 0
        )
        with open(out / "results.csv") as fh:
            tables[engine] = {r["controller"]: r for r in csv.DictReader(fh)}
    for kind in ("dob_asmc", "dob_mpc"):
        graph, core = tables["inprocess"][kind], tables["core"][kind]
        assert float(graph["rms_mm"]) > 0.0
        for key in ("rms_mm", "max_mm", "freq_sat_pct", "bias_sat_pct"):
            assert float(graph[key]) == pytest.approx(float(core[key]), rel=1e-9), (kind, key)
