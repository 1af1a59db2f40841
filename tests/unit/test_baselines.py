"""Baseline controllers (fish_controller.baselines, .mpc, .baseline_block): closed loop, gains,
MPC's QP. The registry's own consistency is tests/unit/test_registry.py."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.optimize import minimize

from fish_controller.baseline_block import crab_angle, path_errors, reference_rates
from fish_controller.baselines import PidGains, SmcGains
from fish_controller.mpc import NU, NX, LtvMpc, MpcGains
from fish_controller.registry import BASELINES, CONTROLLERS, REGISTRY
from fish_controller.trajectories import Trajectory, make_trajectory
from fish_msgs_py.errors import FishConfigError
from fish_plant.agent_model import AgentModel
from fish_plant.params import FishParams, load_fish_params
from fish_system.closed_loop import ClosedLoop, build_system
from fish_system.scenario import Scenario, load_scenario

pytestmark = pytest.mark.unit

ALL = ("dob_asmc", "asmc", "pid", "dob_pid", "smc", "dob_smc", "dob_mpc")
TIGHT = {"eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 200000, "polishing": True}


@pytest.fixture(scope="module")
def params() -> FishParams:
    return load_fish_params()


@pytest.fixture(scope="module")
def tuning() -> Scenario:
    return load_scenario("tuning")


def test_registry_and_observer_use() -> None:
    assert set(BASELINES) == set(ALL) - {"dob_asmc", "asmc"}
    assert set(CONTROLLERS) == set(ALL)
    observed = [k for k in ALL if REGISTRY[k].uses_observer]
    assert observed == ["dob_asmc", "dob_pid", "dob_smc", "dob_mpc"]


@pytest.mark.parametrize("kind", ALL)
def test_closes_the_loop_within_fin_limits(
    kind: str, tuning: Scenario, params: FishParams
) -> None:
    """8 s of the tuning scenario: finite, inside the fin's limits, error stays bounded."""
    loop = ClosedLoop(tuning.with_overrides(duration=8.0, controller=kind))
    err = []
    for _ in range(loop.n_steps):
        r = loop.step()
        assert np.all(np.isfinite(r.fin)) and np.all(np.isfinite(r.tau))
        assert np.all(np.isfinite(r.eta)) and np.all(np.isfinite(r.nu))
        assert -1e-12 <= r.fin[0] <= params.f_max + 1e-12
        assert abs(r.fin[1]) <= params.bias_max + 1e-12
        err.append(math.hypot(*(r.eta[:2] - r.ref_eta[:2])))
        if kind == "dob_mpc":
            assert r.solve_time is not None and r.solve_time > 0.0
    assert max(err) < 0.1  # m: the scenario starts 11 mm off; no baseline runs away
    if kind in ("pid", "smc", "asmc"):
        assert np.all(r.d_hat == 0.0)  # observer off for the laws that ignore it


def test_every_guidance_shares_the_current_estimate_gains(tuning: Scenario) -> None:
    """Issue 10: one current estimate for all; the shared gains reach every law's guidance."""
    for kind in (*BASELINES, "dob_asmc"):
        s = build_system(tuning.with_overrides(controller=kind, gains={"gamma": 0.5}), kind)
        g = s.guidance.guidance.gains
        assert g.adapt_current is True and g.gamma == 0.5, kind


def test_unknown_gain_names_are_refused(tuning: Scenario) -> None:
    with pytest.raises(FishConfigError, match=r"unknown gain\(s\) \['h_u', 'kp'\].*'pid'"):
        build_system(tuning.with_overrides(controller="pid", gains={"kp": 1.0, "h_u": 0.5}))
    with pytest.raises(FishConfigError, match=r"unknown gain\(s\) \['kp_x'\].*'dob_mpc'"):
        build_system(tuning.with_overrides(controller="dob_mpc", gains={"kp_x": 1.0}))
    with pytest.raises(FishConfigError, match="lookahead"):
        build_system(tuning.with_overrides(controller="smc", gains={"lookahead": 0.0}))
    with pytest.raises(FishConfigError, match="n_c"):
        MpcGains(n_c=61, n_p=60)


def test_unknown_controller_is_a_clear_error(tuning: Scenario) -> None:
    with pytest.raises(FishConfigError, match=r"controller 'lqr' unknown; known: .*dob_mpc"):
        build_system(tuning, "lqr")


