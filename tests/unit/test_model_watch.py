"""The model watch (issue 11): fires on a model-sized estimate, not on a wave."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from fish_controller.model_watch import (
    ModelWatch,
    ModelWatchConfig,
    ModelWatchState,
    YawDragError,
    run_model_watch,
    yaw_drag,
)
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params
from fish_plant.variants import scaled_params, variant_path
from fish_system.core_runner import run_core
from fish_system.scenario import load_scenario
from fish_system.variant_bench import bias_swings_per_minute

pytestmark = pytest.mark.unit
RATE = 100.0


def _run(
    d_hat: np.ndarray, fin: np.ndarray, tracking: np.ndarray | None = None
) -> ModelWatchState:
    t = np.arange(len(d_hat)) / RATE
    return run_model_watch(load_fish_params(), t, d_hat, fin, tracking=tracking)


def test_a_wave_of_the_shipped_size_does_not_fire() -> None:
    p = load_fish_params()
    t = np.arange(int(60 * RATE)) / RATE
    amp = np.array([0.22 * p.max_thrust, 0.02, 0.21 * p.c_t * p.max_thrust])
    d_hat = np.outer(np.sin(t), amp)
    fin = np.tile([2.5, 0.1], (len(t), 1))
    state = _run(d_hat, fin)
    assert state.fired_at is None
    assert max(state.peak) < 0.4


def test_a_model_sized_estimate_fires_after_start_and_hold() -> None:
    p = load_fish_params()
    n = int(30 * RATE)
    d_hat = np.tile([-0.6 * p.max_thrust, 0.0, 0.0], (n, 1))
    state = _run(d_hat, np.tile([2.5, 0.0], (n, 1)))
    cfg = ModelWatchConfig()
    assert state.fired_at is not None
    # the low-pass reaches the bound after -window ln(1 - bound / 0.6), then the hold
    reach = -cfg.window * math.log(1.0 - cfg.bound / 0.6)
    assert state.fired_at == pytest.approx(max(cfg.start, reach) + cfg.hold, abs=0.05)
    assert "surge estimate" in state.message and "fish-identify" in state.message


def test_saturation_counts_only_while_tracking() -> None:
    p = load_fish_params()
    n = int(40 * RATE)
    fin = np.tile([p.f_max, 0.0], (n, 1))
    d_hat = np.zeros((n, 3))
    assert _run(d_hat, fin, tracking=np.zeros(n, dtype=bool)).fired_at is None
    fired = _run(d_hat, fin, tracking=np.ones(n, dtype=bool))
    assert fired.fired_at is not None and "saturation" in fired.message
    # a saturated fin is also a path beyond the fish: the advice names both causes
    assert "of the time while tracking" in fired.message
    assert "--retime" in fired.message and "fish-identify" in fired.message


def test_once_fired_it_stays_fired() -> None:
    p = load_fish_params()
    watch = ModelWatch(p, RATE)
    s = ModelWatchState()
    for k in range(int(20 * RATE)):
        s = watch.step(s, k / RATE, np.array([p.max_thrust, 0.0, 0.0]), (2.0, 0.0))
    at = s.fired_at
    assert at is not None
    for k in range(int(20 * RATE), int(40 * RATE)):
        s = watch.step(s, k / RATE, np.zeros(3), (2.0, 0.0))
    assert s.fired_at == at


def test_config_is_validated() -> None:
    with pytest.raises(FishConfigError, match="window"):
        ModelWatchConfig(window=0.0)
    with pytest.raises(FishConfigError, match="bound"):
        ModelWatchConfig(bound=float("nan"))


def test_bias_swings_count_full_swings_only() -> None:
    t = np.arange(6000) / RATE  # 60 s
    bang = 0.8 * np.sign(np.sin(2 * np.pi * 0.1 * t))  # +-0.8 rad, 0.1 Hz: 12 swings / min
    assert bias_swings_per_minute(t, bang, np.pi / 4, 0.0) == pytest.approx(12.0, abs=1.5)
    assert bias_swings_per_minute(t, 0.5 * bang, np.pi / 4, 0.0) == 0.0  # never near a limit


@pytest.mark.slow
def test_core_engine_reports_the_watch_in_its_metrics(tmp_path: Path) -> None:
    sine = load_scenario("sine")
    slow = sine.with_overrides(duration=12.0, plant_params_file=variant_path("damping_x6"))
    fired = run_core(slow, tmp_path / "slow", progress=False)["model_watch"]
    assert fired["fired_at_s"] is not None and fired["fired_at_s"] <= 12.0
    assert "fish-identify" in fired["message"]
    quiet = run_core(sine.with_overrides(duration=12.0), tmp_path / "nominal", progress=False)
    assert quiet["model_watch"]["fired_at_s"] is None


# --- the bias's full swings (a measure, not a trigger) ------------------------------------------
def test_full_swings_are_counted_within_the_window_and_do_not_fire() -> None:
    p = load_fish_params()
    t = np.arange(int(40 * RATE)) / RATE
    bang = p.bias_max * np.sign(np.sin(2 * np.pi * t / 6.6))  # a swing every 3.3 s
    fin = np.column_stack([np.full(len(t), 2.5), 0.9 * bang])  # short of the saturation count
    state = _run(np.zeros((len(t), 3)), fin)
    assert state.peak_swings == 7  # 3.3 s apart: 7 swings span 19.8 s < 20 s
    assert state.fired_at is None
    slow = np.column_stack([np.full(len(t), 2.5), 0.9 * np.sign(np.sin(2 * np.pi * t / 50))])
    assert _run(np.zeros((len(t), 3)), slow).peak_swings == 1  # one swing at 25 s
    with pytest.raises(FishConfigError, match="swing_level"):
        ModelWatchConfig(swing_level=1.5)


@pytest.mark.slow
def test_core_metrics_report_the_bias_swings(tmp_path: Path) -> None:
    """damping_x0.5 on the nominal gains chatters its bias; the nominal fish's first 20 s not."""
    spiral = load_scenario("spiral").with_overrides(duration=20.0)
    weak = spiral.with_overrides(plant_params_file=variant_path("damping_x0.5"))
    chatter = run_core(weak, tmp_path / "weak", progress=False)["model_watch"]
    assert chatter["peak"]["bias_swings_in_window"] >= 3, chatter
    quiet = run_core(spiral, tmp_path / "nominal", progress=False)["model_watch"]
    assert quiet["peak"]["bias_swings_in_window"] <= 1, quiet


