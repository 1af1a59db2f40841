"""The exact plant's inlined RK4 (issue 13) equals RK4 over ``ExactPlant.rhs`` to the last bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fish_plant.params import load_fish_params
from fish_plant.plant import TWO_PI, ExactPlant, PlantState

pytestmark = pytest.mark.unit


def _reference_step(
    plant: ExactPlant,
    state: PlantState,
    cmd: tuple[float, float],
    d: np.ndarray,
    cur: np.ndarray,
    dt: float,
) -> tuple[list[float], float, float]:
    """The integrator of commit 676d886: classical RK4, one call of rhs per stage."""
    p = plant.params
    f_cmd = min(max(cmd[0], p.f_min), p.f_max)
    b_cmd = min(max(cmd[1], -p.bias_max), p.bias_max)
    n_sub = max(1, math.ceil(dt / p.plant_dt - 1e-9))
    h = dt / n_sub
    x = state.x.tolist()
    freq, bias = state.freq, state.bias
    dd = (float(d[0]), float(d[1]), float(d[2]))
    cc = (float(cur[0]), float(cur[1]))
    for _ in range(n_sub):
        freq += min(max(f_cmd - freq, -p.f_slew * h), p.f_slew * h)
        bias += min(max(b_cmd - bias, -p.bias_slew * h), p.bias_slew * h)
        k1 = plant.rhs(x, freq, bias, dd, cc)
        k2 = plant.rhs([a + 0.5 * h * b for a, b in zip(x, k1)], freq, bias, dd, cc)
        k3 = plant.rhs([a + 0.5 * h * b for a, b in zip(x, k2)], freq, bias, dd, cc)
        k4 = plant.rhs([a + h * b for a, b in zip(x, k3)], freq, bias, dd, cc)
        x = [
            a + h / 6.0 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
            for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)
        ]
    x[6] = math.fmod(x[6], TWO_PI)
    return x, freq, bias


@pytest.mark.parametrize("dt", [0.01, 0.0033, 0.02])
def test_inlined_rk4_is_bit_identical_to_rk4_over_rhs(dt: float) -> None:
    plant = ExactPlant(load_fish_params(None))
    rng = np.random.default_rng(13)
    for _ in range(20):
        s = plant.initial_state(
            rng.normal(size=3), 0.1 * rng.normal(size=3), phi0=float(rng.uniform(0, 6))
        )
        for _ in range(40):
            cmd = (float(rng.uniform(-1.0, 4.5)), float(rng.uniform(-1.2, 1.2)))
            d = 0.03 * rng.normal(size=3)
            cur = 0.03 * rng.normal(size=2)
            ref, f_ref, b_ref = _reference_step(plant, s, cmd, d, cur, dt)
            s = plant.step(s, cmd, d, cur, dt)
            assert s.x.tobytes() == np.array(ref).tobytes()
            assert (s.freq, s.bias) == (f_ref, b_ref)