def test_gains_dataclasses_validate() -> None:
    with pytest.raises(FishConfigError, match="kp_x"):
        PidGains(kp_x=-1.0)
    with pytest.raises(FishConfigError, match="crab_feedforward"):
        SmcGains(crab_feedforward=1.0)  # type: ignore[arg-type]
    assert MpcGains(n_p=10.0, n_c=5).n_p == 10  # type: ignore[arg-type]


def test_path_errors_against_finite_differences() -> None:
    traj = make_trajectory({"type": "sine", "amplitude": 2.0, "speed": 0.08})
    t, h = 7.0, 1e-4
    ref = traj.sample(t)
    psi_d, u_d, u_d_dot, r_d, r_d_dot = reference_rates(ref)
    heading = [math.atan2(traj.sample(t + s).dp[1], traj.sample(t + s).dp[0]) for s in (-h, h)]
    assert_allclose(r_d, (heading[1] - heading[0]) / (2 * h), rtol=1e-6)
    rates = [reference_rates(traj.sample(t + s)) for s in (-h, h)]
    assert_allclose(r_d_dot, (rates[1][3] - rates[0][3]) / (2 * h), rtol=1e-5, atol=1e-9)
    assert_allclose(u_d_dot, (rates[1][1] - rates[0][1]) / (2 * h), atol=1e-9)
    # a fish 30 mm ahead and 20 mm left of the reference point, 0.1 rad off, moving
    c, s = math.cos(psi_d), math.sin(psi_d)
    eta = np.array([ref.p[0] + 0.03 * c - 0.02 * s, ref.p[1] + 0.03 * s + 0.02 * c, psi_d + 0.1])
    nu = np.array([0.07, -0.01, 0.02])
    e = path_errors(ref, eta, nu)
    assert_allclose([e.x_e, e.y_e, e.psi_e], [0.03, 0.02, 0.1], atol=1e-12)
    # rates: move the fish by Eq 1 and the reference by its own derivative

    def errs(dt: float) -> np.ndarray:
        p = eta[:2] + dt * np.array(
            [
                math.cos(eta[2]) * nu[0] - math.sin(eta[2]) * nu[1],
                math.sin(eta[2]) * nu[0] + math.cos(eta[2]) * nu[1],
            ]
        )
        ee = path_errors(traj.sample(t + dt), np.r_[p, eta[2] + dt * nu[2]], nu)
        return np.array([ee.x_e, ee.y_e])

    assert_allclose([e.x_e_dot, e.y_e_dot], (errs(h) - errs(-h)) / (2 * h), atol=1e-7)


# --- the MPC's model and QP ----------------------------------------------------------------------
SMALL = MpcGains(n_p=8, n_c=4, dt_pred=0.2, r_x=0.5, r_psi=0.5)


def _case(
    params: FishParams, gains: MpcGains = SMALL, t0: float = 10.0
) -> tuple[Trajectory, LtvMpc, Any, np.ndarray]:
    traj = make_trajectory({"type": "sine", "amplitude": 2.0, "speed": 0.08})
    mpc = LtvMpc(params, gains, settings=TIGHT)
    d_hat = np.array([0.004, -0.003, 2e-4])
    lin = mpc.linearise(traj, t0, d_hat)
    return traj, mpc, lin, d_hat


