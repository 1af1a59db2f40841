"""Issue 9: the manoeuvring envelope against long exact-plant runs, the path check, the family."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from fish_controller.feasibility import (
    Retimed,
    check_envelope,
    envelope_violation,
    max_curvature_at,
)
from fish_controller.path_family import family
from fish_controller.trajectories import CurvatureTrajectory, make_trajectory
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_plant.envelope import (
    ManoeuvringEnvelope,
    cache_key,
    code_fingerprint,
    compute_fish_envelope,
    fish_envelope,
    manoeuvring_envelope,
)
from fish_plant.params import FishParams
from fish_plant.plant import ExactPlant
from fish_system.closed_loop import build_system, retime_scenario
from fish_system.scenario import load_scenario, scenario_from_dict

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def env() -> ManoeuvringEnvelope:
    return manoeuvring_envelope(FishParams())


def _long_run(freq: float, bias: float, seconds: float = 80.0) -> tuple[float, float]:
    """Beat-averaged (u, |r|) after a long exact-plant run from rest (independent start)."""
    p = FishParams()
    plant = ExactPlant(p)
    s = plant.initial_state([0, 0, 0], [0.0, 0.0, 0.0], freq0=freq, bias0=bias)
    us, rs = [], []
    n = int(seconds / 0.01)
    n_avg = int(round(20.0 / (freq * 0.01)))  # twenty whole beats
    for k in range(n):
        s = plant.step(s, (freq, bias), np.zeros(3), np.zeros(2), 0.01)
        if k >= n - n_avg:
            us.append(s.x[3])
            rs.append(s.x[5])
    return float(np.mean(us)), abs(float(np.mean(rs)))


@pytest.mark.slow
@pytest.mark.parametrize(("i", "j"), [(5, 4), (2, 4), (3, 2)])
def test_envelope_points_match_long_runs(env: ManoeuvringEnvelope, i: int, j: int) -> None:
    u, r = _long_run(float(env.freqs[i]), float(env.biases[j]))
    assert env.u[i, j] == pytest.approx(u, rel=0.02)
    assert env.r[i, j] == pytest.approx(r, rel=0.03, abs=1e-4)


def test_turn_radius_grows_as_the_fish_slows(env: ManoeuvringEnvelope) -> None:
    radius = np.hypot(env.u[:, -1], env.v[:, -1]) / env.r[:, -1]  # full bias, over f
    assert np.all(np.diff(radius) < 0.0)  # faster -> tighter
    assert radius[-1] == pytest.approx(0.93, abs=0.05)  # Eq 15's xi_0 (docs/design.md)
    assert max_curvature_at(env, 0.05) < 0.6 * max_curvature_at(env, 0.08)


def test_envelope_cache_round_trip(env: ManoeuvringEnvelope) -> None:
    again = ManoeuvringEnvelope.from_json(env.to_json())
    np.testing.assert_array_equal(again.u, env.u)
    assert again.fingerprint == env.fingerprint


def test_fish_envelope_disk_cache_equals_the_computation(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """fish_envelope's cache (issue 13): keyed by parameters and plant code, exact floats;
    a damaged file is computed again and rewritten."""
    monkeypatch.setenv("FISH_CACHE_DIR", str(tmp_path))
    params = FishParams(mass=3.9)  # not the nominal fish: nothing cached in this process
    fresh = compute_fish_envelope(params)
    fish_envelope.cache_clear()
    assert fish_envelope(params) == fresh
    (path,) = tmp_path.glob("fish-envelope-*.json")
    assert path.name == f"fish-envelope-{cache_key(params)}.json"
    assert code_fingerprint() in path.name
    fish_envelope.cache_clear()
    assert fish_envelope(params) == fresh  # from the file
    path.write_text("{not json")
    fish_envelope.cache_clear()
    assert fish_envelope(params) == fresh and json.loads(path.read_text())
    fish_envelope.cache_clear()


def test_refusal_names_time_demand_and_limit(env: ManoeuvringEnvelope) -> None:
    # a circle of 1.2 m at 0.05 m/s: inside Eq 15 (0.93 m), outside the slow fish's turns
    knots = [[0.0, 0.0], [1.0, 0.0], [2.0, 1 / 1.2], [30.0, 1 / 1.2]]
    tight = CurvatureTrajectory(knots, speed=0.05)
    with pytest.raises(InfeasibleTrajectoryError, match=r"t=\d+\.\d\d s: turn demand .* limit"):
        check_envelope(tight, 0.0, 300.0, env)
    # the same circle at 0.09 m/s is inside
    assert envelope_violation(CurvatureTrajectory(knots, speed=0.09), 0.0, 300.0, env) is None


def test_retime_stretches_a_path_that_is_too_fast(env: ManoeuvringEnvelope) -> None:
    fast = make_trajectory({"type": "racetrack", "straight": 4.0, "radius": 3.0, "speed": 0.13})
    with pytest.raises(InfeasibleTrajectoryError, match=r"speed demand .* --retime would fly"):
        check_envelope(fast, 0.0, 200.0, env)
    slow = Retimed(fast, 1.5)
    assert envelope_violation(slow, 0.0, 300.0, env) is None
    np.testing.assert_allclose(slow.sample(30.0).dp, fast.sample(20.0).dp / 1.5)


@pytest.mark.parametrize(
    "spec",
    [
        {"type": "figure_eight", "length": 9.0, "width": 6.0, "speed": 0.08},
        {"type": "figure_eight_circles", "radius": 3.0, "speed": 0.07},
        {"type": "racetrack", "straight": 4.0, "radius": 2.5, "speed": 0.08},
        {"type": "lawnmower", "leg": 5.0, "radii": [2.0, 2.5], "speed": 0.07},
        {"type": "random", "seed": 4, "max_curvature": 0.3, "speed": 0.06},
    ],
)
def test_family_derivatives_are_consistent(spec: dict) -> None:
    tr = make_trajectory(spec)
    h = 0.01
    ts = np.arange(0.0, 150.0, h)
    p, dp, ddp, dddp = tr.sample_array(ts)
    for lo, hi in ((p, dp), (dp, ddp), (ddp, dddp)):
        fd = np.gradient(lo, h, axis=0)[2:-2]
        np.testing.assert_allclose(fd, hi[2:-2], atol=2e-6)
    np.testing.assert_allclose(np.hypot(dp[:, 0], dp[:, 1]), spec["speed"], rtol=1e-9)
    one = tr.sample(42.42)
    i = int(round(42.42 / h))
    np.testing.assert_allclose(one.p, tr.sample_array([42.42])[0][0])
    assert np.hypot(*(one.p - p[i])) < 0.01


@pytest.mark.parametrize(
    "spec",
    [
        {"type": "racetrack", "straight": 4.0, "radius": 2.5, "speed": 0.08},
        {"type": "random", "seed": 4, "max_curvature": 0.3, "speed": 0.06},
        {"type": "random", "seed": 11, "max_curvature": 0.5, "speed": 0.09},
    ],
)
def test_scalar_sample_is_bit_identical_to_the_array_form(spec: dict) -> None:
    """The scalar CurvatureTrajectory.sample (issue 13) equals sample_array bit for bit:
    random times, every knot, and past the path's end (the constant-curvature tail)."""
    tr = make_trajectory(spec)
    assert isinstance(tr, CurvatureTrajectory)
    end = tr.length / tr.path_speed
    rng = np.random.default_rng(7)
    ts = [*rng.uniform(0.0, 1.3 * end, 2000), *(np.asarray(tr._ks) / tr.path_speed), end, 0.0]
    for t in ts:
        tr._last_sample = None
        one = tr.sample(float(t))
        arrays = tr.sample_array([t])
        for got, want in zip((one.p, one.dp, one.ddp, one.dddp), arrays, strict=True):
            assert np.array_equal(got, want[0]), (t, got, want[0])
    assert tr.sample(float(ts[0])) is tr.sample(float(ts[0]))  # the last sample, kept
    with pytest.raises(FishConfigError, match="before t=0 s or at NaN"):
        tr.sample(-1.0)


