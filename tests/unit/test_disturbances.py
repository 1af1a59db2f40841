"""Disturbance injector: wave forces (body / world frame), currents, determinism, validation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.disturbances import (
    ConstantCurrent,
    DisturbanceInjector,
    DisturbanceSample,
    GaussMarkovCurrent,
    RampCurrent,
    RandomWaveForce,
    WaveForce,
    allowed_types,
)

pytestmark = pytest.mark.unit


# --- wave --------------------------------------------------------------------------------------
def test_wave_matches_formula_after_onset_and_is_zero_before() -> None:
    amp, omega, phase, onset = (0.02, 0.01, 0.003), 1.3, (0.0, 0.5, -1.0), 2.0
    w = WaveForce(amplitude=amp, omega=omega, phase=phase, onset=onset)
    for t in np.linspace(onset, 40.0, 97):
        expected = np.array(amp) * np.sin(omega * (t - onset) + np.array(phase))
        np.testing.assert_allclose(w.force_body(t, 0.4), expected, rtol=0, atol=1e-15)
    for t in (0.0, 1.0, onset - 1e-9):
        assert np.all(w.force_body(t, 0.4) == 0.0)


def test_wave_until_switches_off() -> None:
    w = WaveForce(amplitude=(1.0, 0.0, 0.0), omega=1.0, onset=1.0, until=3.0)
    assert w.force_body(2.0, 0.0)[0] == pytest.approx(math.sin(1.0))
    assert np.all(w.force_body(3.0, 0.0) == 0.0)
    assert np.all(w.force_body(10.0, 0.0) == 0.0)


def test_world_frame_force_is_rotated_into_body() -> None:
    amp = (0.03, 0.01, 0.002)
    world = WaveForce(amplitude=amp, omega=0.7, phase=(0.3, 0.9, 0.1), frame="world")
    body = WaveForce(amplitude=amp, omega=0.7, phase=(0.3, 0.9, 0.1), frame="body")
    for psi in (0.0, 0.7, -2.0, math.pi):
        for t in (0.5, 3.0, 11.0):
            f = body.force_body(t, 0.0)  # the raw force: body frame ignores psi
            c, s = math.cos(psi), math.sin(psi)
            expected = [c * f[0] + s * f[1], -s * f[0] + c * f[1], f[2]]
            np.testing.assert_allclose(world.force_body(t, psi), expected, atol=1e-15)
    # a force pointing east seen by a fish heading north (psi = pi/2) pushes it to starboard
    east = WaveForce(
        amplitude=(1.0, 0.0, 0.0), omega=0.0, phase=(math.pi / 2, 0, 0), frame="world"
    )
    np.testing.assert_allclose(east.force_body(0.0, math.pi / 2), [0.0, -1.0, 0.0], atol=1e-15)
    np.testing.assert_allclose(world.max_force_amplitude(), [math.hypot(0.03, 0.01)] * 2 + [0.002])


# --- random wave -------------------------------------------------------------------------------
def _series(comp: RandomWaveForce, t: np.ndarray) -> np.ndarray:
    return np.array([comp.force_body(float(x), 0.0) for x in t])


def test_random_wave_rms_and_bound() -> None:
    rms = (0.02, 0.01, 0.001)
    comp = RandomWaveForce(rms=rms, band=(0.5, 2.0), seed=7)
    t = np.arange(0.0, 2000.0, 0.05)
    x = _series(comp, t)
    measured = np.sqrt(np.mean(x**2, axis=0))
    np.testing.assert_allclose(measured, rms, rtol=0.05)
    assert np.all(np.abs(x).max(axis=0) <= comp.max_force_amplitude() + 1e-15)


def test_random_wave_reproducible_with_seed() -> None:
    t = np.linspace(0.0, 50.0, 301)
    a = _series(RandomWaveForce(rms=(1.0, 1.0, 0.0), band=(0.2, 1.0), seed=3), t)
    b = _series(RandomWaveForce(rms=(1.0, 1.0, 0.0), band=(0.2, 1.0), seed=3), t)
    c = _series(RandomWaveForce(rms=(1.0, 1.0, 0.0), band=(0.2, 1.0), seed=4), t)
    assert np.array_equal(a, b)
    assert not np.allclose(a, c)
    assert not np.allclose(a[:, 0], a[:, 1])  # axes are independent


def test_random_wave_zero_before_onset() -> None:
    comp = RandomWaveForce(rms=(1.0, 1.0, 1.0), band=(0.5, 1.0), onset=5.0)
    assert np.all(comp.force_body(4.99, 0.0) == 0.0)
    assert np.any(comp.force_body(6.0, 0.0) != 0.0)


# --- currents ----------------------------------------------------------------------------------
def test_constant_current_onset() -> None:
    c = ConstantCurrent(velocity=(0.02, -0.01), onset=10.0)
    assert np.all(c.current_world(9.99) == 0.0)
    np.testing.assert_array_equal(c.current_world(10.0), [0.02, -0.01])
    assert c.max_current_speed() == pytest.approx(math.hypot(0.02, 0.01))


def test_ramp_endpoints_and_midpoint() -> None:
    r = RampCurrent(start=(0.01, 0.0), end=(0.03, -0.02), t0=5.0, t1=15.0)
    np.testing.assert_array_equal(r.current_world(0.0), [0.01, 0.0])
    np.testing.assert_array_equal(r.current_world(5.0), [0.01, 0.0])
    np.testing.assert_allclose(r.current_world(10.0), [0.02, -0.01], atol=1e-15)
    np.testing.assert_array_equal(r.current_world(15.0), [0.03, -0.02])
    np.testing.assert_array_equal(r.current_world(100.0), [0.03, -0.02])
    assert r.max_current_speed() == pytest.approx(math.hypot(0.03, 0.02))


def test_ramp_with_equal_times_is_a_step() -> None:
    r = RampCurrent(start=(0.0, 0.0), end=(0.05, 0.0), t0=3.0, t1=3.0)
    np.testing.assert_array_equal(r.current_world(2.999), [0.0, 0.0])
    np.testing.assert_array_equal(r.current_world(3.0), [0.05, 0.0])


def test_gauss_markov_is_a_pure_function_of_t() -> None:
    times = np.random.default_rng(0).uniform(0.0, 120.0, 400)
    first = GaussMarkovCurrent(mean=(0.01, 0.0), sigma=0.02, tau=2.0, seed=11)
    forward = [first.current_world(float(t)) for t in np.sort(times)]
    second = GaussMarkovCurrent(mean=(0.01, 0.0), sigma=0.02, tau=2.0, seed=11)
    backward = [second.current_world(float(t)) for t in np.sort(times)[::-1]][::-1]
    assert all(np.array_equal(a, b) for a, b in zip(forward, backward, strict=True))
    again = [second.current_world(float(t)) for t in np.sort(times)]
    assert all(np.array_equal(a, b) for a, b in zip(forward, again, strict=True))
    other = GaussMarkovCurrent(mean=(0.01, 0.0), sigma=0.02, tau=2.0, seed=12)
    assert not np.allclose(forward[-1], other.current_world(float(np.sort(times)[-1])))


def test_gauss_markov_starts_at_mean_and_interpolates() -> None:
    gm = GaussMarkovCurrent(mean=(0.03, -0.01), sigma=0.02, tau=1.0, seed=1, onset=2.0, dt=0.1)
    assert np.all(gm.current_world(1.9) == 0.0)
    np.testing.assert_array_equal(gm.current_world(2.0), [0.03, -0.01])
    g = gm.grid(4)
    np.testing.assert_allclose(gm.current_world(2.25), 0.5 * (g[2] + g[3]), atol=1e-15)


def test_gauss_markov_stationary_std_and_correlation() -> None:
    sigma, tau, dt = 0.02, 0.5, 0.01
    gm = GaussMarkovCurrent(sigma=sigma, tau=tau, seed=5, dt=dt)
    x = gm.grid(360_001)[int(10 * tau / dt) :]  # 1 h, 7200 tau; drop the start-up transient
    lag = int(round(tau / dt))
    for axis in range(2):
        s = x[:, axis]
        assert s.std() == pytest.approx(sigma, rel=0.05)
        rho = np.corrcoef(s[:-lag], s[lag:])[0, 1]
        assert rho == pytest.approx(math.exp(-1.0), abs=0.05)
    assert np.corrcoef(x[:, 0], x[:, 1])[0, 1] == pytest.approx(0.0, abs=0.05)


# --- injector ----------------------------------------------------------------------------------
def test_injector_sums_components() -> None:
    w1 = WaveForce(amplitude=(0.02, 0.01, 0.0), omega=1.0)
    w2 = WaveForce(amplitude=(0.01, 0.0, 0.001), omega=0.3, frame="world")
    c1 = ConstantCurrent(velocity=(0.01, 0.0))
    c2 = RampCurrent(start=(0.0, 0.0), end=(0.0, 0.02), t0=0.0, t1=10.0)
    inj = DisturbanceInjector([w1, c1, w2, c2])
    for t, psi in ((0.0, 0.0), (3.3, 0.5), (12.0, -1.2)):
        s = inj.evaluate(t, psi)
        assert isinstance(s, DisturbanceSample)
        assert s.d_body.shape == (3,) and s.current_world.shape == (2,)
        np.testing.assert_allclose(s.d_body, w1.force_body(t, psi) + w2.force_body(t, psi))
        np.testing.assert_allclose(s.current_world, c1.current_world(t) + c2.current_world(t))
    np.testing.assert_allclose(inj.max_force_amplitude(), [0.03, 0.02, 0.001])
    assert inj.max_current_speed() == pytest.approx(0.01 + 0.02)
    empty = DisturbanceInjector([]).evaluate(1.0, 0.0)
    assert np.all(empty.d_body == 0.0) and np.all(empty.current_world == 0.0)


def test_injector_rejects_non_finite_time() -> None:
    inj = DisturbanceInjector([ConstantCurrent(velocity=(0.01, 0.0))])
    with pytest.raises(NonFiniteError):
        inj.evaluate(float("nan"), 0.0)
    with pytest.raises(NonFiniteError):
        inj.evaluate(1.0, float("inf"))


SPECS = [
    {"type": "wave", "amplitude": [0.02, 0.02, 0.0], "omega": 1.0, "onset": 0.0},
    {"type": "random_wave", "rms": [0.01, 0.01, 0.0], "band": [0.5, 2.0]},
    {"type": "step_current", "velocity": [0.01, 0.0], "onset": 5.0},
    {"type": "current_ramp", "start": [0, 0], "end": [0.01, 0.01], "t0": 0, "t1": 10},
    {"type": "current_gauss_markov", "mean": [0.0, 0.01], "sigma": 0.005, "tau": 3.0},
]


def test_from_specs_builds_every_type_and_derives_seeds() -> None:
    a = DisturbanceInjector.from_specs(SPECS, seed=1)
    b = DisturbanceInjector.from_specs(SPECS, seed=1)
    c = DisturbanceInjector.from_specs(SPECS, seed=2)
    assert [type(x).__name__ for x in a.components] == [
        "WaveForce",
        "RandomWaveForce",
        "ConstantCurrent",
        "RampCurrent",
        "GaussMarkovCurrent",
    ]
    sa, sb, sc = (inj.evaluate(7.3, 0.2) for inj in (a, b, c))
    assert np.array_equal(sa.d_body, sb.d_body)
    assert np.array_equal(sa.current_world, sb.current_world)
    assert not np.allclose(sa.d_body, sc.d_body)
    # an explicit seed wins over the derived one
    spec = dict(SPECS[1], seed=9)
    d1 = DisturbanceInjector.from_specs([spec], seed=1).evaluate(3.0)
    d2 = DisturbanceInjector.from_specs([spec], seed=2).evaluate(3.0)
    assert np.array_equal(d1.d_body, d2.d_body)
    # the two seeded components of one injector get different streams
    twin = DisturbanceInjector.from_specs([SPECS[1], SPECS[1]], seed=1)
    f0, f1 = (comp.force_body(3.0, 0.0) for comp in twin.components)
    assert not np.allclose(f0, f1)


def test_allowed_types() -> None:
    assert set(allowed_types()) == {
        "wave",
        "random_wave",
        "current_constant",
        "step_current",
        "current_ramp",
        "current_gauss_markov",
        "wave_orbital",
        "swell",
        "wave_drift",
        "current_turning",
        "tether",
        "fin_asymmetry",
    }


@pytest.mark.parametrize(
    ("spec", "fragments"),
    [
        ({"type": "tsunami"}, ["disturbances[0].type", "tsunami", "random_wave", "wave"]),
        ({"amplitude": [0, 0, 0]}, ["disturbances[0].type", "missing"]),
        (
            {"type": "wave", "amplitude": [0.1, 0, 0], "omega": 1.0, "ampl": 2},
            ["disturbances[0].ampl", "unknown key", "amplitude", "omega"],
        ),
        (
            {"type": "wave", "amplitude": [-0.1, 0, 0], "omega": 1.0},
            ["disturbances[0].amplitude[0]", "-0.1", ">= 0"],
        ),
        (
            {"type": "wave", "amplitude": [0.1, float("nan"), 0], "omega": 1.0},
            ["disturbances[0].amplitude[1]", "nan", "finite"],
        ),
        (
            {"type": "wave", "amplitude": [0.1, 0, 0], "omega": -1.0},
            ["disturbances[0].omega", "-1.0", ">= 0"],
        ),
        (
            {"type": "wave", "amplitude": [0.1, 0, 0], "omega": float("inf")},
            ["disturbances[0].omega", "inf", "finite"],
        ),
        ({"type": "wave", "omega": 1.0}, ["disturbances[0].amplitude", "missing"]),
        (
            {"type": "wave", "amplitude": [0.1, 0], "omega": 1.0},
            ["disturbances[0].amplitude", "3 entries"],
        ),
        (
            {"type": "wave", "amplitude": [0.1, 0, 0], "omega": 1.0, "frame": "ned"},
            ["disturbances[0].frame", "ned", "body", "world"],
        ),
        (
            {"type": "random_wave", "rms": [0.1, 0, -0.2], "band": [0.5, 1.0]},
            ["disturbances[0].rms[2]", "-0.2"],
        ),
        (
            {"type": "random_wave", "rms": [0.1, 0, 0], "band": [1.0, 0.5]},
            ["disturbances[0].band", "w_lo < w_hi"],
        ),
        (
            {"type": "current_gauss_markov", "sigma": -0.01, "tau": 1.0},
            ["disturbances[0].sigma", "-0.01", ">= 0"],
        ),
        (
            {"type": "current_gauss_markov", "sigma": 0.01, "tau": 0.0},
            ["disturbances[0].tau", "0.0", "> 0"],
        ),
        (
            {"type": "current_gauss_markov", "sigma": 0.01, "tau": 1.0, "seed": -3},
            ["disturbances[0].seed", "-3"],
        ),
        (
            {"type": "current_constant", "velocity": [0.01, "1e-3"]},
            ["disturbances[0].velocity[1]", "1e-3", "1.0e-3"],
        ),
        (
            {"type": "current_ramp", "start": [0, 0], "end": [0, 0], "t0": 5.0, "t1": 1.0},
            ["disturbances[0].t1", ">= t0"],
        ),
        (
            {"type": "current_constant", "velocity": [0.01, 0], "onset": 5.0, "until": 2.0},
            ["disturbances[0].until", "onset"],
        ),
    ],
)
def test_bad_specs_name_the_key(spec: dict, fragments: list[str]) -> None:
    with pytest.raises(FishConfigError) as info:
        DisturbanceInjector.from_specs([spec], seed=0)
    message = str(info.value)
    for fragment in fragments:
        assert fragment in message, message


def test_bad_spec_index_is_named() -> None:
    specs = [SPECS[0], {"type": "wave", "amplitude": [0.1, 0, 0], "omega": -2.0}]
    with pytest.raises(FishConfigError, match=r"disturbances\[1\]\.omega"):
        DisturbanceInjector.from_specs(specs, seed=0)


def test_constructor_errors_name_the_argument() -> None:
    with pytest.raises(FishConfigError, match=r"amplitude\[2\]=-1"):
        WaveForce(amplitude=(0, 0, -1), omega=1.0)
    with pytest.raises(FishConfigError, match="tau"):
        GaussMarkovCurrent(sigma=0.1, tau=-1.0)
    with pytest.raises(FishConfigError, match="components"):
        DisturbanceInjector([{"type": "wave"}])  # type: ignore[list-item]


# --- issue 10: disturbances a fish really meets ------------------------------------------------
def test_wave_orbital_is_the_airy_orbital_velocity() -> None:
    from fish_plant.disturbances import GRAVITY, WaveOrbitalCurrent

    w = WaveOrbitalCurrent(height=0.2, period=8.0, depth=1.0, direction=0.5)
    omega = 2.0 * math.pi / 8.0
    k = omega**2 / GRAVITY
    amp = 0.1 * omega * math.exp(-k * 1.0)
    assert w.max_current_speed() == pytest.approx(amp)
    v0 = w.current_world(0.0)
    assert v0 == pytest.approx([amp * math.cos(0.5), amp * math.sin(0.5)])
    assert w.current_world(4.0) == pytest.approx(-v0)  # half a period later
    assert w.force_body(1.0, 0.3) == pytest.approx([0.0, 0.0, 0.0])  # a current, no force


def test_wave_drift_scales_with_height_squared_and_beats_with_the_group() -> None:
    from fish_plant.disturbances import WaveDriftForce

    kw = dict(period=1.2, depth=0.5, reflection=0.3, length=0.45, group_period=20.0)
    d1 = WaveDriftForce(height=0.04, modulation=0.5, **kw)  # type: ignore[arg-type]
    d2 = WaveDriftForce(height=0.08, modulation=0.5, **kw)  # type: ignore[arg-type]
    assert d2.mean_force == pytest.approx(4.0 * d1.mean_force)
    ts = np.linspace(0.0, 20.0, 2001)[:-1]
    mags = np.array([d2.magnitude(t) for t in ts])
    assert mags.mean() == pytest.approx(d2.mean_force, rel=1e-6)  # non-zero mean
    assert mags.max() == pytest.approx(1.5 * d2.mean_force)
    # world frame, towards +x: rotated into the body of a fish heading 90 degrees left
    f = d2.force_body(0.0, math.pi / 2)
    assert f == pytest.approx([0.0, -1.5 * d2.mean_force, 0.0], abs=1e-12)


def test_turning_current_keeps_its_speed_and_turns() -> None:
    from fish_plant.disturbances import TurningCurrent

    c = TurningCurrent(speed=0.02, heading=-math.pi / 2, turn_rate=0.016)
    v = c.current_world(60.0)
    assert math.hypot(*v) == pytest.approx(0.02)
    assert math.atan2(v[1], v[0]) == pytest.approx(-math.pi / 2 + 0.96)


def test_tether_and_fin_asymmetry_wrenches() -> None:
    from fish_plant.disturbances import FinAsymmetry, TetherDrag

    t = TetherDrag(length=5.0, diameter=0.002, tow_speed=0.08, current=(0.0, -0.02))
    q = 0.5 * 1025.0 * 1.2 * 0.002 * 5.0 * 0.5
    assert t.force_body(0.0, 0.0) == pytest.approx([-q * 0.08**2, -q * 0.02**2, 0.0])
    a = FinAsymmetry(bias_offset=0.1, thrust=0.04, lever=0.1, extra_yaw_torque=-1e-4)
    fy = 0.04 * math.sin(0.1)
    assert a.force_body(3.0, 1.0) == pytest.approx(
        [-0.04 * (1 - math.cos(0.1)), fy, -0.1 * fy - 1e-4]
    )


def test_new_types_build_from_specs_and_check_their_keys() -> None:
    inj = DisturbanceInjector.from_specs(
        [
            {"type": "swell", "height": 0.1, "period": 10.0, "depth": 1.0},
            {"type": "current_turning", "speed": 0.02, "heading": 0.0, "turn_rate": 0.01},
            {"type": "tether", "length": 5.0, "diameter": 0.002, "tow_speed": 0.08},
            {"type": "fin_asymmetry", "bias_offset": 0.1, "thrust": 0.04, "lever": 0.1},
            {
                "type": "wave_drift",
                "height": 0.08,
                "period": 1.2,
                "depth": 0.5,
                "reflection": 0.3,
                "length": 0.45,
                "group_period": 20.0,
            },
        ]
    )
    assert len(inj) == 5
    with pytest.raises(FishConfigError, match="reflection"):
        DisturbanceInjector.from_specs(
            [
                {
                    "type": "wave_drift",
                    "height": 0.08,
                    "period": 1.2,
                    "depth": 0.5,
                    "reflection": 1.5,
                    "length": 0.45,
                    "group_period": 20.0,
                }
            ]
        )
    with pytest.raises(FishConfigError, match="depth is missing"):
        DisturbanceInjector.from_specs([{"type": "wave_orbital", "height": 0.1, "period": 8.0}])


@pytest.mark.parametrize(
    "name", ["swell", "wave_drift", "current_turning", "tether", "fin_asymmetry", "offshore"]
)
def test_issue10_scenarios_state_their_strengths_truthfully(name: str) -> None:
    """Each ratio a scenario states is recomputed from its components and FishParams."""
    from fish_plant.params import load_fish_params
    from fish_system.scenario import load_scenario

    p = load_fish_params()
    sc = load_scenario(name)
    assert sc.duration == 60.0
    inj = sc.build_injector()
    drift = [c for c in inj.components if type(c).__name__ == "WaveDriftForce"]
    tether = [c for c in inj.components if type(c).__name__ == "TetherDrag"]
    asym = [c for c in inj.components if type(c).__name__ == "FinAsymmetry"]
    orbital = [c for c in inj.components if type(c).__name__ == "WaveOrbitalCurrent"]
    max_yaw = p.c_t * p.max_thrust * math.sin(p.bias_max)
    computed = {
        "drift_mean_over_max_thrust": drift and drift[0].mean_force / p.max_thrust,
        "drift_peak_over_max_thrust": drift
        and drift[0].mean_force * (1 + drift[0].modulation) / p.max_thrust,
        "tether_over_max_thrust": tether and tether[0].tow_force / p.max_thrust,
        "yaw_torque_over_max_yaw_torque": asym and abs(asym[0].wrench[2]) / max_yaw,
        "orbital_over_cruise": orbital and orbital[0].max_current_speed() / p.cruise_speed,
        "current_over_ref_speed": 0.02 / sc.trajectory["speed"],
    }
    assert sc.ratios
    for key, stated in sc.ratios.items():
        assert computed[key] == pytest.approx(stated, abs=0.01), key