@pytest.mark.parametrize("v_c", [None, (0.01, -0.02)], ids=["still", "drift"])
def test_linearisation_predicts_the_agent_model(
    params: FishParams, v_c: tuple[float, float] | None
) -> None:
    """Affine LTV prediction vs. the nonlinear agent model (Eq 1, Eq 3) near the reference,
    with and without the offset-free drift v_c in the kinematics (eta' = J nu + v_c)."""
    gains = MpcGains(n_p=30, n_c=15, dt_pred=0.1)
    traj, mpc, _, d_hat = _case(params, gains)
    t0 = 10.0
    lin = mpc.linearise(traj, t0, d_hat, None if v_c is None else np.array(v_c))
    drift = np.zeros(3) if v_c is None else np.array([*v_c, 0.0])
    ref = traj.sample(t0)
    psi_d = math.atan2(ref.dp[1], ref.dp[0])
    # near the linearisation point: its heading crabs into the drift (psi_target)
    eta = np.array([ref.p[0] + 0.01, ref.p[1] - 0.02, psi_d + lin.psi_target[0] + 0.05])
    speed = float(np.hypot(*(ref.dp - drift[:2])))  # through the water (0.08 m/s still)
    nu = np.array([speed - 0.01, -0.003, 0.01])
    e = path_errors(ref, eta, nu)
    xi0 = np.array([e.x_e, e.y_e, e.psi_e, *nu])
    w = np.column_stack([np.linspace(0.3, 0.6, gains.n_c), np.linspace(-0.2, 0.2, gains.n_c)])
    f, G = mpc.predict(lin, xi0)
    x_lin = f + G @ w.ravel()
    model = AgentModel(params)
    x, v, sub, h = eta.copy(), nu.copy(), 50, gains.dt_pred
    for k in range(gains.n_p):
        wk = w[min(k, gains.n_c - 1)]
        tau = np.array([mpc.f_max * wk[0], -mpc.t_max * wk[1] / params.c_t, mpc.t_max * wk[1]])
        for _ in range(sub):  # explicit Euler on fine steps (independent of the MPC's scheme)
            cp, sp = math.cos(x[2]), math.sin(x[2])
            xdot = np.array([cp * v[0] - sp * v[1], sp * v[0] + cp * v[1], v[2]]) + drift
            v = v + h / sub * model.acceleration(v, tau, d_hat)
            x = x + h / sub * xdot
        ee = path_errors(traj.sample(t0 + (k + 1) * h), x, v)
        got = x_lin[k]
        assert_allclose(got[:2], [ee.x_e, ee.y_e], atol=2e-3)  # m over up to 3 s
        assert_allclose(got[2], ee.psi_e, atol=5e-3)
        assert_allclose(got[3:6], v, atol=2e-3)
    # the appended integral states: zeta_{k+1} = zeta_k + h (x_e, y_e)_k from zeta0
    zeta0 = np.array([0.1, -0.2])
    fz, Gz = mpc.predict(lin, xi0, zeta0)
    xz = fz + Gz @ w.ravel()
    starts = np.vstack([xi0[:2], xz[:-1, :2]])
    assert_allclose(xz[:, 6:], zeta0 + gains.dt_pred * np.cumsum(starts, axis=0), atol=1e-12)


def test_linearisation_point_is_the_steady_motion_through_the_drift(params: FishParams) -> None:
    """At zero position error, the heading target and the velocities of the linearisation
    point hold the fish on the path through a cross current: x_e' = y_e' = 0 there."""
    gains = MpcGains(n_p=10, n_c=5, dt_pred=0.2, crab_feedforward=True)
    traj, mpc, _, _ = _case(params, gains)
    v_c = np.array([0.0, -0.02])
    lin = mpc.linearise(traj, 10.0, np.zeros(3), v_c)
    ref = traj.sample(10.0)
    psi_d = math.atan2(ref.dp[1], ref.dp[0])
    w = ref.dp - v_c
    speed, r_w = float(np.hypot(*w)), float((w[0] * ref.ddp[1] - w[1] * ref.ddp[0]) / (w @ w))
    beta, v_ss = crab_angle(params, speed, r_w)
    psi = psi_d + lin.psi_target[0]
    assert_allclose(psi, math.atan2(w[1], w[0]) - beta, atol=1e-12)
    nu = np.array([speed * math.cos(beta), speed * math.sin(beta), r_w])
    assert_allclose(nu[1], v_ss, rtol=1e-3)  # the crab of steady_turn_sway at surge ~ speed
    cp, sp = math.cos(psi), math.sin(psi)
    ground = np.array([cp * nu[0] - sp * nu[1], sp * nu[0] + cp * nu[1]]) + v_c
    assert_allclose(ground, ref.dp, atol=1e-12)  # the fish moves with the reference point
    assert abs(lin.psi_target[0]) > 0.1  # rad: the 0.02 m/s cross current asks a real crab


def test_mpc_drift_is_the_shared_current_estimate(tuning: Scenario) -> None:
    """DOB-MPC predicts with the guidance's current estimate (issue 10), which finds the
    tuning scenario's current; without the observer a baseline reads no current."""
    # without the wave filter (the tuning scenario has no waves): the 1/gamma stage alone
    loop = ClosedLoop(
        tuning.with_overrides(duration=12.0, controller="dob_mpc", gains={"current_cutoff": 0.0})
    )
    for _ in range(loop.n_steps):
        r = loop.step()
    est = loop.system.control.v_f_hat
    assert_allclose(est, r.v_f_hat, atol=1e-12)  # the guidance's estimate of this step
    assert_allclose(est, r.v_f_true, atol=0.05 * float(np.hypot(*r.v_f_true)))
    plain = ClosedLoop(tuning.with_overrides(duration=2.0, controller="smc"))
    for _ in range(plain.n_steps):
        r = plain.step()
    assert np.any(r.v_f_hat != 0.0)  # the guidance estimates the current for every law
    assert np.all(plain.system.control.v_f_hat == 0.0)  # but smc has no observer: not read


