"""Issue 9: the acquisition state machine, the divergence watch and the chatter metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fish_controller.acquisition import (
    PHASE_ACQUIRING,
    PHASE_FAILED,
    PHASE_TRACKING,
    AcquisitionState,
    AcquisitionTolerances,
    TrimErrors,
    TrimWindow,
    acquisition_step,
    first_projection,
    paper_start,
    project_time,
    reference_sample,
    slow_acquisition,
    tracking_time,
)
from fish_controller.trajectories import SineTrajectory
from fish_controller.watch import WatchState, divergence_message, watch_step
from fish_system.metrics import bias_beat_line, freq_total_variation_per_s, tracking_scores

pytestmark = pytest.mark.unit

TOL = AcquisitionTolerances(
    position=0.01, heading=0.05, speed=0.005, yaw_rate=0.02, hold=2.0, timeout=30.0
)
IN_TRIM = TrimErrors(tau=3.0, cross_track=0.002, heading=0.01, speed=0.001, yaw_rate=0.005)


def _run(errors: list[TrimErrors], dt: float = 0.01) -> list[AcquisitionState]:
    s = AcquisitionState()
    out = []
    for k, e in enumerate(errors):
        s = acquisition_step(s, k * dt, e, TOL)
        out.append(s)
    return out


def test_clock_starts_after_the_hold_time_in_trim() -> None:
    states = _run([IN_TRIM] * 300)
    k = next(i for i, s in enumerate(states) if s.phase == PHASE_TRACKING)
    assert k == 200  # in trim from t = 0, hold 2 s at 100 Hz
    s = states[k]
    assert s.t_clock == pytest.approx(2.0) and s.tau_clock == 3.0
    # the clock then runs at 1 s per s from the fish's projection
    assert tracking_time(s, 5.0) == pytest.approx(6.0)


def test_a_break_restarts_the_hold() -> None:
    bad = TrimErrors(tau=3.0, cross_track=0.05, heading=0.0, speed=0.0, yaw_rate=0.0)
    states = _run([IN_TRIM] * 150 + [bad] + [IN_TRIM] * 300)
    k = next(i for i, s in enumerate(states) if s.phase == PHASE_TRACKING)
    assert k == 151 + 200
    assert "cross-track error" in states[150].reason


def test_lead_in_line_is_not_the_path() -> None:
    before = TrimErrors(tau=-1.0, cross_track=0.0, heading=0.0, speed=0.0, yaw_rate=0.0)
    states = _run([before] * 400)
    assert all(s.phase == PHASE_ACQUIRING for s in states)
    assert "lead-in" in states[-1].reason


def test_timeout_fails_with_the_unmet_condition() -> None:
    slow = TrimErrors(tau=1.0, cross_track=0.0, heading=0.0, speed=0.02, yaw_rate=0.0)
    states = _run([slow] * 3100)
    assert states[-1].phase == PHASE_FAILED
    assert "30 s" in states[-1].reason and "surge-speed error 0.02" in states[-1].reason
    # a failed acquisition stays failed
    assert acquisition_step(states[-1], 40.0, IN_TRIM, TOL).phase == PHASE_FAILED


def test_a_slow_acquisition_warns_before_the_timeout() -> None:
    """Silent before two thirds of the timeout; from then on, until it gives up, the warning
    names the time, the timeout, the unmet condition and both causes; silent once tracking."""
    slow = TrimErrors(tau=1.0, cross_track=0.03, heading=0.0, speed=0.0, yaw_rate=0.0)
    states = _run([slow] * 3100)
    assert [slow_acquisition(states[k], k * 0.01, TOL) for k in (0, 1999)] == ["", ""]
    warn = slow_acquisition(states[2000], 20.0, TOL)
    assert warn.startswith("still acquiring at t = 20.0 s (gives up at 30 s)"), warn
    assert "cross-track error 0.03 m > tolerance 0.01 m" in warn
    assert "--retime" in warn and "fish-identify" in warn
    assert states[-1].phase == PHASE_FAILED and slow_acquisition(states[-1], 31.0, TOL) == ""
    tracking = _run([IN_TRIM] * 300)[-1]
    assert slow_acquisition(tracking, 20.0, TOL) == ""


def _swinging(mean_cross: float, n: int, dt: float = 0.01) -> list[TrimErrors]:
    """A fish whose track swings with a 1 rad/s wave about a mean cross-track offset.

    +-15 mm across and +-6 mm/s in surge (the sine scenario's wave at strength 1.5 moves
    the fish about that much after the beat average), course and yaw rate swinging too.
    """
    return [
        TrimErrors(
            tau=3.0 + k * dt,
            cross_track=mean_cross + 0.015 * math.sin(k * dt),
            heading=0.03 * math.cos(k * dt),
            speed=0.001 + 0.006 * math.sin(k * dt + 1.0),
            yaw_rate=0.015 * math.sin(k * dt),
        )
        for k in range(n)
    ]


def _run_windowed(errors: list[TrimErrors], window: float) -> list[AcquisitionState]:
    w = TrimWindow(window, 100.0)
    s = AcquisitionState()
    out = []
    for k, e in enumerate(errors):
        s = acquisition_step(s, k * 0.01, w.step(e), TOL)
        out.append(s)
    return out


def test_trim_window_judges_the_mean_track_in_waves() -> None:
    swing = _swinging(0.002, 3100)
    # instantaneously the swing is out of the 10 mm / 5 mm/s bounds twice a wave period:
    # the clock never starts
    assert _run(swing)[-1].phase == PHASE_FAILED
    # over one wave period (2 pi s) the mean track is 2 mm off: the clock starts once the
    # window is full (628 samples) and the mean held for 2 s
    states = _run_windowed(swing, 2.0 * math.pi)
    k = next(i for i, s in enumerate(states) if s.phase == PHASE_TRACKING)
    assert 627 + 200 <= k <= 627 + 200 + 1
    assert "averaging the trim errors" in states[300].reason


def test_trim_window_still_refuses_a_mean_track_off_the_path() -> None:
    states = _run_windowed(_swinging(0.015, 3100), 2.0 * math.pi)  # 15 mm > 10 mm, mean
    assert states[-1].phase == PHASE_FAILED
    assert "cross-track error 0.015" in states[-1].reason


def test_trim_window_is_the_trailing_mean() -> None:
    rng = np.random.default_rng(4)
    x = rng.normal(0.0, 1.0, (5000, 4)) + 1e6  # a large offset: the running sums' rounding
    w = TrimWindow(0.5, 100.0)
    assert w.size == 50
    for k in range(5000):
        m = w.step(TrimErrors(float(k), *x[k]))
        lo = max(0, k - 49)
        want = x[lo : k + 1].mean(axis=0)
        assert (m.cross_track, m.heading, m.speed, m.yaw_rate) == pytest.approx(
            tuple(want), rel=0.0, abs=1e-6
        )
        assert m.tau == float(k)
        assert (m.filling > 0.0) == (k < 49) and w.full == (k >= 49)


def test_paper_start_tracks_from_zero() -> None:
    s = paper_start()
    assert s.phase == PHASE_TRACKING and tracking_time(s, 7.5) == 7.5


def test_projection_finds_the_nearest_path_time() -> None:
    traj = SineTrajectory(amplitude=2.0, speed=0.08)
    ref = traj.sample(12.0)
    normal = np.array([-ref.dp[1], ref.dp[0]]) / np.hypot(*ref.dp)
    p = ref.p + 0.03 * normal  # 3 cm beside the path at t = 12 s
    tau = first_projection(traj, p)
    assert tau == pytest.approx(12.0, abs=0.05)
    assert project_time(traj, tau, p) == pytest.approx(tau, abs=1e-3)


def test_lead_in_extends_the_start_tangent() -> None:
    traj = SineTrajectory(amplitude=2.0, speed=0.08)
    s0 = traj.sample(0.0)
    s = reference_sample(traj, -5.0)
    np.testing.assert_allclose(s.p, s0.p - 5.0 * s0.dp)
    np.testing.assert_allclose(s.dp, s0.dp)
    assert first_projection(traj, s0.p - 0.4 * s0.dp / np.hypot(*s0.dp)) == pytest.approx(
        -0.4 / 0.08, abs=1e-3
    )


def test_watch_fires_after_its_time_and_not_before() -> None:
    s = WatchState()
    fired = None
    for k in range(2000):
        t = k * 0.01
        err = 0.1 if t < 3.0 else 0.3  # above 0.225 m from t = 3 s
        s = watch_step(s, t, err, 0.225, 10.0)
        if s.fired_at is not None and fired is None:
            fired = t
    assert fired == pytest.approx(13.01, abs=0.011)
    msg = divergence_message(s, 0.225, 10.0)
    assert "0.300 m" in msg and "t=13.01" in msg


def test_watch_resets_when_the_error_returns() -> None:
    s = WatchState()
    for k in range(3000):
        t = k * 0.01
        err = 0.3 if (t % 8.0) < 7.0 else 0.01  # never 10 s in a row above the bound
        s = watch_step(s, t, err, 0.225, 10.0)
    assert s.fired_at is None


def test_scores_start_at_the_reference_clock() -> None:
    from fish_system.metrics import TrackingError

    t = np.arange(0.0, 60.0, 0.01)
    err = np.where(t < 25.0, 0.5, 0.004)  # acquisition error far larger than the tracking
    e = TrackingError(t, err, err, 0 * t, err, 0 * t, 0 * t, False)
    s = tracking_scores(e, 20.0)
    assert s["acquisition_time_s"] == 20.0
    assert s["tracking_rms_m"] == pytest.approx(0.004)  # window t >= 25 s
    assert s["settling_time_s"] == pytest.approx(5.0)
    assert tracking_scores(e, None)["tracking_rms_m"] is None


def test_chatter_metrics() -> None:
    t = np.arange(0.0, 20.0, 0.01)
    f = np.where((t * 2).astype(int) % 2 == 0, 0.0, 3.3)  # 0 <-> 3.3 Hz twice a second
    fin = {"t": t, "x": f, "y": 0.05 * np.sin(2 * math.pi * 2.0 * t)}
    assert freq_total_variation_per_s(fin) == pytest.approx(39 * 3.3 / t[-1], rel=1e-6)
    smooth = {"t": t, "x": np.full_like(t, 2.0), "y": 0.05 * np.sin(2 * math.pi * 2.0 * t)}
    line = bias_beat_line(smooth)
    assert line["bias_beat_line_rad"] == pytest.approx(0.05, rel=0.05)
    assert line["bias_beat_line_hz"] == pytest.approx(2.0, abs=0.06)
    quiet = {"t": t, "x": np.full_like(t, 2.0), "y": 0.05 * np.sin(2 * math.pi * 0.2 * t)}
    assert bias_beat_line(quiet)["bias_beat_line_rad"] < 0.005


def test_a_trim_window_longer_than_the_timeout_is_refused() -> None:
    from fish_controller.guidance import GuidanceGains
    from fish_msgs_py.errors import FishConfigError

    GuidanceGains(acq_window=88.0, acq_hold=2.0, acq_timeout=90.0)  # fills and holds in time
    with pytest.raises(FishConfigError, match=r"acq_window=89 s \+ acq_hold=2 s must be <= acq_"):
        GuidanceGains(acq_window=89.0, acq_hold=2.0, acq_timeout=90.0)
    with pytest.raises(FishConfigError, match=r"acq_window=-1.0 must be finite and >= 0"):
        GuidanceGains(acq_window=-1.0)
    GuidanceGains(acq_window=200.0, acquire=False)  # the paper's start: no acquisition
