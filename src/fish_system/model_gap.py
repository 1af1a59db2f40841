"""How far the averaged agent model (Eq 3 + cycle-averaged fin) is from the exact plant.

Both are run from the same state with the fin held at (f, bias) until steady; the table gives
the beat-averaged surge speed, sway speed and yaw rate of each and their difference, and the
ripple the averaging removes. Run: python -m launch_scripts.model_gap
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.integrate import solve_ivp

from fish_plant.agent_model import AgentModel
from fish_plant.params import FishParams, load_fish_params
from fish_plant.plant import ExactPlant


def exact_steady(
    params: FishParams, f: float, bias: float, seconds: float = 40.0
) -> dict[str, np.ndarray]:
    """Beat-averaged steady velocity of the exact plant with the fin held at (f, bias).

    Args:
        params: the fish.
        f: tail-beat frequency [Hz].
        bias: tail-beat bias [rad].
        seconds: simulated time [s]; the last 10 s are averaged.

    Returns:
        ``mean``: the mean [u, v, r] [m/s, m/s, rad/s] over the last 10 s; ``ripple``: half
        the peak-to-peak of each over the same window.
    """
    plant = ExactPlant(params)
    s = plant.initial_state([0, 0, 0], [0.08, 0, 0], freq0=f, bias0=bias)
    dt = 0.01
    rows = []
    for k in range(int(seconds / dt)):
        s = plant.step(s, (f, bias), np.zeros(3), np.zeros(2), dt)
        if k * dt >= seconds - 10.0:
            rows.append(s.x[3:6].copy())
    a = np.array(rows)
    return {"mean": a.mean(axis=0), "ripple": (a.max(axis=0) - a.min(axis=0)) / 2}


def agent_steady(params: FishParams, f: float, bias: float, seconds: float = 40.0) -> np.ndarray:
    """Velocity [u, v, r] of the agent model (Eq 3, averaged fin) after ``seconds`` [s]."""
    model = AgentModel(params)
    tau = model.fin_wrench(f, bias)
    sol = solve_ivp(
        lambda t, v: model.acceleration(v, tau, np.zeros(3)),
        (0, seconds),
        [0.08, 0, 0],
        rtol=1e-9,
        atol=1e-12,
    )
    nu_end: np.ndarray = sol.y[:, -1]
    return nu_end


def gap_table(params: FishParams | None = None) -> list[dict[str, Any]]:
    """One row per (f, bias): exact and agent steady velocity and the exact ripple.

    Each row has ``f`` [Hz], ``bias`` [rad], ``exact`` and ``agent`` ([u, v, r]) and
    ``ripple`` (half peak-to-peak of [u, v, r] of the exact plant).
    """
    params = params or load_fish_params()
    out = []
    for f in (1.5, 2.5, 3.3):
        for bias in (0.0, 0.2, 0.4, math.pi / 4):
            ex = exact_steady(params, f, bias)
            ag = agent_steady(params, f, bias)
            out.append(
                {"f": f, "bias": bias, "exact": ex["mean"], "agent": ag, "ripple": ex["ripple"]}
            )
    return out
