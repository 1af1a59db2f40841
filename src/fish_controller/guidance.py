"""Guidance and velocity correction (Section 3.2) with the adaptive current estimate (Eq 35).

Per control step, from the (tail-beat averaged) pose and the reference sample:
- the reference velocity through the water w = p_d' - v_f_hat (the current estimate is taken
  out of the reference, Eq 25), and from it psi_d (Eq 17), u_d = |w| and
  r_d = (w_x w_y' - w_y w_x') / u_d^2 (the corrected formula below Eq 19, NOTES.md);
- the body-frame errors x_e, y_e (Eq 16) and psi_e = psi - psi_d (Eq 18);
- the velocity correction (Eq 22) u_r = u_d cos psi_e - k_x x_e,
  r_r = r_d - k_y u_d y_e - k_psi sin psi_e. The paper writes k_y = 1 [1/m^2]; the lateral
  convergence rate of this law is about k_y u_d^2 / k_psi, so with the time-scaled references
  (u_d ~ 0.08 m/s instead of the paper's ~1.2 m/s) k_y is scaled by (1.2/0.08)^2 to keep the
  paper's rate (docs/design.md);
- the current estimate (Eq 35) v_f_hat' = gamma (z1 + c1 z2) with z1 = p - p_d (Eq 24) and
  z2 = z1' + c1 z1 (the sliding variable of Eq 27, z1' measured from the averaged pose),
  projected onto |v_f_hat| <= v_f_max (Assumption 1) so it cannot wind up.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fish_controller.trajectories import RefSample
from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.params import FishParams
from fish_plant.vec import Vector, floats


@dataclass(frozen=True)
class GuidanceGains:
    """Gains of Eq 22 and Eq 35 (paper values in Section 4 where the paper gives them)."""

    k_x: float = 1.35  # 1/s, Eq 22 (Section 4)
    k_psi: float = 0.8  # 1/s, Eq 22; paper 3.2, lowered below the yaw loop (docs/design.md)
    k_y: float = 225.0  # 1/m^2, Eq 22 has 1; scaled by (1.2 / 0.08)^2, see module docstring
    lookahead: float = 0.35  # m, if > 0 replaces k_y by k_psi / (lookahead u_d) (LOS form);
    # 0.35 m (0.8 body lengths) = lateral bandwidth u_d / lookahead ~ 0.2 1/s, below the
    # ~0.3 1/s where the fin's side force moves the fish the wrong way first (docs/design.md)
    c1: float = 1.25  # 1/s, Eq 27/35 (Section 4)
    gamma: float = 0.85  # 1/s, Eq 35 (Section 4)
    v_f_max: float = 0.1  # m/s, Assumption 1 bound: about the fish's cruise speed
    u_max: float = 0.12  # m/s, surge reference limit: just below cruise at f_max (0.125 m/s)
    r_max: float = 0.09  # rad/s, yaw-rate reference limit: 90 % of the tightest turn's rate
    sideslip_feedforward: bool = True  # errors in the frame of the reference turn's crab angle
    adapt_current: bool = True  # run the current estimate (False: v_f_hat stays 0)
    current_law: str = "kinematic"  # "kinematic" (measurable error) or "paper" (Eq 35)
    # --- issue 9: no windup, beat-clean heading, acquisition, divergence watch -------------
    u_min_fraction: float = 0.5  # surge-reference floor as a fraction of u_d: a fish ahead of
    # its reference slows to half speed instead of stopping, so it keeps steerage (the fin's
    # yaw authority scales with f^2; at u_r = 0 the tail stops and the bias saturates uselessly)
    beat_sync: bool = False  # beat averages in fin phase (fish_plant.beat), else in time
    position_average: bool = False  # beat-average the position fed back too (LOS input)
    heading_average: bool = True  # heading feedback on the beat-averaged yaw, advanced by half
    # a beat with the averaged yaw rate (the raw yaw ripples ~4 mrad at the beat frequency)
    acquire: bool = True  # start by acquisition (fish_controller.acquisition); False: the
    # paper's literal start, the reference clock runs from t = 0 (scenario ``start: paper``)
    acq_tol_position: float = 0.01  # m, cross-track error to start the clock (2.2 % of 0.45 m)
    acq_tol_heading: float = 0.05  # rad, course error (a 10 mm lateral drift per 0.2 m of path)
    acq_tol_speed: float = 0.005  # m/s, surge error (6 % of the 0.08 m/s reference speed)
    acq_tol_yaw_rate: float = 0.02  # rad/s, yaw-rate error (the yaw loop's boundary layer)
    acq_hold: float = 2.0  # s, the bounds hold this long (about half the surge time constant)
    acq_window: float = 0.0  # s, trailing mean of the trim errors before the bounds judge
    # them (fish_controller.acquisition.TrimWindow): one wave period where the water has
    # waves the fish swings with (the scenarios with a wave set it); 0: instantaneous
    acq_timeout: float = 90.0  # s, acquisition gives up (20 surge time constants of 4.5 s)
    watch_bound: float = 0.225  # m, divergence-watch error bound: 0.5 body length (Table 1)
    watch_time: float = 10.0  # s, how long the error may stay above the bound (issue 9)
    disturbance_feedforward: bool = True  # issue 10 hook: the observer's lateral estimate
    # Y + N / c_t enters the crab angle (fish_plant.agent_model.disturbance_crab_angle)
    crab_tau: float = 10.0  # s, its low-pass: 1 / 0.1 1/s, below the lateral bandwidth 0.2 1/s
    current_cutoff: float = 0.0  # rad/s, issue 10: corner of the wave filter of the kinematic
    # current estimate (a second-order Butterworth low-pass after the 1/gamma stage; 0: off).
    # Set (0.2 rad/s) by the scenarios whose water has an orbital wave motion (swell,
    # wave_drift, offshore); off elsewhere, where its lag only costs (docs/design.md 6.1)
    pose_filter: float = 0.0  # rad/s, corner w of the complementary filter of the measured
    # position (PoseFilter; docs/design.md 6.2): the position the guidance uses is the
    # integrated velocity through the water, corrected towards the measurement at w, so a
    # quantised or noisy pose (the serial link's 1 mm) does not reach the fin; 0: off

    def __post_init__(self) -> None:
        """current_law one of the two laws, every number finite and >= 0 (FishConfigError)."""
        if self.current_law not in ("kinematic", "paper"):
            raise FishConfigError(
                f"current_law={self.current_law!r} must be 'kinematic' or 'paper'"
            )
        for name in (
            "k_x",
            "k_psi",
            "k_y",
            "lookahead",
            "c1",
            "gamma",
            "v_f_max",
            "u_max",
            "r_max",
            "u_min_fraction",
            "acq_tol_position",
            "acq_tol_heading",
            "acq_tol_speed",
            "acq_tol_yaw_rate",
            "acq_hold",
            "acq_window",
            "acq_timeout",
            "watch_bound",
            "watch_time",
            "current_cutoff",
            "pose_filter",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0):
                raise FishConfigError(f"guidance gain {name}={value!r} must be finite and >= 0")
        if self.acquire and self.acq_window + self.acq_hold > self.acq_timeout:
            raise FishConfigError(
                f"guidance gains acq_window={self.acq_window:g} s + acq_hold={self.acq_hold:g} s "
                f"must be <= acq_timeout={self.acq_timeout:g} s: the trim window must fill and "
                f"hold before acquisition gives up"
            )
        if self.u_min_fraction > 1.0:
            raise FishConfigError(
                f"guidance gain u_min_fraction={self.u_min_fraction!r} must be <= 1"
            )


@dataclass(frozen=True)
class GuidanceState:
    """Current estimate v_f_hat (world, m/s) and the last z1 for its derivative."""

    v_f_hat: np.ndarray  # (2,)
    last_z1: np.ndarray | None = None  # (2,) m, z1 of the previous sample (Eq 35's z1')
    last_p: Vector | None = None  # (2,) m, position of the previous sample
    last_water: Vector | None = None  # (2,) J(psi) v at the previous sample
    v_f_kin: Vector | None = None  # (2,) m/s, the kinematic stage before the wave filter
    v_f_rate: Vector | None = None  # (2,) m/s^2, the wave filter's derivative state


def wave_filter_step(
    y: np.ndarray, y_dot: np.ndarray, x: np.ndarray, dt: float, cutoff: float
) -> tuple[np.ndarray, np.ndarray]:
    """One step of the second-order Butterworth low-pass y'' = wc^2 (x - y) - sqrt(2) wc y'.

    Semi-implicit Euler (the rate first, then the value with the new rate), stable for
    wc dt < 1; at wc = 0.2 rad/s and dt = 0.01 s the step is 500x inside that.

    Args:
        y: (2,) filter output [m/s].
        y_dot: (2,) its rate [m/s^2].
        x: (2,) input, the kinematic current estimate [m/s].
        dt: step [s].
        cutoff: corner frequency wc [rad/s].

    Returns:
        The new (y, y_dot).
    """
    wc = float(cutoff)
    rate: np.ndarray = y_dot + dt * (wc * wc * (x - y) - math.sqrt(2.0) * wc * y_dot)
    out: np.ndarray = y + dt * rate
    return out, rate


@dataclass(frozen=True)
class GuidanceOutput:
    """Everything the velocity correction computed at one step."""

    psi_d: float  # rad, Eq 17 (through the water)
    u_d: float  # m/s
    r_d: float  # rad/s
    x_e: float  # m, Eq 16
    y_e: float  # m, Eq 16
    psi_e: float  # rad, Eq 18 (course minus psi_d), wrapped to (-pi, pi]
    u_r: float  # m/s, Eq 22
    r_r: float  # rad/s, Eq 22
    z1: np.ndarray  # (2,) m, Eq 24 (position part)
    v_f_hat: np.ndarray  # (2,) m/s


def steady_turn_sway(params: FishParams, u: float, r: float) -> float:
    """Sway speed v [m/s] of a steady turn at surge u and yaw rate r on the agent model.

    In a steady turn the fin's side force Fy both makes the yaw torque (-c_t Fy balances the
    yaw damping and the Munk moment) and pushes the fish sideways:
      yaw:  0 = (m11 - m22) u v - (N_r + N_rr |r|) r - c_t Fy
      sway: 0 = -m11 u r - (Y_v + Y_vv |v|) v + Fy
    Eliminating Fy gives g(v) = b - c v - Y_vv |v| v = 0 with c = Y_v - (m11 - m22) u / c_t and
    b = -m11 u r - (N_r + N_rr |r|) r / c_t; g is decreasing, its root has the sign of b.
    """
    p = params
    c = p.y_v - (p.m11 - p.m22) * u / p.c_t
    b = -p.m11 * u * r - (p.n_r + p.n_rr * abs(r)) * r / p.c_t
    if c <= 0.0:
        c = 1e-9
    mag = (-c + math.sqrt(c * c + 4.0 * p.y_vv * abs(b))) / (2.0 * p.y_vv)
    return math.copysign(mag, b)


def water_velocity_xy(psi: float, u: float, v: float) -> tuple[float, float]:
    """J(psi) (u, v) as two floats: the velocity through the water in the world frame (Eq 1)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * u - s * v, s * u + c * v


