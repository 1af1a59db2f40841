"""Scenario files: schema validation, error messages, overrides, round trip, builders."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fish_controller.registry import CONTROLLERS
from fish_msgs_py.errors import FishConfigError
from fish_plant.disturbances import DisturbanceInjector
from fish_plant.params import FishParams
from fish_system import scenario as scenario_mod
from fish_system.scenario import (
    Scenario,
    list_scenarios,
    load_scenario,
    scenario_from_dict,
)

pytestmark = pytest.mark.unit


def minimal() -> dict[str, Any]:
    """A small but complete scenario (values from the paper's Section 4, scaled disturbance)."""
    return {
        "name": "fixture",
        "description": "unit-test fixture",
        "duration": 20.0,
        "control_rate": 100.0,
        "seed": 1,
        "params_file": None,
        "trajectory": {"type": "sine", "amplitude": 1.0, "speed": 0.08, "rotation": 0.0},
        "initial_state": {"offset": [0.005, 0.001, 0.005], "nu": [0.05, 0.01, 0.01]},
        "controller": {"type": "dob_asmc", "gains": {"k_x": 1.35, "k_psi": 3.2, "h": 15}},
        "observer": {"K": 0.78, "enabled_from": 15.0},
        "disturbances": [
            {"type": "wave", "amplitude": [0.02, 0.02, 0.0], "omega": 1.0, "onset": 0.0},
            {"type": "current_constant", "velocity": [0.01, 0.0]},
        ],
        "events": [{"t": 5.0, "action": "disturbance_on", "index": 1, "note": "current on"}],
        "ratios": {"force_to_thrust": 0.1},
    }


def write(tmp_path: Path, data: dict[str, Any], name: str = "fixture.yaml") -> Path:
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def load_error(tmp_path: Path, data: dict[str, Any]) -> str:
    path = write(tmp_path, data)
    with pytest.raises(FishConfigError) as info:
        load_scenario(path)
    message = str(info.value)
    assert str(path) in message, message
    return message


# --- loading -----------------------------------------------------------------------------------
def test_load_from_file(tmp_path: Path) -> None:
    path = write(tmp_path, minimal())
    s = load_scenario(path)
    assert isinstance(s, Scenario)
    assert s.name == "fixture" and s.path == path.resolve()
    assert s.duration == 20.0 and s.control_rate == 100.0 and s.seed == 1
    assert s.dt == pytest.approx(0.01) and s.n_steps == 2000
    assert s.trajectory["type"] == "sine"
    assert s.controller == "dob_asmc" and s.gains == {"k_x": 1.35, "k_psi": 3.2, "h": 15}
    assert s.observer_gain == 0.78 and s.observer_enabled_from == 15.0
    assert s.initial_offset == (0.005, 0.001, 0.005) and s.initial_nu == (0.05, 0.01, 0.01)
    assert len(s.disturbances) == 2 and s.ratios == {"force_to_thrust": 0.1}
    assert s.events == [{"t": 5.0, "action": "disturbance_on", "index": 1, "note": "current on"}]


def test_load_str_path_and_defaults(tmp_path: Path) -> None:
    data = {
        "name": "bare",
        "trajectory": {"type": "sine"},
        "controller": {"type": "pid"},
    }
    s = load_scenario(str(write(tmp_path, data)))
    assert s.duration == 30.0  # paper Section 4
    assert s.control_rate == 100.0 and s.seed == 0
    assert s.observer_gain == 0.78 and s.observer_enabled_from == 0.0
    assert s.initial_offset == (0.005, 0.001, 0.005) and s.initial_nu == (0.05, 0.01, 0.01)
    assert s.gains == {} and s.disturbances == [] and s.events == [] and s.ratios == {}
    assert s.params_file is None


def test_bare_name_resolves_in_scenario_dir(tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.setattr(scenario_mod, "SCENARIO_DIR", tmp_path)
    write(tmp_path, minimal(), "alpha.yaml")
    write(tmp_path, dict(minimal(), name="beta"), "beta.yaml")
    assert list_scenarios() == ["alpha", "beta"]
    assert load_scenario("beta").name == "beta"


def test_missing_file_lists_shipped_names(tmp_path: Path, monkeypatch: Any) -> None:
    monkeypatch.setattr(scenario_mod, "SCENARIO_DIR", tmp_path)
    write(tmp_path, minimal(), "alpha.yaml")
    write(tmp_path, minimal(), "beta.yaml")
    with pytest.raises(FishConfigError) as info:
        load_scenario("gamma")
    message = str(info.value)
    assert "'gamma'" in message and "alpha, beta" in message
    with pytest.raises(FishConfigError, match="alpha, beta"):
        load_scenario(tmp_path / "nowhere" / "x.yaml")


def test_invalid_yaml_and_empty_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("name: [unclosed\n")
    with pytest.raises(FishConfigError, match="not valid YAML"):
        load_scenario(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("")
    with pytest.raises(FishConfigError, match="empty"):
        load_scenario(empty)


# --- validation --------------------------------------------------------------------------------
def test_unknown_top_level_key(tmp_path: Path) -> None:
    message = load_error(tmp_path, dict(minimal(), durration=10.0))
    assert "'durration'" in message and "top level" in message
    assert "allowed keys" in message and "duration" in message


def test_unknown_key_in_initial_state(tmp_path: Path) -> None:
    data = minimal()
    data["initial_state"]["pose"] = [0, 0, 0]
    message = load_error(tmp_path, data)
    assert "initial_state.pose" in message and "offset" in message and "nu" in message


@pytest.mark.parametrize(
    ("section", "key"), [("controller", "kind"), ("observer", "gain"), ("events", "time")]
)
def test_unknown_key_in_sections(tmp_path: Path, section: str, key: str) -> None:
    data = minimal()
    if section == "events":
        data["events"][0][key] = 1.0
        place = f"events[0].{key}"
    else:
        data[section][key] = 1.0
        place = f"{section}.{key}"
    message = load_error(tmp_path, data)
    assert place in message and "allowed keys" in message


def test_negative_gain_is_named(tmp_path: Path) -> None:
    data = minimal()
    data["controller"]["gains"]["k_x"] = -1.35
    message = load_error(tmp_path, data)
    assert "controller.gains.k_x=-1.35" in message and ">= 0" in message


@pytest.mark.parametrize("value", [0.0, -5.0, 3601.0, "long", float("nan"), True])
def test_bad_duration(tmp_path: Path, value: Any) -> None:
    message = load_error(tmp_path, dict(minimal(), duration=value))
    assert "duration=" in message and "3600" in message


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("control_rate", 5.0, "control_rate=5.0"),
        ("control_rate", 2000, "control_rate=2000"),
        ("seed", -1, "seed=-1"),
        ("seed", 1.5, "seed=1.5"),
        ("name", "", "name=''"),
        ("controller", {"type": "lqr"}, "controller.type='lqr'"),
        ("controller", {"gains": {}}, "controller.type is missing"),
        ("observer", {"K": 0.0}, "observer.K=0.0"),
        ("observer", {"enabled_from": -1.0}, "observer.enabled_from=-1.0"),
        ("initial_state", {"offset": [0.0, 0.0]}, "initial_state.offset"),
        ("initial_state", {"nu": [0.0, float("inf"), 0.0]}, "initial_state.nu[1]=inf"),
        ("trajectory", {"amplitude": 1.0}, "trajectory.type is missing"),
        ("ratios", {"force": "big"}, "ratios.force='big'"),
        ("params_file", "nope.yaml", "params_file='nope.yaml'"),
        ("disturbances", {"type": "wave"}, "disturbances="),
    ],
)
def test_bad_values_are_named(tmp_path: Path, key: str, value: Any, fragment: str) -> None:
    message = load_error(tmp_path, dict(minimal(), **{key: value}))
    assert fragment in message, message


def test_missing_required_key(tmp_path: Path) -> None:
    data = minimal()
    del data["trajectory"]
    message = load_error(tmp_path, data)
    assert "trajectory" in message and "missing" in message


def test_bad_event_action(tmp_path: Path) -> None:
    data = minimal()
    data["events"] = [{"t": 15.0, "action": "observer_start"}]
    message = load_error(tmp_path, data)
    assert "events[0].action='observer_start'" in message
    assert "observer_on" in message and "disturbance_on" in message


@pytest.mark.parametrize(
    ("events", "fragment"),
    [
        ([{"t": -1.0, "action": "observer_on"}], "events[0].t=-1.0"),
        ([{"action": "observer_on"}], "events[0].t is missing"),
        ([{"t": 1.0, "action": "observer_on", "index": 0}], "events[0].index"),
        ([{"t": 1.0, "action": "disturbance_on", "index": 2}], "events[0].index=2"),
        (
            [{"t": 1.0, "action": "disturbance_on"}, {"t": 2.0, "action": "disturbance_on"}],
            "events[1].action",
        ),
        (
            [{"t": 5.0, "action": "disturbance_on"}, {"t": 2.0, "action": "disturbance_off"}],
            "must come after disturbance_on",
        ),
    ],
)
def test_bad_events(tmp_path: Path, events: list, fragment: str) -> None:
    message = load_error(tmp_path, dict(minimal(), events=events))
    assert fragment in message, message


def test_bad_disturbance_names_file_and_key(tmp_path: Path) -> None:
    data = minimal()
    data["disturbances"][0]["amplitude"] = [-0.02, 0.0, 0.0]
    message = load_error(tmp_path, data)
    assert "disturbances[0].amplitude[0]=-0.02" in message
    data = minimal()
    data["disturbances"][1]["speed"] = 1.0
    assert "disturbances[1].speed" in load_error(tmp_path, data)


def test_yaml_exponent_without_dot_gets_a_hint(tmp_path: Path) -> None:
    path = tmp_path / "exp.yaml"
    path.write_text(
        "name: exp\ntrajectory: {type: sine}\ncontroller: {type: pid}\nobserver: {K: 1e1}\n"
    )
    with pytest.raises(FishConfigError, match=r"1\.0e-3"):
        load_scenario(path)


# --- overrides, round trip ---------------------------------------------------------------------
def test_with_overrides(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, minimal()))
    t = s.with_overrides(duration=5.0, seed=7)
    assert (t.duration, t.seed) == (5.0, 7) and (s.duration, s.seed) == (20.0, 1)
    assert t.gains == s.gains and t.path == s.path
    same = s.with_overrides(controller="dob_asmc")
    assert same.gains == s.gains
    pid = s.with_overrides(controller="pid")
    assert pid.controller == "pid" and pid.gains == {}
    # the shared guidance gains (issue 10) survive a change of law, the law's own do not
    off = load_scenario("offshore")
    assert off.with_overrides(controller="pid").gains == {
        "acq_tol_position": 0.044,
        "current_cutoff": 0.2,
    }
    tuned = s.with_overrides(controller="pid", gains={"kp": 19.08, "ki": 1.02, "kd": 0.1})
    assert tuned.gains == {"kp": 19.08, "ki": 1.02, "kd": 0.1}
    csv = s.with_overrides(trajectory_csv="ref.csv")
    assert csv.trajectory == {"type": "csv", "path": str(Path("ref.csv").resolve())}
    assert s.trajectory["type"] == "sine"
    with pytest.raises(FishConfigError, match="duration=-1"):
        s.with_overrides(duration=-1.0)
    with pytest.raises(FishConfigError, match="controller.type='lqr'"):
        s.with_overrides(controller="lqr")


