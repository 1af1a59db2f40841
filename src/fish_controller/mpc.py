"""DOB-MPC baseline: linear time-varying MPC on the agent model (Eq 3), solved by OSQP.

The paper gives only its settings (Section 4): state weights K0 = diag(2, 2, 2), input weights
Kk = diag(10, 0, 10), control horizon Nc = 30, prediction horizon Np = 60, relaxation factor
rho = 10. The formulation here (docs/baselines.md) is the textbook tracking MPC those settings
belong to (increment-weighted inputs, one slack variable on softened constraints):

State and input. xi = [x_e, y_e, psi_e, u, v, r] with the path-frame errors of
:mod:`fish_controller.baselines` and the tail-beat-averaged velocity; input w = [w_x, w_psi],
the surge force and yaw torque as fractions of the fin's authority,
  tau_x = F_max w_x,   tau_psi = T_max w_psi,   T_max = c_t F_max sin(bias_max),
acting through the fin's coupling as the wrench [tau_x, -tau_psi / c_t, tau_psi] (Section 3.4).

Model. Eq 1 in the rotating path frame plus Eq 3 with the NDO estimate d_hat as a measured
disturbance held over the horizon (zero for a run without observer):
  x_e' = u cos psi_e - v sin psi_e - u_d + r_d y_e,   y_e' = u sin psi_e + v cos psi_e - r_d x_e
  psi_e' = r - r_d,   M nu' = G w + d_hat - B(nu) nu.
It is linearised along the reference at each prediction step k (t_k = t + k h): at zero
position error and the agent model's steady motion on the path, nu_k = u_d (cos b, sin b, .)
with r = r_d and heading psi_e = -b, b the steady-turn crab angle; discretised with the
second-order Taylor expansion of the zero-order hold (A_d = I + hA + h^2/2 A^2,
B_d = (h + h^2/2 A) B), kept affine (first-order Taylor plus the model's drift c_k).

Cost (OSQP's 1/2 z'Pz + q'z, here written without the 1/2):
  sum_{k=1..Np} (e_k - e*_k)' K0 (e_k - e*_k) + sum_{j=0..Nc-1} dw_j' R dw_j + rho eps^2
with e = (x_e, y_e, psi_e), e*_k = (0, 0, -b_k), dw_j = w_j - w_{j-1} (w_{-1} the last input),
R = diag(10, 10) (Kk's sway entry 0 says the sway force is no independent input), inputs held
after Nc. Constraints: the fin's reachable set as hard constraints on every w_j (box
0 <= w_x <= 1, |w_psi| <= 1, the bias cone |Fy| <= tau_x tan(bias_max) and two tangents of the
F_max circle on each side), and the fish's speed envelope 0 <= u_k <= U_cruise,
|r_k| <= r_max softened by one slack eps >= 0 penalised by rho (the "relaxation factor").

Sparse QP in (xi_1..xi_Np, w_0..w_{Nc-1}, eps), set up once; every solve updates only the
values of the time-varying blocks (same sparsity pattern), q, l and u, and OSQP warm-starts
from the last solution.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from fish_controller.baselines import BaselineBlock, path_errors
from fish_controller.guidance import steady_turn_sway
from fish_controller.trajectories import RefSample, Trajectory
from fish_plant.agent_model import AgentModel
from fish_plant.envelope import fish_envelope
from fish_plant.errors import FishConfigError
from fish_plant.params import FishParams

NX = 6  # state size: x_e, y_e, psi_e, u, v, r
NU = 2  # input size: w_x, w_psi
#: Tangent directions (rad) of the F_max circle that bound the fin's set in the force plane;
#: with the box (0 rad) they cut at most 1 - cos(pi/16) = 2 % beyond the circle.
CAP_ANGLES = (math.pi / 8.0, math.pi / 4.0)
#: OSQP settings (engineering choices, measured in docs/baselines.md: with these the solution
#: matches a tight SLSQP solve to 1e-4 of the authority, tests/unit/test_baselines.py).
OSQP_SETTINGS = {
    "eps_abs": 1e-5, "eps_rel": 1e-5, "max_iter": 4000, "polishing": False, "verbose": False,
    "warm_starting": True,
}


@dataclass(frozen=True)
class MpcGains:
    """Weights, horizons and timing of the MPC (paper's values in Section 4 where given)."""

    q_x: float = 2.0  # 1/m^2, K0 (paper 2)
    q_y: float = 2.0  # 1/m^2, K0 (paper 2)
    q_psi: float = 2.0  # 1/rad^2, K0 (paper 2)
    r_x: float = 10.0  # -, Kk on the surge-input increment (paper 10)
    r_psi: float = 10.0  # -, Kk on the yaw-input increment (paper 10)
    rho: float = 10.0  # s^2/m^2, slack penalty of the softened envelope (paper 10)
    n_c: int = 30  # control horizon (paper 30)
    n_p: int = 60  # prediction horizon (paper 60)
    dt_pred: float = 0.1  # s, prediction step: 6 s horizon (surge time constant ~4.6 s)
    solve_every: int = 1  # control steps per QP solve (1: every step at 100 Hz)
    crab_feedforward: bool = True  # heading target -b_k (the model's steady crab angle)

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.type in ("bool", bool):
                if not isinstance(value, bool):
                    raise FishConfigError(f"MPC gain {f.name}={value!r} must be true or false")
            elif f.type in ("int", int):
                if isinstance(value, bool) or not isinstance(value, (int, float)) or (
                    value != int(value) or value < 1
                ):
                    raise FishConfigError(f"MPC gain {f.name}={value!r} must be an integer >= 1")
                object.__setattr__(self, f.name, int(value))
            elif isinstance(value, bool) or not isinstance(value, (int, float)) or not (
                math.isfinite(value) and value >= 0.0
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
    psi_target: np.ndarray  # (Np + 1,) rad, heading error target -b_k at t + k h


@dataclass(frozen=True)
class MpcSolution:
    w: np.ndarray  # (Nc, 2) planned normalised inputs
    xi: np.ndarray  # (Np, 6) predicted states xi_1..xi_Np
    slack: float
    status: str
    iterations: int
    solve_time: float  # s, OSQP's own solve time
    ok: bool


class LtvMpc:
    """The QP of the module docstring: ``linearise`` then ``solve`` once per MPC step."""

    def __init__(
        self, params: FishParams, gains: MpcGains, settings: dict[str, object] | None = None
    ) -> None:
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
        self.n_var = NX * self.n_p + NU * self.n_c + 1
        self._build_pattern()
        self.settings = dict(OSQP_SETTINGS)
        if settings:
            self.settings.update(settings)
        self._solver: osqp.OSQP | None = None

    # --- indices ------------------------------------------------------------------------
    def ix(self, k: int) -> int:
        """Column of xi_k (k = 1..Np)."""
        return NX * (k - 1)

    def iw(self, j: int) -> int:
        """Column of w_j (j = 0..Nc-1)."""
        return NX * self.n_p + NU * j

    @property
    def i_eps(self) -> int:
        return self.n_var - 1

    def input_index(self, k: int) -> int:
        """Input acting over prediction interval k (held after Nc)."""
        return min(k, self.n_c - 1)

    # --- fixed structure ----------------------------------------------------------------
    def _build_pattern(self) -> None:
        n_p, n_c = self.n_p, self.n_c
        rows: list[np.ndarray] = []
        cols: list[np.ndarray] = []
        vals: list[np.ndarray] = []
        var_slots: list[tuple[int, int]] = []  # (start, length) in the entry list: A then B
        count = 0

        def add(r: np.ndarray, c: np.ndarray, v: np.ndarray) -> int:
            nonlocal count
            rows.append(r.ravel())
            cols.append(c.ravel())
            vals.append(v.ravel().astype(float))
            start = count
            count += r.size
            return start

        ii, jj = np.meshgrid(np.arange(NX), np.arange(NX), indexing="ij")
        bi, bj = np.meshgrid(np.arange(NX), np.arange(NU), indexing="ij")
        # dynamics: xi_{k+1} - A_k xi_k - B_k w_j(k) = c_k  (row block k)
        for k in range(n_p):
            r0 = NX * k
            add(r0 + np.arange(NX), self.ix(k + 1) + np.arange(NX), np.ones(NX))
            if k >= 1:
                var_slots.append((add(r0 + ii, self.ix(k) + jj, np.ones((NX, NX))), NX * NX))
            else:
                var_slots.append((-1, 0))
            var_slots.append((
                add(r0 + bi, self.iw(self.input_index(k)) + bj, np.ones((NX, NU))), NX * NU
            ))
        row = NX * n_p
        self.n_eq = row
        lo: list[float] = []
        hi: list[float] = []
        b = self.params.bias_max
        sb = math.sin(b)
        for j in range(n_c):  # the fin's set on every input
            c0 = self.iw(j)
            add(np.array([row, row + 1]), np.array([c0, c0 + 1]), np.ones(2))  # box
            lo += [0.0, -1.0]
            hi += [1.0, 1.0]
            row += 2
            for sgn in (1.0, -1.0):  # cone: w_x / cos b + sgn w_psi >= 0
                add(np.array([row, row]), np.array([c0, c0 + 1]), np.array([1.0 / math.cos(b),
                                                                               sgn]))
                lo.append(0.0)
                hi.append(math.inf)
                row += 1
            for th in CAP_ANGLES:  # circle tangents: w_x cos th +- sin b sin th w_psi <= 1
                for sgn in (1.0, -1.0):
                    add(np.array([row, row]), np.array([c0, c0 + 1]),
                        np.array([math.cos(th), sgn * sb * math.sin(th)]))
                    lo.append(-math.inf)
                    hi.append(1.0)
                    row += 1
        for k in range(1, n_p + 1):  # softened envelope on u_k and r_k
            for state, bound_lo, bound_hi in ((3, 0.0, self.u_hi), (5, -self.r_hi, self.r_hi)):
                col = self.ix(k) + state
                add(np.array([row, row]), np.array([col, self.i_eps]), np.array([1.0, -1.0]))
                lo.append(-math.inf)
                hi.append(bound_hi)
                row += 1
                add(np.array([row, row]), np.array([col, self.i_eps]), np.array([1.0, 1.0]))
                lo.append(bound_lo)
                hi.append(math.inf)
                row += 1
        add(np.array([row]), np.array([self.i_eps]), np.ones(1))  # eps >= 0
        lo.append(0.0)
        hi.append(math.inf)
        row += 1
        self.n_con = row
        r_all = np.concatenate(rows)
        c_all = np.concatenate(cols)
        self._entry_vals = np.concatenate(vals)
        # CSC position of every entry: build with data = entry number + 1, then read it back
        tag = sp.coo_matrix(
            (np.arange(1, count + 1, dtype=float), (r_all, c_all)), shape=(row, self.n_var)
        ).tocsc()
        tag.sort_indices()
        order = tag.data.astype(np.int64) - 1  # csc slot -> entry number
        if len(order) != count:
            raise AssertionError("MPC constraint pattern has duplicate entries")
        self._csc_order = order
        self._A_csc = sp.csc_matrix((self._entry_vals[order], tag.indices.copy(),
                                     tag.indptr.copy()), shape=(row, self.n_var))
        self._var_slots = var_slots
        self._l_ineq = np.array(lo)
        self._u_ineq = np.array(hi)
        # cost: K0 on the errors, R on input increments, rho on the slack
        g = self.gains
        diag = np.zeros(self.n_var)
        qdiag = np.array([g.q_x, g.q_y, g.q_psi, 0.0, 0.0, 0.0])
        for k in range(1, n_p + 1):
            diag[self.ix(k):self.ix(k) + NX] = 2.0 * qdiag
        diag[self.i_eps] = 2.0 * g.rho
        P = sp.diags(diag).tolil()
        R = np.array([g.r_x, g.r_psi])
        D = sp.eye(n_c) - sp.eye(n_c, k=-1)  # (D w)_j = w_j - w_{j-1}, (D w)_0 = w_0
        Pw = 2.0 * sp.kron(D.T @ D, sp.diags(R))
        s0 = self.iw(0)
        P[s0:s0 + NU * n_c, s0:s0 + NU * n_c] = Pw
        self.P = sp.triu(P.tocsc(), format="csc")
        self.R = R

    # --- per-step data --------------------------------------------------------------------
    def linearise(
        self, trajectory: Trajectory, t: float, d_hat: np.ndarray
    ) -> Linearisation:
        """A_k, B_k, c_k along the reference from t (module docstring)."""
        g, p = self.gains, self.params
        h = g.dt_pred
        ts = t + h * np.arange(self.n_p + 1)
        _, dp, ddp, _ = trajectory.sample_array(ts)
        u_d = np.hypot(dp[:, 0], dp[:, 1])
        if np.any(u_d < 1e-6):
            raise FishConfigError(f"reference speed ~0 within the MPC horizon from t={t:.2f} s")
        r_d = (dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0]) / (u_d * u_d)
        if g.crab_feedforward:
            v_ss = np.array([steady_turn_sway(p, float(a), float(b)) for a, b in zip(u_d, r_d)])
            beta = np.arctan2(v_ss, u_d)
        else:
            beta = np.zeros_like(u_d)
        n = self.n_p
        ub, vb, rb = u_d[:n] * np.cos(beta[:n]), u_d[:n] * np.sin(beta[:n]), r_d[:n]
        psib = -beta[:n]
        cps, sps = np.cos(psib), np.sin(psib)
        A = np.zeros((n, NX, NX))
        A[:, 0, 1] = rb
        A[:, 0, 2] = -ub * sps - vb * cps
        A[:, 0, 3] = cps
        A[:, 0, 4] = -sps
        A[:, 1, 0] = -rb
        A[:, 1, 2] = ub * cps - vb * sps
        A[:, 1, 3] = sps
        A[:, 1, 4] = cps
        A[:, 2, 5] = 1.0
        m11, m22 = p.m11, p.m22
        JB = np.zeros((n, 3, 3))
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
        bv = np.stack([
            -m22 * vb * rb + (p.x_u + p.x_uu * np.abs(ub)) * ub,
            m11 * ub * rb + (p.y_v + p.y_vv * np.abs(vb)) * vb + p.y_r * rb,
            -(m11 - m22) * ub * vb + p.n_v * vb + (p.n_r + p.n_rr * np.abs(rb)) * rb,
        ], axis=1)
        f = np.zeros((n, NX))
        f[:, 0] = ub * cps - vb * sps - u_d[:n]
        f[:, 1] = ub * sps + vb * cps
        f[:, 2] = 0.0
        f[:, 3:] = (np.asarray(d_hat, float)[None, :] - bv) * Minv[None, :]
        xb = np.zeros((n, NX))
        xb[:, 2], xb[:, 3], xb[:, 4], xb[:, 5] = psib, ub, vb, rb
        c_cont = f - np.einsum("kij,kj->ki", A, xb)
        eye = np.eye(NX)[None]
        A2 = np.einsum("kij,kjl->kil", A, A)
        Gam = h * eye + 0.5 * h * h * A
        Ad = eye + h * A + 0.5 * h * h * A2
        Bd = np.einsum("kij,jl->kil", Gam, Bc)
        cd = np.einsum("kij,kj->ki", Gam, c_cont)
        return Linearisation(A=Ad, B=Bd, c=cd, psi_target=-beta)

    def qp_data(
        self, lin: Linearisation, xi0: np.ndarray, w_prev: np.ndarray
    ) -> tuple[sp.csc_matrix, np.ndarray, sp.csc_matrix, np.ndarray, np.ndarray]:
        """(P, q, A, l, u) of the QP for the measured state xi0 and the last input w_prev."""
        vals = self._entry_vals.copy()
        for k in range(self.n_p):
            a_start, a_len = self._var_slots[2 * k]
            b_start, b_len = self._var_slots[2 * k + 1]
            if a_len:
                vals[a_start:a_start + a_len] = -lin.A[k].ravel()
            vals[b_start:b_start + b_len] = -lin.B[k].ravel()
        A = self._A_csc.copy()
        A.data = vals[self._csc_order]
        beq = lin.c.copy()
        beq[0] += lin.A[0] @ np.asarray(xi0, float)
        l = np.concatenate([beq.ravel(), self._l_ineq])
        u = np.concatenate([beq.ravel(), self._u_ineq])
        g = self.gains
        q = np.zeros(self.n_var)
        qw = np.array([g.q_x, g.q_y, g.q_psi])
        for k in range(1, self.n_p + 1):
            target = np.array([0.0, 0.0, lin.psi_target[k]])
            q[self.ix(k):self.ix(k) + 3] = -2.0 * qw * target
        q[self.iw(0):self.iw(0) + NU] = -2.0 * self.R * np.asarray(w_prev, float)
        return self.P, q, A, l, u

    def solve(self, lin: Linearisation, xi0: np.ndarray, w_prev: np.ndarray) -> MpcSolution:
        """Solve the QP with OSQP (set up on the first call, then updated and warm-started)."""
        P, q, A, l, u = self.qp_data(lin, xi0, w_prev)
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(P, q, A, l, u, **self.settings)
        else:
            self._solver.update(q=q, l=l, u=u, Ax=A.data)
        res = self._solver.solve()
        status = str(res.info.status)
        x = res.x
        ok = x is not None and bool(np.all(np.isfinite(x))) and status in (
            "solved", "solved inaccurate", "maximum iterations reached"
        )
        if not ok:
            x = np.full(self.n_var, np.nan)
        n_w = NX * self.n_p
        return MpcSolution(
            w=x[n_w:n_w + NU * self.n_c].reshape(self.n_c, NU),
            xi=x[:n_w].reshape(self.n_p, NX), slack=float(x[self.i_eps]), status=status,
            iterations=int(res.info.iter), solve_time=float(res.info.solve_time), ok=ok,
        )


class MpcBlock(BaselineBlock):
    """DOB-MPC: the LTV MPC above, one QP every ``solve_every`` control steps.

    Between solves the plan's input for the elapsed time is applied (piecewise constant over
    the prediction steps). A failed solve (OSQP status other than solved / inaccurate /
    max-iter, or NaN) falls back to the rest of the last plan and is counted in ``stats``.
    """

    def __init__(
        self, params: FishParams, gains: MpcGains, rate: float, trajectory: Trajectory,
        use_observer: bool,
    ) -> None:
        super().__init__(params, rate, trajectory, use_observer)
        self.gains = gains
        self.mpc = LtvMpc(params, gains)
        self._plan: np.ndarray | None = None  # (Nc, 2)
        self._plan_t = 0.0
        self._w_prev = np.zeros(NU)
        self._k = 0
        self.stats: dict[str, list[float]] = {"solve_time": [], "wall_time": [],
                                              "iterations": [], "failures": []}

    def law(
        self, t: float, eta: np.ndarray, nu: np.ndarray, d_hat: np.ndarray, ref: RefSample
    ) -> tuple[float, float, float | None]:
        g = self.gains
        solve_time: float | None = None
        if self._plan is None or self._k % g.solve_every == 0:
            t0 = time.perf_counter()
            e = path_errors(ref, eta, nu)
            xi0 = np.array([e.x_e, e.y_e, e.psi_e, nu[0], nu[1], nu[2]])
            d = d_hat if self.use_observer else np.zeros(3)
            lin = self.mpc.linearise(self.trajectory, t, d)
            sol = self.mpc.solve(lin, xi0, self._w_prev)
            if sol.ok:
                self._plan = sol.w.copy()
                self._plan_t = t
            elif self._plan is None:
                self._plan = np.tile(self._w_prev, (g.n_c, 1))
                self._plan_t = t
            solve_time = time.perf_counter() - t0
            self.stats["solve_time"].append(sol.solve_time)
            self.stats["wall_time"].append(solve_time)
            self.stats["iterations"].append(sol.iterations)
            self.stats["failures"].append(0.0 if sol.ok else 1.0)
        self._k += 1
        assert self._plan is not None
        j = min(int((t - self._plan_t + 1e-9) / g.dt_pred), self.mpc.n_c - 1)
        w = self._plan[j]
        self._w_prev = w.copy()
        return self.mpc.f_max * float(w[0]), self.mpc.t_max * float(w[1]), solve_time
