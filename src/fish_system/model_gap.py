"""How far the averaged agent model (Eq 3 + cycle-averaged fin) is from the exact plant.

Both are run from the same state with the fin held at (f, bias) until steady; the table gives
the beat-averaged surge speed, sway speed and yaw rate of each and their difference, and the
ripple the averaging removes. Run: python -m launch_scripts.model_gap
"""

from __future__ import annotations

import math

import numpy as np
from scipy.integrate import solve_ivp

from fish_plant.agent_model import AgentModel
from fish_plant.params import FishParams, load_fish_params
from fish_plant.plant import ExactPlant


def exact_steady(params: FishParams, f: float, bias: float, seconds: float = 40.0) -> dict:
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
    model = AgentModel(params)
    tau = model.fin_wrench(f, bias)
    sol = solve_ivp(
        lambda t, v: model.acceleration(v, tau, np.zeros(3)),
        (0, seconds),
        [0.08, 0, 0],
        rtol=1e-9,
        atol=1e-12,
    )
    return sol.y[:, -1]


def gap_table(params: FishParams | None = None) -> list[dict]:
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