def test_qp_matches_slsqp_with_active_constraints(params: FishParams) -> None:
    """OSQP's solution of the MPC's QP against SLSQP on the same QP (inputs at their limits)."""
    _, mpc, lin, _ = _case(params)
    xi0 = np.array([-0.15, 0.12, 0.3, 0.03, 0.0, 0.05])  # far behind, left, off heading
    P, q, A, l, u = mpc.qp_data(lin, xi0, np.array([0.2, 0.0]))
    sol = mpc.solve(lin, xi0, np.array([0.2, 0.0]))
    assert sol.ok
    Pd = P.toarray()
    Pd = Pd + np.triu(Pd, 1).T
    Ad = A.toarray()
    lo_rows = np.isfinite(l)
    hi_rows = np.isfinite(u)
    cons = [
        {
            "type": "ineq",
            "fun": lambda z: Ad[lo_rows] @ z - l[lo_rows],
            "jac": lambda z: Ad[lo_rows],
        },
        {
            "type": "ineq",
            "fun": lambda z: u[hi_rows] - Ad[hi_rows] @ z,
            "jac": lambda z: -Ad[hi_rows],
        },
    ]
    z0 = np.zeros(mpc.n_var)
    z0[0 : mpc.n_w : 2] = 0.5
    ref = minimize(
        lambda z: 0.5 * z @ Pd @ z + q @ z,
        z0,
        jac=lambda z: Pd @ z + q,
        constraints=cons,
        method="SLSQP",
        options={"ftol": 1e-14, "maxiter": 1000},
    )
    assert ref.success, ref.message
    z = np.r_[sol.w.ravel(), sol.slack]
    az = A @ z
    assert np.any(np.minimum(np.abs(az - u), np.abs(az - l)) < 1e-6)  # some are active
    assert_allclose(z, ref.x, atol=2e-5)


def test_qp_matches_closed_form_when_constraints_inactive(params: FishParams) -> None:
    """Unconstrained least squares from an independent forward simulation of (A_k, B_k, c_k)."""
    gains = dataclasses.replace(SMALL, r_x=5.0, r_psi=5.0, crab_feedforward=False)
    _, mpc, lin, _ = _case(params, gains)
    xi0 = np.array([0.004, -0.003, 0.01, 0.079, 0.0, 0.0])
    w_prev = np.array([0.45, 0.05])
    sol = mpc.solve(lin, xi0, w_prev)
    assert sol.ok
    w = sol.w.ravel()
    assert np.all(w[0::2] > 0.01) and np.all(w[0::2] < 0.99) and np.all(np.abs(w[1::2]) < 0.5)

    def simulate(wv: np.ndarray) -> np.ndarray:
        x, out = xi0.copy(), []
        for k in range(gains.n_p):
            j = min(k, gains.n_c - 1)
            x = lin.A[k] @ x + lin.B[k] @ wv[NU * j : NU * j + NU] + lin.c[k]
            out.append(x[:3] - np.array([0.0, 0.0, lin.psi_target[k + 1]]))
        return np.concatenate(out)

    n_w = NU * gains.n_c
    e0 = simulate(np.zeros(n_w))
    Gam = np.column_stack([simulate(np.eye(n_w)[i]) - e0 for i in range(n_w)])
    Q = np.tile([gains.q_x, gains.q_y, gains.q_psi], gains.n_p)
    D = np.kron(np.eye(gains.n_c) - np.eye(gains.n_c, k=-1), np.eye(NU))
    R = np.tile([gains.r_x, gains.r_psi], gains.n_c)
    b = np.zeros(n_w)
    b[:NU] = w_prev
    # min |e0 + Gam w|_Q^2 + |D w - b|_R^2
    H = Gam.T @ (Q[:, None] * Gam) + D.T @ (R[:, None] * D)
    g = Gam.T @ (Q * e0) - D.T @ (R * b)
    w_ref = np.linalg.solve(H, -g)
    assert_allclose(w, w_ref, atol=1e-6)
    assert abs(sol.slack) < 1e-8
    assert NX == 6