def water_velocity_world(psi: float, nu: Vector) -> np.ndarray:
    """J(psi) (u, v): the velocity through the water in the world frame (Eq 1)."""
    return np.array(water_velocity_xy(psi, float(nu[0]), float(nu[1])))


def clip_norm(v: np.ndarray, bound: float) -> np.ndarray:
    """The vector v projected onto the disc |v| <= bound (Assumption 1's bound on v_f)."""
    norm = float(np.hypot(v[0], v[1]))
    return v * (bound / norm) if norm > bound else v


def _clip_norm2(v0: float, v1: float, bound: float) -> tuple[float, float]:
    """:func:`clip_norm` of the vector (v0, v1) in floats (the same values).

    The norm is np.hypot's, as there (math.hypot may differ in the last bit); a vector well
    inside the disc (|v|^2 below 0.98 bound^2, far beyond the rounding of either) needs none.
    """
    if v0 * v0 + v1 * v1 < 0.98 * bound * bound:
        return v0, v1
    norm = float(np.hypot(v0, v1))
    if norm > bound:
        k = bound / norm
        return v0 * k, v1 * k
    return v0, v1


def kinematic_current_step(
    v_f_hat: np.ndarray,
    p_now: np.ndarray,
    p_last: np.ndarray,
    water_now: np.ndarray,
    water_last: np.ndarray | None,
    dt: float,
    gamma: float,
) -> np.ndarray:
    """One step of the kinematic current estimate (docs/design.md, "current estimate").

    The measurable current error is the ground velocity from the pose minus the velocity
    through the water rotated to the world frame, J(psi) v (Eq 1), both un-averaged (the beat
    ripple is in both and cancels), the latter by the trapezoid rule over the sample interval:
      v_f_hat <- v_f_hat + dt gamma ((p_k - p_{k-1}) / dt - J v (trapezoid) - v_f_hat).
    A first-order low-pass of time constant 1 / gamma; no projection (the caller bounds it).
    """
    ground = (np.asarray(p_now, float) - np.asarray(p_last, float)) / dt
    water = water_now if water_last is None else 0.5 * (water_now + water_last)
    v_new: np.ndarray = v_f_hat + dt * gamma * (ground - water - v_f_hat)
    return v_new