def test_to_dict_round_trip(tmp_path: Path) -> None:
    s = load_scenario(write(tmp_path, minimal()))
    d = s.to_dict()
    assert scenario_from_dict(d, s.path) == s
    assert scenario_from_dict(yaml.safe_load(yaml.safe_dump(d)), s.path) == s
    # to_dict hands out copies: editing it does not touch the scenario
    d["controller"]["gains"]["k_x"] = 99.0
    d["disturbances"][0]["omega"] = 9.0
    assert s.gains["k_x"] == 1.35 and s.disturbances[0]["omega"] == 1.0
    assert set(d) == set(scenario_mod.TOP_KEYS)


def test_scenario_from_dict_without_source() -> None:
    s = scenario_from_dict(minimal())
    assert s.path is None
    with pytest.raises(FishConfigError, match="<scenario dict>"):
        scenario_from_dict(dict(minimal(), duration=0.0))


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_every_controller_type_is_accepted(controller: str) -> None:
    data = minimal()
    data["controller"] = {"type": controller}
    assert scenario_from_dict(data).controller == controller


# --- builders ----------------------------------------------------------------------------------
def test_build_injector_folds_events() -> None:
    s = scenario_from_dict(minimal())
    inj = s.build_injector()
    assert isinstance(inj, DisturbanceInjector) and len(inj) == 2
    np.testing.assert_array_equal(inj.evaluate(4.9, 0.0).current_world, [0.0, 0.0])
    np.testing.assert_array_equal(inj.evaluate(5.0, 0.0).current_world, [0.01, 0.0])
    assert inj.evaluate(1.0, 0.0).d_body[0] == pytest.approx(0.02 * np.sin(1.0))
    assert s.disturbances[1].get("onset") is None  # the stored spec is untouched
    data = minimal()
    data["events"] = [
        {"t": 2.0, "action": "disturbance_on"},
        {"t": 8.0, "action": "disturbance_off", "index": 0},
    ]
    inj = scenario_from_dict(data).build_injector()
    assert np.all(inj.evaluate(1.0, 0.0).d_body == 0.0)
    assert inj.evaluate(2.5, 0.0).d_body[0] == pytest.approx(0.02 * np.sin(0.5))
    assert np.all(inj.evaluate(8.0, 0.0).d_body == 0.0)
    np.testing.assert_array_equal(inj.evaluate(9.0, 0.0).current_world, [0.01, 0.0])


