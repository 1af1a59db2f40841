"""Unit tests of fish_controller.guidance (Eq 16-22 in LOS form, Eq 17, r_d, current estimate)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_controller.guidance import (
    Guidance,
    GuidanceGains,
    GuidanceState,
    steady_turn_sway,
    wave_filter_step,
)
from fish_controller.trajectories import RefSample, make_trajectory
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.params import load_fish_params

pytestmark = pytest.mark.unit

P = load_fish_params()
DT = 0.01
U_D = 0.08  # m/s, the default reference path speed


def _straight(
    t: float, heading: float = 0.0, speed: float = U_D, origin: tuple[float, float] = (0.0, 0.0)
) -> RefSample:
    """Straight line through origin along heading at constant speed."""
    e = np.array([math.cos(heading), math.sin(heading)])
    return RefSample(
        t=t,
        p=np.asarray(origin, float) + speed * t * e,
        dp=speed * e,
        ddp=np.zeros(2),
        dddp=np.zeros(2),
    )


# --- on the reference -----------------------------------------------------------------------
@pytest.mark.parametrize("heading", [0.0, 1.0, -2.5, math.pi])
def test_on_straight_reference_all_errors_vanish(heading: float) -> None:
    g = Guidance(GuidanceGains(), P)
    ref = _straight(3.0, heading, origin=(1.0, -2.0))
    eta = np.array([ref.p[0], ref.p[1], heading])
    _, out = g.step(g.initial_state(), eta, np.array([U_D, 0.0, 0.0]), ref, DT)
    assert_allclose([out.x_e, out.y_e, out.psi_e], 0.0, atol=1e-15)
    assert_allclose(out.u_d, U_D, rtol=1e-15)
    assert_allclose(out.u_r, U_D, rtol=1e-15)
    assert out.r_d == 0.0
    assert_allclose(out.r_r, 0.0, atol=1e-15)
    assert_allclose(math.remainder(out.psi_d - heading, 2 * math.pi), 0.0, atol=1e-15)
    assert_allclose(out.z1, 0.0, atol=1e-15)


@pytest.mark.parametrize("t", [0.0, 7.3, 19.6, 31.0, 55.5])
def test_r_d_psi_d_u_d_follow_the_trajectory_without_current(t: float) -> None:
    """v_f_hat = 0: psi_d = atan2(y', x') (Eq 17), u_d = |p'|, r_d = trajectory.yaw_rate(t)."""
    traj = make_trajectory({"type": "sine"})
    ref = traj.sample(t)
    g = Guidance(GuidanceGains(), P)
    st = g.initial_state()
    assert_allclose(st.v_f_hat, 0.0, atol=0)
    eta = np.array([ref.p[0] + 0.02, ref.p[1] - 0.01, traj.heading(t) + 0.1])
    _, out = g.step(st, eta, np.array([0.08, 0.0, 0.0]), ref, DT)
    assert_allclose(out.r_d, traj.yaw_rate(t), rtol=1e-12, atol=1e-15)
    assert_allclose(out.psi_d, traj.heading(t), rtol=1e-12, atol=1e-15)
    assert_allclose(out.u_d, traj.speed(t), rtol=1e-12)


def test_current_estimate_is_taken_out_of_the_reference() -> None:
    """w = p_d' - v_f_hat: a following current lowers u_d, a cross current turns psi_d."""
    g = Guidance(GuidanceGains(), P)
    ref = _straight(0.0)
    st = GuidanceState(v_f_hat=np.array([0.0, 0.03]))
    _, out = g.step(st, np.array([0.0, 0.0, 0.0]), np.zeros(3), ref, DT)
    assert_allclose(out.psi_d, math.atan2(-0.03, U_D), rtol=1e-14)
    assert_allclose(out.u_d, math.hypot(U_D, 0.03), rtol=1e-14)
    st = GuidanceState(v_f_hat=np.array([0.05, 0.0]))
    _, out = g.step(st, np.array([0.0, 0.0, 0.0]), np.zeros(3), ref, DT)
    assert_allclose(out.u_d, U_D - 0.05, rtol=1e-14)


