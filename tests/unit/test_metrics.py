"""fish_system.metrics: known errors of synthetic bags, and one value per metric across commands.

The same bag's figures must agree wherever they are reported: ``metrics.json`` of fish-run
(:func:`compute_metrics` of the bag), fish-analyze's metrics JSON (top level and figures) and
fish-compare's table row and ablation windows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_msgs_py import topics as tp
from fish_system import comparison as C
from fish_system import metrics as M
from fish_system.analysis import analyze_bag
from fish_system.bag import BagRecorder, read_bag
from fish_system.scenario import load_scenario, scenario_from_dict

pytestmark = pytest.mark.unit

DT = 0.01  # s, the 100 Hz control period of the scenarios
N = 2300  # 23 s: the late window t >= 20 s has 300 samples
TRANSIENT = 0.05  # m, |e| of the start-up transient
E_STEADY = 0.004  # m, |e| after it (below SETTLED_ERROR)
HEADING = 0.01  # rad, psi - psi_d throughout
D_OFFSET = (0.0005, -0.002, 0.0001)  # d_hat - d [N, N, N m]
CURRENT = (0.0, -0.02)  # m/s, true current
CURRENT_OFFSET = 0.001  # m/s, estimate - truth along x
FORCE = (0.1, 0.02)  # N, requested Fx, Fy throughout
F_MAX, BIAS_MAX = 3.3, math.pi / 4  # FishParams' defaults (compute_metrics without params)
K_FREQ_SAT = 690  # the first 30 % of the samples at f_max
K_BIAS_SAT = 230  # the first 10 % at +bias_max, then a +-0.3 rad square wave
BIAS_REVERSALS = 20  # sign changes of the bias rate of that wave (k = 230, 300, ..., 2200)


def _bias(k: int) -> float:
    return BIAS_MAX if k < K_BIAS_SAT else (0.3 if (k // 100) % 2 else -0.3)


def make_bag(path: Path, k_settle: int = 300) -> Path:
    """A straight-line run at 0.08 m/s whose |e| is TRANSIENT before step ``k_settle``."""
    with BagRecorder(path) as bag:
        for k in range(N):
            t = k * DT
            e = TRANSIENT if k < k_settle else E_STEADY
            xd = 0.08 * t
            d = (0.02 * math.sin(t), 0.02 * math.cos(t), 0.0013 * math.sin(t))
            bag.write_pose(tp.POSE, t, xd, e, HEADING)
            bag.write_pose(tp.REF_POSE, t, xd, 0.0, 0.0)
            bag.write_twist(tp.TWIST, t, 0.082, 0.0, 0.0)
            bag.write_twist(tp.REF_TWIST, t, 0.08, 0.0, 0.0)
            bag.write_wrench(tp.WRENCH, t, FORCE[0], FORCE[1], 0.0)
            bag.write_vector3(tp.FIN, t, F_MAX if k < K_FREQ_SAT else 2.8, _bias(k), 0.5)
            bag.write_wrench(tp.DIST_TRUE, t, *d)
            bag.write_wrench(tp.DIST_HAT, t, *(a + b for a, b in zip(d, D_OFFSET, strict=True)))
            bag.write_twist(tp.CURRENT_TRUE, t, CURRENT[0], CURRENT[1], 0.0)
            bag.write_twist(tp.CURRENT_HAT, t, CURRENT[0] + CURRENT_OFFSET, CURRENT[1], 0.0)
    return path


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_bag(tmp_path_factory.mktemp("metrics") / "bag")


# --- known errors -----------------------------------------------------------------------------
def test_scores_are_the_known_errors(bag: Path) -> None:
    m = M.compute_metrics(read_bag(bag))
    assert m["missing"] == []
    for key in ("tracking_rms_m", "tracking_max_m", "tracking_rms_late_m", "tracking_final_m"):
        assert_allclose(m[key], E_STEADY, rtol=1e-9, err_msg=key)
    assert_allclose(m["settling_time_s"], 300 * DT, rtol=1e-9)
    assert_allclose(m["duration_s"], (N - 1) * DT, rtol=1e-9)
    for axis, off in zip(M.OBSERVER_AXES, D_OFFSET, strict=True):
        obs = m["observer"][axis]
        assert list(obs) == list(M.OBSERVER_SCORES)
        assert_allclose(obs["rms_error"], abs(off), rtol=1e-6)
        assert_allclose(obs["rms_error_over_amplitude"], obs["rms_error"] / obs["amplitude"])
    assert_allclose(m["observer"]["fx"]["amplitude"], 0.02, rtol=1e-3)
    assert_allclose(m["current_rms_error_mps"], CURRENT_OFFSET, rtol=1e-6)
    assert_allclose(m["current_max_rel_error"], CURRENT_OFFSET / 0.02, rtol=1e-6)
    assert m["fin_within_limits"] is True
    assert_allclose(m["freq_saturated_fraction"], K_FREQ_SAT / N)
    assert_allclose(m["bias_saturated_fraction"], K_BIAS_SAT / N)
    assert_allclose(m["bias_reversals_per_s"], BIAS_REVERSALS / ((N - 1) * DT), rtol=1e-9)
    assert_allclose(m["control_effort"], (FORCE[0] ** 2 + FORCE[1] ** 2) * N * DT, rtol=1e-6)


def test_figures_are_the_known_errors(bag: Path) -> None:
    data = read_bag(bag)
    e = M.tracking_error(data, interpolate=True)
    assert e is not None and e.interpolated is False
    fig8 = M.tracking_error_figures(e, 0.45)
    assert_allclose(fig8["cross_track_rms_m"], E_STEADY, rtol=1e-9)  # the path runs along x
    assert_allclose(fig8["along_track_rms_m"], 0.0, atol=1e-12)
    assert_allclose(fig8["heading_error_rms_rad"], HEADING, rtol=1e-9)
    after = np.arange(N) * DT >= M.TRACKING_FROM - DT / 2
    below = (np.arange(N) >= 300)[after]
    assert_allclose(fig8["fraction_below_limit_after_2s"], np.mean(below))
    fin = M.fin_figures(data[tp.FIN.name], F_MAX, BIAS_MAX)
    assert_allclose(fin["longest_freq_saturation_s"], K_FREQ_SAT * DT, rtol=1e-6)
    assert_allclose(fin["longest_bias_saturation_s"], K_BIAS_SAT * DT, rtol=1e-6)
    t, hat, truth = M.estimate_and_truth(data, tp.CURRENT_HAT.name, tp.CURRENT_TRUE.name)
    cur = M.current_figures(t, hat, truth)
    assert_allclose(cur["vx_mean_error_mps"], CURRENT_OFFSET, rtol=1e-6)
    assert cur["converged_from_s"] == 0.0  # 1 mm/s <= 10 % of 20 mm/s throughout


@pytest.mark.parametrize(("k_settle", "settling_s"), [(0, 0.0), (300, 3.0), (700, 7.0), (N, None)])
def test_transient_is_its_own_figure(tmp_path: Path, k_settle: int, settling_s: Any) -> None:
    """The steady score is over t >= STEADY_FROM whatever the transient; a transient that ends
    before it leaves the score alone, one that lasts into it counts in full, and the settling
    time reports it either way."""
    m = M.compute_metrics(read_bag(make_bag(tmp_path / "bag", k_settle)))
    if settling_s is None:
        assert m["settling_time_s"] is None
    else:
        assert_allclose(m["settling_time_s"], settling_s, rtol=1e-9, atol=1e-12)
    k0 = int(M.STEADY_FROM / DT)
    n_tr = min(max(k_settle - k0, 0), N - k0)  # transient samples inside the steady window
    expected = math.sqrt((n_tr * TRANSIENT**2 + (N - k0 - n_tr) * E_STEADY**2) / (N - k0))
    assert_allclose(m["tracking_rms_m"], expected, rtol=1e-9)


def test_window_helpers() -> None:
    t = np.arange(0.0, 10.0, 1.0)
    e = np.where(t < 4.0, 2.0, 1.0)
    assert M.window_rms(t, e, 4.0) == 1.0
    assert M.window_rms(t, e, 2.0, 5.0) == pytest.approx(math.sqrt((2 * 4.0 + 2 * 1.0) / 4))
    assert M.window_rms(t, e, 20.0) is None
    assert M.stays_below(t, e, 1.5) == 4.0
    assert M.stays_below(t, np.append(e[:-1], 3.0), 1.5) is None
    assert M.settling_time(t[:0], e[:0]) is None
    after, before = M.switch_window_rms(t, e, 3.0)  # t >= 8 s and 5 s <= t <= 3 s
    assert after == 1.0 and before is None
    assert M.after_switch_from(3.0) == 3.0 + M.STEADY_FROM
    assert M.reduction_pct(1.0, 4.0) == pytest.approx(75.0)
    assert M.reduction_pct(None, 4.0) is None and M.reduction_pct(1.0, 0.0) is None


def test_timing_metrics_known_times() -> None:
    times = [0.001] * 99 + [0.02]  # s: one step of 20 ms among 1 ms ones
    out = M.timing_metrics(times, [], period=0.01)
    assert_allclose(out["controller_time_mean_ms"], (99 * 1.0 + 20.0) / 100)
    assert_allclose(out["controller_time_p99_ms"], 1.0 + 0.01 * 19.0)  # linear interpolation
    assert_allclose(out["controller_time_max_ms"], 20.0)
    assert_allclose(out["controller_over_period_fraction"], 0.01)
    assert out["solve_time_mean_ms"] is None and out["solves"] == 0
    solved = M.timing_metrics([], [0.002, 0.004])
    assert "controller_time_mean_ms" not in solved
    assert_allclose([solved["solve_time_mean_ms"], solved["solve_time_max_ms"]], [3.0, 4.0])
    res = M.fin_residual_rms([(0.3, 0.0, -0.1), (-0.3, 0.4, 0.1)])
    assert_allclose([res["fx_N"], res["fy_N"], res["tz_Nm"]], [0.3, math.sqrt(0.08), 0.1])


# --- one value per metric across fish-run, fish-analyze and fish-compare ----------------------
def _mm(v: float | None) -> float | None:
    return None if v is None else 1e3 * v


def _agree(run: dict[str, Any], analysis: dict[str, Any], row: dict[str, Any]) -> None:
    """The figures of fish-analyze and the row of fish-compare that restate fish-run's
    metrics hold the same values, to the bit."""
    figs = analysis["figures"]
    assert figs["tracking_error"]["settling_time_s"] == run["settling_time_s"]
    assert figs["fin"]["freq_saturated_fraction"] == run["freq_saturated_fraction"]
    assert figs["fin"]["bias_saturated_fraction"] == run["bias_saturated_fraction"]
    assert figs["current"]["rms_error_mps"] == run["current_rms_error_mps"]
    for axis in M.OBSERVER_AXES:
        for key in M.OBSERVER_SCORES:
            assert figs["disturbance"][axis][key] == run["observer"][axis][key], (axis, key)
    assert row["rms_mm"] == _mm(run["tracking_rms_m"])
    assert row["max_mm"] == _mm(run["tracking_max_m"])
    assert row["late_rms_mm"] == _mm(run["tracking_rms_late_m"])
    assert row["settling_s"] == run["settling_time_s"]
    assert row["obs_fx_mN"] == _mm(run["observer"]["fx"]["rms_error"])
    assert row["effort_N2s"] == run["control_effort"]
    assert row["freq_sat_pct"] == 100.0 * run["freq_saturated_fraction"]
    assert row["bias_sat_pct"] == 100.0 * run["bias_saturated_fraction"]
    assert row["chatter_per_s"] == run["bias_reversals_per_s"]


def test_synthetic_bag_one_value_everywhere(bag: Path, tmp_path: Path) -> None:
    run = json.loads(json.dumps(M.compute_metrics(read_bag(bag))))  # as fish-run writes it
    analysis = analyze_bag(bag, tmp_path / "analysis")
    for key, value in run.items():
        if key != "missing":
            assert analysis[key] == value, key
    row = C.table_row({**run, "scenario": "synthetic", "controller": "dob_asmc"})
    _agree(run, analysis, row)
    t, e = C.error_series(read_bag(bag))  # the ablations' series
    assert M.window_rms(t, e, M.STEADY_FROM) == run["tracking_rms_m"]


@pytest.mark.slow
def test_core_run_one_value_everywhere(tmp_path: Path) -> None:
    """A real core run as fish-compare runs it: its metrics.json (fish-run's), the row, and
    fish-analyze of the same bag."""
    scenario = load_scenario("tuning").with_overrides(duration=6.0, controller="dob_asmc")
    # the paper's start: fish-analyze's figures (Fig. 8's settling) count from t = 0, the
    # run's scores from the reference clock; with the clock at 0 both must agree to the bit
    scenario = scenario_from_dict({**scenario.to_dict(), "start": "paper"}, scenario.path)
    m = C.run_job(C.Job("tuning__dob_asmc", scenario, "table"), tmp_path / "runs")
    assert m["error"] is None
    bag = tmp_path / "runs" / "tuning__dob_asmc"
    run = json.loads((bag / "metrics.json").read_text())
    assert run == {k: v for k, v in m.items() if k in run}
    analysis = analyze_bag(bag, tmp_path / "analysis")
    for key in M.compute_metrics(read_bag(bag), scenario.fish_params()):
        if key != "missing":
            assert analysis[key] == run[key], key
    _agree(run, analysis, C.table_row(m))


def test_fig8_figures_count_from_the_reference_clock() -> None:
    """Fig. 8's windows and settling time start at the reference clock, as the run metrics
    do: an acquisition start's approach is neither in the RMS nor in the settling time."""
    t = np.arange(0.0, 40.0, 0.01)
    norm = np.where(t < 20.0, 0.05, 0.005)  # the approach, then settled from t = 20 s
    zeros = np.zeros_like(t)
    e = M.TrackingError(t, norm, zeros, norm, zeros, norm, zeros, False)
    fig = M.tracking_error_figures(e, 0.45, 15.0)
    assert fig["settling_time_s"] == pytest.approx(5.0)  # 20 s - the clock's 15 s
    after = t >= 15.0 + M.TRACKING_FROM
    assert fig["rms_after_2s_m"] == pytest.approx(float(np.sqrt(np.mean(norm[after] ** 2))))
    assert fig["window_from_s"] == 15.0 + M.STEADY_FROM
    paper = M.tracking_error_figures(e, 0.45)  # a paper start: the clock at 0
    assert paper["settling_time_s"] == pytest.approx(20.0)
    never = M.tracking_error_figures(e, 0.45, None)
    assert never["settling_time_s"] is None and never["rms_after_2s_m"] is None
    assert never["note"] == "the reference clock never started"