#: rad/s, the pose filter's corner where the pose crosses the serial link (1 mm, FISH_STATE;
#: ``fish-run --bridge`` sets it unless the scenario does): three times the fastest loop that
#: closes through the fish (about 0.3 1/s, where the fin's side force moves it the wrong way
#: first; GuidanceGains.lookahead), so that those loops see the measured position, and low
#: enough that the link's millimetre steps reach the guidance at 0.18 of their size and their
#: step-to-step increments, which the current estimate differentiates, at 1.5 %
#: (tests/unit/test_pose_filter.py; the fin's ripple in docs/design.md 6.2).
LINK_POSE_FILTER = 1.0


class PoseFilter:
    """Complementary filter of the measured position (``GuidanceGains.pose_filter``).

    The position is the integral of the ground velocity J(psi) v + v_c (Eq 1 with the
    current), and the velocity through the water, the twist, comes at a finer resolution than
    the pose. The filter integrates it (trapezoid, like the current estimate) with a velocity
    offset b_hat of its own (the current, and any bias of the twist), and corrects both
    towards the measured position: a critically damped second-order observer of corner w,

        p_pred = p_hat + dt (J v (trapezoid) + b_hat),   e = p - p_pred,
        p_hat  = p_pred + 2 w dt e,                      b_hat = b_hat + w^2 dt e.

    Below w the measurement wins, above it the integrated velocity: the measurement's
    quantisation and noise are attenuated, the beat ripple (in both) passes unchanged. Its own
    offset makes it unbiased for a constant current (a ramp of the current leaves ramp / w^2)
    and keeps it independent of the guidance's current estimate, which it feeds.
    """

    def __init__(self, corner: float) -> None:
        """The filter with corner ``corner`` [rad/s] (> 0)."""
        if not (math.isfinite(corner) and corner > 0.0):
            raise FishConfigError(f"pose_filter={corner!r} must be a finite corner > 0 rad/s")
        self.corner = float(corner)
        self.p_hat: tuple[float, float] | None = None
        self.b_hat = (0.0, 0.0)  # m/s, the velocity offset (world)
        self._water: tuple[float, float] | None = None

    def step(self, p: Vector, psi: float, nu: Vector, dt: float) -> tuple[float, float]:
        """The filtered position from the measured one ``p`` (2,), the yaw and the twist.

        ``dt`` [s] is the time since the sample before (>= 0; 0, a repeated sample, leaves the
        estimate as it was).

        Raises:
            NonFiniteError: an input is not finite; the filter's state is left as it was, so
                a rejected sample does not poison the samples after it.
        """
        p0, p1 = float(p[0]), float(p[1])
        if not all(math.isfinite(v) for v in (p0, p1, psi, float(nu[0]), float(nu[1]))):
            raise NonFiniteError(f"pose filter input not finite: p=({p0}, {p1}), psi={psi}")
        w0, w1 = water_velocity_xy(psi, float(nu[0]), float(nu[1]))
        if self.p_hat is None or self._water is None:
            self.p_hat = (p0, p1)
        elif dt > 0.0:
            h0, h1 = self.p_hat
            l0, l1 = self._water
            b0, b1 = self.b_hat
            q0 = h0 + dt * (0.5 * (w0 + l0) + b0)
            q1 = h1 + dt * (0.5 * (w1 + l1) + b1)
            e0, e1 = p0 - q0, p1 - q1
            k1 = min(2.0 * self.corner * dt, 1.0)
            k2 = self.corner * self.corner * dt
            self.p_hat = (q0 + k1 * e0, q1 + k1 * e1)
            self.b_hat = (b0 + k2 * e0, b1 + k2 * e1)
        self._water = (w0, w1)
        return self.p_hat


