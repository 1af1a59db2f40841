"""Issue 9, closed loop on the exact plant (core engine): acquisition, no windup, the watch."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fish_controller.acquisition import PHASE_ACQUIRING, PHASE_DIVERGED, PHASE_TRACKING
from fish_controller.guidance import GuidanceGains
from fish_controller.trajectories import (
    CurvatureTrajectory,
    RefSample,
    SampleArrays,
    Trajectory,
    smootherstep,
)
from fish_system.bag import read_bag
from fish_system.closed_loop import ClosedLoop
from fish_system.core_runner import run_core
from fish_system.family import fly_family
from fish_system.metrics import compute_metrics, reference_clock, tracking_error
from fish_system.scenario import load_scenario, scenario_from_dict

pytestmark = [pytest.mark.unit, pytest.mark.slow]


def _integral(x: np.ndarray) -> np.ndarray:
    """Integral of smootherstep from 0 to x (x in [0, 1]; linear beyond)."""
    xc = np.clip(x, 0.0, 1.0)
    inside = xc**6 - 3 * xc**5 + 2.5 * xc**4
    return inside + np.maximum(x - 1.0, 0.0)


class SpeedStepLine(Trajectory):
    """A straight line along +x whose speed steps smoothly (smootherstep over ``ramp``)."""

    name = "speed_steps"

    def __init__(self, v0: float, steps: list[tuple[float, float]], ramp: float = 2.0) -> None:
        self.v0, self.steps, self.ramp = v0, steps, ramp

    def sample_array(self, ts: Any) -> SampleArrays:
        t = np.atleast_1d(np.asarray(ts, dtype=float))
        x, v, a, j = self.v0 * t, np.full_like(t, self.v0), 0 * t, 0 * t
        T = self.ramp
        for t_i, dv in self.steps:
            s = np.clip((t - t_i) / T, 0.0, 1.0)
            x = x + dv * T * _integral(np.maximum((t - t_i) / T, 0.0))
            v = v + dv * smootherstep(s)
            a = a + dv * 30 * s * s * (1 - s) ** 2 / T
            j = j + dv * 60 * s * (1 - s) * (1 - 2 * s) / T**2
        z = np.zeros_like(t)
        return (
            np.column_stack([x, z]),
            np.column_stack([v, z]),
            np.column_stack([a, z]),
            np.column_stack([j, z]),
        )

    def sample(self, t: float) -> RefSample:
        p, dp, ddp, dddp = self.sample_array([t])
        return RefSample(float(t), p[0], dp[0], ddp[0], dddp[0])


def _straight_scenario(duration: float, gains: dict[str, Any] | None = None) -> Any:
    """The sine scenario's fish and disturbances on a long straight (+x) from the origin."""
    d = load_scenario("sine").to_dict()
    d["controller"]["gains"] = dict(gains or {})
    d["trajectory"] = {"type": "racetrack", "straight": 60.0, "radius": 5.0, "speed": 0.06}
    d["duration"] = duration
    return scenario_from_dict(d)


def test_no_windup_after_a_reference_the_fish_cannot_follow() -> None:
    """20 s at 0.16 m/s (faster than the 0.125 m/s cruise), then 0.05 m/s: the fish falls
    ~0.8 m behind at full speed, catches up, does not overshoot into a stop, and from 60 s
    after the path is feasible again it tracks as a fish in these waters does: RMS <= 13.5 mm
    (3 % of the body length, the campaigns' success criterion) and never beyond 22.5 mm (5 %).
    (The divergence watch is given 60 s here, so that the test sees the loops, not the watch.)

    Scored by RMS, not by the last crossing of 13.5 mm: the steady error on this straight in
    the sine scenario's disturbances ripples at 5-18 mm, so "stays under 13.5 mm from t on"
    moved by 50 s when crab_tau went from 10 s to 9.99 or 10.01 s (measured, issue 13); the
    RMS of that window stayed at 6.5-9.4 mm for all of them."""
    loop = ClosedLoop(_straight_scenario(180.0, {"watch_time": 60.0}))
    line = SpeedStepLine(0.06, [(40.0, 0.10), (60.0, -0.11)])
    loop.system.guidance.trajectory = line
    errs, ts, phases, u_r = [], [], [], []
    for _ in range(loop.n_steps):
        r = loop.step()
        errs.append(math.hypot(r.eta[0] - r.ref_eta[0], r.eta[1] - r.ref_eta[1]))
        ts.append(r.t)
        phases.append(r.phase)
        u_r.append(r.ref_twist[0])
        assert not r.message, r.message
    t, e = np.array(ts), np.array(errs)
    t_ref = np.array([p[2] for p in phases])  # the reference (path) time of each step
    assert any(p[0] == PHASE_TRACKING for p in phases)
    fast = (t_ref >= 45.0) & (t_ref <= 60.0)  # the path's fast segment is 40..60 s
    assert np.max(e[fast]) > 0.3  # it really could not follow
    assert np.min(np.array(u_r)[fast]) > 0.1  # full speed ahead, not stuck
    t_feasible = float(t[np.argmax(t_ref >= 60.0)])
    late = t >= t_feasible + 60.0
    rms = float(np.sqrt(np.mean(e[late] ** 2)))
    assert rms <= 0.0135, (rms, t_feasible)
    assert float(np.max(e[late])) <= 0.0225, (float(np.max(e[late])), t_feasible)
    assert np.min(np.array(u_r)[t_ref >= 60.0]) > 0.02  # never asked to stop (floor)


