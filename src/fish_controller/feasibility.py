"""Is a path flyable? The reference against the fish's manoeuvring envelope (issue 9).

Eq 15 (curvature <= 1 / xi_0, xi_0 the tightest turn at full authority) is necessary but not
sufficient: the exact plant's steady turn radius grows as the fish slows (at full bias,
0.88 m at 3.3 Hz, 1.6 m at 2 Hz, 3 m at 1.2 Hz: the side force and the drag both scale with the
tail-beat frequency squared, the turn's centripetal demand with u r), and the surge
acceleration and deceleration the fin can produce are small (under 0.016 m/s^2). So every
sample of the reference is checked against the measured envelope
(:func:`fish_plant.envelope.manoeuvring_envelope`) through the water, w = p_d' - v_f with the
scenario's current v_f(t), with margins for the feedback and the unknown part of the
disturbances:

- the speed: |w| <= ``SPEED_MARGIN`` x the largest steady speed;
- the turn: the yaw rate through the water <= ``YAW_MARGIN`` x the largest steady yaw rate
  at |w|;
- the timing: the acceleration along the path within ``ACCEL_MARGIN`` x the acceleration (or
  deceleration) the fin produces at |w|.

A failure names the time, the demand and the limit (:class:`InfeasibleTrajectoryError`), and
says whether re-timing the path (a uniform stretch of its time, ``--retime``) can help:
:func:`retime_factor` finds the smallest stretch that passes.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fish_controller.trajectories import Retimed, Trajectory
from fish_msgs_py.errors import InfeasibleTrajectoryError
from fish_plant.envelope import SPEED_MARGIN, ManoeuvringEnvelope

#: Share of the steady yaw rate a reference may ask: the rest is authority for the position
#: feedback (Eq 22) and for the disturbances (engineering choice, like SPEED_MARGIN).
YAW_MARGIN = 0.8
#: Share of the fin's surge acceleration / deceleration a reference may ask (same reason).
ACCEL_MARGIN = 0.8
#: Sampling step of the check [s] (the references change over seconds).
CHECK_DT = 0.05


@dataclass(frozen=True)
class EnvelopeViolation:
    """The first sample of a reference outside the envelope.

    Attributes:
        t: reference time [s].
        what: "speed", "turn", "acceleration" or "deceleration".
        demand: what the reference asks there (m/s, rad/s or m/s^2).
        limit: what the envelope allows there (same unit).
        unit: the unit of demand and limit.
        speed: the speed through the water of the failing end [m/s].
    """

    t: float
    what: str
    demand: float
    limit: float
    unit: str
    speed: float

    def message(self, name: str) -> str:
        """One line naming the time, the demand and the limit."""
        return (
            f"trajectory '{name}' outside the fish's envelope at t={self.t:.2f} s: {self.what} "
            f"demand {self.demand:.4g} {self.unit} > limit {self.limit:.4g} {self.unit} "
            f"(speed through the water {self.speed:.3f} m/s)"
        )


#: A known current as a function of time: t [s] -> (2,) world-frame velocity [m/s].
CurrentFn = Callable[[float], np.ndarray]


#: Window of the current's slow part [s]: longer than the longest swell period (12 s) and
#: than the fish's time constants (4.5 s), shorter than a turn of the path.
CURRENT_WINDOW = 20.0


def _slow_part(vf: np.ndarray, dt: float) -> np.ndarray:
    """The current's centred moving average over CURRENT_WINDOW (its slow part).

    The fish flies a path through the slowly varying current (Eq 33); a wave's orbital
    velocity, which reverses within a wave period, is a disturbance the feedback rejects, not
    a drift the path must be flown through.
    """
    n = max(1, min(len(vf), int(round(CURRENT_WINDOW / dt))))
    if n == 1:
        return vf
    kernel = np.ones(n)
    count = np.convolve(np.ones(len(vf)), kernel, mode="same")  # the window shrinks at the ends
    return np.column_stack([np.convolve(vf[:, i], kernel, mode="same") / count for i in range(2)])


def envelope_violation(
    trajectory: Trajectory,
    t0: float,
    t1: float,
    env: ManoeuvringEnvelope,
    current: CurrentFn | None = None,
    dt: float = CHECK_DT,
    yaw_margin: float = YAW_MARGIN,
) -> EnvelopeViolation | None:
    """The first sample of the reference on [t0, t1] outside the envelope, or None.

    The demand is taken through the water, w = p_d' - v_f (Eq 25) with v_f the known current
    (``current``, None: still water): speed |w|, yaw rate (w x w') / |w|^2 (the corrected
    r_d below Eq 19 through the water; the current is slowly varying, w' = p_d''), and the
    acceleration of |w| along the path.
    """
    ts = np.arange(max(t0, trajectory.t0), min(t1, trajectory.t_end) + 1e-9, dt)
    _p, dp, ddp, _ = trajectory.sample_array(ts)
    if current is not None:
        vf = np.array([np.asarray(current(float(t)), dtype=float)[:2] for t in ts])
        dp = dp - _slow_part(vf, dt)
    u_w = np.hypot(dp[:, 0], dp[:, 1])
    safe = np.maximum(u_w, 1e-9)
    r_w = np.abs(dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0]) / safe**2
    a_t = (dp[:, 0] * ddp[:, 0] + dp[:, 1] * ddp[:, 1]) / safe
    v_max = SPEED_MARGIN * env.max_speed
    checks: list[tuple[str, np.ndarray, np.ndarray, str, np.ndarray]] = [
        ("speed", u_w, np.full_like(u_w, v_max), "m/s", u_w),
        ("turn", r_w, yaw_margin * env.max_yaw_rate(u_w), "rad/s", u_w),
        ("acceleration", a_t, ACCEL_MARGIN * env.max_accel(u_w), "m/s^2", u_w),
        ("deceleration", -a_t, ACCEL_MARGIN * env.max_decel(u_w), "m/s^2", u_w),
    ]
    first: EnvelopeViolation | None = None
    for what, demand, limit, unit, speed in checks:
        bad = ~(demand <= limit)
        if np.any(bad):
            i = int(np.argmax(bad))
            if first is None or ts[i] < first.t:
                first = EnvelopeViolation(
                    float(ts[i]), what, float(demand[i]), float(limit[i]), unit, float(speed[i])
                )
    return first


def check_envelope(
    trajectory: Trajectory,
    t0: float,
    t1: float,
    env: ManoeuvringEnvelope,
    current: CurrentFn | None = None,
    yaw_margin: float = YAW_MARGIN,
) -> None:
    """Refuse a reference outside the envelope on [t0, t1] (module docstring).

    Raises:
        InfeasibleTrajectoryError: names the time, the demand and the limit, and the stretch
            of ``--retime`` that would pass if there is one.
    """
    v = envelope_violation(trajectory, t0, t1, env, current, yaw_margin=yaw_margin)
    if v is None:
        return
    k = retime_factor(trajectory, t0, t1, env, current, yaw_margin=yaw_margin)
    hint = (
        f"; --retime would fly it {k:.3f} x slower"
        if k is not None
        else "; no uniform re-timing helps (the path's shape is outside the envelope)"
    )
    raise InfeasibleTrajectoryError(v.message(trajectory.name) + hint)


def retime_factor(
    trajectory: Trajectory,
    t0: float,
    t1: float,
    env: ManoeuvringEnvelope,
    current: CurrentFn | None = None,
    factors: tuple[float, ...] = (1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.5, 3.0),
    yaw_margin: float = YAW_MARGIN,
) -> float | None:
    """The smallest stretch (time x factor) that puts the reference inside the envelope.

    Slower is not always better: the fish's turning radius grows as it slows, so a path that
    fails on a turn may fail more slowly; then None.
    """
    ts = np.arange(max(t0, trajectory.t0), min(t1, trajectory.t_end) + 1e-9, CHECK_DT)
    _p, dp, _a, _j = trajectory.sample_array(ts)
    slowest = float(np.min(np.hypot(dp[:, 0], dp[:, 1])))
    for k in factors:
        if slowest / k < env.min_speed:  # slower than the fish's slowest steady swimming
            break
        rt = Retimed(trajectory, k)
        if envelope_violation(rt, t0 * k, t1 * k, env, current, yaw_margin=yaw_margin) is None:
            return k
    return None


def max_curvature_at(
    env: ManoeuvringEnvelope, speed: float, yaw_margin: float = YAW_MARGIN
) -> float:
    """The tightest curvature the reference may ask at ``speed`` [1/m] (with ``yaw_margin``)."""
    r = float(env.max_yaw_rate(np.array([speed]))[0])
    return yaw_margin * r / speed if speed > 0 and math.isfinite(r) else 0.0


def yaw_margin_for(torque_disturbance: float, max_fin_torque: float) -> float:
    """YAW_MARGIN less the share of the fin's yaw torque a known yaw disturbance takes.

    The steady envelope is the fin's whole authority; a yaw-torque disturbance of amplitude
    N_d needs N_d / N_max of it at any time (the sine scenario's wave: 21 %), so a reference
    may ask only the rest minus the feedback's share. Never below 0.2.
    """
    share = torque_disturbance / max_fin_torque if max_fin_torque > 0 else 0.0
    return max(0.2, YAW_MARGIN - share)