# --- Eq 16, 18, 22 ----------------------------------------------------------------------------
def test_eq16_rotation_eq18_and_eq22_los_form() -> None:
    # r_r unclipped here (the clip is tested below); the literal Eq 22 without the issue-9
    # surge floor (tested in test_reference_limits)
    gains = GuidanceGains(r_max=10.0, u_min_fraction=0.0)
    g = Guidance(gains, P)
    psi = 0.6
    ref = RefSample(
        t=0.0, p=np.array([0.7, 2.4]), dp=np.array([U_D, 0.0]), ddp=np.zeros(2), dddp=np.zeros(2)
    )
    eta = np.array([1.0, 2.0, psi])
    _, out = g.step(g.initial_state(), eta, np.array([0.06, 0.0, 0.0]), ref, DT)
    ex, ey = 0.3, -0.4
    x_e = math.cos(psi) * ex + math.sin(psi) * ey  # Eq 16
    y_e = -math.sin(psi) * ex + math.cos(psi) * ey
    assert_allclose([out.x_e, out.y_e], [x_e, y_e], rtol=1e-14)
    assert_allclose([out.x_e, out.y_e], [0.021744, -0.499527], atol=1e-6)  # by hand
    assert_allclose(out.psi_e, psi, rtol=1e-14)  # Eq 18, psi_d = 0
    u_r = U_D * math.cos(psi) - gains.k_x * x_e  # Eq 22
    assert_allclose(out.u_r, u_r, rtol=1e-13)
    # LOS form: r_r = r_d - k_psi sin(psi_e + atan(y_e / lookahead)), clipped to +-r_max
    r_r = -gains.k_psi * math.sin(psi + math.atan(y_e / gains.lookahead))
    assert abs(r_r) < gains.r_max  # this point is not clipped
    assert_allclose(out.r_r, r_r, rtol=1e-13)
    assert_allclose(out.z1, [ex, ey], rtol=1e-14)  # Eq 24
    # default r_max = 0.09 rad/s clips the same demand
    _, out = Guidance(GuidanceGains(), P).step(
        GuidanceState(v_f_hat=np.zeros(2)), eta, np.array([0.06, 0.0, 0.0]), ref, DT
    )
    assert out.r_r == math.copysign(0.09, r_r)


def test_eq22_k_y_form_without_lookahead() -> None:
    gains = GuidanceGains(lookahead=0.0, r_max=10.0)
    g = Guidance(gains, P)
    ref = _straight(0.0)
    eta = np.array([0.0, 0.01, -0.05])  # 1 cm to the left, heading slightly right
    _, out = g.step(g.initial_state(), eta, np.zeros(3), ref, DT)
    x_e = math.sin(-0.05) * 0.01
    y_e = math.cos(-0.05) * 0.01
    assert_allclose([out.x_e, out.y_e], [x_e, y_e], rtol=1e-14)
    expected = -gains.k_psi * math.sin(-0.05 + math.atan(gains.k_y * U_D * y_e / gains.k_psi))
    assert_allclose(out.r_r, expected, rtol=1e-13)
    # first order: r_r ~ r_d - k_y u_d y_e - k_psi sin(psi_e) for small errors
    lin = -gains.k_y * U_D * y_e - gains.k_psi * math.sin(-0.05)
    assert_allclose(out.r_r, lin, rtol=0.05)


def test_heading_error_is_wrapped() -> None:
    g = Guidance(GuidanceGains(), P)
    ref = _straight(0.0, heading=-3.0)
    eta = np.array([0.0, 0.0, 3.0])
    _, out = g.step(g.initial_state(), eta, np.zeros(3), ref, DT)
    assert_allclose(out.psi_e, 6.0 - 2 * math.pi, rtol=1e-12)


def test_reference_limits() -> None:
    gains = GuidanceGains()
    g = Guidance(gains, P)
    ref = _straight(0.0)
    # far behind and to the right: u_r clipped to u_max, r_r (turn left, towards the path)
    # clipped to +r_max
    _, out = g.step(g.initial_state(), np.array([-5.0, -5.0, 0.0]), np.zeros(3), ref, DT)
    assert out.u_r == gains.u_max
    assert out.r_r == gains.r_max
    # far ahead: u_r floored at u_min_fraction u_d (issue 9: it keeps steerage, no windup)
    _, out = g.step(g.initial_state(), np.array([5.0, 0.0, 0.0]), np.zeros(3), ref, DT)
    assert out.u_r == pytest.approx(gains.u_min_fraction * U_D)
    # the paper's law (floor 0): never negative (the fish cannot swim backwards)
    g0 = Guidance(GuidanceGains(u_min_fraction=0.0), P)
    _, out = g0.step(g0.initial_state(), np.array([5.0, 0.0, 0.0]), np.zeros(3), ref, DT)
    assert out.u_r == 0.0


