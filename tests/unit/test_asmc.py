"""Unit tests of fish_controller.asmc (inverse sliding mode, Sec. 3.3, Eq 30) and
fish_controller.fin_inverse (closed-form inverse of the averaged fin, Sec. 3.4)."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_controller.asmc import InverseSlidingMode, InverseSlidingModeGains, sat
from fish_controller.fin_inverse import FinCommand, FinInverse
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import load_fish_params

pytestmark = pytest.mark.unit

P = load_fish_params()
MODEL = AgentModel(P)
INV = FinInverse(P)
DT = 0.01
F_SCALE = P.max_thrust  # N, largest mean thrust (0.089 N)
ZERO3 = np.zeros(3)


# ==========================================================================================
# fin inverse
# ==========================================================================================
def test_round_trip_reachable_requests() -> None:
    """(tau_x, tau_psi) from mean_fin_wrench(f, bias) -> solve() returns f, bias, residual 0."""
    rng = np.random.default_rng(42)
    for _ in range(200):
        f = rng.uniform(0.5, P.f_max)
        b = rng.uniform(-P.bias_max, P.bias_max)
        tau = mean_fin_wrench(P, f, b)
        res = INV.solve(tau[0], tau[2], None, DT)
        assert_allclose([res.command.freq, res.command.bias], [f, b], rtol=1e-12, atol=1e-12)
        assert res.command.amplitude == P.delta_a
        assert_allclose(res.tau_requested, tau, rtol=1e-12, atol=1e-15)
        assert_allclose(res.residual, 0.0, atol=1e-12 * F_SCALE)
        assert not res.saturated_bias and not res.saturated_freq


def test_round_trip_on_the_limits() -> None:
    for b in (P.bias_max, -P.bias_max):
        tau = mean_fin_wrench(P, P.f_max, b)
        res = INV.solve(tau[0], tau[2], None, DT)
        assert_allclose([res.command.freq, res.command.bias], [P.f_max, b], rtol=1e-12)
        assert_allclose(res.residual, 0.0, atol=1e-12 * F_SCALE)
        assert res.saturated_freq and res.saturated_bias


def test_virtual_wrench_ties_side_force_to_yaw() -> None:
    assert_allclose(INV.virtual_wrench(0.05, -0.002), [0.05, 0.002 / P.c_t, -0.002], rtol=1e-15)


@pytest.mark.parametrize("scale", [1e-6, 1.0, 10.0, 1e6, 1e300])
def test_unreachable_requests_saturate_within_limits(scale: float) -> None:
    rng = np.random.default_rng(7)
    for _ in range(100):
        tx, tp = rng.normal(0.0, 1.0, 2) * scale * np.array([F_SCALE, P.c_t * F_SCALE])
        res = INV.solve(float(tx), float(tp), None, DT)
        c = res.command
        assert math.isfinite(c.freq) and math.isfinite(c.bias)
        assert P.f_min <= c.freq <= P.f_max
        assert abs(c.bias) <= P.bias_max
        assert np.all(np.isfinite(res.residual))
        assert_allclose(res.tau_achieved, mean_fin_wrench(P, c.freq, c.bias), rtol=0)
        assert_allclose(res.residual, res.tau_requested - res.tau_achieved, rtol=0)


@pytest.mark.parametrize(
    ("tau_x", "tau_psi"),
    [
        (0.0, 0.0),
        (-0.0, -0.0),
        (-1.0, 0.0),
        (-1e300, 1e300),
        (1e300, -1e300),
        (5e-324, 0.0),
        (0.0, 1e-300),
    ],
)
def test_degenerate_requests_never_nan(tau_x: float, tau_psi: float) -> None:
    res = INV.solve(tau_x, tau_psi, None, DT)
    assert math.isfinite(res.command.freq) and math.isfinite(res.command.bias)
    assert 0.0 <= res.command.freq <= P.f_max and abs(res.command.bias) <= P.bias_max


def test_zero_and_backward_requests_stop_the_tail() -> None:
    assert INV.solve(0.0, 0.0, None, DT).command.freq == 0.0
    assert INV.solve(-0.05, 0.0, None, DT).command.freq == 0.0  # the tail cannot pull back


def test_huge_forward_request_saturates_frequency_keeps_bias() -> None:
    tau = mean_fin_wrench(P, 1.0, 0.3) * 1e4  # direction reachable, magnitude not
    res = INV.solve(tau[0], tau[2], None, DT)
    assert res.command.freq == P.f_max and res.saturated_freq
    assert_allclose(res.command.bias, 0.3, rtol=1e-12)


def test_out_of_sector_request_is_weighted_nearest_point() -> None:
    """Request beyond +-bias_max: bias = +-bias_max on the request's side and the force F
    minimises (tau_x - F cos b)^2 + w (Fy* - F sin b)^2 over the reachable forces."""
    rng = np.random.default_rng(3)
    forces = np.linspace(INV.f_min_force, INV.f_max_force, 20001)
    for _ in range(50):
        tx = rng.uniform(-0.05, 0.1)
        fy = rng.choice([-1, 1]) * rng.uniform(0.12, 0.3)
        if abs(math.atan2(fy, tx)) <= P.bias_max:
            continue
        res = INV.solve(tx, -fy * P.c_t, None, DT)
        b = res.command.bias
        assert b == math.copysign(P.bias_max, fy)
        cost = (tx - forces * math.cos(b)) ** 2 + INV.yaw_weight * (fy - forces * math.sin(b)) ** 2
        best = forces[np.argmin(cost)]
        f_got = INV.a0 * res.command.freq**2
        assert_allclose(f_got, best, atol=2 * (forces[1] - forces[0]))


def test_slew_limits_relative_to_previous() -> None:
    rng = np.random.default_rng(11)
    prev = FinCommand(freq=2.0, bias=0.1, amplitude=P.delta_a)
    hit_f = hit_b = False
    for _ in range(200):
        tx = rng.uniform(-0.2, 0.2)
        tp = rng.uniform(-0.02, 0.02)
        res = INV.solve(tx, tp, prev, DT)
        df = res.command.freq - prev.freq
        db = res.command.bias - prev.bias
        assert abs(df) <= P.f_slew * DT + 1e-12
        assert abs(db) <= P.bias_slew * DT + 1e-12
        hit_f |= math.isclose(abs(df), P.f_slew * DT, rel_tol=1e-9)
        hit_b |= math.isclose(abs(db), P.bias_slew * DT, rel_tol=1e-9)
    assert hit_f and hit_b  # the random requests did exercise both limits
    # within the slew the request is met exactly
    f, b = 2.05, 0.11
    tau = mean_fin_wrench(P, f, b)
    res = INV.solve(tau[0], tau[2], prev, DT)
    assert_allclose([res.command.freq, res.command.bias], [f, b], rtol=1e-12)


@pytest.mark.parametrize(
    "bad", [(math.nan, 0.0), (0.0, math.nan), (math.inf, 0.0), (0.0, -math.inf)]
)
def test_fin_inverse_non_finite_raises(bad: tuple[float, float]) -> None:
    with pytest.raises(NonFiniteError, match="not finite"):
        INV.solve(bad[0], bad[1], None, DT)


# ==========================================================================================
# sat()
# ==========================================================================================
def test_sat_properties() -> None:
    xs = np.linspace(-5.0, 5.0, 2001)
    ys = np.array([sat(float(x)) for x in xs])
    inside = np.abs(xs) <= 1.0
    assert_allclose(ys[inside], xs[inside], rtol=0, atol=0)  # identity in the layer
    assert_allclose(ys[~inside], np.sign(xs[~inside]), rtol=0, atol=0)  # sgn outside
    assert np.all(np.diff(ys) >= 0.0)  # monotone
    assert_allclose(ys, -ys[::-1], atol=0)  # odd
    assert sat(math.inf) == 1.0 and sat(-math.inf) == -1.0
    assert sat(1e300) == 1.0


# ==========================================================================================
# sliding mode controller on the averaged agent model
# ==========================================================================================
def _controller(gains: InverseSlidingModeGains | None = None) -> InverseSlidingMode:
    return InverseSlidingMode(MODEL, gains or InverseSlidingModeGains(), FinInverse(P))


#: sliding surfaces (n, 2), the controller outputs and the final velocity nu of _closed_loop
ClosedLoopRun = tuple[np.ndarray, list[Any], np.ndarray]


def _closed_loop(
    u_r: float,
    r_r: float,
    seconds: float,
    d: np.ndarray = ZERO3,
    d_hat: np.ndarray = ZERO3,
    gains: InverseSlidingModeGains | None = None,
    nu0: tuple[float, float, float] = (0.05, 0.01, 0.01),
) -> ClosedLoopRun:
    """Controller at 100 Hz on v' = M^-1 (F(f, bias) + d - B(v) v), RK4 at 1 kHz, no ripple."""
    ctl = _controller(gains)
    st = ctl.initial_state()
    nu = np.array(nu0, dtype=float)
    h = DT / 10
    surfaces, outs = [], []
    for _ in range(int(round(seconds / DT))):
        st, out = ctl.step(st, nu, u_r, r_r, d_hat, DT)
        surfaces.append(out.sliding_surface)
        outs.append(out)
        tau = mean_fin_wrench(P, out.fin.command.freq, out.fin.command.bias)

        def f(n: np.ndarray, tau: np.ndarray = tau) -> np.ndarray:
            return MODEL.acceleration(n, tau, d)

        for _ in range(10):
            k1 = f(nu)
            k2 = f(nu + 0.5 * h * k1)
            k3 = f(nu + 0.5 * h * k2)
            k4 = f(nu + h * k3)
            nu = nu + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return np.array(surfaces), outs, nu


