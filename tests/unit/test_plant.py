"""Unit tests of fish_plant.plant (exact plant, Eq 1, 2, 25, 36-43) and fish_plant.envelope."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.agent_model import AgentModel
from fish_plant.envelope import fish_envelope
from fish_plant.fin import fin_angle
from fish_plant.params import load_fish_params
from fish_plant.plant import ExactPlant, PlantState

pytestmark = pytest.mark.unit

P = load_fish_params()
DT = 0.01  # s, control period
TWO_PI = 2.0 * math.pi
ZERO3 = np.zeros(3)
ZERO2 = np.zeros(2)


@pytest.fixture(scope="module")
def plant() -> ExactPlant:
    return ExactPlant(P)


def _run(
    plant: ExactPlant,
    s: PlantState,
    cmd: tuple[float, float],
    seconds: float,
    d: np.ndarray = ZERO3,
    cur: np.ndarray = ZERO2,
) -> list[PlantState]:
    states = [s]
    for _ in range(int(round(seconds / DT))):
        s = plant.step(s, cmd, d, cur, DT)
        states.append(s)
    return states


@pytest.fixture(scope="module")
def cruise_run(plant: ExactPlant) -> list[PlantState]:
    """40 s from rest at f_max, zero bias (the fin servo slews up from 0 Hz)."""
    s0 = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], freq0=0.0, bias0=0.0)
    return _run(plant, s0, (P.f_max, 0.0), 40.0)


# --- integrator against scipy ---------------------------------------------------------------
def test_rk4_step_matches_dop853(plant: ExactPlant) -> None:
    """200 control steps (1000 RK4 sub-steps) vs solve_ivp DOP853 rtol 1e-10 on plant.rhs.

    Constant command (servo already there, so no slew), constant d and current, 2 s.
    Tolerances: pose 1e-8 m / rad, velocity 1e-7, phase 1e-9 rad (measured ~1e-10, 1e-9).
    """
    cmd = (2.7, 0.3)
    d = np.array([0.01, -0.005, 0.001])
    cur = np.array([0.02, -0.01])
    s0 = plant.initial_state(
        [0.1, -0.2, 0.3], [0.05, 0.01, 0.02], phi0=0.4, freq0=cmd[0], bias0=cmd[1]
    )
    s = _run(plant, s0, cmd, 2.0, d, cur)[-1]
    assert_allclose(s.t, 2.0, rtol=1e-12)
    sol = solve_ivp(
        lambda t, x: plant.rhs(x, cmd[0], cmd[1], d, cur),
        (0.0, 2.0),
        s0.x,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
    )
    assert sol.success
    ref = sol.y[:, -1]
    assert_allclose(s.eta, ref[0:3], rtol=0, atol=1e-8)
    assert_allclose(s.nu, ref[3:6], rtol=0, atol=1e-7)
    assert_allclose(math.remainder(s.x[6] - ref[6], TWO_PI), 0.0, atol=1e-9)
    # the phase integrates w = 2 pi f exactly and is kept in [0, 2 pi)
    assert_allclose(ref[6], 0.4 + TWO_PI * 2.7 * 2.0, rtol=1e-12)
    assert 0.0 <= s.x[6] < TWO_PI
    # the run did move: this is not a trivial comparison
    assert np.linalg.norm(s.eta - s0.eta) > 0.05


def test_rhs_velocity_part_is_agent_model_without_fin(plant: ExactPlant) -> None:
    """With the tail stopped (f = 0) the plant's nu' is Eq 3's M^-1 (d - B(v) v)."""
    agent = AgentModel(P)
    rng = np.random.default_rng(1)
    for _ in range(20):
        nu = rng.uniform([-0.1, -0.05, -0.3], [0.2, 0.05, 0.3])
        d = rng.normal(0.0, 0.05, 3)
        x = [0.0, 0.0, rng.uniform(-3, 3), *nu, rng.uniform(0, TWO_PI)]
        xdot = plant.rhs(x, 0.0, rng.uniform(-0.7, 0.7), d, (0.0, 0.0))
        assert_allclose(xdot[3:6], agent.acceleration(nu, np.zeros(3), d), rtol=1e-12, atol=1e-15)
        assert xdot[6] == 0.0


def test_rhs_kinematics_eq1_with_current(plant: ExactPlant) -> None:
    psi = 0.7
    x = [1.0, 2.0, psi, 0.1, 0.02, 0.05, 0.0]
    cur = (0.03, -0.04)
    xdot = plant.rhs(x, 0.0, 0.0, (0.0, 0.0, 0.0), cur)
    c, s = math.cos(psi), math.sin(psi)
    assert_allclose(
        xdot[0:3], [0.1 * c - 0.02 * s + 0.03, 0.1 * s + 0.02 * c - 0.04, 0.05], rtol=1e-14
    )


