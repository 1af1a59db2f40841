"""Unit tests of fish_controller.trajectories (reference curves, Eq 15, Eq 17, r_d)."""

from __future__ import annotations

import math
import re
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import quad, solve_ivp

from fish_controller.trajectories import (
    CloverleafTrajectory,
    CsvTrajectory,
    RefSample,
    SineTrajectory,
    SpiralTrajectory,
    Trajectory,
    check_feasible,
    make_trajectory,
)
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError

pytestmark = pytest.mark.unit

SPEED = 0.08  # m/s, the module default path speed


# --- helpers -------------------------------------------------------------------------------
def _smooth_xy(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A smooth test path (about 0.1 m/s) used to write CSV files."""
    return 0.1 * t + 0.3 * np.sin(0.2 * t), 0.5 * np.cos(0.15 * t)


def _write_csv(path: Path, t: np.ndarray) -> Path:
    x, y = _smooth_xy(t)
    path.write_text(
        "t,x,y\n"
        + "".join(
            f"{a!r},{b!r},{c!r}\n"
            for a, b, c in zip(t.tolist(), x.tolist(), y.tolist(), strict=True)
        )
    )
    return path


@pytest.fixture
def csv_traj(tmp_path: Path) -> CsvTrajectory:
    return CsvTrajectory(_write_csv(tmp_path / "ref.csv", np.arange(0.0, 60.01, 0.5)))


def _analytic() -> list[Trajectory]:
    return [
        SineTrajectory(t_max=200.0),
        SpiralTrajectory(t_max=200.0),
        CloverleafTrajectory(t_max=200.0),
        SineTrajectory(
            amplitude=0.7, speed=0.12, tau0=0.4, origin=(2.0, -1.0), rotation=0.9, t_max=200.0
        ),
    ]


def _bad_csv(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.csv"
    p.write_text(text)
    return p


_GOOD_ROWS = "".join(f"{0.5 * i},{0.05 * i},{0.01 * i * i}\n" for i in range(8))


# --- derivatives ---------------------------------------------------------------------------
@pytest.mark.parametrize("traj", _analytic(), ids=lambda tr: f"{tr.name}")
def test_analytic_derivatives_match_central_differences(traj: Trajectory) -> None:
    ts = np.array([0.05, 3.3, 17.77, 41.0, 88.8, 150.25, 199.0])
    h = 0.01
    for t in ts:
        lo, mid, hi = traj.sample(t - h), traj.sample(t), traj.sample(t + h)
        for name_lo, name_hi, name_d in (
            ("p", "p", "dp"),
            ("dp", "dp", "ddp"),
            ("ddp", "ddp", "dddp"),
        ):
            fd = (getattr(hi, name_hi) - getattr(lo, name_lo)) / (2 * h)
            exact = getattr(mid, name_d)
            scale = np.max(np.abs(exact)) + 1e-12
            assert_allclose(
                fd, exact, rtol=1e-5, atol=1e-5 * scale, err_msg=f"{traj.name} {name_d} at t={t}"
            )


def test_csv_derivatives_match_central_differences(csv_traj: CsvTrajectory) -> None:
    h = 1e-3
    for t in (0.01, 7.3, 20.0, 33.33, 59.99):  # 20.0 lies on a data point
        lo, mid, hi = csv_traj.sample(t - h), csv_traj.sample(t), csv_traj.sample(t + h)
        assert_allclose((hi.p - lo.p) / (2 * h), mid.dp, rtol=1e-6, atol=1e-9)
        assert_allclose((hi.dp - lo.dp) / (2 * h), mid.ddp, rtol=1e-5, atol=1e-8)
        assert_allclose((hi.ddp - lo.ddp) / (2 * h), mid.dddp, rtol=1e-4, atol=1e-7)


def test_csv_spline_interpolates_the_file_and_its_derivatives(csv_traj: CsvTrajectory) -> None:
    t = np.arange(0.0, 60.01, 0.5)
    x, y = _smooth_xy(t)
    p, _, _, _ = csv_traj.sample_array(t)
    assert_allclose(p, np.column_stack([x, y]), atol=1e-12)
    # between the points the quintic spline follows the smooth function and its derivatives
    s = csv_traj.sample(30.25)
    tt = 30.25
    assert_allclose(
        s.dp, [0.1 + 0.06 * math.cos(0.2 * tt), -0.075 * math.sin(0.15 * tt)], atol=1e-6
    )
    assert_allclose(
        s.ddp, [-0.012 * math.sin(0.2 * tt), -0.01125 * math.cos(0.15 * tt)], atol=1e-5
    )


@pytest.mark.parametrize("traj", _analytic(), ids=lambda tr: f"{tr.name}")
def test_sample_array_equals_sample(traj: Trajectory) -> None:
    ts = np.linspace(0.0, 180.0, 37)
    arrays = traj.sample_array(ts)
    for i, t in enumerate(ts):
        s = traj.sample(t)
        for arr, vec in zip(arrays, (s.p, s.dp, s.ddp, s.dddp), strict=True):
            assert_allclose(arr[i], vec, rtol=1e-12, atol=1e-14)


def test_csv_sample_array_equals_sample(csv_traj: CsvTrajectory) -> None:
    ts = np.linspace(0.0, 60.0, 41)
    arrays = csv_traj.sample_array(ts)
    for i, t in enumerate(ts):
        s = csv_traj.sample(t)
        for arr, vec in zip(arrays, (s.p, s.dp, s.ddp, s.dddp), strict=True):
            assert_allclose(arr[i], vec, rtol=1e-12, atol=1e-14)


# --- time scaling --------------------------------------------------------------------------
@pytest.mark.parametrize("traj", _analytic(), ids=lambda tr: f"{tr.name}")
def test_constant_path_speed(traj: Trajectory) -> None:
    _, dp, _, _ = traj.sample_array(np.linspace(0.0, 400.0, 2001))  # beyond t_max=200 too
    assert_allclose(np.hypot(dp[:, 0], dp[:, 1]), traj.path_speed, rtol=0, atol=1e-9)
    assert traj.speed(123.4) == pytest.approx(traj.path_speed, abs=1e-12)


def test_sine_position_matches_independent_arclength_parametrisation() -> None:
    a = 1.0
    traj = SineTrajectory(amplitude=a, speed=SPEED)
    for t in (10.0, 97.3, 250.0, 599.0):
        tau = traj.tau(t)
        arc, _ = quad(
            lambda x: a * math.sqrt(1.0 + math.cos(x) ** 2), 0.0, tau, epsabs=1e-13, epsrel=1e-13
        )
        assert arc == pytest.approx(SPEED * t, abs=1e-9)
        assert_allclose(traj.sample(t).p, [a * tau, a * math.sin(tau)], atol=1e-12)


@pytest.mark.parametrize(
    ("traj", "dc"),
    [
        (
            SpiralTrajectory(r0=1.5, k=1.125, speed=0.1, tau0=0.3),
            lambda x: math.hypot(1.5 + 1.125 * x, 1.125),
        ),
        (
            CloverleafTrajectory(radius=4.0),
            lambda x: 4.0 * math.hypot(math.sin(2 * x), 2 * math.cos(2 * x)),
        ),
        (SineTrajectory(amplitude=0.6, tau0=-1.0), lambda x: 0.6 * math.hypot(1, math.cos(x))),
    ],
    ids=["spiral", "cloverleaf", "sine"],
)
def test_tau_matches_independent_ode_solution(
    traj: Trajectory, dc: Callable[[float], float]
) -> None:
    """tau(t) between and at the table nodes vs a tighter DOP853 solution of tau' = V/|c'|."""
    v = traj.path_speed
    sol = solve_ivp(
        lambda _t, y: [v / dc(y[0])],
        (0.0, 300.0),
        [traj.tau0],
        method="DOP853",
        rtol=1e-13,
        atol=1e-13,
        dense_output=True,
    )
    ts = np.linspace(0.0, 300.0, 1201)
    assert_allclose([traj.tau(t) for t in ts], sol.sol(ts)[0], rtol=0, atol=2e-10)


def test_table_extends_beyond_t_max() -> None:
    short = SineTrajectory(t_max=20.0)
    long = SineTrajectory(t_max=600.0)
    assert short.t_end == math.inf
    for t in (150.0, 35.0, 420.0):
        assert_allclose(short.sample(t).p, long.sample(t).p, atol=1e-9)
        assert_allclose(short.sample(t).dddp, long.sample(t).dddp, atol=1e-12)


# --- heading, yaw rate, curvature ----------------------------------------------------------
@pytest.mark.parametrize("traj", _analytic(), ids=lambda tr: f"{tr.name}")
def test_yaw_rate_is_derivative_of_heading(traj: Trajectory) -> None:
    h = 0.01
    for t in (2.0, 30.0, 75.5, 160.0):
        s = traj.sample(t)
        assert traj.heading(t) == pytest.approx(math.atan2(s.dp[1], s.dp[0]))
        dpsi = (traj.heading(t + h) - traj.heading(t - h) + math.pi) % (2 * math.pi) - math.pi
        assert traj.yaw_rate(t) == pytest.approx(dpsi / (2 * h), rel=1e-5, abs=1e-9)
        # unsigned Eq 15 curvature and signed yaw rate: |r_d| = C_d u_d
        assert abs(traj.yaw_rate(t)) == pytest.approx(traj.curvature(t) * traj.speed(t))


@pytest.mark.parametrize("a", [1.0, 0.5, 2.5])
def test_sine_curvature_at_crest_is_one_over_amplitude(a: float) -> None:
    traj = SineTrajectory(amplitude=a, speed=SPEED)
    arc, _ = quad(
        lambda x: a * math.sqrt(1.0 + math.cos(x) ** 2),
        0.0,
        math.pi / 2,
        epsabs=1e-13,
        epsrel=1e-13,
    )
    t_crest = arc / SPEED
    assert traj.sample(t_crest).p == pytest.approx([a * math.pi / 2, a], abs=1e-9)
    assert traj.curvature(t_crest) == pytest.approx(1.0 / a, rel=1e-8)
    assert traj.heading(t_crest) == pytest.approx(0.0, abs=1e-8)
    assert traj.yaw_rate(t_crest) == pytest.approx(-SPEED / a, rel=1e-8)  # right turn


def test_spiral_curvature_matches_archimedean_formula() -> None:
    r0, k = 1.5, 1.125
    traj = SpiralTrajectory(r0=r0, k=k)
    # default start: (r0^2 + 2 k^2) / (r0^2 + k^2)^1.5 = 0.725 1/m
    assert traj.curvature(0.0) == pytest.approx(0.7253, abs=1e-4)
    for t in (0.0, 40.0, 333.0):
        r = r0 + k * traj.tau(t)
        assert traj.curvature(t) == pytest.approx(
            (r * r + 2 * k * k) / (r * r + k * k) ** 1.5, rel=1e-9
        )


def test_cloverleaf_curvature_at_leaf_tip_is_five_over_radius() -> None:
    big_r = 4.0
    traj = CloverleafTrajectory(radius=big_r)  # tau0 = pi/8
    arc, _ = quad(
        lambda x: big_r * math.hypot(math.sin(2 * x), 2 * math.cos(2 * x)),
        math.pi / 8,
        math.pi / 4,
        epsabs=1e-13,
        epsrel=1e-13,
    )
    t_tip = arc / SPEED
    assert traj.tau(t_tip) == pytest.approx(math.pi / 4, abs=2e-10)
    assert traj.curvature(t_tip) == pytest.approx(5.0 / big_r, rel=1e-8)


# --- placement -----------------------------------------------------------------------------
@pytest.mark.parametrize("cls", [SineTrajectory, SpiralTrajectory, CloverleafTrajectory])
def test_starts_at_origin_and_rotation_rotates_everything(cls: type) -> None:
    origin, rot = (3.0, -2.0), 0.7
    base = cls()
    moved = cls(origin=origin, rotation=rot)
    assert_allclose(base.sample(0.0).p, [0.0, 0.0], atol=1e-15)
    assert_allclose(moved.sample(0.0).p, origin, atol=1e-15)
    rmat = np.array([[math.cos(rot), -math.sin(rot)], [math.sin(rot), math.cos(rot)]])
    assert_allclose(moved.sample(0.0).dp, rmat @ base.sample(0.0).dp, atol=1e-15)
    assert moved.heading(0.0) == pytest.approx(base.heading(0.0) + rot)
    b, m = base.sample(55.0), moved.sample(55.0)
    assert_allclose(m.p, np.asarray(origin) + rmat @ b.p, atol=1e-12)
    assert_allclose(m.ddp, rmat @ b.ddp, atol=1e-15)
    assert_allclose(m.dddp, rmat @ b.dddp, atol=1e-15)


def test_sine_starts_along_x_with_paper_heading() -> None:
    s = SineTrajectory().sample(0.0)
    # c'(0) = (a, a): psi_d(0) = atan(cos 0) = pi/4, as the paper's eta_d = [t, sin t, atan(cos t)]
    assert math.atan2(s.dp[1], s.dp[0]) == pytest.approx(math.pi / 4)
    assert isinstance(s, RefSample) and s.t == 0.0


def test_csv_origin_and_rotation(tmp_path: Path) -> None:
    f = _write_csv(tmp_path / "r.csv", np.arange(0.0, 10.01, 0.5))
    raw = CsvTrajectory(f)
    moved = CsvTrajectory(f, origin=[1.0, 2.0], rotation=math.pi / 2)
    assert_allclose(raw.sample(0.0).p, [0.0, 0.5], atol=1e-15)  # file coordinates kept
    assert_allclose(moved.sample(0.0).p, [1.0, 2.0], atol=1e-15)
    r0, m0 = raw.sample(4.2), moved.sample(4.2)
    assert_allclose(m0.dp, [-r0.dp[1], r0.dp[0]], atol=1e-15)
    assert_allclose(m0.p - [1.0, 2.0], [-(r0.p[1] - 0.5), r0.p[0]], atol=1e-12)
    assert raw.t0 == 0.0 and raw.t_end == 10.0


# --- factory -------------------------------------------------------------------------------
def test_make_trajectory_builds_each_type(tmp_path: Path) -> None:
    f = _write_csv(tmp_path / "ref.csv", np.arange(0.0, 10.01, 0.5))
    sine = make_trajectory({"type": "sine", "amplitude": 0.8, "speed": 0.1, "origin": [1, 2]})
    assert isinstance(sine, SineTrajectory) and sine.amplitude == 0.8
    assert_allclose(sine.sample(0.0).p, [1.0, 2.0])
    assert isinstance(make_trajectory({"type": "spiral", "k": 0.9}), SpiralTrajectory)
    assert isinstance(make_trajectory({"type": "cloverleaf", "radius": 5}), CloverleafTrajectory)
    csv_t = make_trajectory({"type": "csv", "path": "ref.csv"}, base_dir=tmp_path)
    assert isinstance(csv_t, CsvTrajectory) and csv_t.t_end == 10.0
    assert make_trajectory({"type": "csv", "path": str(f)}).name == "csv"


def test_make_trajectory_unknown_type() -> None:
    # (issue 9 added the path family: figure_eight, figure_eight_circles, lawnmower, ...)
    with pytest.raises(
        FishConfigError, match=r"'zigzag'.*allowed: cloverleaf, csv, .*sine, spiral"
    ):
        make_trajectory({"type": "zigzag"})


def test_make_trajectory_missing_type() -> None:
    with pytest.raises(FishConfigError, match="no 'type'"):
        make_trajectory({"speed": 0.1})


def test_make_trajectory_unknown_key() -> None:
    with pytest.raises(FishConfigError, match=r"'ampl'.*'sine'.*allowed: amplitude, origin"):
        make_trajectory({"type": "sine", "ampl": 1.0})


# --- bad parameters ------------------------------------------------------------------------
def test_negative_speed_rejected() -> None:
    with pytest.raises(FishConfigError, match=r"speed must be a finite number > 0 m/s, got -0.1"):
        SineTrajectory(speed=-0.1)


def test_nan_rejected() -> None:
    with pytest.raises(FishConfigError, match=r"radius must be a finite number > 0 m, got nan"):
        CloverleafTrajectory(radius=float("nan"))


def test_non_numeric_parameter_rejected() -> None:
    with pytest.raises(FishConfigError, match=r"k must be .*got '1.0'"):
        make_trajectory({"type": "spiral", "k": "1.0"})


def test_bad_origin_rejected() -> None:
    with pytest.raises(FishConfigError, match=r"origin must have 2 entries"):
        SpiralTrajectory(origin=[1.0, 2.0, 3.0])


def test_negative_time_rejected() -> None:
    with pytest.raises(FishConfigError, match=r"t=-1.0 s, valid range \[0, inf\)"):
        SineTrajectory().sample(-1.0)


# --- bad CSV files -------------------------------------------------------------------------
def test_csv_missing_file(tmp_path: Path) -> None:
    with pytest.raises(FishConfigError, match="file not found"):
        CsvTrajectory(tmp_path / "nope.csv")


def test_csv_wrong_header(tmp_path: Path) -> None:
    f = _bad_csv(tmp_path, "time,x,y\n" + _GOOD_ROWS)
    with pytest.raises(FishConfigError, match=r"header is 'time,x,y', expected exactly 't,x,y'"):
        CsvTrajectory(f)


def test_csv_non_monotone_time(tmp_path: Path) -> None:
    rows = _GOOD_ROWS.splitlines()
    rows[4] = "1.0,0.2,0.16"  # data row 5 = line 6; previous t is 1.5
    f = _bad_csv(tmp_path, "t,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(FishConfigError, match=r"line 6: t=1.0 s is not greater than .* t=1.5 s"):
        CsvTrajectory(f)


def test_csv_too_short(tmp_path: Path) -> None:
    f = _bad_csv(tmp_path, "t,x,y\n" + "".join(_GOOD_ROWS.splitlines(True)[:5]))
    with pytest.raises(FishConfigError, match=r"5 data rows, need at least 6"):
        CsvTrajectory(f)


def test_csv_non_numeric_cell(tmp_path: Path) -> None:
    rows = _GOOD_ROWS.splitlines()
    rows[2] = "1.0,abc,0.04"
    f = _bad_csv(tmp_path, "t,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(FishConfigError, match=r"line 4, column 'x': 'abc' is not a number"):
        CsvTrajectory(f)


def test_csv_non_finite_cell(tmp_path: Path) -> None:
    rows = _GOOD_ROWS.splitlines()
    rows[3] = "1.5,0.15,inf"
    f = _bad_csv(tmp_path, "t,x,y\n" + "\n".join(rows) + "\n")
    with pytest.raises(FishConfigError, match=r"line 5, column 'y': 'inf' is not finite"):
        CsvTrajectory(f)


def test_csv_sampled_outside_its_time_range(csv_traj: CsvTrajectory) -> None:
    with pytest.raises(FishConfigError, match=r"t=60.5 s, outside its time range \[0.0, 60.0\]"):
        csv_traj.sample(60.5)


# --- feasibility ---------------------------------------------------------------------------
def test_check_feasible_passes_gentle_sine() -> None:
    check_feasible(
        SineTrajectory(amplitude=1.0), duration=120.0, max_curvature=1.5, max_speed=0.15
    )


def test_check_feasible_rejects_tight_sine_at_first_offending_time() -> None:
    traj = SineTrajectory(amplitude=0.5)  # crest curvature 2 1/m
    with pytest.raises(InfeasibleTrajectoryError) as err:
        check_feasible(traj, duration=60.0, max_curvature=1.5, max_speed=0.15)
    msg = str(err.value)
    m = re.fullmatch(
        r"trajectory 'sine' infeasible at t=(\d+\.\d\d) s: curvature ([\d.]+) 1/m > limit "
        r"1\.5 1/m \(Eq 15, minimum turning radius 0\.667 m\)",
        msg,
    )
    assert m, msg
    t_bad, kappa = float(m.group(1)), float(m.group(2))
    assert kappa == pytest.approx(traj.curvature(t_bad), rel=1e-2)
    assert traj.curvature(t_bad) > 1.5 >= traj.curvature(t_bad - 0.01)
    arc, _ = quad(lambda x: 0.5 * math.sqrt(1.0 + math.cos(x) ** 2), 0.0, math.pi / 2)
    assert 0.0 < t_bad < arc / SPEED  # before the first crest


def test_check_feasible_rejects_too_fast() -> None:
    with pytest.raises(
        InfeasibleTrajectoryError,
        match=r"^trajectory 'spiral' infeasible at t=0\.00 s: speed 0\.2 m/s > "
        r"limit 0\.15 m/s$",
    ):
        check_feasible(
            SpiralTrajectory(speed=0.2), duration=30.0, max_curvature=1.5, max_speed=0.15
        )


def test_check_feasible_rejects_standstill(tmp_path: Path) -> None:
    t = np.arange(0.0, 20.01, 0.5)
    f = tmp_path / "stop.csv"  # x = c (t - 10)^3 comes to rest at t = 10 s
    x = 4e-4 * (t - 10.0) ** 3  # speed 1.2e-3 (t - 10)^2 <= 0.12 m/s, < 1e-3 m/s from 9.09 s
    f.write_text(
        "t,x,y\n"
        + "".join(f"{a!r},{b!r},0.0\n" for a, b in zip(t.tolist(), x.tolist(), strict=True))
    )
    with pytest.raises(
        InfeasibleTrajectoryError, match=r"at t=9\.\d\d s: speed .* m/s < minimum 0\.001 m/s"
    ):
        check_feasible(CsvTrajectory(f), duration=20.0, max_curvature=1.5, max_speed=0.15)


def test_check_feasible_duration_beyond_csv(csv_traj: CsvTrajectory) -> None:
    with pytest.raises(FishConfigError, match=r"\[0.0, 60.0\] s.*run \[0, 61.0\] s"):
        check_feasible(csv_traj, duration=61.0, max_curvature=1.5, max_speed=0.15)


def test_check_feasible_rejects_bad_limit() -> None:
    with pytest.raises(FishConfigError, match=r"max_curvature must be .* > 0 1/m, got -1.0"):
        check_feasible(SineTrajectory(), duration=10.0, max_curvature=-1.0, max_speed=0.15)


@pytest.mark.parametrize(
    "spec",
    [
        {"type": "sine", "amplitude": 1.3, "speed": 0.07},
        {"type": "spiral", "r0": 1.2, "k": 0.9, "speed": 0.08},
    ],
)
def test_tau_table_cache_gives_the_solved_table(
    spec: dict, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The first tau-table chunk comes from a disk cache once solved (issue 13): the same
    floats as solving, one file per curve, a damaged file solved again."""
    monkeypatch.setenv("FISH_CACHE_DIR", str(tmp_path))
    first = make_trajectory(dict(spec))
    (path,) = tmp_path.glob("tau-*.npy")
    again = make_trajectory(dict(spec))
    np.testing.assert_array_equal(again._tau_nodes, first._tau_nodes)
    np.testing.assert_array_equal(again._coef, first._coef)
    other = make_trajectory({**spec, "speed": spec["speed"] + 0.01})
    assert len(list(tmp_path.glob("tau-*.npy"))) == 2
    assert not np.array_equal(other._tau_nodes[:10], first._tau_nodes[:10])
    path.write_bytes(b"damaged")
    third = make_trajectory(dict(spec))
    np.testing.assert_array_equal(third._tau_nodes, first._tau_nodes)
    ts = np.linspace(0.0, 900.0, 77)  # past the first chunk too (extended by the solver)
    for a, b in zip(third.sample_array(ts), first.sample_array(ts), strict=True):
        np.testing.assert_array_equal(a, b)
