"""Caudal-fin forces: Lighthill's slender-body model (Eq 36-43) and its cycle averages (Eq 46).

Sign convention of the paper's body frame {C_b}: x forward, y left, z up (REP 103). A positive
bias delta_0 gives a positive (leftward) mean side force Fy and, through Tz = -c_t Fy, a
negative (clockwise) yaw torque: the fish turns right.

All forces are scaled by the thrust efficiency K_t of Eq 2 (``FishParams.thrust_efficiency``):
Lighthill's reactive model of a rigid 45-degree tail overestimates the thrust of the real fin
by orders of magnitude, see docs/design.md.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.params import FishParams, j1
from fish_plant.plant import servo_command, substeps

TWO_PI = 2.0 * math.pi
#: s, how far back TailPhaseModel.measured accepts a measurement: ten FISH_TAILs at 10 Hz, far
#: beyond the link's delay of tens of ms (docs/serial_protocol.md, latency budget).
HISTORY_S = 1.0


def fin_angle(phi: float, bias: float, delta_a: float) -> float:
    """Tail angle delta = delta_0 + delta_A sin(phi) [rad] (Eq 36, with phase phi = w t)."""
    return bias + delta_a * math.sin(phi)


def lighthill_wrench(
    params: FishParams, delta: float, delta_ddot: float
) -> tuple[float, float, float]:
    """Instantaneous fin wrench (Fx [N], Fy [N], Tz [N m]) of Eq 43, times K_t.

    Fx = -1/2 m_t L^2 delta'' sin(delta), Fy = 1/2 m_t L^2 delta'' cos(delta),
    Tz = -1/2 m_t L^2 c_t delta'' cos(delta) - m_t L^3 / 3 delta''.
    """
    g = params.fin_gain  # K_t m_t L^2
    s = math.sin(delta)
    c = math.cos(delta)
    fx = -0.5 * g * delta_ddot * s
    fy = 0.5 * g * delta_ddot * c
    tz = -0.5 * g * params.c_t * delta_ddot * c - g * params.tail_length / 3.0 * delta_ddot
    return fx, fy, tz


def mean_fin_wrench(params: FishParams, freq_hz: float, bias: float) -> np.ndarray:
    """Exact cycle average of Eq 43 for a constant frequency and bias (NOTES.md).

    With delta = delta_0 + delta_A sin(phi) and delta'' = -delta_A w^2 sin(phi):
    Fx = 1/2 K_t m_t L^2 delta_A w^2 J1(delta_A) cos(delta_0),
    Fy = 1/2 K_t m_t L^2 delta_A w^2 J1(delta_A) sin(delta_0), Tz = -c_t Fy.
    Returns an array (3,) [N, N, N m].
    """
    return np.array(mean_fin_wrench_values(params, freq_hz, bias))


def mean_fin_wrench_values(
    params: FishParams, freq_hz: float, bias: float
) -> tuple[float, float, float]:
    """:func:`mean_fin_wrench` as three floats (Fx [N], Fy [N], Tz [N m]), the per-step form."""
    w = TWO_PI * freq_hz
    amp = 0.5 * params.fin_gain * params.delta_a * w * w * float(j1(params.delta_a))
    fy = amp * math.sin(bias)
    return (amp * math.cos(bias), fy, -params.c_t * fy)


def taylor_fin_wrench(params: FishParams, freq_hz: float, bias: float) -> np.ndarray:
    """The paper's Taylor-expanded average, Eq 46 (times K_t), for comparison.

    Fx = 1/4 m_t L^2 dA^2 w^2 (1 - d0^2/2 - dA^2/8), Fy = 1/4 m_t L^2 dA^2 w^2 d0,
    Tz = -c_t Fy.
    """
    w = TWO_PI * freq_hz
    amp = 0.25 * params.fin_gain * params.delta_a**2 * w * w
    fx = amp * (1.0 - 0.5 * bias**2 - params.delta_a**2 / 8.0)
    fy = amp * bias
    return np.array([fx, fy, -params.c_t * fy])


def numeric_cycle_average(
    params: FishParams, freq_hz: float, bias: float, n: int = 4096
) -> np.ndarray:
    """Average of Eq 43 over one tail beat by the trapezoid rule on n points (Eq 44)."""
    phi = np.linspace(0.0, TWO_PI, n, endpoint=False)
    w = TWO_PI * freq_hz
    delta = bias + params.delta_a * np.sin(phi)
    ddelta = -params.delta_a * w * w * np.sin(phi)
    g = params.fin_gain
    fx = -0.5 * g * ddelta * np.sin(delta)
    fy = 0.5 * g * ddelta * np.cos(delta)
    tz = -0.5 * g * params.c_t * ddelta * np.cos(delta) - g * params.tail_length / 3.0 * ddelta
    return np.array([fx.mean(), fy.mean(), tz.mean()])


def _check_finite(what: str, **values: float) -> None:
    """NonFiniteError naming the first value that is not finite."""
    for name, value in values.items():
        if not math.isfinite(value):
            raise NonFiniteError(f"{what} {name}={value!r} is not finite")


class TailPhaseModel:
    """The fin servo of the exact plant, run on the commands: the tail phase and its wrench.

    The exact plant's fin (``fish_plant.plant``) follows its command through the slew limits
    ``f_slew`` [Hz/s] and ``bias_slew`` [rad/s], applied at the start of every ``plant_dt``
    sub-step, clips it to [f_min, f_max] and +-bias_max, and advances its phase by
    phi' = 2 pi f (Eq 36 with a varying frequency). Given the same commands from the same start
    (the plant's: phi = 0, f = 0, delta_0 = 0 at t = 0), this model reproduces the servo's
    frequency, bias and phase, and so the instantaneous Lighthill wrench of Eq 43: what the
    cycle average of the agent model (Eq 44-46) leaves out. The internal-model observer uses
    it (``fin_phase``, docs/design.md 5a) where the command swings within a beat and the cycle
    average no longer holds.

    It is a model of the servo, not a measurement: on a real fish whose servo lags or slips
    its command the phase drifts, and the measured tail phase (FISH_TAIL,
    docs/serial_protocol.md) is the signal to use instead; :meth:`sync` sets it.
    """

    def __init__(self, params: FishParams, dt: float) -> None:
        """The servo at rest (phase 0, frequency 0, bias 0) for control steps of dt [s].

        Raises:
            FishConfigError: dt not finite and > 0.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise FishConfigError(f"tail phase model dt={dt!r} s must be finite and > 0")
        p = params
        self.params = p
        self.n_sub, self.h = substeps(p, dt)  # as ExactPlant.step
        self.phi = 0.0  # rad, tail phase
        self.freq = 0.0  # Hz, the servo's frequency now
        self.bias = 0.0  # rad, the servo's bias now
        # (t, phi, freq, bias) after each step of the last second (:meth:`measured`): a
        # measurement arrives within the link's delay (tens of ms); 1 s is ten FISH_TAILs
        self._history: deque[tuple[float, float, float, float]] = deque(
            maxlen=max(2, math.ceil(HISTORY_S / dt))
        )
        self._pending: deque[tuple[float, float, float, float]] = deque(maxlen=16)
        self.last_correction: float | None = None  # rad, the phase correction applied last
        self.corrections = 0  # measurements applied

    def stamp(self, t: float) -> None:
        """Remember the servo's state as that of time t [s] (after a step), for :meth:`measured`.

        A measurement not older than the model's state (:meth:`measured` with t_m at or after
        the last stamp) is applied here, at the first stamp after its time.
        """
        self._history.append((float(t), self.phi, self.freq, self.bias))
        while self._pending and self._pending[0][0] < t:
            self._apply(*self._pending.popleft())

    def measured(self, t_m: float, phi: float, freq: float, bias: float) -> float | None:
        """Correct the model by the servo's measured phase, frequency and bias at t_m [s].

        The measurement (FISH_TAIL, topic /fish/fin/state) is older than the model's state by
        the link's delay, so it is compared with the model's own state at t_m: the last
        :meth:`stamp` at or before t_m, its phase carried on to t_m at its frequency. The
        differences (the phase's wrapped to (-pi, pi]) are added to the state now and to the
        remembered states after t_m, the phase's with the frequency's difference run on since
        t_m, so the model runs on from the measured servo. Measured in
        ``tests/unit/test_fin.py``: a servo that slews at half the model's rate is held
        to the measured phase.

        A measurement at or after the last stamp (by at most a second) waits for the model to
        pass its time (:meth:`stamp` applies it at the next stamp after t_m), so the result does
        not depend on whether the measurement or the state of the same step arrives first (the
        graph's topics have no order; the core loop gives the measurement of step k after the
        observer's step k, and both apply it at step k + 1).

        Returns:
            The phase correction [rad]; None when t_m is older than the remembered second
            (nothing changed) or the measurement waits (``pending`` counts those).

        Raises:
            NonFiniteError: a measured value is not finite.
        """
        _check_finite("measured tail", phi=phi, freq=freq, bias=bias, t=t_m)
        hist = self._history
        if not hist or t_m < hist[0][0] or t_m > hist[-1][0] + HISTORY_S:
            return None
        if t_m >= hist[-1][0]:
            self._pending.append((float(t_m), float(phi), float(freq), float(bias)))
            return None
        return self._apply(t_m, phi, freq, bias)

    @property
    def pending(self) -> int:
        """Measurements waiting for the model to reach their time."""
        return len(self._pending)

    def _apply(self, t_m: float, phi: float, freq: float, bias: float) -> float:
        hist = self._history
        k = len(hist) - 1
        while hist[k][0] > t_m:
            k -= 1
        t_k, phi_k, freq_k, bias_k = hist[k]
        d_phi = math.remainder(phi - (phi_k + TWO_PI * freq_k * (t_m - t_k)), TWO_PI)
        d_freq, d_bias = freq - freq_k, bias - bias_k
        # the states after t_m: the frequency's offset has run on in the phase since then
        for j in range(k, len(hist)):
            t_j, phi_j, freq_j, bias_j = hist[j]
            d_j = d_phi + TWO_PI * d_freq * max(t_j - t_m, 0.0)
            hist[j] = (t_j, phi_j + d_j, freq_j + d_freq, bias_j + d_bias)
        d_now = d_phi + TWO_PI * d_freq * max(hist[-1][0] - t_m, 0.0)
        self.phi = math.fmod(self.phi + d_now, TWO_PI)
        self.freq += d_freq
        self.bias += d_bias
        self.last_correction = d_phi
        self.corrections += 1
        return d_phi

    def sync(self, phi: float, freq: float, bias: float) -> None:
        """Set the servo's phase [rad], frequency [Hz] and bias [rad] (a measurement)."""
        _check_finite("tail phase model", phi=phi, freq=freq, bias=bias)
        self.phi, self.freq, self.bias = math.fmod(phi, TWO_PI), float(freq), float(bias)

    def wrench(self) -> tuple[float, float, float]:
        """Eq 43 (times K_t) at the servo's phase, frequency and bias now [N, N, N m]."""
        p = self.params
        w = TWO_PI * self.freq
        s_phi = math.sin(self.phi)
        return lighthill_wrench(p, self.bias + p.delta_a * s_phi, -p.delta_a * w * w * s_phi)

    def step(self, fin_cmd: tuple[float, float]) -> tuple[float, float, float]:
        """Advance one control step with the command (freq [Hz], bias [rad]) held over it.

        Returns the wrench of Eq 43 at the end of the step (the phase the plant is at when
        the next state is sampled). A non-finite command holds the servo where it is (the
        plant refuses one; the observer must not take its phase off with it).
        """
        self.advance(fin_cmd)
        return self.wrench()

    def advance(self, fin_cmd: tuple[float, float]) -> None:
        """Advance the servo one control step with the command held (see :meth:`step`)."""
        p = self.params
        f_cmd, b_cmd = float(fin_cmd[0]), float(fin_cmd[1])
        if math.isfinite(f_cmd) and math.isfinite(b_cmd):
            f_cmd, b_cmd = servo_command(p, f_cmd, b_cmd)  # as ExactPlant.step
            df, db = p.f_slew * self.h, p.bias_slew * self.h
            freq, bias, phi = self.freq, self.bias, self.phi
            for _ in range(self.n_sub):
                freq += min(max(f_cmd - freq, -df), df)
                bias += min(max(b_cmd - bias, -db), db)
                phi += self.h * TWO_PI * freq
            self.freq, self.bias, self.phi = freq, bias, math.fmod(phi, TWO_PI)
