"""The observer node's core: tail-beat average of the velocity plus the NDO (Section 3.1).

One ``step`` per control step k, from the twist of step k and the fin command of step k-1
(the command that acted over the last interval). The node wraps exactly this object.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fish_observer.ndo import DisturbanceObserver
from fish_plant.agent_model import AgentModel
from fish_plant.filters import TailBeatFilter
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams


class ObserverBlock:
    """d_hat_k from nu_k and fin command k-1; zero while the observer is switched off."""

    def __init__(
        self,
        params: FishParams,
        gain: float,
        rate: float,
        active: Callable[[float], bool] = lambda t: True,
    ) -> None:
        self.params = params
        self.dt = 1.0 / rate
        self.ndo = DisturbanceObserver(AgentModel(params), gain)
        self.filter = TailBeatFilter(3, rate)
        self.active = active
        self._state = self.ndo.initial_state()
        self._was_on = False

    def step(self, t: float, nu: np.ndarray, fin_prev: tuple[float, float]) -> np.ndarray:
        """d_hat [N, N, N m] at t from the raw velocity nu and the previous (freq, bias)."""
        nu_avg = self.filter.step(nu, fin_prev[0])
        on = bool(self.active(t))
        if on and not self._was_on:
            self._state = self.ndo.initial_state()  # switched on now (Fig. 4): start from 0
        self._was_on = on
        if not on:
            return np.zeros(3)
        tau_prev = mean_fin_wrench(self.params, fin_prev[0], fin_prev[1])
        self._state, d_hat = self.ndo.step(self._state, nu_avg, tau_prev, self.dt)
        return d_hat
