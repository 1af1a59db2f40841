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
        """Pose [x, y, psi] now (Eq 1), a copy."""
        return self.state.eta

    @property
    def nu(self) -> np.ndarray:
        """Velocity through the water [u, v, r] now (body frame), a copy."""
        return self.state.nu

    def step(
        self, fin: tuple[float, float], d_body: np.ndarray, current: np.ndarray, dt: float
    ) -> None:
        """Integrate one control period dt [s] with the fin command (freq [Hz], bias [rad]).

        Args:
            fin: commanded tail-beat frequency [Hz] and bias [rad], held over the period.
            d_body: disturbance wrench (Fx [N], Fy [N], Tz [N m]) in the body frame.
            current: ocean current (vx, vy) [m/s] in the world frame (ENU).
            dt: control period [s].
        """
        self.state = self.plant.step(self.state, fin, d_body, current, dt)


class InjectorBlock:
    """Disturbance wrench (body) and current (world) at t for the fish's yaw psi."""

    def __init__(self, injector: DisturbanceInjector) -> None:
        self.injector = injector

    def step(self, t: float, psi: float) -> tuple[np.ndarray, np.ndarray]:
        """Disturbance wrench in the body frame and current in the world frame at t [s].

        Args:
            t: time since the start of the run [s].
            psi: yaw of the fish [rad] (rotates world-frame forces into the body frame).

        Returns:
            (Fx [N], Fy [N], Tz [N m]) in the body frame and (vx, vy) [m/s] in ENU.
        """
        s = self.injector.evaluate(t, psi)
        return np.asarray(s.d_body, dtype=float), np.asarray(s.current_world, dtype=float)