class Guidance:
    """Velocity correction and current adaptation; ``step`` is one control period."""

    def __init__(self, gains: GuidanceGains, params: FishParams) -> None:
        """Guidance with ``gains`` on the fish ``params`` (its steady-turn crab angle)."""
        self.gains = gains
        self.params = params

    def initial_state(self) -> GuidanceState:
        """No current estimated yet, no previous sample."""
        return GuidanceState(v_f_hat=np.zeros(2))

    def step(
        self,
        state: GuidanceState,
        eta: Vector,
        nu: Vector,
        ref: RefSample,
        dt: float,
        nu_raw: Vector | None = None,
        crab_feedforward: float = 0.0,
        eta_raw: Vector | None = None,
    ) -> tuple[GuidanceState, GuidanceOutput]:
        """One guidance step (module docstring).

        Args:
            state: the state before this step.
            eta: (3,) pose x, y [m], psi [rad].
            nu: (3,) tail-beat averaged velocity u, v [m/s], r [rad/s].
            ref: the reference sample at this step's time.
            dt: control period [s].
            nu_raw: (3,) un-averaged velocity of this sample, which feeds the current
                estimate (default nu).
            crab_feedforward: an extra crab angle [rad] added to the steady-turn one: the
                place where a lateral disturbance feedforward enters (a side force F_y or a
                yaw torque makes the fish crab; issue 10 feeds the observer's estimate here).
            eta_raw: (3,) the un-averaged pose of this sample for the current estimate, whose
                ground and water velocities must carry the same beat ripple (default eta,
                when eta is the raw pose).

        Returns:
            The new state and this step's output.

        Raises:
            NonFiniteError: eta or nu is NaN or infinite.
            FishConfigError: the reference speed through the water is ~0 (Eq 17 undefined).
        """
        # Python floats throughout (a step's 2-vectors as numpy arrays cost more than their
        # arithmetic): every operation as the array form of the module docstring, elementwise
        # and in the same order, so the values are the same to the last bit.
        g = self.gains
        e = floats(eta)
        n = floats(nu)
        if not (all(map(math.isfinite, e)) and all(map(math.isfinite, n))):
            raise NonFiniteError(f"guidance input not finite: eta={e}, nu={n}")
        vf0, vf1 = floats(state.v_f_hat)
        dp0, dp1 = floats(ref.dp)
        ddp0, ddp1 = floats(ref.ddp)
        rp0, rp1 = floats(ref.p)
        w0, w1 = dp0 - vf0, dp1 - vf1  # reference velocity through the water
        # w' = p_d'': the current estimate is treated as slowly varying (Eq 33)
        u_d = math.hypot(w0, w1)
        if u_d < 1e-6:
            raise FishConfigError(
                f"reference speed through the water {u_d:.3g} m/s at t={ref.t:.2f} s is ~0: "
                "the fish cannot hold a heading without moving (Eq 17 undefined)"
            )
        psi_d = math.atan2(w1, w0)  # Eq 17
        r_d = (w0 * ddp1 - w1 * ddp0) / (u_d * u_d)  # corrected r_d below Eq 19
        x, y, psi = e[0], e[1], e[2]
        # sideslip: the fin's side force makes the fish crab (v ~ 0.3 u in the tightest turn),
        # so the errors are taken in the frame of the course chi = psi + beta (Eq 16-22 with
        # psi -> chi), beta the crab angle the reference turn needs on the agent model (a
        # feedforward: the measured sideslip answers the fin the wrong way first)
        beta = float(crab_feedforward)
        if g.sideslip_feedforward:
            beta += math.atan2(steady_turn_sway(self.params, u_d, r_d), u_d)
        chi = psi + beta
        ex, ey = x - rp0, y - rp1
        c, s = math.cos(chi), math.sin(chi)
        x_e = c * ex + s * ey  # Eq 16
        y_e = -s * ex + c * ey
        psi_e = math.remainder(chi - psi_d, 2.0 * math.pi)  # Eq 18
        speed_r = u_d * math.cos(psi_e) - g.k_x * x_e  # Eq 22, speed along the course
        # its surge component, floored at u_min_fraction u_d (anti-windup: a fish ahead of its
        # reference slows but never stops, so it keeps steerage and rejoins the timing)
        u_floor = min(g.u_min_fraction * u_d * math.cos(beta), g.u_max)
        u_r = min(max(speed_r * math.cos(beta), u_floor), g.u_max)
        # Eq 22: r_r = r_d - k_y u_d y_e - k_psi sin(psi_e). The lateral term is put inside the
        # heading error, k_psi sin(psi_e + atan(k_y u_d y_e / k_psi)): identical to first order,
        # but a large y_e then asks at most a 90-degree correction instead of an unbounded
        # yaw rate (line-of-sight form, lookahead k_psi / (k_y u_d)).
        if g.lookahead > 0.0:  # k_y u_d / k_psi = 1 / lookahead: a speed-independent LOS
            los = math.atan(y_e / g.lookahead)
        else:
            los = math.atan(g.k_y * u_d * y_e / g.k_psi) if g.k_psi > 0.0 else 0.0
        r_r = r_d - g.k_psi * math.sin(psi_e + los)
        r_r = min(max(r_r, -g.r_max), g.r_max)
        # z1 = p - p_d (Eq 24); the current estimate's inputs: the raw pose and velocity
        er = e if eta_raw is None else floats(eta_raw)
        nr = n if nu_raw is None else floats(nu_raw)
        pn0, pn1 = er[0], er[1]
        wn0, wn1 = water_velocity_xy(er[2], nr[0], nr[1])
        v0, v1 = vf0, vf1
        k0, k1 = (vf0, vf1) if state.v_f_kin is None else floats(state.v_f_kin)
        q0, q1 = (0.0, 0.0) if state.v_f_rate is None else floats(state.v_f_rate)
        if g.adapt_current and state.last_p is not None:
            if g.current_law == "kinematic":
                # the measurable current error (kinematic_current_step, docs/design.md)
                pl0, pl1 = floats(state.last_p)
                gr0, gr1 = (pn0 - pl0) / dt, (pn1 - pl1) / dt
                if state.last_water is None:
                    wa0, wa1 = wn0, wn1
                else:
                    wl0, wl1 = floats(state.last_water)
                    wa0, wa1 = 0.5 * (wn0 + wl0), 0.5 * (wn1 + wl1)
                kg = dt * g.gamma
                k0, k1 = _clip_norm2(
                    k0 + kg * (gr0 - wa0 - k0), k1 + kg * (gr1 - wa1 - k1), g.v_f_max
                )
                v0, v1 = k0, k1
                if g.current_cutoff > 0.0:  # issue 10: the waves' orbital velocity out
                    wc = float(g.current_cutoff)  # wave_filter_step
                    wc2, wcs = wc * wc, math.sqrt(2.0) * wc
                    q0 = q0 + dt * (wc2 * (k0 - vf0) - wcs * q0)
                    q1 = q1 + dt * (wc2 * (k1 - vf1) - wcs * q1)
                    v0, v1 = vf0 + dt * q0, vf1 + dt * q1
            else:  # "paper": Eq 35 with z2 = z1' + c1 z1 measured from the pose
                assert state.last_z1 is not None
                lz0, lz1 = floats(state.last_z1)
                z20 = (ex - lz0) / dt + g.c1 * ex
                z21 = (ey - lz1) / dt + g.c1 * ey
                kg = dt * g.gamma
                v0, v1 = vf0 + kg * (ex + g.c1 * z20), vf1 + kg * (ey + g.c1 * z21)
            v0, v1 = _clip_norm2(v0, v1, g.v_f_max)  # projection onto Assumption 1's bound
        z1 = np.array((ex, ey))
        v_new = np.array((v0, v1))
        out = GuidanceOutput(
            psi_d=psi_d,
            u_d=u_d,
            r_d=r_d,
            x_e=x_e,
            y_e=y_e,
            psi_e=psi_e,
            u_r=u_r,
            r_r=r_r,
            z1=z1,
            v_f_hat=v_new,
        )
        return (
            GuidanceState(
                v_f_hat=v_new,
                last_z1=z1,
                last_p=(pn0, pn1),
                last_water=(wn0, wn1),
                v_f_kin=(k0, k1),
                v_f_rate=(q0, q1),
            ),
            out,
        )