def test_variant_bench_retime_flies_a_refused_path_slower(tmp_path: Path) -> None:
    """variant_bench --retime (issue 11): a path outside a weak fish's own envelope is flown
    slower instead of refused, and the row says by how much."""
    from fish_plant.variants import list_variants
    from fish_system.variant_bench import fly

    v = {x.name: x for x in list_variants()}["fin_x0.5"]
    args = (v.name, v.path, v.max_deviation(), "dob_asmc", "identified", v.path, "sine", 20.0)
    refused = fly(*args, tmp_path)
    assert refused.refused and refused.retime_factor is None
    flown = fly(*args, tmp_path, retime=True)
    assert not flown.refused and flown.retime_factor is not None and flown.retime_factor > 1.0
    assert flown.final_mm is not None and math.isfinite(flown.final_mm)


@pytest.mark.slow
def test_the_swings_of_damping_x05_are_forced_by_the_wave(tmp_path: Path) -> None:
    """The bias swings of damping_x0.5 (above) vanish when the paths' 1 rad/s wave is removed
    (variant_bench --without wave): the wave forces them, the loop does not sustain them (no
    limit cycle; docs/bringing_up_a_fish.md)."""
    from fish_plant.variants import list_variants
    from fish_system.variant_bench import fly

    v = {x.name: x for x in list_variants()}["damping_x0.5"]
    args = (v.name, v.path, v.max_deviation(), "dob_asmc", "nominal", None, "sine", 40.0)
    forced = fly(*args, tmp_path)
    calm = fly(*args, tmp_path, without=("wave",))
    assert forced.bias_swings_per_min is not None and forced.bias_swings_per_min >= 5.0, forced
    assert calm.bias_swings_per_min == 0.0, calm
    assert calm.acquisition_s is not None and calm.rms_mm is not None, calm


def test_variant_bench_keys_the_identified_file_by_fish_and_code(tmp_path: Path) -> None:
    """An identified file of another fish (or of other code) under the same variant name is
    never reused: the bench's file name carries both fingerprints."""
    from fish_plant.variants import list_variants
    from fish_system.variant_bench import identified_path

    v = {x.name: x for x in list_variants()}
    a = identified_path(tmp_path, "x", load_fish_params(v["fin_x6"].path))
    b = identified_path(tmp_path, "x", load_fish_params(v["stiff_x6"].path))
    assert a != b and a.parent == b.parent == tmp_path / "identified"
    assert a == identified_path(tmp_path, "x", load_fish_params(v["fin_x6"].path))


# --- the yaw drag error (kappa_psi) -------------------------------------------------------------
def _weaving(t: float) -> np.ndarray:
    """A fish turning one way and the other at 0.05 rad/s, up to 0.04 rad/s (a sine path's
    bends: 0.46 of the tightest turn's 0.097 rad/s)."""
    return np.array([0.08, 0.003 * math.sin(0.05 * t), 0.04 * math.sin(0.05 * t)])


@pytest.mark.parametrize("kappa", [0.5, -0.5, 0.2])
def test_yaw_drag_error_is_the_regression_of_the_estimate_on_the_drag(kappa: float) -> None:
    """d_hat_psi = kappa N(nu) + a constant trim: the regression finds kappa where the fish
    turns. The ridge only shrinks it, by var / (var + ridge^2) with var the drag's variance
    within the 10 s window: a bend of 126 s period changes the drag little in 10 s (about
    16 % here)."""
    p = load_fish_params()
    est = YawDragError(p, RATE, ModelWatchConfig())
    for k in range(int(120 * RATE)):
        nu = _weaving(k / RATE)
        got = est.step(nu, kappa * yaw_drag(p, nu[1], nu[2]) + 2e-4, 2.0)
    assert 0.75 * abs(kappa) <= got * math.copysign(1.0, kappa) <= abs(kappa)


