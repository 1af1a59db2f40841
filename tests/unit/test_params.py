"""Unit tests of fish_plant.params (FishParams, YAML loading, K_t calibration of Eq 2)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest
import yaml
from numpy.testing import assert_allclose
from scipy.special import j1

from fish_msgs_py.errors import FishConfigError
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams, fish_params_from_dict, load_fish_params

pytestmark = pytest.mark.unit

DEFAULT_YAML = Path(__file__).resolve().parents[2] / "src/fish_plant/data/fish_params.yaml"


def _field_names() -> set[str]:
    return {f.name for f in dataclasses.fields(FishParams) if not f.name.startswith("_")}


# --- loading -------------------------------------------------------------------------------
def test_default_file_loads_and_matches_yaml() -> None:
    p = load_fish_params()
    data = yaml.safe_load(DEFAULT_YAML.read_text())
    assert set(data) == _field_names(), "the YAML file must list every parameter exactly once"
    for key, value in data.items():
        assert_allclose(getattr(p, key), value, rtol=0, atol=0, err_msg=key)
    # Table 1 values (paper) survive loading
    assert_allclose(
        [p.mass, p.length, p.izz, p.fin_area, p.tail_length],
        [3.68, 0.45, 0.0123, 0.0062, 0.258],
        rtol=0,
        atol=0,
    )
    assert_allclose([p.f_max, p.bias_max, p.delta_a], [3.3, math.pi / 4, math.pi / 4], rtol=1e-15)


def test_explicit_path_loads_same_values(tmp_path: Path) -> None:
    f = tmp_path / "p.yaml"
    f.write_text(DEFAULT_YAML.read_text())
    assert load_fish_params(f) == load_fish_params()
    assert load_fish_params(str(f)) == load_fish_params()


def test_partial_dict_uses_defaults() -> None:
    p = fish_params_from_dict({"mass": 4.0})
    assert p.mass == 4.0
    assert p.izz == FishParams().izz


def test_missing_file_is_config_error(tmp_path: Path) -> None:
    missing = tmp_path / "nope.yaml"
    with pytest.raises(FishConfigError, match="nope.yaml"):
        load_fish_params(missing)


def test_invalid_yaml_is_config_error(tmp_path: Path) -> None:
    f = tmp_path / "bad.yaml"
    f.write_text("mass: [1, 2\n")
    with pytest.raises(FishConfigError, match="not valid YAML"):
        load_fish_params(f)


def test_top_level_must_be_mapping(tmp_path: Path) -> None:
    f = tmp_path / "list.yaml"
    f.write_text("- 1\n- 2\n")
    with pytest.raises(FishConfigError, match="mapping"):
        load_fish_params(f)


# --- validation ----------------------------------------------------------------------------
def test_unknown_key_is_named(tmp_path: Path) -> None:
    with pytest.raises(FishConfigError, match="bogus_gain"):
        fish_params_from_dict({"mass": 3.68, "bogus_gain": 1.0})
    f = tmp_path / "p.yaml"
    f.write_text(DEFAULT_YAML.read_text() + "tail_lenght: 0.2\n")
    with pytest.raises(FishConfigError, match="tail_lenght"):
        load_fish_params(f)


@pytest.mark.parametrize(
    ("key", "value", "pattern"),
    [
        ("mass", -1.0, r"mass=-1\.0"),
        ("mass", 0.0, r"mass=0\.0"),
        ("izz", -0.5, r"izz=-0\.5"),
        ("x_u", -0.1, r"x_u=-0\.1"),
        ("mass", float("nan"), r"mass=nan"),
        ("rho", float("inf"), r"rho=inf"),
        ("f_max", -3.3, r"f_max=-3\.3"),
    ],
)
def test_bad_value_is_named(key: str, value: float, pattern: str) -> None:
    with pytest.raises(FishConfigError, match=pattern):
        fish_params_from_dict({key: value})


@pytest.mark.parametrize("value", ["3.68", True, None, [3.68]])
def test_non_number_is_rejected(value: object) -> None:
    with pytest.raises(FishConfigError, match="mass"):
        fish_params_from_dict({"mass": value})


def test_cross_field_limits() -> None:
    with pytest.raises(FishConfigError, match="f_min"):
        FishParams(f_min=3.3, f_max=3.3)
    with pytest.raises(FishConfigError, match="bias_max"):
        FishParams(bias_max=2.0)
    # 20 sub-steps per beat at f_max = 3.3 Hz: plant_dt <= 0.05 / 3.3 = 0.01515 s
    FishParams(plant_dt=0.015)
    with pytest.raises(FishConfigError, match="plant_dt"):
        FishParams(plant_dt=0.016)


def test_replace_revalidates_and_recalibrates() -> None:
    p = FishParams()
    q = p.replace(cruise_speed=0.1)
    assert q.cruise_speed == 0.1 and p.cruise_speed == 0.125
    assert q.thrust_efficiency < p.thrust_efficiency
    with pytest.raises(FishConfigError, match="mass"):
        p.replace(mass=-2.0)


# --- derived quantities --------------------------------------------------------------------
def test_derived_inertias_and_fin_mass() -> None:
    p = load_fish_params()
    assert_allclose(p.m11, 3.68 + 0.36, rtol=1e-15)
    assert_allclose(p.m22, 3.68 + 3.08, rtol=1e-15)
    assert_allclose(p.m33, 0.0123 + 0.0229, rtol=1e-15)
    # Eq 37: m_t = rho pi d^2 / 4 = 1025 * pi * 0.01 / 4 = 8.0503 kg/m
    assert_allclose(p.m_t, 8.050331174823846, rtol=1e-12)
    assert_allclose(p.fin_gain, p.thrust_efficiency * p.m_t * 0.258**2, rtol=1e-15)


def test_k_t_calibration_balances_drag_at_cruise() -> None:
    """k_t <= 0: mean thrust at f_max, zero bias == surge drag at cruise_speed (analytic)."""
    p = load_fish_params()
    assert p.k_t == 0.0
    # surge drag X_u u + X_uu u^2 at u = 0.125 m/s: 0.0125 + 4.9 * 0.015625 = 0.0890625 N
    drag = 0.10 * 0.125 + 4.9 * 0.125**2
    assert_allclose(drag, 0.0890625, rtol=1e-15)
    assert_allclose(p.surge_drag(0.125), drag, rtol=1e-15)
    assert_allclose(mean_fin_wrench(p, p.f_max, 0.0)[0], drag, rtol=1e-12)
    assert_allclose(p.max_thrust, drag, rtol=1e-12)
    # K_t by hand: drag / (1/2 m_t L^2 dA w^2 J1(dA))
    w = 2 * math.pi * 3.3
    k_t = drag / (0.5 * p.m_t * 0.258**2 * (math.pi / 4) * w * w * j1(math.pi / 4))
    assert_allclose(p.thrust_efficiency, k_t, rtol=1e-12)
    assert 0.0 < p.thrust_efficiency < 1.0


@pytest.mark.parametrize("speed", [0.05, 0.1, 0.2])
def test_k_t_calibration_follows_cruise_speed(speed: float) -> None:
    p = FishParams(cruise_speed=speed)
    assert_allclose(mean_fin_wrench(p, p.f_max, 0.0)[0], p.surge_drag(speed), rtol=1e-12)


def test_explicit_k_t_is_used() -> None:
    p = FishParams(k_t=0.01)
    assert p.thrust_efficiency == 0.01
    assert_allclose(p.fin_gain, 0.01 * p.m_t * p.tail_length**2, rtol=1e-15)
    # negative k_t also means "calibrate"
    assert_allclose(
        FishParams(k_t=-1.0).thrust_efficiency, FishParams().thrust_efficiency, rtol=1e-15
    )


def test_j1_is_scipys_value_and_a_cached_one_needs_no_scipy(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """J1 through the disk cache (issue 13): scipy's own value bit for bit, and a process
    that finds it cached does not import scipy.special (~0.25 s of CPU in every node)."""
    import subprocess
    import sys

    from scipy.special import j1 as scipy_j1

    from fish_plant.params import j1

    monkeypatch.setenv("FISH_CACHE_DIR", str(tmp_path))
    for x in (0.123456789, 0.7853981633974483, 2.5):
        j1.cache_clear()
        assert j1(x) == float(scipy_j1(x))  # computed (and stored)
        j1.cache_clear()
        assert j1(x) == float(scipy_j1(x))  # from the file
    code = (
        "import sys; from fish_plant.params import j1; v = j1(2.5); "
        "print(v.hex(), 'scipy.special' in sys.modules)"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout.split()
    assert out == [float(scipy_j1(2.5)).hex(), "False"]
    (path,) = tmp_path.glob("j1-scipy-*.json")
    path.write_text("{damaged")
    j1.cache_clear()
    assert j1(2.5) == float(scipy_j1(2.5))
    j1.cache_clear()
