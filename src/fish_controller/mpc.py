"""DOB-MPC baseline: linear time-varying MPC on the agent model (Eq 3), solved by OSQP.

The paper gives only its settings (Section 4): state weights K0 = diag(2, 2, 2), input weights
Kk = diag(10, 0, 10), control horizon Nc = 30, prediction horizon Np = 60, relaxation factor
rho = 10. The formulation here (docs/baselines.md) is the textbook tracking MPC those settings
belong to (increment-weighted inputs, one slack variable on softened constraints):

State and input. xi = [x_e, y_e, psi_e, u, v, r] with the path-frame errors of
:mod:`fish_controller.baseline_block` and the tail-beat-averaged velocity; input
w = [w_x, w_psi], the surge force and yaw torque as fractions of the fin's authority,
  tau_x = F_max w_x,   tau_psi = T_max w_psi,   T_max = c_t F_max sin(bias_max),
acting through the fin's coupling as the wrench [tau_x, -tau_psi / c_t, tau_psi] (Section 3.4).

Model. Eq 1 in the rotating path frame plus Eq 3 with the NDO estimate d_hat as a measured
disturbance held over the horizon (zero for a run without observer), and the offset-free
drift v_c (world frame, rotated into the path frame as (v_cx, v_cy)):
  x_e' = u cos psi_e - v sin psi_e - u_d + r_d y_e + v_cx
  y_e' = u sin psi_e + v cos psi_e - r_d x_e + v_cy
  psi_e' = r - r_d,   M nu' = G w + d_hat - B(nu) nu.
The drift is offset-free MPC's disturbance model (Pannocchia & Rawlings 2003, the standard
remedy for a constant disturbance the model lacks): a position drift estimated from what the
kinematics fail to predict, i.e. ground velocity minus velocity through the water. Issue 10:
that is exactly the guidance's current estimate, so the MPC takes the shared one
(``ControlInputs.v_f_hat``, /fish/observer/current) instead of keeping its own: every
controller with an observer uses the same observer output and the same current estimate.
Without it the MPC, which has no integral action, drifts with the current at up to 20 mm/s
(docs/baselines.md).
It is linearised along the reference at each prediction step k (t_k = t + k h): at zero
position error and the agent model's steady motion that keeps the fish on the path through
the drift, velocity through the water w_k = p_d'(t_k) - v_c, nu_k = |w_k| (cos b, sin b, .)
with r = r_w (the turn rate of w) and heading psi_e = atan2(w_k) - psi_d - b, b the
steady-turn crab angle (if ``crab_feedforward``); discretised with the zero-order hold
(second-order Taylor expansion on h/4, squared twice), kept affine (first-order Taylor plus
the model's drift c_k).

Cost (OSQP's 1/2 z'Pz + q'z, here written without the 1/2):
  sum_{k=1..Np} (e_k - e*_k)' K0 (e_k - e*_k) + sum_{j=0..Nc-1} dw_j' R dw_j + rho eps^2
with e = (x_e, y_e, psi_e), e*_k = (0, 0, psi_e of that steady motion),
dw_j = w_j - w_{j-1} (w_{-1} the last input),
R = diag(10, 10) (Kk's sway entry 0 says the sway force is no independent input), inputs held
after Nc. Constraints: the fin's reachable set as hard constraints on every w_j (box
0 <= w_x <= 1, |w_psi| <= 1, the bias cone |Fy| <= tau_x tan(bias_max) and two tangents of the
F_max circle on each side), and the fish's speed envelope 0 <= u_k <= U_cruise,
|r_k| <= r_max softened by one slack eps >= 0 penalised by rho (the "relaxation factor").

The QP is condensed (states eliminated, decision variables w_0..w_{Nc-1} and eps), set up
once; every solve updates only the values of P, q, A, l, u (one sparsity pattern) and OSQP
warm-starts from the last solution.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from fish_controller.baseline_block import BaselineBlock, path_errors
from fish_controller.guidance import steady_turn_sway
from fish_controller.trajectories import RefSample, Trajectory
from fish_msgs_py.errors import FishConfigError
from fish_plant.agent_model import AgentModel
from fish_plant.envelope import fish_envelope
from fish_plant.params import FishParams

if TYPE_CHECKING:  # imported where used: osqp and scipy.sparse take ~0.2 s, only the MPC uses them
    import osqp
    import scipy.sparse as sp

NX = 6  # state size of the model: x_e, y_e, psi_e, u, v, r
NZ = 2  # integral states zeta = (int x_e, int y_e), appended in the prediction
NU = 2  # input size: w_x, w_psi
#: Tangent directions (rad) of the F_max circle that bound the fin's set in the force plane;
#: with the box (0 rad) they cut at most 1 - cos(pi/16) = 2 % beyond the circle.
CAP_ANGLES = (math.pi / 8.0, math.pi / 4.0)
#: OSQP settings (engineering choices, measured in docs/baselines.md: with these the solution
#: matches a tight SLSQP solve to 1e-4 of the authority, tests/unit/test_baselines.py).
#: Sub-steps 2^m of the discretisation (m halvings): with h = 0.3 s and the yaw pole at
#: 3 1/s one sub-step is h / 4 * 3 = 0.23, whose Taylor error is 2e-3 of the step.
DISCRETE_HALVINGS = 2
#: The softened envelope is imposed on every ENVELOPE_EVERY-th prediction step (0.4 s at the
#: default h = 0.2 s, about the yaw time constant m33 / N_r = 0.35 s); on all 60 it triples
#: the solve time (measured with h = 0.1 s, docs/baselines.md).
ENVELOPE_EVERY = 2
OSQP_SETTINGS: dict[str, object] = {
    "eps_abs": 1e-4,
    "eps_rel": 1e-4,
    "max_iter": 4000,
    "polishing": False,
    "verbose": False,
    "warm_starting": True,
}


@dataclass(frozen=True)
class MpcGains:
    """Weights, horizons and timing of the MPC.

    Defaults: the best of the sweep on the ``tuning`` scenario (launch_scripts/
    tune_baselines.py, docs/baselines.md), started from the paper's K0 = diag(2, 2, 2),
    Kk = diag(10, 0, 10), Nc = 30, Np = 60, rho = 10 (Section 4). Weights are on errors in m
    and rad and on inputs as fractions of the fin's authority (module docstring).
    """

    q_x: float = 2.0  # 1/m^2, K0 (paper 2)
    q_y: float = 2.0  # 1/m^2, K0 (paper 2)
    q_psi: float = 0.6  # 1/rad^2, K0 (paper 2; sweep)
    r_x: float = 0.01  # -, Kk on the surge-input increment (paper 10; sweep)
    r_psi: float = 0.003  # -, Kk on the yaw-input increment (paper 10; sweep)
    rho: float = 10.0  # s^2/m^2, slack penalty of the softened envelope (paper 10)
    n_c: int = 30  # control horizon (paper 30)
    n_p: int = 60  # prediction horizon (paper 60)
    dt_pred: float = 0.2  # s, prediction step: 12 s horizon (sweep over 0.05 .. 0.5 s)
    solve_every: int = 1  # control steps per QP solve (1: every step at 100 Hz)
    crab_feedforward: bool = True  # linearise about the model's steady-turn crab (sweep)
    q_int: float = 0.003  # 1/(m s)^2, weight on the integral of x_e, y_e (not in the paper)
    int_limit: float = 1.0  # m s, clamp of that integral (anti-windup; 50 mm held for 20 s)
    #: Use the shared current estimate as the offset-free drift (module docstring; False: no
    #: drift model, the ablation of the offset-free term).
    drift_model: bool = True

    def __post_init__(self) -> None:
        """Bools bool, integers >= 1, numbers finite >= 0, n_c <= n_p (FishConfigError)."""
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool", bool):
                if not isinstance(value, bool):
                    raise FishConfigError(f"MPC gain {f.name}={value!r} must be true or false")
            elif f.type in ("int", int):
                if (
                    isinstance(value, bool)
                    or not isinstance(value, (int, float))
                    or (value != int(value) or value < 1)
                ):
                    raise FishConfigError(f"MPC gain {f.name}={value!r} must be an integer >= 1")
                object.__setattr__(self, f.name, int(value))
            elif (
                isinstance(value, bool)
                or not isinstance(value, (int, float))
                or not (math.isfinite(value) and value >= 0.0)
            ):
                raise FishConfigError(f"MPC gain {f.name}={value!r} must be finite and >= 0")
        if self.n_c > self.n_p:
            raise FishConfigError(f"MPC n_c={self.n_c} must be <= n_p={self.n_p}")
        if self.dt_pred <= 0.0:
            raise FishConfigError(f"MPC dt_pred={self.dt_pred} s must be > 0")
        if self.q_x + self.q_y + self.q_psi <= 0.0:
            raise FishConfigError("MPC state weights q_x, q_y, q_psi are all 0")


#: Defaults: the best of the tuning sweep (launch_scripts/tune_baselines.py, ``tuning``
#: scenario only; docs/baselines.md), started from the paper's K0, Kk, Nc, Np, rho.
DEFAULT_MPC_GAINS = MpcGains()


@dataclass(frozen=True)
class Linearisation:
    """Discrete affine model xi_{k+1} = A_k xi_k + B_k w_k + c_k for k = 0..Np-1."""

    A: np.ndarray  # (Np, 6, 6)
    B: np.ndarray  # (Np, 6, 2)
    c: np.ndarray  # (Np, 6)
    psi_target: np.ndarray  # (Np + 1,) rad, psi_e of the steady motion at t + k h


@dataclass(frozen=True)
class MpcSolution:
    """One QP solve: the plan and OSQP's report."""

    w: np.ndarray  # (Nc, 2) planned normalised inputs
    slack: float
    status: str
    iterations: int
    solve_time: float  # s, OSQP's own solve time
    ok: bool