def test_yaw_drag_error_reads_zero_straight_and_small_in_a_wave() -> None:
    """Straight at constant speed: exactly 0 (no variation). Rolling in the sine scenario's
    1 rad/s yaw wave, the yaw rate following the torque with the inertia's lag: well below
    the bound, although the estimate and the drag are correlated at the wave."""
    p = load_fish_params()
    cfg = ModelWatchConfig()
    est = YawDragError(p, RATE, cfg)
    for _ in range(int(30 * RATE)):
        got = est.step(np.array([0.08, 0.0, 0.0]), 2e-4, 2.0)
    assert got == 0.0
    tau = p.m33 / p.n_r  # s, the yaw time constant
    worst = 0.0
    for k in range(int(90 * RATE)):
        t = k / RATE
        torque = 0.0013 * math.sin(t)  # N m
        r = torque / p.n_r / math.hypot(1.0, tau) * math.sin(t - math.atan(tau))
        worst = max(worst, abs(est.step(np.array([0.08, 0.0, r]), 2e-4 + torque, 2.0)))
    assert worst < 0.5 * cfg.drag_bound


def _watch_weaving(p_model: FishParams, p_fish: FishParams, seconds: float) -> ModelWatchState:
    """The watch on the model p_model while the estimate reports p_fish's yaw drag error."""
    t = np.arange(int(seconds * RATE)) / RATE
    nu = np.array([_weaving(x) for x in t])
    d_psi = np.array([yaw_drag(p_model, v[1], v[2]) - yaw_drag(p_fish, v[1], v[2]) for v in nu])
    d_hat = np.column_stack([np.zeros(len(t)), np.zeros(len(t)), d_psi])
    fin = np.tile([2.0, 0.1], (len(t), 1))
    return run_model_watch(p_model, t, d_hat, fin, nu=nu)


def test_the_watch_fires_on_a_yaw_drag_error_beyond_its_bound() -> None:
    """Half the yaw damping: fired after the regression's window and the hold, naming the
    signal, while the estimate itself stays below its own 40 % bound; 0.85 of it (kappa
    0.15, inside the bound): silent; without the velocity the same estimate fires nothing."""
    p = load_fish_params()
    cfg = ModelWatchConfig()
    half = _watch_weaving(p, scaled_params(p, {"yaw_damping": 0.5}), 40.0)
    assert half.fired_at is not None
    assert cfg.drag_window + cfg.hold <= half.fired_at <= 20.0
    assert "yaw drag error" in half.message and "fish-identify" in half.message
    assert "slow yaw torque" in half.message and "still water" in half.message  # both causes
    assert 0.4 <= half.peak[3] <= 0.5
    assert half.peak[1] < cfg.bound  # the estimate alone would not have told
    near = _watch_weaving(p, scaled_params(p, {"yaw_damping": 0.85}), 40.0)
    assert near.fired_at is None and 0.1 <= near.peak[3] <= 0.15
    t = np.arange(int(40 * RATE)) / RATE
    nu = np.array([_weaving(x) for x in t])
    d_psi = np.array([0.5 * yaw_drag(p, v[1], v[2]) for v in nu])
    blind = run_model_watch(
        p, t, np.column_stack([0 * t, 0 * t, d_psi]), np.tile([2.0, 0.1], (len(t), 1))
    )
    assert blind.fired_at is None and blind.peak[3] == 0.0
    with pytest.raises(FishConfigError, match="drag_window"):
        ModelWatchConfig(drag_window=0.0)
    with pytest.raises(FishConfigError, match="drag_ridge"):
        ModelWatchConfig(drag_ridge=0.0)  # a straight run would divide 0 by 0


@pytest.mark.slow
def test_core_watch_names_the_yaw_drag_error_of_damping_x05(tmp_path: Path) -> None:
    """damping_x0.5 flies the spiral on the nominal gains (within 1.5 % of the body length),
    and its estimate never reaches the 40 % bound; the yaw drag error names it within 20 s.
    The nominal fish over the same 20 s: silent, its yaw drag error below half the bound."""
    spiral = load_scenario("spiral").with_overrides(duration=20.0)
    weak = spiral.with_overrides(plant_params_file=variant_path("damping_x0.5"))
    fired = run_core(weak, tmp_path / "weak", progress=False)["model_watch"]
    assert fired["fired_at_s"] is not None and fired["fired_at_s"] <= 20.0, fired
    assert "yaw drag error" in fired["message"], fired
    quiet = run_core(spiral, tmp_path / "nominal", progress=False)["model_watch"]
    assert quiet["fired_at_s"] is None, quiet
    assert quiet["peak"]["yaw_drag_error"] < 0.5 * ModelWatchConfig().drag_bound, quiet