def test_racetrack_turns_by_pi_per_half_circle() -> None:
    tr = make_trajectory({"type": "racetrack", "straight": 4.0, "radius": 2.0, "speed": 0.08})
    length = 4.0 + 0.6 + (math.pi - 0.5 * 0.6) * 2.0 + 0.6  # straight, ramps, arc, ramp
    a = tr.sample(0.0).dp
    b = tr.sample(length / 0.08 + 1.0).dp  # on the next straight
    assert np.dot(a, b) / (np.hypot(*a) * np.hypot(*b)) == pytest.approx(-1.0, abs=1e-6)


def test_random_family_members_are_inside_the_envelope(env: ManoeuvringEnvelope) -> None:
    members = family(env, 0.02, yaw_margin=0.59, n_random=20)
    randoms = [m for m in members if m.name.startswith("random")]
    assert len(randoms) == 20 and len({m.spec["seed"] for m in randoms}) == 20
    cur = lambda t: np.array([0.0, -0.02])  # noqa: E731
    for m in randoms:
        tr = make_trajectory(m.spec)
        assert envelope_violation(tr, 0.0, m.duration, env, cur, yaw_margin=0.59) is None, m


def test_retime_scenario_flies_a_too_fast_path_slower() -> None:
    """``fish-run --retime``: a racetrack at 0.13 m/s (above the 0.11 m/s limit through the
    sine's current) is stretched until the envelope accepts it, and says by how much."""
    d = load_scenario("sine").to_dict()
    d["trajectory"] = {"type": "racetrack", "straight": 4.0, "radius": 3.0, "speed": 0.13}
    sc = scenario_from_dict(d)
    with pytest.raises(InfeasibleTrajectoryError, match=r"speed .* > limit"):
        build_system(sc)
    retimed, factor = retime_scenario(sc)
    assert factor is not None and factor > 1.0
    assert retimed.trajectory["time_scale"] == factor
    system = build_system(retimed)  # accepted now
    assert system.trajectory.speed(1.0) == pytest.approx(0.13 / factor)
    same, none = retime_scenario(load_scenario("sine"))
    assert none is None and same == load_scenario("sine")