@pytest.fixture(scope="module")
def turn_run() -> ClosedLoopRun:
    return _closed_loop(0.08, -0.05, 20.0)


def test_surfaces_converge_into_boundary_layer(turn_run: ClosedLoopRun) -> None:
    g = InverseSlidingModeGains()
    s, outs, nu = turn_run
    assert abs(s[0, 0]) > g.phi_u or abs(s[0, 1]) > g.phi_r  # started outside the layer
    late = s[int(10.0 / DT) :]
    assert np.all(np.abs(late[:, 0]) < g.phi_u)
    assert np.all(np.abs(late[:, 1]) < g.phi_r)
    assert_allclose(nu[[0, 2]], [0.08, -0.05], atol=1e-6)
    for out in outs:
        assert np.all(np.isfinite(out.tau)) and np.all(np.isfinite(out.sliding_surface))
        assert 0.0 <= out.fin.command.freq <= P.f_max
        assert abs(out.fin.command.bias) <= P.bias_max


def test_reaching_law_rate_inside_the_layer(turn_run: ClosedLoopRun) -> None:
    """Inside the layer s' = -(h + c2/phi) s: 0.9 1/s (surge, to 1 %), 5 1/s (yaw, to 10 %:
    the fast yaw damping, dB/dr / m33 = 3.6 1/s, acts within each 10 ms hold of tau and the
    sway is still settling, measured 5.4 1/s)."""
    g = InverseSlidingModeGains()
    s, _, _ = turn_run
    k0, k1 = int(6.0 / DT), int(10.0 / DT)
    rate_u = math.log(abs(s[k0, 0] / s[k1, 0])) / 4.0
    assert_allclose(rate_u, g.h_u + g.c2_u / g.phi_u, rtol=0.01)
    k0, k1 = int(1.0 / DT), int(2.0 / DT)
    rate_r = math.log(abs(s[k0, 1] / s[k1, 1])) / 1.0
    assert_allclose(rate_r, g.h_r + g.c2_r / g.phi_r, rtol=0.1)


