"""Variant fish (issue 11): the shipped files, their factors, and the plant's own parameters."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from fish_msgs_py.errors import FishConfigError
from fish_plant.params import load_fish_params
from fish_plant.variants import list_variants, scaled_params, variant_path
from fish_system.closed_loop import build_system
from fish_system.ros_params import node_values, run_parameters, section
from fish_system.scenario import load_scenario, scenario_from_dict

pytestmark = pytest.mark.unit


def test_every_variant_loads_with_a_description_and_its_stated_factors() -> None:
    variants = list_variants()
    names = {v.name for v in variants}
    assert {"nominal", "fin_x0.5", "fin_x6", "damping_x0.5", "damping_x6", "stiff_x6"} <= names
    assert len(variants) >= 14
    nominal = load_fish_params()
    for v in variants:
        assert v.description and "\n" not in v.description
        p = v.params()
        expected = scaled_params(nominal, v.factors)
        for f in dataclasses.fields(p):
            if f.name.startswith("_") or f.name == "cruise_speed":
                continue
            assert math.isclose(getattr(p, f.name), getattr(expected, f.name), rel_tol=1e-12), (
                v.name,
                f.name,
            )


def test_the_set_spans_the_issue_ranges() -> None:
    factors = [v.factors for v in list_variants()]
    fin = [f.get("fin", 1.0) for f in factors]
    damping = [f.get("damping", 1.0) * f.get("surge_sway_damping", 1.0) for f in factors]
    inertia = [f.get("inertia", 1.0) for f in factors]
    c_t = [f.get("c_t", 1.0) for f in factors]
    assert min(fin) == 0.5 and max(fin) == 6.0
    assert min(damping) == 0.5 and max(damping) == 6.0
    assert min(inertia) == 0.8 and max(inertia) == 1.5
    assert min(c_t) == 0.5 and max(c_t) == 2.0


def test_nominal_variant_is_the_packaged_fish() -> None:
    nominal = load_fish_params()
    p = load_fish_params(variant_path("nominal"))
    assert math.isclose(p.thrust_efficiency, nominal.thrust_efficiency, rel_tol=1e-12)
    assert p.max_thrust == pytest.approx(nominal.max_thrust, rel=1e-12)


def test_unknown_variant_names_the_shipped_ones() -> None:
    with pytest.raises(FishConfigError, match="fin_x6"):
        variant_path("no_such_fish")
    with pytest.raises(FishConfigError, match="unknown variant factor"):
        scaled_params(load_fish_params(), {"wings": 2.0})


def test_plant_params_file_goes_to_the_plant_section_only() -> None:
    fish = variant_path("fin_x6")
    scenario = load_scenario("sine").with_overrides(plant_params_file=fish)
    sections = run_parameters(scenario)
    assert sections[section("plant")]["fish_params_file"] == str(fish)
    assert node_values(sections, "plant")["fish_params_file"] == str(fish)
    assert node_values(sections, "controller")["fish_params_file"] == ""
    system = build_system(scenario)
    assert system.plant.plant.params == load_fish_params(fish)
    assert system.params == load_fish_params()  # the controller side keeps the nominal fish


def test_without_plant_params_the_sections_are_unchanged() -> None:
    sections = run_parameters(load_scenario("sine"))
    assert "fish_params_file" not in sections[section("plant")]


def test_scenario_key_is_validated(tmp_path: Path) -> None:
    scenario = load_scenario("sine")
    d = scenario.to_dict()
    d["plant_params_file"] = "missing.yaml"
    with pytest.raises(FishConfigError, match="plant_params_file"):
        scenario_from_dict(d, tmp_path / "s.yaml")
    d["plant_params_file"] = str(variant_path("ct_x2"))
    s = scenario_from_dict(d, tmp_path / "s.yaml")
    assert s.plant_params_path() == variant_path("ct_x2")
    assert scenario_from_dict(s.to_dict(), tmp_path / "s.yaml") == s