def test_divergence_watch_fires_on_a_path_out_of_the_envelope(tmp_path: Path) -> None:
    """A circle of 0.5 m radius (the tightest steady turn is 0.93 m): the watch fires within
    its 10 s after the error passes 0.5 body length, the run ends, the bag says diverged."""
    sc = _straight_scenario(200.0)
    loop = ClosedLoop(sc)
    knots = [[0.0, 0.0], [5.0, 0.0], [5.5, 2.0], [50.0, 2.0]]  # 5 m straight, then the circle
    loop.system.guidance.trajectory = CurvatureTrajectory(knots, speed=0.06)
    above_since = None
    fired = None
    for _ in range(loop.n_steps):
        r = loop.step()
        err = math.hypot(r.eta[0] - r.ref_eta[0], r.eta[1] - r.ref_eta[1])
        if r.phase[0] == PHASE_TRACKING:
            above_since = (above_since or r.t) if err > 0.225 else None
        if r.message:
            fired = r
            break
    assert fired is not None, "the watch never fired"
    assert fired.phase[0] == PHASE_DIVERGED
    assert above_since is not None and fired.t - above_since == pytest.approx(10.0, abs=0.02)
    assert "divergence watch" in fired.message and f"t={fired.t:.2f}" in fired.message
    assert fired.ref_twist[0] == 0.0 and fired.ref_twist[1] == 0.0  # the safe command


def test_acquisition_start_from_rest_across_the_path(tmp_path: Path) -> None:
    """At rest, 0.3 m beside the path's start, heading 90 degrees off: acquisition brings the
    fish onto the path, the clock starts, and the bag shows both phases and the clock."""
    d = load_scenario("sine").to_dict()
    d["duration"] = 100.0
    d["initial_state"] = {"offset": [0.0, -0.3, 1.5707963267948966], "nu": [0.0, 0.0, 0.0]}
    sc = scenario_from_dict(d)
    out = tmp_path / "bag"
    m = run_core(sc, out, progress=False)
    data = read_bag(out)
    ph = data["/fish/reference/phase"]
    assert ph["x"][0] == PHASE_ACQUIRING and ph["x"][-1] == PHASE_TRACKING
    t_c = reference_clock(data)
    assert t_c is not None and 5.0 < t_c < 90.0
    assert m["acquisition_time_s"] == pytest.approx(t_c)
    e = tracking_error(data)
    assert e is not None
    # the clock starts with the fish on the path: over the first period of the wave after it
    # (sine.yaml's acq_window) the error averages within twice the cross-track tolerance (the
    # gate judges the mean track; the along-track error starts at zero and then swings with
    # the wave by about as much). It used to be asserted as the max of the first 2 s below
    # 20 mm, which the wave's phase at the start decided (18.6 mm instantaneous gate, 23.3 mm
    # windowed; the first period's mean 17.1 / 16.4 mm)
    window = float(d["controller"]["gains"]["acq_window"])
    first = (e.t >= t_c) & (e.t < t_c + window)
    assert window > 0.0 and np.count_nonzero(first) > 0.9 * window * 100.0
    assert float(np.mean(e.norm[first])) <= 2.0 * GuidanceGains().acq_tol_position
    assert m["tracking_rms_m"] is not None and m["tracking_rms_m"] < 0.0135
    assert compute_metrics(data)["acquisition_time_s"] == pytest.approx(t_c)


def test_paper_start_keeps_the_clock_at_zero(tmp_path: Path) -> None:
    d = load_scenario("sine").to_dict()
    d["duration"] = 20.0
    d["start"] = "paper"
    out = tmp_path / "bag"
    m = run_core(scenario_from_dict(d), out, progress=False)
    ph = read_bag(out)["/fish/reference/phase"]
    assert np.all(ph["x"] == PHASE_TRACKING) and np.all(ph["y"] == 0.0)
    np.testing.assert_allclose(ph["z"], ph["t"], atol=1e-9)  # reference time = run time
    assert m["acquisition_time_s"] == 0.0


def test_family_subset_flies_and_refuses(tmp_path: Path) -> None:
    """Three accepted members meet the family's targets without diverging; a refused one is
    refused before the run with the time, the demand and the limit (the whole family:
    ``python -m launch_scripts.fly_family``)."""
    names = ["eight_r3.5_v0.08", "racetrack_r2.5_v0.08", "random_00", "eight_r2.0_v0.08"]
    results = {r.member.name: r for r in fly_family(tmp_path, only=names, keep_bags=False)}
    assert set(results) == set(names)
    refused = results["eight_r2.0_v0.08"]
    assert refused.metrics is None and refused.refused is not None
    assert "turn demand" in refused.refused and "limit" in refused.refused
    for name in names[:3]:
        r = results[name]
        assert r.metrics is not None and not r.metrics.get("stopped"), r.line()
        assert r.meets(), r.line()