def test_observer_error_leaves_predicted_offset() -> None:
    """Unestimated d: s settles at e_d / (m (h + c2/phi)) (inside the layer); with d_hat = d
    the offset vanishes."""
    g = InverseSlidingModeGains()
    d = np.array([0.005, 0.0, -2e-4])
    s, _, _ = _closed_loop(0.08, 0.0, 15.0, d=d)
    assert_allclose(s[-1, 0], d[0] / (P.m11 * (g.h_u + g.c2_u / g.phi_u)), rtol=0.02)
    assert_allclose(s[-1, 1], d[2] / (P.m33 * (g.h_r + g.c2_r / g.phi_r)), rtol=0.02)
    s, _, _ = _closed_loop(0.08, 0.0, 15.0, d=d, d_hat=d)
    assert_allclose(s[-1], 0.0, atol=1e-5)


def test_saturated_fin_stays_finite() -> None:
    """u_r above cruise: the fin saturates at f_max, the outputs stay finite and bounded."""
    s, outs, nu = _closed_loop(0.3, 0.0, 5.0)
    assert outs[-1].fin.command.freq == P.f_max and outs[-1].fin.saturated_freq
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(nu))
    assert nu[0] < P.cruise_speed * 1.01


def test_control_law_at_one_step() -> None:
    """tau_u = m11 (u_r' - h_u s_u - c2_u sat(s_u/phi_u)) + [B(v)v]_u - d_hat_u, same in yaw
    (Eq 30 restricted to u, r, first step: u_r' = r_r' = 0)."""
    g = InverseSlidingModeGains()
    ctl = _controller()
    nu = np.array([0.06, 0.01, 0.02])
    d_hat = np.array([0.002, 0.0, -1e-4])
    _, out = ctl.step(ctl.initial_state(), nu, 0.065, 0.0, d_hat, DT)
    s_u, s_r = 0.06 - 0.065, 0.02
    bv = MODEL.b_times_v(nu)
    tau_u = P.m11 * (-g.h_u * s_u - g.c2_u * sat(s_u / g.phi_u)) + bv[0] - d_hat[0]
    tau_r = P.m33 * (-g.h_r * s_r - g.c2_r * sat(s_r / g.phi_r)) + bv[2] - d_hat[2]
    assert_allclose(out.sliding_surface, [s_u, s_r], rtol=1e-14)
    assert_allclose(out.tau, [tau_u, -tau_r / P.c_t, tau_r], rtol=1e-13)