class LtvMpc:
    """The QP of the module docstring: ``linearise`` then ``solve`` once per MPC step.

    Condensed form: the states are eliminated with the affine model,
      xi_{k+1} = f_k + G_k W,   W = (w_0 .. w_{Nc-1}),
    so the decision variables are z = (W, eps), 2 Nc + 1 of them. (A sparse form with the
    states as variables was tried first: OSQP needed 400-4000 iterations on its chain of 60
    equality blocks and missed 100 Hz by a factor 3; condensed it needs tens to a few hundred.)
    P, q, A, l, u keep one sparsity pattern (set up once); every solve updates their values.
    """

    def __init__(
        self, params: FishParams, gains: MpcGains, settings: dict[str, object] | None = None
    ) -> None:
        """The QP's fixed structure; ``settings`` override OSQP_SETTINGS."""
        self.params = params
        self.gains = gains
        self.model = AgentModel(params)
        p = params
        self.f_max = p.max_thrust  # N
        self.t_max = p.c_t * p.max_thrust * math.sin(p.bias_max)  # N m
        self.G = np.array([[self.f_max, 0.0], [0.0, -self.t_max / p.c_t], [0.0, self.t_max]])
        env = fish_envelope(params)
        self.u_hi = env.cruise_speed  # m/s, soft bound on u (the fish's top speed)
        self.r_hi = env.max_yaw_rate  # rad/s, soft bound on |r| (tightest turn)
        self.n_p, self.n_c = gains.n_p, gains.n_c
        self.n_w = NU * self.n_c
        self.n_var = self.n_w + 1
        #: prediction steps k (1..Np) whose u_k, r_k carry the softened envelope
        self.env_steps = np.arange(ENVELOPE_EVERY, self.n_p + 1, ENVELOPE_EVERY)
        self._build_pattern()
        self.settings = dict(OSQP_SETTINGS)
        if settings:
            self.settings.update(settings)
        self._solver: osqp.OSQP | None = None
        #: The cost is scaled by 1 / max diag(P) of the first QP: with the tuned weights it is
        #: O(1e-4), and OSQP's eps_abs acts on unscaled residuals, so unscaled a "solved" QP
        #: could be 10 % off its optimum (seen as 0 <-> 3.3 Hz chatter of the fin command).
        self._cost_scale: float | None = None

    @property
    def i_eps(self) -> int:
        """Index of the slack eps among the decision variables."""
        return self.n_var - 1

    def input_index(self, k: int) -> int:
        """Input acting over prediction interval k = 0..Np-1 (held after Nc)."""
        return min(k, self.n_c - 1)

    # --- fixed structure ----------------------------------------------------------------
    def _build_pattern(self) -> None:
        n_c, nw = self.n_c, self.n_w
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        count = 0

        def add(r: Any, c: Any, v: Any) -> int:
            nonlocal count
            r, c = np.asarray(r).ravel(), np.asarray(c).ravel()
            rows.append(r)
            cols.append(c)
            vals.append(np.asarray(v, dtype=float).ravel())
            start = count
            count += r.size
            return start

        lo: list[float] = []
        hi: list[float] = []
        b = self.params.bias_max
        sb = math.sin(b)
        row = 0
        for j in range(n_c):  # the fin's set on every input (constant rows)
            c0 = NU * j
            add([row, row + 1], [c0, c0 + 1], [1.0, 1.0])  # box
            lo += [0.0, -1.0]
            hi += [1.0, 1.0]
            row += 2
            for sgn in (1.0, -1.0):  # cone: w_x / cos b + sgn w_psi >= 0
                add([row, row], [c0, c0 + 1], [1.0 / math.cos(b), sgn])
                lo.append(0.0)
                hi.append(math.inf)
                row += 1
            for th in CAP_ANGLES:  # circle tangents: w_x cos th +- sin b sin th w_psi <= 1
                for sgn in (1.0, -1.0):
                    add([row, row], [c0, c0 + 1], [math.cos(th), sgn * sb * math.sin(th)])
                    lo.append(-math.inf)
                    hi.append(1.0)
                    row += 1
        self._n_input_rows = row
        # softened envelope on u_k, r_k: rows [G_k W -+ eps] within the bounds minus f_k;
        # where each G entry goes (entry number <- (k - 1, state, column)) and each row's bound
        pos: list[np.ndarray] = []
        src: list[np.ndarray] = []
        env_rows: list[tuple[int, int, float, float]] = []  # (k - 1, state, lo, hi)
        for k in self.env_steps:
            ncol = NU * (self.input_index(int(k) - 1) + 1)  # inputs that reach xi_k
            for state, b_lo, b_hi in ((3, 0.0, self.u_hi), (5, -self.r_hi, self.r_hi)):
                for sgn, lo_, hi_ in ((-1.0, -math.inf, b_hi), (1.0, b_lo, math.inf)):
                    start = add(
                        np.full(ncol + 1, row),
                        np.r_[np.arange(ncol), self.i_eps],
                        np.r_[np.ones(ncol), sgn],
                    )
                    pos.append(start + np.arange(ncol))
                    src.append(
                        np.column_stack(
                            [np.full(ncol, k - 1), np.full(ncol, state), np.arange(ncol)]
                        )
                    )
                    env_rows.append((int(k) - 1, state, lo_, hi_))
                    row += 1
        self._env_pos = np.concatenate(pos)
        self._env_src = tuple(np.concatenate(src).T)
        er = np.array(env_rows, dtype=float)
        self._env_k, self._env_state = er[:, 0].astype(int), er[:, 1].astype(int)
        self._env_lo, self._env_hi = er[:, 2], er[:, 3]
        add([row], [self.i_eps], [1.0])  # eps >= 0
        row += 1
        self.n_con = row
        self._entry_vals = np.concatenate(vals)
        self._A_order, self._A_csc = _tagged_csc(
            np.concatenate(rows), np.concatenate(cols), self._entry_vals, (row, self.n_var)
        )
        self._l_in = np.array(lo)
        self._u_in = np.array(hi)
        # cost: the W block of P is dense (upper triangle), then rho on eps
        iu, ju = np.triu_indices(nw)
        self._P_iu, self._P_ju = iu, ju
        p_rows = np.r_[iu, self.i_eps]
        p_cols = np.r_[ju, self.i_eps]
        self._P_vals = np.zeros(len(p_rows))
        self._P_order, self._P_csc = _tagged_csc(
            p_rows, p_cols, np.ones(len(p_rows)), (self.n_var, self.n_var)
        )
        g = self.gains
        self.R = np.array([g.r_x, g.r_psi])
        D = np.eye(n_c) - np.eye(n_c, k=-1)  # (D w)_j = w_j - w_{j-1}, (D w)_0 = w_0
        self._P_inputs = 2.0 * np.kron(D.T @ D, np.diag(self.R))
        # weighted states: x_e, y_e, psi_e (K0) and, if q_int > 0, the error integrals
        self._cost_states = [0, 1, 2] + ([NX, NX + 1] if g.q_int > 0.0 else [])
        self._q_err = np.array([g.q_x, g.q_y, g.q_psi] + [g.q_int] * (len(self._cost_states) - 3))

    # --- per-step data --------------------------------------------------------------------
    def linearise(
        self,
        trajectory: Trajectory,
        t: float,
        d_hat: np.ndarray,
        v_c: np.ndarray | None = None,
    ) -> Linearisation:
        """A_k, B_k, c_k along the reference from t (module docstring).

        ``v_c`` (m/s, world frame) is the offset-free drift estimate held over the horizon
        (None or 0: no current in the model). The linearisation point is the steady motion
        that keeps the fish on the path through that drift: velocity through the water
        w_k = p_d'(t_k) - v_c, speed |w_k|, turn rate r_w = (w x w') / |w|^2, heading
        atan2(w_k) - b_k with b_k the crab angle at (|w_k|, r_w) if ``crab_feedforward``.
        """
        g, p = self.gains, self.params
        h = g.dt_pred
        ts = t + h * np.arange(self.n_p + 1)
        _, dp, ddp, _ = trajectory.sample_array(ts)
        u_d = np.hypot(dp[:, 0], dp[:, 1])
        if np.any(u_d < 1e-6):
            raise FishConfigError(f"reference speed ~0 within the MPC horizon from t={t:.2f} s")
        r_d = (dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0]) / (u_d * u_d)
        psi_d = np.arctan2(dp[:, 1], dp[:, 0])
        vc = np.zeros(2) if v_c is None else np.asarray(v_c, dtype=float)
        wv = dp - vc[None, :]  # velocity through the water the path asks
        u_w = np.hypot(wv[:, 0], wv[:, 1])
        if np.any(u_w < 1e-6):
            raise FishConfigError(
                f"reference speed through the water ~0 within the MPC horizon from t={t:.2f} s"
                f" (drift estimate {vc.tolist()} m/s)"
            )
        r_w = (wv[:, 0] * ddp[:, 1] - wv[:, 1] * ddp[:, 0]) / (u_w * u_w)
        if g.crab_feedforward:
            v_ss = np.array(
                [steady_turn_sway(p, float(a), float(b)) for a, b in zip(u_w, r_w, strict=True)]
            )
            beta = np.arctan2(v_ss, u_w)
        else:
            beta = np.zeros_like(u_w)
        # heading of the steady motion relative to the path frame (the psi_e target)
        psi_bar = (
            np.remainder(np.arctan2(wv[:, 1], wv[:, 0]) - psi_d - beta + np.pi, 2.0 * np.pi)
            - np.pi
        )
        # the drift in the path frame at each step
        drift_x = np.cos(psi_d) * vc[0] + np.sin(psi_d) * vc[1]
        drift_y = -np.sin(psi_d) * vc[0] + np.cos(psi_d) * vc[1]
        n = self.n_p
        ub, vb, rb = u_w[:n] * np.cos(beta[:n]), u_w[:n] * np.sin(beta[:n]), r_w[:n]
        rp = r_d[:n]  # rotation rate of the path frame
        psib = psi_bar[:n]
        cps, sps = np.cos(psib), np.sin(psib)
        A = np.zeros((n, NX, NX))
        A[:, 0, 1] = rp
        A[:, 0, 2] = -ub * sps - vb * cps
        A[:, 0, 3] = cps
        A[:, 0, 4] = -sps
        A[:, 1, 0] = -rp
        A[:, 1, 2] = ub * cps - vb * sps
        A[:, 1, 3] = sps
        A[:, 1, 4] = cps
        A[:, 2, 5] = 1.0
        m11, m22 = p.m11, p.m22
        JB = np.zeros((n, 3, 3))  # Jacobian of B(nu) nu (agent_model.b_times_v)
        JB[:, 0, 0] = p.x_u + 2.0 * p.x_uu * np.abs(ub)
        JB[:, 0, 1] = -m22 * rb
        JB[:, 0, 2] = -m22 * vb
        JB[:, 1, 0] = m11 * rb
        JB[:, 1, 1] = p.y_v + 2.0 * p.y_vv * np.abs(vb)
        JB[:, 1, 2] = m11 * ub + p.y_r
        JB[:, 2, 0] = -(m11 - m22) * vb
        JB[:, 2, 1] = -(m11 - m22) * ub + p.n_v
        JB[:, 2, 2] = p.n_r + 2.0 * p.n_rr * np.abs(rb)
        Minv = np.diag(self.model.M_inv)
        A[:, 3:, 3:] = -Minv[None, :, None] * JB
        Bc = np.zeros((NX, NU))
        Bc[3:, :] = Minv[:, None] * self.G
        # drift at the linearisation point, then the affine term c = f(xi_bar) - A xi_bar
        bv = np.stack(
            [
                -m22 * vb * rb + (p.x_u + p.x_uu * np.abs(ub)) * ub,
                m11 * ub * rb + (p.y_v + p.y_vv * np.abs(vb)) * vb + p.y_r * rb,
                -(m11 - m22) * ub * vb + p.n_v * vb + (p.n_r + p.n_rr * np.abs(rb)) * rb,
            ],
            axis=1,
        )
        f = np.zeros((n, NX))
        f[:, 0] = ub * cps - vb * sps - u_d[:n] + drift_x[:n]
        f[:, 1] = ub * sps + vb * cps + drift_y[:n]
        f[:, 2] = rb - rp
        f[:, 3:] = (np.asarray(d_hat, float)[None, :] - bv) * Minv[None, :]
        xb = np.zeros((n, NX))
        xb[:, 2], xb[:, 3], xb[:, 4], xb[:, 5] = psib, ub, vb, rb
        c_cont = f - np.einsum("kij,kj->ki", A, xb)
        # zero-order hold over h: second-order Taylor on h / 2^m, then m squarings
        # (Phi, Gam) -> (Phi^2, (I + Phi) Gam); exact to O((h / 2^m)^3) per sub-step
        eye = np.eye(NX)[None]
        hs = h / 2**DISCRETE_HALVINGS
        Phi = eye + hs * A + 0.5 * hs * hs * np.einsum("kij,kjl->kil", A, A)
        Gam = hs * eye + 0.5 * hs * hs * A
        for _ in range(DISCRETE_HALVINGS):
            Gam = Gam + np.einsum("kij,kjl->kil", Phi, Gam)
            Phi = np.einsum("kij,kjl->kil", Phi, Phi)
        Bd = np.einsum("kij,jl->kil", Gam, Bc)
        cd = np.einsum("kij,kj->ki", Gam, c_cont)
        return Linearisation(A=Phi, B=Bd, c=cd, psi_target=psi_bar)

    def predict(
        self, lin: Linearisation, xi0: np.ndarray, zeta0: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """(f, G) with [xi, zeta]_{k+1} = f[k] + G[k] W for k = 0..Np-1.

        Shapes (Np, 8) and (Np, 8, 2Nc); zeta_{k+1} = zeta_k + h (x_e, y_e)_k is the integral
        of the position error (zeta0: its measured value, default 0).
        """
        h = self.gains.dt_pred
        f = np.zeros((self.n_p, NX + NZ))
        G = np.zeros((self.n_p, NX + NZ, self.n_w))
        x = np.asarray(xi0, dtype=float)
        z = np.zeros(NZ) if zeta0 is None else np.asarray(zeta0, dtype=float)
        Gk = np.zeros((NX, self.n_w))
        Gz = np.zeros((NZ, self.n_w))
        for k in range(self.n_p):
            j = NU * self.input_index(k)
            z = z + h * x[:NZ]
            Gz = Gz + h * Gk[:NZ]
            Gk = lin.A[k] @ Gk
            Gk[:, j : j + NU] += lin.B[k]
            x = lin.A[k] @ x + lin.c[k]
            f[k, :NX], f[k, NX:] = x, z
            G[k, :NX], G[k, NX:] = Gk, Gz
        return f, G

    def qp_data(
        self,
        lin: Linearisation,
        xi0: np.ndarray,
        w_prev: np.ndarray,
        zeta0: np.ndarray | None = None,
    ) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """(P, q, A, l, u) of the condensed QP (OSQP form: min 1/2 z'Pz + q'z, l <= Az <= u)."""
        Px, q, Ax, lo, hi = self.qp_values(lin, xi0, w_prev, zeta0)
        P = self._P_csc.copy()
        P.data = Px
        A = self._A_csc.copy()
        A.data = Ax
        return P, q, A, lo, hi

    def qp_values(
        self,
        lin: Linearisation,
        xi0: np.ndarray,
        w_prev: np.ndarray,
        zeta0: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(P.data, q, A.data, l, u) in the fixed CSC patterns of the first setup."""
        f, G = self.predict(lin, xi0, zeta0)
        n_p = self.n_p
        cost_states = self._cost_states
        ne = len(cost_states)
        Ge = G[:, cost_states, :].reshape(ne * n_p, self.n_w)
        target = np.zeros((n_p, ne))
        target[:, 2] = lin.psi_target[1:]
        qv = np.tile(self._q_err, n_p)
        resid = (f[:, cost_states] - target).ravel()
        Pw = 2.0 * Ge.T @ (qv[:, None] * Ge) + self._P_inputs
        q = np.zeros(self.n_var)
        q[: self.n_w] = 2.0 * Ge.T @ (qv * resid)
        q[:NU] -= 2.0 * self.R * np.asarray(w_prev, float)
        if self._cost_scale is None:  # fixed from the first QP on (warm starts stay valid)
            self._cost_scale = 1.0 / max(float(np.max(np.diag(Pw))), 1e-12)
        c = self._cost_scale
        q *= c
        Px = c * np.r_[Pw[self._P_iu, self._P_ju], 2.0 * self.gains.rho][self._P_order]
        vals = self._entry_vals.copy()
        vals[self._env_pos] = G[self._env_src]
        free = f[self._env_k, self._env_state]
        lo = np.r_[self._l_in, self._env_lo - free, 0.0]  # -inf stays -inf
        hi = np.r_[self._u_in, self._env_hi - free, math.inf]
        return Px, q, vals[self._A_order], lo, hi

    def solve(
        self,
        lin: Linearisation,
        xi0: np.ndarray,
        w_prev: np.ndarray,
        zeta0: np.ndarray | None = None,
    ) -> MpcSolution:
        """Solve the QP with OSQP (set up on the first call, then updated and warm-started)."""
        if self._solver is None:
            import osqp

            P, q, A, lo, hi = self.qp_data(lin, xi0, w_prev, zeta0)
            self._solver = osqp.OSQP()
            self._solver.setup(P, q, A, lo, hi, **self.settings)
        else:
            Px, q, Ax, lo, hi = self.qp_values(lin, xi0, w_prev, zeta0)
            self._solver.update(q=q, l=lo, u=hi, Px=Px, Ax=Ax)
        res = self._solver.solve(raise_error=False)
        status = str(res.info.status)
        x = res.x
        ok = (
            x is not None
            and bool(np.all(np.isfinite(x)))
            and status in ("solved", "solved inaccurate", "maximum iterations reached")
        )
        if not ok:
            x = np.full(self.n_var, np.nan)
        return MpcSolution(
            w=x[: self.n_w].reshape(self.n_c, NU),
            slack=float(x[self.i_eps]),
            status=status,
            iterations=int(res.info.iter),
            solve_time=float(res.info.solve_time),
            ok=ok,
        )


def _tagged_csc(
    rows: np.ndarray, cols: np.ndarray, vals: np.ndarray, shape: tuple[int, int]
) -> tuple[np.ndarray, sp.csc_matrix]:
    """(order, M): CSC matrix M of the entries, explicit zeros kept, and each slot's entry.

    ``order`` is the entry number of every CSC slot, so that new values v (in entry order) go
    in as ``M.data = v[order]``.
    """
    import scipy.sparse as sp

    tag = sp.coo_matrix(
        (np.arange(1, len(rows) + 1, dtype=float), (rows, cols)), shape=shape
    ).tocsc()
    tag.sort_indices()
    order = tag.data.astype(np.int64) - 1
    if len(order) != len(rows):
        raise AssertionError("MPC QP pattern has duplicate entries")
    M = sp.csc_matrix(
        (np.asarray(vals, float)[order], tag.indices.copy(), tag.indptr.copy()), shape=shape
    )
    return order, M


class MpcBlock(BaselineBlock):
    """DOB-MPC: the LTV MPC above, one QP every ``solve_every`` control steps.

    Between solves the plan's input for the elapsed time is applied (piecewise constant over
    the prediction steps). A failed solve (OSQP status other than solved / inaccurate /
    max-iter, or NaN) falls back to the rest of the last plan and is counted in ``failures``.
    """

    def __init__(
        self,
        params: FishParams,
        gains: MpcGains,
        rate: float,
        trajectory: Trajectory,
        use_observer: bool,
    ) -> None:
        """The MPC block; ``use_observer`` puts d_hat into the prediction (DOB-MPC)."""
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains
        self.mpc = LtvMpc(params, gains)
        self._plan: np.ndarray | None = None  # (Nc, 2)
        self._plan_t = 0.0
        self._w_prev = np.zeros(NU)
        self._zeta = np.zeros(NZ)  # m s, integral of (x_e, y_e) (used if q_int > 0)
        self._k = 0
        self.solves = 0  # QPs solved; their times go out as ControlStep.solve_time
        self.failures = 0  # of those, failed (the rest of the last plan was applied)

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        """(tau_x, tau_psi, QP time or None): the plan's input at t (a new QP when due)."""
        g = self.gains
        solve_time: float | None = None
        e = path_errors(ref, eta, nu)
        if self._plan is None or self._k % g.solve_every == 0:
            t0 = time.perf_counter()
            xi0 = np.array([e.x_e, e.y_e, e.psi_e, nu[0], nu[1], nu[2]])
            d = d_hat if self.use_observer else np.zeros(3)
            v_c = self.v_f_hat if g.drift_model else np.zeros(2)  # the shared estimate
            lin = self.mpc.linearise(self.trajectory, t, d, v_c)
            sol = self.mpc.solve(lin, xi0, self._w_prev, self._zeta)
            if sol.ok:
                self._plan = sol.w.copy()
                self._plan_t = t
            elif self._plan is None:
                self._plan = np.tile(self._w_prev, (g.n_c, 1))
                self._plan_t = t
            solve_time = time.perf_counter() - t0
            self.solves += 1
            self.failures += 0 if sol.ok else 1
        self._k += 1
        if g.q_int > 0.0:  # integral of the measured position error, clamped (anti-windup)
            self._zeta = np.clip(
                self._zeta + self.dt * np.array([e.x_e, e.y_e]), -g.int_limit, g.int_limit
            )
        assert self._plan is not None
        j = min(int((t - self._plan_t + 1e-9) / g.dt_pred), self.mpc.n_c - 1)
        w = self._plan[j]
        self._w_prev = w.copy()
        return self.mpc.f_max * float(w[0]), self.mpc.t_max * float(w[1]), solve_time
