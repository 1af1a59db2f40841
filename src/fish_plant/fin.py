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

import numpy as np

from fish_plant.params import FishParams, j1

TWO_PI = 2.0 * math.pi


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
