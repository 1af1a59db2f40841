"""Cores of the plant node and of the disturbance-injector node."""

from __future__ import annotations

import numpy as np

from fish_plant.disturbances import DisturbanceInjector
from fish_plant.params import FishParams
from fish_plant.plant import ExactPlant, PlantState


class PlantBlock:
    """The exact plant with its state; ``step`` integrates one control period."""

    def __init__(self, params: FishParams, eta0: np.ndarray, nu0: np.ndarray) -> None:
        self.plant = ExactPlant(params)
        self.state: PlantState = self.plant.initial_state(eta0, nu0, freq0=0.0, bias0=0.0)

    @property
    def eta(self) -> np.ndarray:
        return self.state.x[0:3].copy()

    @property
    def nu(self) -> np.ndarray:
        return self.state.x[3:6].copy()

    def step(
        self, fin: tuple[float, float], d_body: np.ndarray, current: np.ndarray, dt: float
    ) -> None:
        self.state = self.plant.step(self.state, fin, d_body, current, dt)


class InjectorBlock:
    """Disturbance wrench (body) and current (world) at t for the fish's yaw psi."""

    def __init__(self, injector: DisturbanceInjector) -> None:
        self.injector = injector

    def step(self, t: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
        s = self.injector.evaluate(t, psi)
        return np.asarray(s.d_body, dtype=float), np.asarray(s.current_world, dtype=float)
