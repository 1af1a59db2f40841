"""The gain rule (issue 11): defaults carried to another fish by the ratios they were sized on."""

from __future__ import annotations

import pytest

from fish_controller.asmc import InverseSlidingModeGains
from fish_controller.gain_rule import (
    capped_switching_gains,
    fish_properties,
    lateral_zero,
    rescaled_gains,
)
from fish_controller.guidance import GuidanceGains
from fish_plant.params import load_fish_params
from fish_plant.variants import list_variants, variant_path
from fish_system.ros_params import gains_of, node_values, run_parameters
from fish_system.scenario import load_scenario

pytestmark = pytest.mark.unit


def test_nominal_fish_keeps_the_defaults() -> None:
    p = load_fish_params()
    assert rescaled_gains(p, p) == {}


def test_nominal_properties_match_the_gain_comments() -> None:
    props = fish_properties(load_fish_params())
    assert props.yaw_bandwidth == pytest.approx(2.8, rel=0.02)  # "open loop 2.8 1/s"
    assert props.surge_bandwidth == pytest.approx(0.27, rel=0.05)  # "open loop 0.27 1/s"
    assert props.surge_authority == pytest.approx(0.022, rel=0.02)
    assert props.yaw_authority == pytest.approx(0.18, rel=0.02)
    assert lateral_zero(load_fish_params()) == pytest.approx(0.34, rel=0.03)


def test_fin_force_scales_the_switching_gains_in_proportion() -> None:
    nominal = load_fish_params()
    strong = load_fish_params(variant_path("fin_x6"))
    g = rescaled_gains(strong, nominal)
    s = InverseSlidingModeGains()
    assert g["c2_u"] == pytest.approx(6.0 * s.c2_u, rel=1e-9)
    # the yaw switching gain meets the beat-delay bound first (next test)
    assert g["c2_r"] == pytest.approx(g["phi_r"] / fish_properties(strong).beat_delay, rel=1e-9)
    assert g["c2_r"] < 6.0 * s.c2_r
    assert g["h_r"] == pytest.approx(s.h_r, rel=1e-9)  # yaw damping and inertia unchanged
    assert g["u_max"] > 2.0 * GuidanceGains().u_max  # cruises at 0.31 m/s


def test_switching_gains_stay_within_the_beat_delay_bound() -> None:
    nominal = load_fish_params()
    props = fish_properties(nominal)
    assert props.beat_delay == pytest.approx(0.23, rel=0.02)  # half a 2.2 Hz beat
    s = InverseSlidingModeGains()
    assert s.c2_r * props.beat_delay / s.phi_r == pytest.approx(0.46, rel=0.02)
    strong = load_fish_params(variant_path("fin_x6"))
    assert fish_properties(strong).beat_delay == pytest.approx(0.56, rel=0.02)  # a 0.9 Hz beat
    bound = {"fin_x6", "damping_x6", "stiff_x6"}
    for v in list_variants():
        g = rescaled_gains(v.params(), nominal)
        if not g:
            continue
        delay = fish_properties(v.params()).beat_delay
        for axis in ("u", "r"):
            overshoot = g[f"c2_{axis}"] * delay / g[f"phi_{axis}"]
            assert overshoot <= 1.0 + 1e-9, (v.name, axis, overshoot)
        binds = g["c2_r"] * delay / g["phi_r"] > 1.0 - 1e-9
        assert binds == (v.name in bound), v.name
        capped = capped_switching_gains(v.params(), nominal)
        assert set(capped) == ({"c2_r"} if binds else set()), (v.name, capped)
        if binds:
            assert capped["c2_r"] > g["c2_r"]
    assert capped_switching_gains(nominal, nominal) == {}


def test_lookahead_never_shrinks_below_the_heading_loop_limit() -> None:
    nominal = load_fish_params()
    g = rescaled_gains(load_fish_params(variant_path("stiff_x6")), nominal)
    assert g["lookahead"] >= GuidanceGains().lookahead
    slow_yaw = rescaled_gains(load_fish_params(variant_path("inertia_x1.5")), nominal)
    assert slow_yaw["k_psi"] < GuidanceGains().k_psi
    assert slow_yaw["lookahead"] > GuidanceGains().lookahead


def test_rule_is_applied_where_the_run_parameters_are_written() -> None:
    fish = variant_path("fin_x6")
    scenario = load_scenario("sine").with_overrides(params_file=fish, plant_params_file=fish)
    gains = gains_of(node_values(run_parameters(scenario), "controller"))
    assert gains["c2_u"] == pytest.approx(6.0 * InverseSlidingModeGains().c2_u, rel=1e-9)
    own = load_scenario("sine").with_overrides(params_file=fish, gains={"c2_u": 0.01})
    assert gains_of(node_values(run_parameters(own), "controller"))["c2_u"] == 0.01
    mpc = gains_of(node_values(run_parameters(scenario, controller="dob_mpc"), "controller"))
    assert "c2_u" not in mpc  # the baselines keep their own gains
