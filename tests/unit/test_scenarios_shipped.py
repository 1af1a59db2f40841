"""The shipped scenarios are as demanding as the paper's (issue #2, item 9), and say so."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fish_plant.envelope import fish_envelope
from fish_system.ros_params import check_trajectory
from fish_system.scenario import list_scenarios, load_scenario

pytestmark = pytest.mark.unit

SCORED = ("sine", "spiral", "cloverleaf")


def measured_ratios(name: str) -> dict[str, float]:
    sc = load_scenario(name)
    params = sc.fish_params()
    env = fish_envelope(params)
    traj = sc.build_trajectory()
    check_trajectory(traj, sc.duration, params)
    ts = np.arange(0.0, sc.duration, 0.05)
    speed = max(traj.speed(t) for t in ts)
    kappa = max(traj.curvature(t) for t in ts)
    inj = sc.build_injector()
    amp = inj.max_force_amplitude()
    cur = np.array(inj.evaluate(sc.duration / 2, 0.0).current_world)
    # mean path direction over the run
    p0, p1 = traj.sample(0.0).p, traj.sample(sc.duration).p
    heading = (p1 - p0) / np.linalg.norm(p1 - p0)
    cos_along = abs(float(cur @ heading)) / max(float(np.linalg.norm(cur)), 1e-12)
    return {
        "ref_speed_over_cruise": speed / env.cruise_speed,
        "curvature_over_tightest": kappa / env.max_curvature,
        "wave_over_max_thrust": float(min(amp[0], amp[1])) / params.max_thrust,
        "current_over_ref_speed": float(np.linalg.norm(cur)) / speed,
        "cos_current_path": cos_along,
    }


def test_shipped_names() -> None:
    assert set(SCORED) <= set(list_scenarios())
    assert "tuning" in list_scenarios()


def test_default_is_as_demanding_as_the_paper() -> None:
    r = measured_ratios("sine")
    assert r["ref_speed_over_cruise"] >= 0.5, r
    assert r["curvature_over_tightest"] >= 0.3, r
    assert r["wave_over_max_thrust"] >= 0.2, r
    assert r["current_over_ref_speed"] >= 0.2, r
    # "not along the path": at least 60 degrees off the mean direction of the sine
    assert r["cos_current_path"] <= math.cos(math.radians(60.0)), r


@pytest.mark.parametrize("name", SCORED)
def test_stated_ratios_match_the_physics(name: str) -> None:
    sc = load_scenario(name)
    measured = measured_ratios(name)
    assert sc.ratios, f"{name} states no ratios"
    for key, stated in sc.ratios.items():
        assert measured[key] == pytest.approx(stated, abs=0.02), (key, stated, measured[key])


def test_tuning_scenario_differs_from_every_scored_one() -> None:
    tun = load_scenario("tuning")
    for name in SCORED:
        sc = load_scenario(name)
        assert tun.trajectory != sc.trajectory
        assert tun.disturbances != sc.disturbances
        assert tun.seed != sc.seed
