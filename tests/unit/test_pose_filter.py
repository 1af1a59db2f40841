"""The measured position's complementary filter (GuidanceGains.pose_filter, docs/design.md 6.2).

The serial link carries the pose in whole millimetres (FISH_STATE, docs/serial_protocol.md).
Without the filter the along-track term, the line of sight and the kinematic current estimate
(a difference of positions over 0.01 s) turn that step into a fin that chatters at its slew
limits; with it the fin moves as on the exact pose.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from fish_controller.blocks import GuidanceBlock
from fish_controller.guidance import LINK_POSE_FILTER, GuidanceGains, PoseFilter
from fish_controller.trajectories import make_trajectory
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_msgs_py.wire.codec import FishState, state_fields, state_from_fields
from fish_plant.params import load_fish_params
from fish_system.closed_loop import ClosedLoop
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.unit

DT = 0.01


def _wire(x: float, y: float, psi: float) -> tuple[float, float, float]:
    """(x, y, psi) as the serial bridge decodes them from a FISH_STATE (the wire's scales)."""
    fields = state_fields(FishState(0, x, y, psi, 0.0, 0.0, 0.0))
    s = state_from_fields(SimpleNamespace(**fields))
    return s.x, s.y, s.psi


def _turning_fish(n: int, current: tuple[float, float] = (0.0, -0.02)) -> tuple[np.ndarray, ...]:
    """A fish on a 1 m circle at 0.1 m/s in a current: true position, yaw, body velocity."""
    t = np.arange(n) * DT
    u, r = 0.1, 0.1
    psi = r * t
    vel = np.column_stack([u * np.cos(psi) + current[0], u * np.sin(psi) + current[1]])
    p = np.vstack([np.zeros(2), np.cumsum(0.5 * (vel[1:] + vel[:-1]) * DT, axis=0)])
    nu = np.column_stack([np.full(n, u), np.zeros(n), np.full(n, r)])
    return p, psi, nu, np.array(current)


def _filtered(flt: PoseFilter, p: np.ndarray, psi: np.ndarray, nu: np.ndarray) -> np.ndarray:
    return np.array([flt.step(p[k], psi[k], nu[k], DT) for k in range(len(p))])


def test_an_exact_pose_passes_unchanged_once_the_current_is_found() -> None:
    # the filter starts without the current (b_hat = 0) and finds it at its corner: after
    # 10 / w seconds the exact pose passes to within the trapezoid's 1e-9 m
    p, psi, nu, _ = _turning_fish(6000)
    flt = PoseFilter(LINK_POSE_FILTER)
    out = _filtered(flt, p, psi, nu)
    settled = int(10.0 / LINK_POSE_FILTER / DT)
    assert np.max(np.abs(out - p)[settled:]) < 1e-5
    assert flt.b_hat == pytest.approx((0.0, -0.02), abs=1e-5)  # the current, found


def test_the_links_millimetres_are_filtered_out() -> None:
    p, psi, nu, _ = _turning_fish(6000)
    rx = np.array([_wire(x, y, a)[:2] for (x, y), a in zip(p, psi)])
    assert np.max(np.abs(rx - p)) > 4e-4  # the wire does quantise (0.5 mm at most)
    out = _filtered(PoseFilter(LINK_POSE_FILTER), rx, psi, nu)
    settled = int(10.0 / LINK_POSE_FILTER / DT)
    raw = (rx - p)[settled:]
    err = (out - p)[settled:]
    # what the guidance differentiates (the current estimate's step increments): 1.5 % left
    step_ratio = float(np.std(np.diff(err, axis=0)) / np.std(np.diff(raw, axis=0)))
    assert step_ratio < 0.03, step_ratio
    # and the position itself: 0.18 of the quantisation error (not white: a slow fish
    # crosses the millimetre steps one by one)
    assert float(np.std(err)) < 0.3 * float(np.std(raw))


def test_a_ramping_current_is_followed_with_the_second_order_lag() -> None:
    # the second-order filter follows a ramp of its velocity offset (a current that grows)
    # with a position lag of ramp / w^2, and its offset (the current) lags by 2 / w
    p, psi, nu, _ = _turning_fish(3000, current=(0.0, 0.0))
    # a current that ramps at 1e-4 m/s^2 (from 0 to 3 mm/s over the run)
    t = np.arange(len(p)) * DT
    p_ramp = p + np.column_stack([0.5e-4 * t**2, np.zeros_like(t)])
    corner = 2.0
    flt = PoseFilter(corner)
    out = _filtered(flt, p_ramp, psi, nu)
    err = out[-1] - p_ramp[-1]
    assert err[0] == pytest.approx(-1e-4 / corner**2, rel=0.1)
    assert abs(err[1]) < 1e-5
    assert flt.b_hat[0] == pytest.approx(1e-4 * (t[-1] - 2.0 / corner), rel=0.01)  # 2 / w late


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_a_bad_corner_is_refused_by_name(bad: float) -> None:
    with pytest.raises(FishConfigError, match="pose_filter"):
        PoseFilter(bad)
    if not bad == 0.0:
        with pytest.raises(FishConfigError, match="pose_filter"):
            GuidanceGains(pose_filter=bad)


def test_dropped_and_repeated_samples_are_taken_at_their_own_times() -> None:
    # the link drops every fourth state (the filter gets the next one 0.02 s later) and
    # repeats one: integrated over the states' own intervals, the exact pose still passes
    p, psi, nu, _ = _turning_fish(6000)
    flt = PoseFilter(LINK_POSE_FILTER)
    out, last = [], None
    for k in range(len(p)):
        if k % 4 == 3:
            continue
        dt = DT if last is None else (k - last) * DT
        last = k
        out.append((k, flt.step(p[k], float(psi[k]), nu[k], dt)))
        if k == 4000:
            again = flt.step(p[k], float(psi[k]), nu[k], 0.0)  # the same state twice
            assert again == out[-1][1]
    settled = [(k, q) for k, q in out if k > int(10.0 / LINK_POSE_FILTER / DT)]
    err = max(float(np.max(np.abs(np.array(q) - p[k]))) for k, q in settled)
    assert err < 2e-5, err


def test_a_non_finite_sample_is_refused_and_does_not_poison_the_filter() -> None:
    p, psi, nu, _ = _turning_fish(200)
    flt = PoseFilter(LINK_POSE_FILTER)
    _filtered(flt, p[:100], psi[:100], nu[:100])
    before = (flt.p_hat, flt.b_hat)
    with pytest.raises(NonFiniteError, match="pose filter"):
        flt.step(np.array([math.nan, 0.0]), float(psi[100]), nu[100], DT)
    assert (flt.p_hat, flt.b_hat) == before
    out = flt.step(p[100], float(psi[100]), nu[100], DT)
    assert all(math.isfinite(v) for v in out)


class _WireLoop(ClosedLoop):
    """The core loop with the pose the serial bridge hands on (whole millimetres)."""

    def __init__(self, scenario: object) -> None:
        super().__init__(scenario)
        codec = self._pose_codec

        class _Quantised:
            def received(self, x: float, y: float, psi: float) -> tuple[float, float, float]:
                return codec.received(*_wire(x, y, psi))

        self._pose_codec = _Quantised()  # type: ignore[assignment]


def _freq_ripple(loop: ClosedLoop) -> float:
    """RMS of the frequency command minus its 0.2 s moving average, from t = 10 s [Hz]."""
    f = np.array([loop.step().fin[0] for _ in range(loop.n_steps)])[int(10.0 / DT) :]
    k = 20
    return float(np.std((f - np.convolve(f, np.ones(k) / k, mode="same"))[k:-k]))


@pytest.mark.slow
def test_the_fin_does_not_chatter_on_the_links_pose() -> None:
    sc = load_scenario("cloverleaf").with_overrides(duration=40.0)
    on = sc.with_overrides(gains={**sc.gains, "pose_filter": LINK_POSE_FILTER})
    exact = _freq_ripple(ClosedLoop(sc))
    wire = _freq_ripple(_WireLoop(sc))
    wire_filtered = _freq_ripple(_WireLoop(on))
    assert wire > 3.0 * exact, (wire, exact)  # the fault this filter is for
    assert wire_filtered < 1.5 * exact, (wire_filtered, exact)


def _current_after_a_drop(drop: bool) -> float:
    """Largest |v_f_hat| of the guidance block on a fish gliding at 0.08 m/s in still water."""
    params = load_fish_params(None)
    block = GuidanceBlock(
        params, GuidanceGains(), make_trajectory({"type": "sine"}), rate=1.0 / DT
    )
    worst = 0.0
    for k in range(400):
        if drop and k == 200:
            continue  # the link dropped this state
        t = k * DT
        step = block.step(
            t, np.array([0.08 * t, 0.0, 0.0]), np.array([0.08, 0.0, 0.0]), (2.0, 0.0)
        )
        if k > 200:
            worst = max(worst, float(np.hypot(*step.out.v_f_hat)))
    return worst


def test_a_dropped_state_is_not_a_current() -> None:
    # the current estimate differences the position: over the dropped state's real interval
    # (DROPPED_STATE), not the control period, or 1.6 mm / 0.01 s would read as 0.08 m/s
    assert _current_after_a_drop(drop=False) < 1e-9
    assert _current_after_a_drop(drop=True) < 1e-9
