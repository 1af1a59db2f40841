"""Unit tests of fish_observer.ndo (NDO, Eq 4-14) and fish_observer.block (ObserverBlock)."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import fsolve

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_observer.block import ObserverBlock
from fish_observer.ndo import DisturbanceObserver
from fish_plant.agent_model import AgentModel
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import load_fish_params

pytestmark = pytest.mark.unit

P = load_fish_params()
MODEL = AgentModel(P)
DT_OBS = 0.01  # s, observer period
H_SIM = 0.001  # s, 1 kHz RK4 of the agent model
D_TRUE = np.array([0.03, -0.02, 0.002])  # N, N, N m: constant lumped disturbance
TAU = mean_fin_wrench(P, 2.5, 0.3)  # a fixed fin wrench


def _rk4(nu: np.ndarray, tau: np.ndarray, d: np.ndarray, h: float) -> np.ndarray:
    f = MODEL.acceleration
    k1 = f(nu, tau, d)
    k2 = f(nu + 0.5 * h * k1, tau, d)
    k3 = f(nu + 0.5 * h * k2, tau, d)
    k4 = f(nu + h * k3, tau, d)
    return nu + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)


#: times, d_hat and nu of one observer run (see _observe)
ObserverRun = tuple[np.ndarray, np.ndarray, np.ndarray]


def _observe(
    gain: float,
    seconds: float,
    d: np.ndarray = D_TRUE,
    nu0: tuple[float, float, float] = (0.05, 0.01, 0.01),
) -> ObserverRun:
    """Times, d_hat and nu of the NDO fed every 10 ms from the agent model at 1 kHz."""
    ndo = DisturbanceObserver(MODEL, gain)
    st = ndo.initial_state()
    nu = np.array(nu0, dtype=float)
    sub = int(round(DT_OBS / H_SIM))
    ts, dh, nus = [], [], []
    for k in range(int(round(seconds / DT_OBS)) + 1):
        st, d_hat = ndo.step(st, nu, TAU, DT_OBS)
        ts.append(k * DT_OBS)
        dh.append(d_hat)
        nus.append(nu.copy())
        for _ in range(sub):
            nu = _rk4(nu, TAU, d, H_SIM)
    return np.array(ts), np.array(dh), np.array(nus)


@pytest.fixture(scope="module")
def paper_gain_run() -> ObserverRun:
    return _observe(0.78, 4.0)


def test_agent_model_eq3() -> None:
    """M v' + B(v) v = tau + d with M = diag(m11, m22, m33)."""
    nu = np.array([0.1, -0.02, 0.05])
    acc = MODEL.acceleration(nu, TAU, D_TRUE)
    assert_allclose(MODEL.M @ acc + MODEL.b_times_v(nu), TAU + D_TRUE, rtol=1e-13)
    assert_allclose(MODEL.M, np.diag([P.m11, P.m22, P.m33]), rtol=0)
    assert_allclose(MODEL.M @ MODEL.M_inv, np.eye(3), atol=1e-15)
    # B(v) v by hand at that point
    u, v, r = nu
    expected = [
        -P.m22 * v * r + (P.x_u + P.x_uu * abs(u)) * u,
        P.m11 * u * r + (P.y_v + P.y_vv * abs(v)) * v + P.y_r * r,
        -(P.m11 - P.m22) * u * v + P.n_v * v + (P.n_r + P.n_rr * abs(r)) * r,
    ]
    assert_allclose(MODEL.b_times_v(nu), expected, rtol=1e-14)
    assert_allclose(MODEL.fin_wrench(2.5, 0.3), TAU, rtol=0)


def test_first_call_gives_zero(paper_gain_run: ObserverRun) -> None:
    _, dh, _ = paper_gain_run
    assert_allclose(dh[0], 0.0, atol=0)


