"""Unit tests of the identified fin map (fish_plant.fin_map, issue 10)."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose

from fish_plant.agent_model import AgentModel, disturbance_crab_angle, lateral_force
from fish_plant.fin import mean_fin_wrench
from fish_plant.fin_map import (
    FIN_MAP_FILE,
    FinMap,
    load_fin_map,
    params_fingerprint,
    steady_state,
)
from fish_plant.params import load_fish_params

pytestmark = pytest.mark.unit

P = load_fish_params()


def test_stored_map_belongs_to_the_packaged_parameters() -> None:
    stored = FinMap.from_json(FIN_MAP_FILE.read_text())
    assert stored.fingerprint == params_fingerprint(P), (
        "regenerate it: python -m launch_scripts.fin_map"
    )
    assert np.array_equal(load_fin_map(P).table, stored.table)


def test_map_balances_the_exact_plants_steady_state() -> None:
    """At a grid point the map is B(v_bar) v_bar of a fresh exact-plant run at that command."""
    fmap = load_fin_map(P)
    f, b = 2.5, float(fmap.biases[2])
    v_bar, drift = steady_state(P, f, b)
    assert np.all(np.abs(drift) < 1e-4)
    assert_allclose(fmap.wrench(f, b), AgentModel(P).b_times_v(v_bar), rtol=1e-9, atol=1e-12)


def test_map_is_close_to_the_cycle_average_in_surge_and_sway() -> None:
    """Surge and sway within 1 % of Eq 43's average; the yaw torque is where the gap is."""
    fmap = load_fin_map(P)
    for f in (1.5, 3.3):
        for b in (0.2, 0.6):
            w, ref = fmap.wrench(f, b), mean_fin_wrench(P, f, b)
            assert_allclose(w[:2], ref[:2], rtol=0.01)
            assert 0.5 < w[2] / ref[2] < 1.0  # the exact plant turns less (docs/design.md)


def test_map_symmetry_zero_and_f_squared() -> None:
    fmap = load_fin_map(P)
    w_pos, w_neg = fmap.wrench(2.2, 0.3), fmap.wrench(2.2, -0.3)
    assert_allclose(w_neg, [w_pos[0], -w_pos[1], -w_pos[2]])
    assert_allclose(fmap.wrench(0.0, 0.4), 0.0, atol=0.0)
    # between 0 and the first grid frequency the map is linear in f^2
    assert_allclose(fmap.wrench(0.5, 0.0), 0.25 * fmap.wrench(1.0, 0.0), rtol=1e-12)


def test_crab_angle_solves_the_steady_sway_balance() -> None:
    """v = u tan(beta) satisfies (Y_v - (m11 - m22) u / c_t + Y_vv |v|) v = Y + N / c_t."""
    d = np.array([0.0, 0.01, -0.0004])
    fy = lateral_force(P, d)
    assert fy == pytest.approx(0.01 - 0.004)
    u = 0.08
    v = u * np.tan(disturbance_crab_angle(P, fy, u))
    c = P.y_v - (P.m11 - P.m22) * u / P.c_t
    assert (c + P.y_vv * abs(v)) * v == pytest.approx(fy, rel=1e-9)
    assert disturbance_crab_angle(P, -fy, u) == pytest.approx(-disturbance_crab_angle(P, fy, u))
