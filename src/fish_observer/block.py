"""The observer node's core: tail-beat average of the velocity plus the NDO (Section 3.1).

One ``step`` per control step k, from the twist of step k and the fin command of step k-1
(the command that acted over the last interval). The node wraps exactly this object.

Two observers (``kind``, :class:`ObserverConfig`):

* ``paper``: the NDO of Eq 9-10 (:mod:`fish_observer.ndo`) on the beat-averaged velocity and
  the cycle-averaged wrench of the last command (the reference implementation);
* ``internal_model``: a bias plus oscillators at the wave frequencies
  (:mod:`fish_observer.internal_model`) on beat-clean inputs: fin wrench and velocity
  increments through the same one-beat moving average (the velocity re-integrated from its
  averaged increments, :class:`fish_plant.filters.IncrementAverage`, so the model's v' is the
  average of v' also while the window follows a changing beat frequency), the estimate
  advanced by the average's delay; the
  frequencies given or estimated online by a frequency-locked loop; the fin wrench from the
  identified fin map (:mod:`fish_plant.fin_map`), the exact cycle average, or (``fin_phase``)
  the instantaneous Lighthill wrench of Eq 43 at the tail phase of the servo model
  (:class:`fish_plant.fin.TailPhaseModel`) with the damping of the raw velocity, both
  beat-averaged.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from fish_msgs_py.errors import FishConfigError
from fish_observer.internal_model import (
    FrequencyLockedLoop,
    InternalModelObserver,
    InternalModelState,
)
from fish_observer.ndo import DisturbanceObserver, NdoState
from fish_plant.agent_model import AgentModel
from fish_plant.filters import IncrementAverage, TailBeatFilter
from fish_plant.fin import TailPhaseModel, mean_fin_wrench, mean_fin_wrench_values
from fish_plant.fin_map import FinMap, load_fin_map
from fish_plant.params import FishParams

_ZERO3 = np.zeros(3)
#: The observer kinds (scenario ``observer.kind``).
OBSERVER_KINDS = ("paper", "internal_model")


@dataclass(frozen=True)
class ObserverConfig:
    """Which observer and its settings (scenario ``observer``; ros_params' observer section).

    Attributes:
        kind: "paper" (Eq 9-10) or "internal_model".
        gain: the paper NDO's K [1/s] (Section 4: 0.78).
        frequencies: wave frequencies of the internal model [rad/s]; with ``estimate_frequency``
            the FLL's start value (one frequency).
        bandwidth: all observer poles at -bandwidth [rad/s] (internal model).
        estimate_frequency: estimate the (one) wave frequency online with the FLL.
        fll_gain: the first-order NDO gain that feeds the FLL [1/s].
        fll_axis: the axis (0 surge, 1 sway, 2 yaw) whose estimate feeds the FLL.
        fin_map: use the identified fin map instead of the exact cycle average.
        fin_phase: use the instantaneous fin wrench (Eq 43) at the tail phase of the servo
            model and B(v) v of the raw velocity, both beat-averaged, instead of the cycle
            average (or the map) and B(v) v at the averaged velocity (internal model only;
            ``fin_map`` is then unused). docs/design.md 5a.
        tail_sync: with ``fin_phase``, correct the servo model by the measured tail (topic
            /fish/fin/state, FISH_TAIL on the serial link; :meth:`ObserverBlock.tail_measurement`).
        advance: advance the oscillators by the delay of the beat average.
    """

    kind: str = "paper"
    gain: float = 0.78
    frequencies: tuple[float, ...] = (1.0,)
    bandwidth: float = 0.8  # rad/s, chosen on the tuning scenario (docs/design.md, 5b)
    estimate_frequency: bool = False
    fll_gain: float = 2.0
    fll_axis: int = 0
    fin_map: bool = True
    fin_phase: bool = False  # docs/design.md 5a: a better estimate, worse tracking
    tail_sync: bool = True  # the measured tail corrects the servo model (fin_phase only)
    advance: bool = True

    def __post_init__(self) -> None:
        """The kind one of OBSERVER_KINDS, the numbers in range (FishConfigError names it)."""
        if self.kind not in OBSERVER_KINDS:
            raise FishConfigError(f"observer kind={self.kind!r} is not one of {OBSERVER_KINDS}")
        for name in ("gain", "bandwidth", "fll_gain"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise FishConfigError(f"observer {name}={v} must be finite and > 0")
        if self.fll_axis not in (0, 1, 2):
            raise FishConfigError(f"observer fll_axis={self.fll_axis} must be 0, 1 or 2")
        if self.fin_phase and self.kind != "internal_model":
            raise FishConfigError(
                f"observer fin_phase=true needs kind internal_model, not {self.kind!r} "
                "(the paper's NDO takes the cycle-averaged wrench of Eq 44)"
            )
        if self.kind == "internal_model":
            if not self.frequencies:
                raise FishConfigError("observer frequencies: the internal model needs >= 1")
            if self.estimate_frequency and len(self.frequencies) != 1:
                raise FishConfigError(
                    f"observer frequencies={list(self.frequencies)}: the FLL estimates one "
                    "frequency; give one start value"
                )


class ObserverBlock:
    """d_hat_k from nu_k and fin command k-1; zero while the observer is switched off."""

    def __init__(
        self,
        params: FishParams,
        gain: float,
        rate: float,
        active: Callable[[float], bool] = lambda t: True,
        config: ObserverConfig | None = None,
    ) -> None:
        """The observer at ``rate`` [Hz]; ``config`` None is the paper's NDO with ``gain``."""
        self.params = params
        self.rate = float(rate)
        self.dt = 1.0 / rate
        self.config = config if config is not None else ObserverConfig(gain=gain)
        model = AgentModel(params)
        self.ndo = DisturbanceObserver(model, self.config.gain)
        self.filter = TailBeatFilter(3, rate)
        self.active = active
        self._state: NdoState = self.ndo.initial_state()
        self._was_on = False
        self.kind = self.config.kind
        self.fin_map: FinMap | None = None
        #: the servo model of the tail-phase observer (``fin_phase``), else None
        self.phase_model: TailPhaseModel | None = None
        if self.kind == "internal_model":
            cfg = self.config
            self.im = InternalModelObserver(model, cfg.frequencies, cfg.bandwidth, self.dt)
            self._im_state: InternalModelState = self.im.initial_state()
            self.tau_filter = TailBeatFilter(3, rate)
            # the measurement: increments averaged over the same window (docs/design.md 5a)
            self.y_filter = IncrementAverage(3, rate)
            self._freq_lagged = 0.0
            self.phase_model = TailPhaseModel(params, self.dt) if cfg.fin_phase else None
            self._phase_started = False
            self.fin_map = (
                load_fin_map(params) if cfg.fin_map and self.phase_model is None else None
            )
            self.fll: FrequencyLockedLoop | None = None
            if cfg.estimate_frequency:
                self.fll = FrequencyLockedLoop(cfg.frequencies[0], self.dt)
                self.fll_ndo = DisturbanceObserver(model, cfg.fll_gain)
                self._fll_state = self.fll_ndo.initial_state()
                self._omega_used = cfg.frequencies[0]

    @property
    def frequencies(self) -> tuple[float, ...]:
        """The wave frequencies the internal model uses now [rad/s] (paper kind: none)."""
        if self.kind != "internal_model":
            return ()
        return self._im_state.designs[0].omegas

    def fin_wrench(self, freq: float, bias: float) -> np.ndarray:
        """The mean fin wrench the observer assumes for (freq [Hz], bias [rad])."""
        if self.fin_map is not None:
            return self.fin_map.wrench(freq, bias)
        return mean_fin_wrench(self.params, freq, bias)

    def step(self, t: float, nu: np.ndarray, fin_prev: tuple[float, float]) -> np.ndarray:
        """d_hat [N, N, N m] at t from the raw velocity nu and the previous (freq, bias)."""
        if self.kind == "internal_model":
            y = self.y_filter.step(nu, fin_prev[0])
            return self._step_internal_model(t, self.filter.step(nu, fin_prev[0]), y, fin_prev, nu)
        nu_avg = self.filter.step_values(nu, fin_prev[0])
        on = bool(self.active(t))
        if on and not self._was_on:
            self._state = self.ndo.initial_state()  # switched on now (Fig. 4): start from 0
        self._was_on = on
        if not on:
            return np.zeros(3)
        tau_prev = mean_fin_wrench_values(self.params, fin_prev[0], fin_prev[1])
        self._state, d_hat = self.ndo.step(self._state, nu_avg, tau_prev, self.dt)
        return d_hat

    def _step_internal_model(
        self,
        t: float,
        nu_avg: np.ndarray,
        y: np.ndarray,
        fin_prev: tuple[float, float],
        nu: np.ndarray,
    ) -> np.ndarray:
        cfg = self.config
        # the fin wrench through the same one-beat average as the velocity: both delayed alike
        if self.phase_model is not None:
            # Eq 43 at the servo model's phase, less B(v) v of the raw velocity: the model
            # input u = tau - B(v) v beat-averaged whole (the servo runs also while off)
            if self._phase_started:  # the first sample (t = 0) has no interval before it
                self.phase_model.advance(fin_prev)
            self._phase_started = True
            self.phase_model.stamp(t)
            fx, fy, tz = self.phase_model.wrench()
            bx, by, bz = self.im.model.b_times_v_values(float(nu[0]), float(nu[1]), float(nu[2]))
            tau_avg = self.tau_filter.step(np.array((fx - bx, fy - by, tz - bz)), fin_prev[0])
            damping_nu = _ZERO3  # u already holds B(v) v
        else:
            tau_avg = self.tau_filter.step(self.fin_wrench(fin_prev[0], fin_prev[1]), fin_prev[0])
            damping_nu = nu_avg
        on = bool(self.active(t))
        if on and not self._was_on:
            self._im_state = self.im.initial_state()  # switched on now (Fig. 4): start from 0
            if self.fll is not None:
                self._fll_state = self.fll_ndo.initial_state()
        self._was_on = on
        if not on:
            return np.zeros(3)
        if self.fll is not None:
            self._fll_state, d1 = self.fll_ndo.step(self._fll_state, nu_avg, tau_avg, self.dt)
            omega = self.fll.step(float(d1[cfg.fll_axis]))
            if abs(omega - self._omega_used) > 0.01 * self._omega_used:
                self.im.redesign(self._im_state, (omega,))
                self._omega_used = omega
        # the window's frequency follows the command through the filter's lag (filters.py)
        a = self.dt / (self.filter.freq_lag + self.dt)
        self._freq_lagged += a * (fin_prev[0] - self._freq_lagged)
        delay = self.average_delay(self._freq_lagged) if cfg.advance else 0.0
        # y: the level whose increments are the window's average increments (so the model's
        # v' is the average of v' also while the window changes); B(v) v at the average
        self._im_state, d_hat = self.im.step(
            self._im_state, y, tau_avg, delay, damping_nu=damping_nu
        )
        return d_hat

    def tail_measurement(self, t_m: float, phi: float, freq: float, bias: float) -> float | None:
        """Correct the servo model by a measured tail (topic /fish/fin/state) at t_m [s].

        Only the tail-phase observer (``fin_phase``) has a servo model; otherwise, with
        ``tail_sync`` off, or when t_m is outside the model's remembered second, nothing
        changes and None is returned.
        Else the phase correction [rad] (``TailPhaseModel.measured``).

        Raises:
            NonFiniteError: a measured value is not finite.
        """
        if self.phase_model is None or not self.config.tail_sync:
            return None
        return self.phase_model.measured(t_m, phi, freq, bias)

    def average_delay(self, freq_hz: float) -> float:
        """Delay [s] of the observer's inputs at the beat frequency ``freq_hz``.

        The one-beat moving average delays by (window - 1) / 2 samples, the zero-order hold
        of the inputs over the last interval by half a step more.
        """
        window = self.filter.window(freq_hz)
        return 0.5 * (window - 1.0) * self.dt + 0.5 * self.dt


def observer_config(
    kind: str,
    gain: float,
    frequencies: Sequence[float],
    bandwidth: float,
    estimate_frequency: bool,
    fin_map: bool,
    fin_phase: bool = False,
    tail_sync: bool = True,
) -> ObserverConfig:
    """An :class:`ObserverConfig` from the observer node's parameters."""
    return ObserverConfig(
        kind=str(kind),
        gain=float(gain),
        frequencies=tuple(float(w) for w in frequencies),
        bandwidth=float(bandwidth),
        estimate_frequency=bool(estimate_frequency),
        fin_map=bool(fin_map),
        fin_phase=bool(fin_phase),
        tail_sync=bool(tail_sync),
    )
