"""Exact plant: 3-DOF surge-sway-yaw fish driven by the un-averaged caudal fin (Eq 1, 2, 36-43).

State x = [x, y, psi, u, v, r, phi]:
  x, y [m], psi [rad]  pose in the world frame (ENU), Eq 1;
  u, v [m/s], r [rad/s] velocity of the body through the water, body frame (x fwd, y left);
  phi [rad]            phase of the tail beat, phi' = 2 pi f, continuous across commands.

Dynamics (Fossen's 3-DOF manoeuvring model, the structure of Eq 2), with
M = diag(m11, m22, m33) (rigid body plus added mass), centre of gravity at the origin:
  m11 u' =  m22 v r - (X_u + X_uu |u|) u             + Fx_fin + d_x
  m22 v' = -m11 u r - (Y_v + Y_vv |v|) v - Y_r r     + Fy_fin + d_y
  m33 r' = (m11 - m22) u v - N_v v - (N_r + N_rr |r|) r + Tz_fin + d_psi
where the fin wrench is Eq 43 at the instantaneous tail angle (not averaged). The ocean
current v_f (world frame) enters the kinematics as in Eq 25:
  x' = u cos psi - v sin psi + v_fx,  y' = u sin psi + v cos psi + v_fy,  psi' = r.
This relative-velocity form is exact for an irrotational current and a neutrally buoyant body
(Fossen 2011, Sec. 10.3): an accelerating uniform current then moves the fish with it.

The fin servo follows its command through rate limits (f_slew [Hz/s], bias_slew [rad/s])
applied once per integrator sub-step. Integration: classical RK4 on ``plant_dt`` sub-steps,
cross-checked against scipy's solve_ivp in tests/unit/test_plant.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from fish_msgs_py.errors import FishConfigError, NonFiniteError
from fish_plant.params import FishParams
from fish_plant.vec import floats

TWO_PI = 2.0 * math.pi
STATE_SIZE = 7


def servo_command(params: FishParams, freq_cmd: float, bias_cmd: float) -> tuple[float, float]:
    """The command the fin servo acts on: clipped to [f_min, f_max] and +-bias_max.

    The servo saturates: a command beyond the limits is clipped, never applied.
    """
    p = params
    return min(max(freq_cmd, p.f_min), p.f_max), min(max(bias_cmd, -p.bias_max), p.bias_max)


def substeps(params: FishParams, dt: float) -> tuple[int, float]:
    """The RK4 sub-steps of a control step dt [s]: their number and length h [s].

    The servo slews once per sub-step, so a model of it (``fish_plant.fin.TailPhaseModel``)
    steps the same way.
    """
    n_sub = max(1, math.ceil(dt / params.plant_dt - 1e-9))
    return n_sub, dt / n_sub


@dataclass(frozen=True)
class PlantState:
    """Immutable state of the exact plant at time t [s]."""

    t: float
    x: np.ndarray  # (7,) [x, y, psi, u, v, r, phi]
    freq: float  # Hz, frequency the fin servo is at now
    bias: float  # rad, bias the fin servo is at now

    @property
    def eta(self) -> np.ndarray:
        """Pose [x, y, psi] (Eq 1)."""
        eta: np.ndarray = self.x[0:3].copy()
        return eta

    @property
    def nu(self) -> np.ndarray:
        """Velocity through the water [u, v, r] in the body frame."""
        nu: np.ndarray = self.x[3:6].copy()
        return nu

    @property
    def tail(self) -> tuple[float, float, float]:
        """The tail as the servo measures it: (phi in [0, 2 pi) [rad], f [Hz], bias [rad]).

        What FISH_TAIL carries from a real fish and /fish/fin/state from the simulated one
        (fish_msgs_py.topics.TAIL_STATE); phi (Eq 36) never decreases (f >= 0), so the
        remainder of 2 pi puts it in the contract's range.
        """
        return math.fmod(float(self.x[6]), 2.0 * math.pi), float(self.freq), float(self.bias)


class ExactPlant:
    """The referee: exact fish model, un-averaged Lighthill fin, current in the kinematics."""

    def __init__(self, params: FishParams) -> None:
        self.params = params
        p = params
        # constants of the right-hand side, unpacked once for speed
        self._k = (
            p.m11,
            p.m22,
            p.m33,
            p.x_u,
            p.x_uu,
            p.y_v,
            p.y_vv,
            p.y_r,
            p.n_v,
            p.n_r,
            p.n_rr,
            p.fin_gain,
            p.c_t,
            p.tail_length,
            p.delta_a,
        )

    # --- initial state ----------------------------------------------------------------
    def initial_state(
        self,
        eta0: npt.ArrayLike,
        nu0: npt.ArrayLike,
        t0: float = 0.0,
        phi0: float = 0.0,
        freq0: float = 0.0,
        bias0: float = 0.0,
    ) -> PlantState:
        """A state at rest in the fin (frequency freq0, bias bias0) with pose and velocity."""
        eta0 = np.asarray(eta0, dtype=float).reshape(3)
        nu0 = np.asarray(nu0, dtype=float).reshape(3)
        x = np.concatenate([eta0, nu0, [phi0]])
        if not np.all(np.isfinite(x)):
            raise NonFiniteError(f"initial plant state has a non-finite value: {x.tolist()}")
        self._check_command(freq0, bias0)
        return PlantState(t=float(t0), x=x, freq=float(freq0), bias=float(bias0))

    # --- right-hand side --------------------------------------------------------------
    def rhs(
        self,
        x: np.ndarray | list[float],
        freq: float,
        bias: float,
        d: tuple[float, float, float] | np.ndarray,
        current: tuple[float, float] | np.ndarray,
    ) -> list[float]:
        """Time derivative of the state for a fin held at (freq, bias) (Eq 1, 2, 25, 43)."""
        (m11, m22, m33, x_u, x_uu, y_v, y_vv, y_r, n_v, n_r, n_rr, g, c_t, L, d_a) = self._k
        _, _, psi, u, v, r, phi = x
        w = TWO_PI * freq
        s_phi = math.sin(phi)
        delta = bias + d_a * s_phi  # Eq 36
        dd = -d_a * w * w * s_phi  # delta'' for constant w
        sd = math.sin(delta)
        cd = math.cos(delta)
        fx = -0.5 * g * dd * sd  # Eq 43
        fy = 0.5 * g * dd * cd
        tz = -0.5 * g * c_t * dd * cd - g * L / 3.0 * dd
        cp = math.cos(psi)
        sp = math.sin(psi)
        return [
            u * cp - v * sp + current[0],
            u * sp + v * cp + current[1],
            r,
            (m22 * v * r - (x_u + x_uu * abs(u)) * u + fx + d[0]) / m11,
            (-m11 * u * r - (y_v + y_vv * abs(v)) * v - y_r * r + fy + d[1]) / m22,
            ((m11 - m22) * u * v - n_v * v - (n_r + n_rr * abs(r)) * r + tz + d[2]) / m33,
            w,
        ]

    # --- one control step -------------------------------------------------------------
    def step(
        self,
        state: PlantState,
        fin_cmd: tuple[float, float],
        d_body: np.ndarray,
        current_world: np.ndarray,
        dt: float,
    ) -> PlantState:
        """Advance by dt [s] with the fin command (freq [Hz], bias [rad]) held (zero-order hold).

        The disturbance wrench d_body (3,) [N, N, N m] and current (2,) [m/s] are held over the
        step, as the disturbance injector publishes them once per control step.
        """
        p = self.params
        freq_cmd, bias_cmd = float(fin_cmd[0]), float(fin_cmd[1])
        if not (math.isfinite(freq_cmd) and math.isfinite(bias_cmd)):
            raise NonFiniteError(
                f"fin command freq={freq_cmd} Hz, bias={bias_cmd} rad is not finite"
            )
        freq_cmd, bias_cmd = servo_command(p, freq_cmd, bias_cmd)
        if not (dt > 0.0 and math.isfinite(dt)):
            raise FishConfigError(f"plant step dt={dt} s must be > 0")
        d0, d1, d2 = floats(d_body)
        c0, c1 = floats(current_world)
        d = (d0, d1, d2)
        cur = (c0, c1)
        isfinite = math.isfinite
        if not (isfinite(d0) and isfinite(d1) and isfinite(d2) and isfinite(c0) and isfinite(c1)):
            raise NonFiniteError(f"disturbance {d} or current {cur} is not finite")
        n_sub, h = substeps(p, dt)
        x = state.x.tolist()
        freq, bias = state.freq, state.bias
        df_max = p.f_slew * h
        db_max = p.bias_slew * h
        try:
            x, freq, bias = self._integrate(
                x, n_sub, h, freq, bias, freq_cmd, bias_cmd, df_max, db_max, d, cur
            )
        except (ValueError, OverflowError) as exc:  # inf reached math.cos/sin mid-step
            raise NonFiniteError(
                f"plant state became non-finite at t={state.t + dt:.3f} s ({exc})"
            ) from exc
        x[6] = math.fmod(x[6], TWO_PI)  # keep the phase bounded; sin/cos are unchanged
        if not all(map(isfinite, x)):
            raise NonFiniteError(f"plant state became non-finite at t={state.t + dt:.3f} s: {x}")
        return PlantState(t=state.t + dt, x=np.array(x), freq=freq, bias=bias)

    def _integrate(
        self,
        x: list[float],
        n_sub: int,
        h: float,
        freq: float,
        bias: float,
        freq_cmd: float,
        bias_cmd: float,
        df_max: float,
        db_max: float,
        d: tuple[float, float, float],
        cur: tuple[float, float],
    ) -> tuple[list[float], float, float]:
        """RK4 over n_sub sub-steps with the servo slewing towards the command.

        The right-hand side of :meth:`rhs`, inlined (no call, no list per stage) with every
        product and sum in the same order as there, so the result is the same to the last bit
        (tests/unit/test_plant.py checks it against a loop over :meth:`rhs`). The fin's
        w = 2 pi f and -delta_A w^2 are computed once per sub-step, as the servo holds f over it.
        """
        (m11, m22, m33, x_u, x_uu, y_v, y_vv, y_r, n_v, n_r, n_rr, g, c_t, L, d_a) = self._k
        sin, cos = math.sin, math.cos
        # constant factors, grouped as Python evaluates the products of rhs left to right
        k_fx = -0.5 * g  # Eq 43
        k_fy = 0.5 * g
        k_tz1 = -0.5 * g * c_t
        k_tz2 = g * L / 3.0
        neg_m11 = -m11
        m11_m22 = m11 - m22
        neg_da = -d_a
        c0, c1 = cur
        d0, d1, d2 = d
        hh = 0.5 * h
        h6 = h / 6.0
        px, py, psi, u, v, r, phi = x
        for _ in range(n_sub):
            # the servo's slew, min(max(cmd - now, -limit), limit) as comparisons (the same
            # values: max(a, b) is b if b > a else a, min(a, b) is b if b < a else a)
            step = freq_cmd - freq
            step = -df_max if -df_max > step else step
            freq += df_max if df_max < step else step
            step = bias_cmd - bias
            step = -db_max if -db_max > step else step
            bias += db_max if db_max < step else step
            w = TWO_PI * freq
            k_dd = neg_da * w * w  # delta'' = -delta_A w^2 sin(phi), Eq 36
            # stage 1 at (psi, u, v, r, phi)
            s_phi = sin(phi)
            delta = bias + d_a * s_phi
            dd = k_dd * s_phi
            sd = sin(delta)
            cd = cos(delta)
            cp = cos(psi)
            sp = sin(psi)
            a0 = u * cp - v * sp + c0
            a1 = u * sp + v * cp + c1
            a2 = r
            a3 = (m22 * v * r - (x_u + x_uu * abs(u)) * u + k_fx * dd * sd + d0) / m11
            a4 = (
                neg_m11 * u * r - (y_v + y_vv * abs(v)) * v - y_r * r + k_fy * dd * cd + d1
            ) / m22
            a5 = (
                m11_m22 * u * v
                - n_v * v
                - (n_r + n_rr * abs(r)) * r
                + (k_tz1 * dd * cd - k_tz2 * dd)
                + d2
            ) / m33
            # stage 2 at x + h/2 k1
            psi2 = psi + hh * a2
            u2 = u + hh * a3
            v2 = v + hh * a4
            r2 = r + hh * a5
            phi2 = phi + hh * w
            s_phi = sin(phi2)
            delta = bias + d_a * s_phi
            dd = k_dd * s_phi
            sd = sin(delta)
            cd = cos(delta)
            cp = cos(psi2)
            sp = sin(psi2)
            fx2 = k_fx * dd * sd  # Eq 43 at the mid-step phase, shared by stages 2 and 3
            fy2 = k_fy * dd * cd
            tz2 = k_tz1 * dd * cd - k_tz2 * dd
            b0 = u2 * cp - v2 * sp + c0
            b1 = u2 * sp + v2 * cp + c1
            b2 = r2
            b3 = (m22 * v2 * r2 - (x_u + x_uu * abs(u2)) * u2 + fx2 + d0) / m11
            b4 = (neg_m11 * u2 * r2 - (y_v + y_vv * abs(v2)) * v2 - y_r * r2 + fy2 + d1) / m22
            b5 = (m11_m22 * u2 * v2 - n_v * v2 - (n_r + n_rr * abs(r2)) * r2 + tz2 + d2) / m33
            # stage 3 at x + h/2 k2 (the phase, hence the fin wrench, is that of stage 2)
            psi2 = psi + hh * b2
            u2 = u + hh * b3
            v2 = v + hh * b4
            r2 = r + hh * b5
            cp = cos(psi2)
            sp = sin(psi2)
            e0 = u2 * cp - v2 * sp + c0
            e1 = u2 * sp + v2 * cp + c1
            e2 = r2
            e3 = (m22 * v2 * r2 - (x_u + x_uu * abs(u2)) * u2 + fx2 + d0) / m11
            e4 = (neg_m11 * u2 * r2 - (y_v + y_vv * abs(v2)) * v2 - y_r * r2 + fy2 + d1) / m22
            e5 = (m11_m22 * u2 * v2 - n_v * v2 - (n_r + n_rr * abs(r2)) * r2 + tz2 + d2) / m33
            # stage 4 at x + h k3
            psi2 = psi + h * e2
            u2 = u + h * e3
            v2 = v + h * e4
            r2 = r + h * e5
            phi2 = phi + h * w
            s_phi = sin(phi2)
            delta = bias + d_a * s_phi
            dd = k_dd * s_phi
            sd = sin(delta)
            cd = cos(delta)
            cp = cos(psi2)
            sp = sin(psi2)
            f0 = u2 * cp - v2 * sp + c0
            f1 = u2 * sp + v2 * cp + c1
            f3 = (m22 * v2 * r2 - (x_u + x_uu * abs(u2)) * u2 + k_fx * dd * sd + d0) / m11
            f4 = (
                neg_m11 * u2 * r2 - (y_v + y_vv * abs(v2)) * v2 - y_r * r2 + k_fy * dd * cd + d1
            ) / m22
            f5 = (
                m11_m22 * u2 * v2
                - n_v * v2
                - (n_r + n_rr * abs(r2)) * r2
                + (k_tz1 * dd * cd - k_tz2 * dd)
                + d2
            ) / m33
            px += h6 * (a0 + 2.0 * b0 + 2.0 * e0 + f0)
            py += h6 * (a1 + 2.0 * b1 + 2.0 * e1 + f1)
            psi += h6 * (a2 + 2.0 * b2 + 2.0 * e2 + r2)
            u += h6 * (a3 + 2.0 * b3 + 2.0 * e3 + f3)
            v += h6 * (a4 + 2.0 * b4 + 2.0 * e4 + f4)
            r += h6 * (a5 + 2.0 * b5 + 2.0 * e5 + f5)
            phi += h6 * (w + 2.0 * w + 2.0 * w + w)
        return [px, py, psi, u, v, r, phi], freq, bias

    def _check_command(self, freq: float, bias: float) -> None:
        p = self.params
        if not (math.isfinite(freq) and math.isfinite(bias)):
            raise NonFiniteError(f"fin command freq={freq} Hz, bias={bias} rad is not finite")
        if freq < p.f_min - 1e-9 or freq > p.f_max + 1e-9:
            raise FishConfigError(
                f"fin frequency {freq} Hz outside [{p.f_min}, {p.f_max}] Hz (fin limits)"
            )
        if abs(bias) > p.bias_max + 1e-9:
            raise FishConfigError(f"fin bias {bias} rad outside +-{p.bias_max} rad (fin limits)")