def test_reference_derivative_filter_tracks_a_ramp() -> None:
    """x_r' by a dirty derivative (tau_d = 0.3 s): a ramp's slope is recovered after 10 tau_d."""
    ctl = _controller()
    st = ctl.initial_state()
    for k in range(400):
        t = k * DT
        st, _ = ctl.step(
            st, np.array([0.05, 0.0, 0.0]), 0.05 + 0.002 * t, 0.01 * t, np.zeros(3), DT
        )
    assert_allclose([st.u_r_dot, st.r_r_dot], [0.002, 0.01], rtol=1e-4)


def test_controller_rejects_non_finite_input() -> None:
    ctl = _controller()
    st = ctl.initial_state()
    with pytest.raises(NonFiniteError):
        ctl.step(st, np.array([np.nan, 0.0, 0.0]), 0.05, 0.0, np.zeros(3), DT)
    with pytest.raises(NonFiniteError):
        ctl.step(st, np.zeros(3), math.inf, 0.0, np.zeros(3), DT)
    with pytest.raises(NonFiniteError):
        ctl.step(st, np.zeros(3), 0.05, 0.0, np.array([0.0, 0.0, np.nan]), DT)


@pytest.mark.parametrize(
    "kw", [{"h_u": -1.0}, {"c2_r": -0.1}, {"phi_u": 0.0}, {"phi_r": -1.0}, {"tau_d": math.nan}]
)
def test_sliding_mode_gains_validated(kw: dict[str, float]) -> None:
    with pytest.raises(FishConfigError, match=next(iter(kw))):
        InverseSlidingModeGains(**kw)