def test_error_decays_as_exp_minus_kt(paper_gain_run: ObserverRun) -> None:
    """Eq 14: |d - d_hat|(t) / |d| = e^{-K t} (d_hat(0) = 0), K = 0.78 (paper).

    Checked at t = 1, 2, 4 s to 1 % absolute. The fish accelerates meanwhile; the discrete
    observer then carries a bias of about K dt / 2 |M v'| (0.3 % of |d| here, see
    test_discretisation_bias_is_half_step)."""
    ts, dh, nus = paper_gain_run
    # the velocity really changes (the observer is not fed a constant)
    assert np.ptp(nus[:, 0]) > 0.02
    K = 0.78
    for t in (1.0, 2.0, 4.0):
        k = int(round(t / DT_OBS))
        assert_allclose(ts[k], t, rtol=1e-12)
        ratio = np.linalg.norm(D_TRUE - dh[k]) / np.linalg.norm(D_TRUE)
        assert_allclose(ratio, math.exp(-K * t), atol=1e-2, err_msg=f"t={t} s")
        # component-wise, every axis decays alike (d_tilde' = -K d_tilde, Eq 13)
        assert_allclose(
            D_TRUE - dh[k],
            D_TRUE * math.exp(-K * t),
            atol=1e-2 * np.linalg.norm(D_TRUE),
            err_msg=f"t={t} s",
        )


def _equilibrium(d: np.ndarray) -> np.ndarray:
    """nu* with B(nu*) nu* = tau + d: the fish has settled, v' = 0."""
    sol = fsolve(
        lambda n: MODEL.b_times_v(n) - TAU - d,
        np.array([0.1, 0.0, 0.0]),
        xtol=1e-14,
        full_output=True,
    )
    assert sol[2] == 1, sol[3]
    return sol[0]


@pytest.mark.parametrize("gain", [0.78, 3.0])
def test_error_is_exactly_exponential_at_equilibrium(gain: float) -> None:
    """With v' = 0 the ZOH discretisation of Eq 10 is exact: error = e^{-K t} d to 1e-9 |d|."""
    nu_star = _equilibrium(D_TRUE)
    assert_allclose(MODEL.acceleration(nu_star, TAU, D_TRUE), 0.0, atol=1e-12)
    ndo = DisturbanceObserver(MODEL, gain)
    st = ndo.initial_state()
    for k in range(401):
        st, d_hat = ndo.step(st, nu_star, TAU, DT_OBS)
        if k in (0, 100, 200, 400):
            assert_allclose(
                D_TRUE - d_hat,
                D_TRUE * math.exp(-gain * k * DT_OBS),
                rtol=0,
                atol=1e-9 * np.linalg.norm(D_TRUE),
                err_msg=f"k={k}",
            )