def test_steady_turn_sway_balances_agent_model() -> None:
    """Sway of a steady turn: with Fy from the yaw balance, the sway equation closes too."""
    u, r = 0.09, -0.09
    v = steady_turn_sway(P, u, r)
    fy = ((P.m11 - P.m22) * u * v - (P.n_r + P.n_rr * abs(r)) * r) / P.c_t
    sway = -P.m11 * u * r - (P.y_v + P.y_vv * abs(v)) * v + fy
    assert_allclose(sway, 0.0, atol=1e-12)
    assert v > 0.0  # a right turn (r < 0) crabs left
    assert_allclose(steady_turn_sway(P, u, -r), -v, rtol=1e-14)
    assert steady_turn_sway(P, u, 0.0) == 0.0


# --- current estimate (kinematic law) --------------------------------------------------------
def _current_run(
    gains: GuidanceGains,
    current: np.ndarray,
    seconds: float,
    psi: float = 0.4,
    nu: tuple[float, float, float] = (0.07, 0.01, 0.0),
) -> np.ndarray:
    """Constant heading: ground velocity = J(psi) nu + current, poses built exactly."""
    g = Guidance(gains, P)
    st = g.initial_state()
    nu = np.asarray(nu, float)
    c, s = math.cos(psi), math.sin(psi)
    water = np.array([c * nu[0] - s * nu[1], s * nu[0] + c * nu[1]])
    p0 = np.array([0.2, -0.1])
    history = []
    for k in range(int(round(seconds / DT)) + 1):
        t = k * DT
        p = p0 + (water + current) * t
        st, out = g.step(st, np.array([p[0], p[1], psi]), nu, _straight(t, psi), DT)
        history.append(out.v_f_hat.copy())
    return np.array(history)


def test_current_estimate_converges_exponentially() -> None:
    """v_f_hat' = gamma (ground - J(psi) nu - v_f_hat): v_f_hat_k = v_f (1 - (1 - gamma dt)^k)
    (k updates; the first call only stores the pose), ~ v_f (1 - e^{-gamma t})."""
    gains = GuidanceGains(current_cutoff=0.0)  # the 1/gamma stage alone (no wave filter)
    current = np.array([0.03, -0.04])
    hist = _current_run(gains, current, 6.0)
    assert_allclose(hist[0], 0.0, atol=0)
    gamma = gains.gamma
    for t in (1.0, 3.0, 6.0):
        k = int(round(t / DT))
        exact = current * (1.0 - (1.0 - gamma * DT) ** k)
        assert_allclose(hist[k], exact, rtol=1e-9, atol=1e-13)
        assert_allclose(
            hist[k],
            current * (1.0 - math.exp(-gamma * t)),
            atol=5e-3 * np.linalg.norm(current),
            err_msg=f"t={t}",
        )
    # Fig. 7: the estimate reaches the current within ~3 s (here 1 - e^{-0.85*6} = 99.4 % at 6)
    assert np.linalg.norm(hist[-1] - current) < 0.01 * np.linalg.norm(current)


def test_current_estimate_on_a_turning_fish_uses_raw_velocity() -> None:
    """Turning fish (u = 0.08 m/s, r = 0.1 rad/s) on an exact circle plus a current. The
    water velocity J(psi) nu_raw is taken by the trapezoid rule over each interval, so the
    estimate converges to the current to O((r dt)^2 u) ~ 1e-8 m/s (an end-point rule would be
    off by u r dt / 2 = 4e-5). The averaged nu passed beside it (here deliberately wrong) does
    not enter the estimate."""
    gains = GuidanceGains(gamma=2.0, current_cutoff=0.0)
    g = Guidance(gains, P)
    st = g.initial_state()
    u, r, psi0 = 0.08, 0.1, 0.3
    current = np.array([-0.02, 0.03])
    p0 = np.array([0.5, 0.5])
    for k in range(int(round(8.0 / DT)) + 1):
        t = k * DT
        psi = psi0 + r * t
        p = (
            p0
            + (u / r) * np.array([math.sin(psi) - math.sin(psi0), math.cos(psi0) - math.cos(psi)])
            + current * t
        )
        st, out = g.step(
            st,
            np.array([p[0], p[1], psi]),
            np.array([0.05, 0.02, 0.0]),
            _straight(t, psi),
            DT,
            nu_raw=np.array([u, 0.0, r]),
        )
    assert_allclose(out.v_f_hat, current, rtol=0, atol=1e-6)