# --- cruise (Fig. 9) --------------------------------------------------------------------------
def test_cruise_speed_and_sway_band(cruise_run: list[PlantState]) -> None:
    """f_max, zero bias, after 40 s: mean surge in [0.1, 0.15] m/s and the sway ripple inside
    Fig. 9's band [-0.03, 0.02] m/s (averaged over the last 10 beats, ~3.03 s)."""
    last = cruise_run[-303:]
    u = np.array([s.x[3] for s in last])
    v = np.array([s.x[4] for s in last])
    assert 0.10 <= u.mean() <= 0.15, f"mean surge {u.mean():.4f} m/s"
    assert -0.03 <= v.min() and v.max() <= 0.02, f"sway in [{v.min():.4f}, {v.max():.4f}]"
    # the calibration target (K_t, params.py) is met to within the recoil loss (< 2 %)
    assert_allclose(u.mean(), P.cruise_speed, rtol=0.02)
    # symmetric beat: no mean sway, no mean yaw rate, heading kept
    assert abs(v.mean()) < 1e-3
    assert abs(np.mean([s.x[5] for s in last])) < 1e-3
    assert abs(cruise_run[-1].x[2]) < 0.05
    # the servo reached and held the saturation frequency
    assert cruise_run[-1].freq == P.f_max


def test_positive_bias_turns_right(plant: ExactPlant) -> None:
    s0 = plant.initial_state([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], freq0=P.f_max, bias0=0.3)
    run = _run(plant, s0, (P.f_max, 0.3), 10.0)
    r = np.array([s.x[5] for s in run[-303:]])
    assert r.mean() < -0.01, f"mean yaw rate {r.mean():.4f} rad/s at bias +0.3 rad"
    assert run[-1].x[2] < -0.1


# --- phase continuity -------------------------------------------------------------------------
def test_phase_continuous_across_frequency_change(plant: ExactPlant) -> None:
    """A frequency command change moves phi by 2 pi sum(f_i h) over the slewing sub-steps: the
    fin angle never jumps (phi' = 2 pi f, not phi = 2 pi f t)."""
    s = plant.initial_state([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], freq0=1.5, bias0=0.0)
    s = _run(plant, s, (1.5, 0.0), 0.37)[-1]
    n_sub = 5
    h = DT / n_sub
    max_dphi = 0.0
    max_ddelta = 0.0
    for cmd_f in [3.3] * 30 + [0.8] * 40:
        freq = s.freq
        dphi = 0.0
        for _ in range(n_sub):  # the servo model: slew once per sub-step, then integrate
            freq += min(max(cmd_f - freq, -P.f_slew * h), P.f_slew * h)
            dphi += TWO_PI * freq * h
        new = plant.step(s, (cmd_f, 0.0), ZERO3, ZERO2, DT)
        assert_allclose(math.remainder(new.x[6] - s.x[6] - dphi, TWO_PI), 0.0, atol=1e-12)
        assert_allclose(new.freq, freq, rtol=1e-14)
        step = abs(math.remainder(new.x[6] - s.x[6], TWO_PI))
        max_dphi = max(max_dphi, step)
        ddelta = abs(
            fin_angle(new.x[6], new.bias, P.delta_a) - fin_angle(s.x[6], s.bias, P.delta_a)
        )
        max_ddelta = max(max_ddelta, ddelta)
        s = new
    assert max_dphi <= TWO_PI * P.f_max * DT + 1e-12
    assert max_ddelta <= P.delta_a * TWO_PI * P.f_max * DT + 1e-12


# --- current only in the kinematics (Eq 25) ---------------------------------------------------
def test_still_fish_drifts_exactly_with_current(plant: ExactPlant) -> None:
    cur = np.array([0.05, -0.03])
    eta0 = np.array([1.0, -2.0, 0.4])
    s0 = plant.initial_state(eta0, [0.0, 0.0, 0.0], phi0=1.0, freq0=0.0, bias0=0.2)
    run = _run(plant, s0, (0.0, 0.2), 5.0, cur=cur)
    for s in run[::50]:
        assert_allclose(
            s.eta, eta0 + np.array([cur[0] * s.t, cur[1] * s.t, 0.0]), rtol=0, atol=1e-12
        )
        assert_allclose(s.nu, 0.0, atol=0)


def test_current_does_not_change_water_velocity(plant: ExactPlant) -> None:
    """A swimming, turning fish: with or without current nu(t) is identical and the position
    differs by current * t."""
    cur = np.array([-0.04, 0.06])
    s0 = plant.initial_state([0.0, 0.0, 0.2], [0.08, 0.0, 0.0], freq0=2.5, bias0=0.2)
    a = _run(plant, s0, (3.0, 0.4), 3.0)
    b = _run(plant, s0, (3.0, 0.4), 3.0, cur=cur)
    for sa, sb in zip(a[::30], b[::30]):
        assert_allclose(sb.nu, sa.nu, rtol=0, atol=1e-15)
        assert_allclose(sb.x[2], sa.x[2], atol=1e-15)
        assert_allclose(sb.x[0:2] - sa.x[0:2], cur * sa.t, rtol=0, atol=1e-12)