def test_larger_gain_converges_faster() -> None:
    errors = []
    for gain in (0.5, 0.78, 2.0, 5.0):
        _, dh, _ = _observe(gain, 1.0)
        errors.append(np.linalg.norm(D_TRUE - dh[-1]) / np.linalg.norm(D_TRUE))
    assert all(a > 1.2 * b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.05


def test_discretisation_bias_is_half_step() -> None:
    """B(v)v and K M v are held at the start of each interval, so while the fish accelerates
    d_hat - d settles at (K dt / 2) M v' (first order in dt). K = 3, t = 4 s (e^{-12} ~ 0):
    the predicted bias holds to 15 %."""
    gain = 3.0
    _, dh, nus = _observe(gain, 4.0)
    m_vdot = MODEL.M @ MODEL.acceleration(nus[-1], TAU, D_TRUE)
    predicted = 0.5 * gain * DT_OBS * m_vdot
    assert np.linalg.norm(predicted) > 1e-2 * np.linalg.norm(D_TRUE)  # not a vacuous check
    assert_allclose(dh[-1] - D_TRUE, predicted, rtol=0.15, atol=0.05 * np.abs(predicted).max())


def test_zero_disturbance_gives_small_estimate() -> None:
    """d = 0: d_hat stays within the half-step bias, K dt / 2 max|M v'| (here < 3e-4 N)."""
    _, dh, nus = _observe(0.78, 1.0, d=np.zeros(3))
    m_vdot = np.array([MODEL.M @ MODEL.acceleration(n, TAU, np.zeros(3)) for n in nus])
    bound = 0.5 * 0.78 * DT_OBS * np.abs(m_vdot).max(axis=0)
    assert np.all(np.abs(dh) <= 1.05 * bound + 1e-12)
    assert np.abs(dh).max() < 3e-4


def test_discrete_step_matches_hand_formula() -> None:
    """Eq 10 by ZOH: z+ = e^{-K dt} z + (1 - e^{-K dt}) (B(v0) v0 - tau - K M v0);
    Eq 9: d_hat = z + K M v."""
    K = 1.3
    ndo = DisturbanceObserver(MODEL, K)
    nu0 = np.array([0.08, 0.01, -0.02])
    nu1 = np.array([0.082, 0.009, -0.018])
    st, _ = ndo.step(ndo.initial_state(), nu0, TAU, 0.02)
    assert_allclose(st.z, -K * MODEL.M @ nu0, rtol=1e-15)
    st1, d1 = ndo.step(st, nu1, TAU, 0.02)
    a = math.exp(-K * 0.02)
    z = a * st.z + (1 - a) * (MODEL.b_times_v(nu0) - TAU - K * MODEL.M @ nu0)
    assert_allclose(st1.z, z, rtol=1e-14)
    assert_allclose(d1, z + K * MODEL.M @ nu1, rtol=1e-12)
    assert_allclose(st1.last_nu, nu1, rtol=0)


@pytest.mark.parametrize("gain", [0.0, -0.78, float("nan"), float("inf")])
def test_bad_gain_rejected(gain: float) -> None:
    with pytest.raises(FishConfigError, match="K="):
        DisturbanceObserver(MODEL, gain)


def test_non_finite_input_rejected() -> None:
    ndo = DisturbanceObserver(MODEL, 0.78)
    st = ndo.initial_state()
    with pytest.raises(NonFiniteError):
        ndo.step(st, np.array([np.nan, 0.0, 0.0]), TAU, 0.01)
    with pytest.raises(NonFiniteError):
        ndo.step(st, np.zeros(3), np.array([0.0, np.inf, 0.0]), 0.01)


# --- observer block -------------------------------------------------------------------------
def _block_run(active: Callable[[float], bool], seconds: float) -> list[tuple[float, np.ndarray]]:
    """ObserverBlock at 100 Hz on the agent model with constant disturbance and fin command."""
    fin = (2.5, 0.3)
    tau = mean_fin_wrench(P, *fin)
    block = ObserverBlock(P, 0.78, 100.0, active=active)
    nu = np.array([0.1, 0.0, 0.0])
    out = []
    for k in range(int(round(seconds / DT_OBS))):
        t = k * DT_OBS
        out.append((t, block.step(t, nu, fin)))
        for _ in range(10):
            nu = _rk4(nu, tau, D_TRUE, H_SIM)
    return out


def test_block_zero_while_inactive_and_restarts_at_zero() -> None:
    def active(t: float) -> bool:
        return 1.0 <= t < 3.0 or t >= 4.0

    out = _block_run(active, 6.0)
    for t, d_hat in out:
        if not active(t):
            assert_allclose(d_hat, 0.0, atol=0, err_msg=f"t={t}")
    by_t = {round(t, 2): d for t, d in out}
    for t_on in (1.0, 4.0):  # switching on restarts the estimate from exactly 0
        assert_allclose(by_t[t_on], 0.0, atol=0)
        assert np.linalg.norm(by_t[round(t_on + 0.5, 2)]) > 0.1 * np.linalg.norm(D_TRUE)
    # just before switching off at 3 s the estimate has grown to about 1 - e^{-0.78 * 2} = 79 %
    # of d on the surge axis (the beat filter delays nu by a fraction of a second: loose bound)
    assert 0.5 * D_TRUE[0] < by_t[2.99][0] < 1.0 * D_TRUE[0]


def test_block_always_on_matches_bare_observer_on_constant_speed() -> None:
    """Steady fish (nu constant, so the beat filter is transparent): block == bare NDO."""
    fin = (2.0, 0.0)
    tau = mean_fin_wrench(P, *fin)
    nu = np.array([0.07, 0.0, 0.0])
    block = ObserverBlock(P, 0.78, 100.0)
    ndo = DisturbanceObserver(MODEL, 0.78)
    st = ndo.initial_state()
    for k in range(150):
        d_block = block.step(k * DT_OBS, nu, fin)
        st, d_bare = ndo.step(st, nu, tau, DT_OBS)
        assert_allclose(d_block, d_bare, rtol=1e-12, atol=1e-15)
    # the constant nu is not an equilibrium of this tau: a disturbance must show up
    assert np.linalg.norm(d_bare) > 1e-3