def test_current_estimate_rate_follows_gamma() -> None:
    current = np.array([0.0, 0.05])
    slow = _current_run(GuidanceGains(gamma=0.5, current_cutoff=0.0), current, 1.0)[-1]
    fast = _current_run(GuidanceGains(gamma=2.0, current_cutoff=0.0), current, 1.0)[-1]
    assert_allclose(np.linalg.norm(slow - current) / 0.05, math.exp(-0.5), atol=5e-3)
    assert_allclose(np.linalg.norm(fast - current) / 0.05, math.exp(-2.0), atol=5e-3)


def test_wave_filter_passes_a_current_and_stops_a_swell() -> None:
    """The wave filter (issue 10) is the second-order Butterworth
    |H(jw)| = 1 / sqrt(1 + (w / wc)^4): a sinusoid through wave_filter_step ends at that
    amplitude (0.146 of a 10 s swell at wc = 0.2 rad/s), a constant at gain 1."""
    wc, dt = 0.2, 0.01
    for omega in (0.05, 0.628, 2.0):
        y, yd = np.zeros(2), np.zeros(2)
        t = np.arange(0.0, 400.0, dt)
        out = np.empty(len(t))
        for k, tk in enumerate(t):
            y, yd = wave_filter_step(y, yd, np.array([math.sin(omega * tk), 0.0]), dt, wc)
            out[k] = y[0]
        w = t >= 200.0  # after the transient: least-squares amplitude of the sinusoid
        basis = np.column_stack((np.sin(omega * t[w]), np.cos(omega * t[w])))
        coef = np.linalg.lstsq(basis, out[w], rcond=None)[0]
        amp = float(np.hypot(*coef))
        assert amp == pytest.approx(1.0 / math.sqrt(1.0 + (omega / wc) ** 4), rel=0.01), omega
    # through the guidance: a constant current is still found (gain 1 at w = 0)
    current = np.array([0.0, -0.02])
    hist = _current_run(GuidanceGains(current_cutoff=wc), current, 60.0)
    assert_allclose(hist[-1], current, atol=1e-4)
    assert np.linalg.norm(hist[int(round(3.0 / DT))] - current) > 0.5 * 0.02  # slower than 1/gamma


def test_no_adaptation_when_disabled() -> None:
    current = np.array([0.03, 0.0])
    assert_allclose(_current_run(GuidanceGains(adapt_current=False), current, 1.0), 0.0, atol=0)


def test_projection_bounds_the_current_estimate() -> None:
    gains = GuidanceGains(v_f_max=0.1, gamma=2.0, current_cutoff=0.0)
    current = np.array([0.3, -0.2])  # beyond Assumption 1's bound
    hist = _current_run(gains, current, 8.0)
    norms = np.linalg.norm(hist, axis=1)
    assert np.all(norms <= gains.v_f_max * (1 + 1e-12))
    # it ends on the bound, pointing at the current
    assert_allclose(norms[-1], gains.v_f_max, rtol=1e-9)
    assert_allclose(hist[-1] / norms[-1], current / np.linalg.norm(current), atol=1e-6)


# --- errors ---------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "bad",
    [
        (np.array([np.nan, 0.0, 0.0]), np.zeros(3)),
        (np.array([0.0, 0.0, np.inf]), np.zeros(3)),
        (np.zeros(3), np.array([0.0, np.nan, 0.0])),
    ],
)
def test_non_finite_input_raises(bad: tuple[np.ndarray, np.ndarray]) -> None:
    g = Guidance(GuidanceGains(), P)
    with pytest.raises(NonFiniteError, match="not finite"):
        g.step(g.initial_state(), bad[0], bad[1], _straight(0.0), DT)


@pytest.mark.parametrize(
    "name", ["k_x", "k_psi", "k_y", "lookahead", "c1", "gamma", "v_f_max", "u_max", "r_max"]
)
def test_negative_gain_is_config_error(name: str) -> None:
    with pytest.raises(FishConfigError, match=name):
        GuidanceGains(**{name: -0.1})


def test_bad_gain_values() -> None:
    with pytest.raises(FishConfigError, match="k_x"):
        GuidanceGains(k_x=float("nan"))
    with pytest.raises(FishConfigError, match="current_law"):
        GuidanceGains(current_law="magic")


def test_reference_standing_still_in_the_water_is_config_error() -> None:
    g = Guidance(GuidanceGains(), P)
    st = GuidanceState(v_f_hat=np.array([U_D, 0.0]))  # current estimate == path velocity
    with pytest.raises(FishConfigError, match="reference speed"):
        g.step(st, np.zeros(3), np.zeros(3), _straight(0.0), DT)