# --- servo: slew and saturation -------------------------------------------------------------
def test_slew_limits_respected(plant: ExactPlant) -> None:
    s = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], freq0=0.0, bias0=-P.bias_max)
    df = []
    db = []
    for _ in range(60):
        new = plant.step(s, (P.f_max, P.bias_max), ZERO3, ZERO2, DT)
        df.append(new.freq - s.freq)
        db.append(new.bias - s.bias)
        s = new
    df = np.array(df)
    db = np.array(db)
    assert np.all(np.abs(df) <= P.f_slew * DT + 1e-12)
    assert np.all(np.abs(db) <= P.bias_slew * DT + 1e-12)
    # far from the target the servo moves at exactly its slew rate (0.1 Hz, 0.02 rad per step)
    assert_allclose(df[:30], P.f_slew * DT, rtol=1e-9)
    assert_allclose(db[:60], P.bias_slew * DT, rtol=1e-9)
    # and it stops on the target without overshoot
    assert s.freq == pytest.approx(P.f_max, abs=1e-12)
    assert_allclose(df[-1], 0.0, atol=1e-12)


@pytest.mark.parametrize(
    ("cmd", "target"),
    [
        ((10.0, 2.0), (3.3, math.pi / 4)),
        ((-4.0, -5.0), (0.0, -math.pi / 4)),
        ((1e9, -1e9), (3.3, -math.pi / 4)),
    ],
)
def test_out_of_range_command_clipped(
    plant: ExactPlant, cmd: tuple[float, float], target: tuple[float, float]
) -> None:
    s = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], freq0=1.0, bias0=0.0)
    for _ in range(100):
        s = plant.step(s, cmd, ZERO3, ZERO2, DT)
        assert P.f_min <= s.freq <= P.f_max
        assert abs(s.bias) <= P.bias_max
    assert_allclose([s.freq, s.bias], target, rtol=0, atol=1e-12)
    assert np.all(np.isfinite(s.x))


@pytest.mark.parametrize("bad", [(float("nan"), 0.0), (2.0, float("nan")), (float("inf"), 0.0)])
def test_non_finite_command_raises(plant: ExactPlant, bad: tuple[float, float]) -> None:
    s = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteError, match="not finite"):
        plant.step(s, bad, ZERO3, ZERO2, DT)


def test_non_finite_disturbance_or_current_raises(plant: ExactPlant) -> None:
    s = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(NonFiniteError):
        plant.step(s, (1.0, 0.0), np.array([0.0, np.nan, 0.0]), ZERO2, DT)
    with pytest.raises(NonFiniteError):
        plant.step(s, (1.0, 0.0), ZERO3, np.array([np.inf, 0.0]), DT)


def test_initial_state_validation(plant: ExactPlant) -> None:
    with pytest.raises(NonFiniteError):
        plant.initial_state([0.0, np.nan, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(FishConfigError, match="4.0 Hz"):
        plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], freq0=4.0)
    with pytest.raises(FishConfigError, match="bias"):
        plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0], bias0=1.0)
    s = plant.initial_state([0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    with pytest.raises(FishConfigError, match="dt"):
        plant.step(s, (1.0, 0.0), ZERO3, ZERO2, 0.0)


def test_blow_up_to_nan_raises_non_finite(plant: ExactPlant) -> None:
    """A state that overflows into NaN inside a step is reported as NonFiniteError."""
    s = plant.initial_state([0.0, 0.0, 0.0], [1e200, 0.0, 0.0])
    with pytest.raises(NonFiniteError, match="non-finite"):
        plant.step(s, (1.0, 0.0), ZERO3, ZERO2, DT)


@pytest.mark.parametrize(
    ("nu0", "d"),
    [([0.0, 0.0, 1e160], [0.0, 0.0, 0.0]), ([0.1, 0.0, 0.0], [0.0, 0.0, 1e306])],
)
def test_blow_up_to_inf_raises_non_finite(
    plant: ExactPlant, nu0: list[float], d: list[float]
) -> None:
    """An overflow to inf inside a sub-step (math.cos(inf) raises) is a NonFiniteError too."""
    s = plant.initial_state([0.0, 0.0, 0.0], nu0)
    with pytest.raises(NonFiniteError, match="non-finite"):
        plant.step(s, (1.0, 0.0), np.array(d), ZERO2, DT)


# --- envelope -------------------------------------------------------------------------------
def test_envelope_turning_radius_and_cruise() -> None:
    env = fish_envelope(P)
    r = env.min_turn_radius
    assert math.isfinite(r) and 0.3 < r < 3.0, f"min turning radius xi_0 = {r:.4f} m"
    assert_allclose(env.max_curvature, 1.0 / r, rtol=1e-12)
    assert_allclose(r, env.turn_speed / env.max_yaw_rate, rtol=1e-12)
    assert 0.10 <= env.cruise_speed <= 0.15, f"cruise {env.cruise_speed:.4f} m/s"
    assert env.turn_speed < env.cruise_speed  # the side force costs speed
    assert_allclose(env.max_reference_speed, 0.9 * env.cruise_speed, rtol=1e-12)
