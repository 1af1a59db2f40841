"""Closed loop on the default scenario through the core runner, measured from the bag.

The paper's targets that this honest plant does not reach are strict xfails: they document
the gap (docs/design.md, "Results") and fail loudly the day the gap closes.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Reader

from fish_msgs_py import topics as T
from fish_system.bag import read_bag
from fish_system.core_runner import run_core
from fish_system.metrics import compute_metrics
from fish_system.scenario import load_scenario, scenario_from_dict

pytestmark = [pytest.mark.unit, pytest.mark.slow]


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("core") / "sine"
    metrics = run_core(load_scenario("sine"), out, progress=False)
    return out, metrics


@pytest.fixture(scope="module")
def paper_start_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    """The paper's literal start (issue 9: opt-in), 30 s as in the paper's Section 4."""
    out = tmp_path_factory.mktemp("core") / "sine_paper"
    d = load_scenario("sine").to_dict()
    d.update(start="paper", duration=30.0)
    return run_core(scenario_from_dict(d, load_scenario("sine").path), out, progress=False)


@pytest.fixture(scope="module")
def asmc_run(tmp_path_factory: pytest.TempPathFactory) -> dict:
    out = tmp_path_factory.mktemp("core") / "sine_asmc"
    return run_core(load_scenario("sine").with_overrides(controller="asmc"), out, progress=False)


def test_bag_round_trip_with_rosbags(default_run: tuple[Path, dict]) -> None:
    out, _ = default_run
    assert (out / "metadata.yaml").is_file()
    with Reader(out) as reader:
        names = {c.topic: c.msgtype for c in reader.connections}
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert names == {s.name: s.msg_type for s in T.RECORDED_TOPICS}
    n = load_scenario("sine").n_steps  # every topic every step (95 s at 100 Hz)
    tail = counts.pop(T.TAIL_STATE.name)
    assert set(counts.values()) == {n}
    data = read_bag(out)
    stamps = [data[s.name]["t"] for s in T.ALL_TOPICS]
    for s in stamps[1:]:  # every message of one control step carries the same stamp
        np.testing.assert_array_equal(s, stamps[0])
    np.testing.assert_allclose(np.diff(stamps[0]), 0.01, atol=1e-9)
    # the servo's tail every tenth step (10 Hz), in the contract's range, as the plant has it
    assert tail == n // 10
    t10 = data[T.TAIL_STATE.name]
    np.testing.assert_array_equal(t10["t"], stamps[0][::10])
    assert np.all((t10["x"] >= 0.0) & (t10["x"] < 2.0 * np.pi))
    fin = data[T.FIN.name]
    assert np.all((t10["y"] >= 0.0) & (t10["y"] <= np.max(fin["x"]) + 1e-12))


def test_metrics_from_bag_equal_runner_metrics(default_run: tuple[Path, dict]) -> None:
    out, metrics = default_run
    again = compute_metrics(read_bag(out), load_scenario("sine").fish_params())
    assert again["tracking_rms_m"] == pytest.approx(metrics["tracking_rms_m"], rel=1e-12)


def test_fin_commands_within_limits_and_rarely_saturated(default_run: tuple[Path, dict]) -> None:
    """Issue #2 asks < 30 % of the time; with the acquisition start the catch-up happens
    before the reference clock starts, and the frequency rarely saturates after it."""
    out, m = default_run
    assert m["fin_within_limits"] is True
    assert m["freq_saturated_fraction"] < 0.35
    fin = read_bag(out)[T.FIN.name]
    late = fin["t"] >= m["acquisition_time_s"] + 5.0
    assert np.mean(fin["x"][late] >= 3.3 - 1e-9) < 0.05


def test_acquisition_start_meets_the_tracking_target(default_run: tuple[Path, dict]) -> None:
    """Issue 9: from a real start, RMS <= 9.9 mm and max <= 20 mm from 5 s after the reference
    clock starts (measured 7.6 / 16.9 mm); the acquisition is its own figure (24.5 s)."""
    _, m = default_run
    assert m["tracking_rms_m"] <= 0.0099
    assert m["tracking_max_m"] <= 0.020
    assert 0.0 < m["acquisition_time_s"] < 40.0


def test_current_estimate_close(default_run: tuple[Path, dict]) -> None:
    """Issue #2 target: within 5 % of the true current from t = 5 s (measured 1.4 %)."""
    _, m = default_run
    assert m["current_max_rel_error"] < 0.05
    assert m["current_rms_error_mps"] < 0.0005


def test_observer_tracks_the_wave(default_run: tuple[Path, dict]) -> None:
    """K = 0.78 (paper) is a first-order low-pass at 1 rad/s: |j/(j+K)| = 79 % (NOTES)."""
    _, m = default_run
    for axis in ("fx", "fy"):
        assert m["observer"][axis]["rms_error_over_amplitude"] < 0.8


@pytest.mark.xfail(strict=True, reason="paper's start: 0.0099 m from 5 s not reached (18.6 mm)")
def test_paper_tracking_target(paper_start_run: dict) -> None:
    m = paper_start_run
    assert m["tracking_rms_m"] <= 0.0099 and m["tracking_max_m"] <= 0.02


@pytest.mark.xfail(strict=True, reason="NDO with K = 0.78 and the averaged model: ~65 %")
def test_paper_observer_target(default_run: tuple[Path, dict]) -> None:
    _, m = default_run
    assert all(m["observer"][a]["rms_error_over_amplitude"] <= 0.05 for a in ("fx", "fy"))


@pytest.mark.xfail(strict=True, reason="tracking error here is set by manoeuvring, not waves")
def test_observer_matters_5x(default_run: tuple[Path, dict], asmc_run: dict) -> None:
    _, m = default_run
    assert asmc_run["tracking_rms_m"] >= 5.0 * m["tracking_rms_m"]


def test_asmc_never_uses_the_observer(asmc_run: dict) -> None:
    """The ablation publishes d_hat = 0: its observer error is the disturbance itself."""
    obs = asmc_run["observer"]["fx"]
    assert obs["rms_error_over_amplitude"] == pytest.approx(1 / math.sqrt(2), rel=0.05)


def test_cyclic_gc_paused_restores_the_collector() -> None:
    """The core runner's loop runs with the cyclic collector off; it is on again after, also
    when the block raises, and stays off if it was off."""
    import gc

    from fish_system.core_runner import cyclic_gc_paused

    assert gc.isenabled()
    with cyclic_gc_paused():
        assert not gc.isenabled()
    assert gc.isenabled()
    with pytest.raises(RuntimeError), cyclic_gc_paused():
        raise RuntimeError("inside")
    assert gc.isenabled()
    gc.disable()
    try:
        with cyclic_gc_paused():
            pass
        assert not gc.isenabled()
    finally:
        gc.enable()