def test_build_injector_is_seeded() -> None:
    data = minimal()
    data["disturbances"] = [{"type": "random_wave", "rms": [0.01, 0.01, 0.0], "band": [0.5, 2]}]
    data["events"] = []
    a = scenario_from_dict(data).build_injector().evaluate(3.0, 0.0).d_body
    b = scenario_from_dict(data).build_injector().evaluate(3.0, 0.0).d_body
    c = scenario_from_dict(data).with_overrides(seed=2).build_injector().evaluate(3.0).d_body
    assert np.array_equal(a, b) and not np.allclose(a, c)


def test_observer_active() -> None:
    s = scenario_from_dict(minimal())  # enabled_from 15 s
    assert not s.observer_active(14.99) and s.observer_active(15.0)
    data = minimal()
    data["observer"]["enabled_from"] = 0.0
    data["events"] = [{"t": 5.0, "action": "observer_off"}, {"t": 9.0, "action": "observer_on"}]
    s = scenario_from_dict(data)
    assert [s.observer_active(t) for t in (0.0, 4.0, 5.0, 8.0, 9.0)] == [
        True,
        True,
        False,
        False,
        True,
    ]


def test_initial_conditions_are_relative_to_reference() -> None:
    s = scenario_from_dict(minimal())
    eta0, nu0 = s.initial_conditions([1.0, 2.0, 0.5])
    np.testing.assert_allclose(eta0, [1.005, 2.001, 0.505])
    np.testing.assert_allclose(nu0, [0.05, 0.01, 0.01])


