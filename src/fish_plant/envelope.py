"""The fish's speed and turning envelope, measured on the exact plant.

Eq 15 needs xi_0, the minimum radius of gyration (turning radius) of the fish. It is not a
parameter but a property of plant and fin, so it is measured: the exact plant is run at f_max
with the bias held at +bias_max from the cruise state until the turn is steady, and the radius
is U / |r| of the beat-averaged motion. The same run at zero bias gives the cruise speed.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from fish_plant.params import FishParams
from fish_plant.plant import ExactPlant

#: Margin on the cruise speed a reference may ask: the rest is authority for corrections
#: (position feedback, current and wave rejection). Engineering choice, docs/design.md.
SPEED_MARGIN = 0.9


@dataclass(frozen=True)
class Envelope:
    """What the exact plant can do at full fin authority (speeds, turn rate, turn radius)."""

    cruise_speed: float  # m/s, beat-averaged surge speed at f_max, zero bias
    turn_speed: float  # m/s, speed through the water in the tightest turn
    max_yaw_rate: float  # rad/s, beat-averaged |r| in the tightest turn
    min_turn_radius: float  # m, xi_0 of Eq 15
    max_curvature: float  # 1/m, 1 / xi_0
    max_reference_speed: float  # m/s, SPEED_MARGIN * cruise_speed


def _steady(plant: ExactPlant, bias: float, seconds: float = 40.0) -> tuple[float, float]:
    p = plant.params
    s = plant.initial_state([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], freq0=p.f_max, bias0=bias)
    dt = 0.01
    n = int(seconds / dt)
    n_avg = int(round(10.0 * p.f_max)) * int(round(1.0 / (p.f_max * dt)))  # ~10 beats
    speeds = []
    rates = []
    for k in range(n):
        s = plant.step(s, (p.f_max, bias), np.zeros(3), np.zeros(2), dt)
        if k >= n - n_avg:
            speeds.append(math.hypot(s.x[3], s.x[4]))
            rates.append(s.x[5])
    return float(np.mean(speeds)), float(np.mean(rates))


@functools.lru_cache(maxsize=8)
def fish_envelope(params: FishParams) -> Envelope:
    """Cruise speed and tightest turn of the exact plant (about 0.3 s of computing)."""
    plant = ExactPlant(params)
    cruise, _ = _steady(plant, 0.0)
    turn_speed, rate = _steady(plant, params.bias_max)
    radius = turn_speed / max(abs(rate), 1e-9)
    return Envelope(
        cruise_speed=cruise,
        turn_speed=turn_speed,
        max_yaw_rate=abs(rate),
        min_turn_radius=radius,
        max_curvature=1.0 / radius,
        max_reference_speed=SPEED_MARGIN * cruise,
    )