def test_fish_params_default_and_file(tmp_path: Path) -> None:
    s = scenario_from_dict(minimal())
    assert isinstance(s.fish_params(), FishParams)
    (tmp_path / "heavy.yaml").write_text("mass: 4.0\n")
    data = dict(minimal(), params_file="heavy.yaml")
    s = load_scenario(write(tmp_path, data))
    assert s.params_path() == (tmp_path / "heavy.yaml").resolve()
    assert s.fish_params().mass == 4.0
    ratios = s.computed_ratios()
    assert ratios["force_x_over_max_thrust"] == pytest.approx(0.02 / s.fish_params().max_thrust)
    assert ratios["current_over_cruise_speed"] == pytest.approx(0.01 / 0.125)


def test_build_trajectory_resolves_csv_paths(tmp_path: Path, monkeypatch: Any) -> None:
    seen: list[dict] = []
    monkeypatch.setattr(
        scenario_mod, "make_trajectory", lambda spec: seen.append(spec) or "trajectory"
    )
    s = load_scenario(write(tmp_path, minimal()))
    assert s.build_trajectory() == "trajectory"
    assert seen[-1] == minimal()["trajectory"]
    data = dict(minimal(), trajectory={"type": "csv", "path": "ref.csv"})
    s = load_scenario(write(tmp_path, data))
    s.build_trajectory()
    assert seen[-1]["path"] == str((tmp_path / "ref.csv").resolve())


@pytest.mark.parametrize("name", ["sine", "spiral", "cloverleaf"])
def test_shipped_scenarios_load(name: str) -> None:
    assert name in list_scenarios()
    s = load_scenario(name)
    assert s.name == name
    s.build_injector()
    assert scenario_from_dict(s.to_dict(), s.path) == s
