"""Reference trajectories eta_d(t) = [x_d, y_d] with analytic derivatives to third order.

The paper (Section 3.2) asks for "sufficiently smooth functions with at least three
derivatives"; the controller needs x_d', y_d' (speed and heading, Eq 17), x_d'', y_d'' (yaw
rate r_d below Eq 19, corrected per ``shared/paper/NOTES.md``) and one more order for r_d'.
Feasibility is Eq 15: the curvature ``C_d = |x' y'' - y' x''| / (x'^2 + y'^2)^(3/2)`` must not
exceed ``1 / xi_0`` (xi_0 the minimum turning radius).

Time scaling. The paper's curves, written in a parameter tau, ask for 1-20 m/s (NOTES,
"Speeds"), far beyond this 0.45 m fish (cruise 0.125 m/s, Fig. 9). Every analytic curve
``c(tau)`` is therefore flown at a constant path speed ``V`` (arc-length parametrisation):
``tau' = g(tau) = V / |c'(tau)|``, ``tau(0) = tau0``. ``tau(t)`` is integrated once (DOP853,
rtol 1e-12) onto a uniform time grid and stored as a quintic Hermite interpolant (node values,
exact ``tau'`` and ``tau''``); everything else is closed form by the chain rule::

    tau'   = g
    tau''  = g' g
    tau''' = (g'' g + g'^2) g
    p'   = c' tau'
    p''  = c'' tau'^2 + c' tau''
    p''' = c''' tau'^3 + 3 c'' tau' tau'' + c' tau'''

with, for ``q = |c'|^2``, ``g = V q^(-1/2)``, ``g' = -g q' / (2 q)``,
``g'' = g (3/4 (q'/q)^2 - q'' / (2 q))``, ``q' = 2 c'.c''``, ``q'' = 2 (c''.c'' + c'.c''')``.
Since ``tau'`` comes from the exact formula at the interpolated tau, ``|p'| == V`` to rounding.

Every trajectory is placed by a rigid transform that makes it start at ``origin`` at t = 0:
``p = origin + Rot(rotation) (c(tau(t)) - c(tau0))``; derivatives are rotated alike.

``sample(t)`` is on the control path (100 calls per simulated second), so its scalar path is
plain ``math`` on floats; ``sample_array(ts)`` runs the same formulas on numpy arrays (used by
:func:`check_feasible` and for plotting).
"""

from __future__ import annotations

import bisect
import csv
import functools
import hashlib
import math
import numbers
import tempfile
import timeit
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_plant.cache import cache_dir, source_fingerprint, write_atomic

FloatArray = NDArray[np.float64]
#: (p, dp, ddp, dddp), each of shape (n, 2), as returned by :meth:`Trajectory.sample_array`.
SampleArrays = tuple[FloatArray, FloatArray, FloatArray, FloatArray]

# Numerical settings of the tau(t) table (engineering choices, not from the paper):
#: Largest change of tau between two grid nodes [rad]. The quintic Hermite error scales with
#: the 6th power of it: on the default cloverleaf (the worst of the three) the interpolated tau
#: is off a tight independent ODE solution by 1e-8 rad at 0.05 rad, 6e-11 at 0.02 rad and 2e-11
#: (the node error) at 0.01 rad; 0.02 rad keeps position errors below 1e-9 m with 2400 nodes
#: per 600 s on the default sine (checked in tests/unit/test_trajectories.py).
_DTAU_PER_NODE = 0.02
#: Relative and absolute tolerance of the DOP853 integration of tau' = g(tau).
_ODE_TOL = 1e-12
#: Upper bound on the nodes of one table chunk (memory guard: 2e6 nodes are about 100 MB).
_MAX_NODES = 2_000_000
#: The quintic spline of a CSV trajectory (scipy make_interp_spline k=5) needs k + 1 points.
_CSV_MIN_ROWS = 6
#: Slack on the ends of a CSV time range, relative to max(1 s, |t|), for rounding only.
_T_SLACK = 1e-9


@dataclass(frozen=True)
class RefSample:
    """Reference at time ``t``: position and its first three time derivatives (world ENU)."""

    t: float
    p: np.ndarray  #: (2,) x_d, y_d [m]
    dp: np.ndarray  #: (2,) x_d', y_d' [m/s]
    ddp: np.ndarray  #: (2,) x_d'', y_d'' [m/s^2]
    dddp: np.ndarray  #: (2,) x_d''', y_d''' [m/s^3]


# ----------------------------------------------------------------------------------------
# validation helpers
# ----------------------------------------------------------------------------------------
def _real(owner: str, key: str, value: Any, unit: str, *, positive: bool = False) -> float:
    """Return ``value`` as a finite float, or raise FishConfigError naming value and limit."""
    limit = f"a finite number > 0 {unit}" if positive else f"a finite number [{unit}]"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise FishConfigError(f"{owner}: {key} must be {limit}, got {value!r}")
    x = float(value)
    if not math.isfinite(x) or (positive and x <= 0.0):
        raise FishConfigError(f"{owner}: {key} must be {limit}, got {x!r}")
    return x


def _point(owner: str, key: str, value: Any) -> tuple[float, float]:
    """Return a 2-vector of finite floats [m] (tuple, list or array of 2 numbers)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, (Sequence, np.ndarray)):
        raise FishConfigError(f"{owner}: {key} must be 2 finite numbers [m], got {value!r}")
    items = list(value)
    if len(items) != 2:
        raise FishConfigError(
            f"{owner}: {key} must have 2 entries (x, y) [m], got {len(items)}: {value!r}"
        )
    return (_real(owner, f"{key}[0]", items[0], "m"), _real(owner, f"{key}[1]", items[1], "m"))


def _vec(x: Any, y: Any, n: int) -> FloatArray:
    """Stack component arrays (or scalars, broadcast to n) into shape (n, 2)."""
    out = np.empty((n, 2))
    out[:, 0] = x
    out[:, 1] = y
    return out


# ----------------------------------------------------------------------------------------
# base class
# ----------------------------------------------------------------------------------------
class Trajectory(ABC):
    """A reference eta_d(t) = [x_d(t), y_d(t)] in the world frame, smooth to third order.

    Attributes:
        name: short type name ("sine", "spiral", "cloverleaf", "csv").
        t0: first valid time [s] (0 for the analytic curves).
        t_end: last valid time [s] (``math.inf`` for the analytic curves).
    """

    name: str = "trajectory"
    t0: float = 0.0
    t_end: float = math.inf

    @abstractmethod
    def sample(self, t: float) -> RefSample:
        """Position and analytic first, second and third derivatives at time ``t`` [s]."""

    @abstractmethod
    def sample_array(self, ts: Any) -> SampleArrays:
        """Vectorised :meth:`sample`: (p, dp, ddp, dddp), each of shape (len(ts), 2)."""

    def speed(self, t: float) -> float:
        """Reference path speed u_d = |eta_d'| [m/s]."""
        dp = self.sample(t).dp
        return math.hypot(dp[0], dp[1])

    def heading(self, t: float) -> float:
        """Reference yaw psi_d = atan2(y_d', x_d') [rad] (Eq 17, four-quadrant form)."""
        dp = self.sample(t).dp
        return math.atan2(dp[1], dp[0])

    def curvature(self, t: float) -> float:
        """Unsigned curvature C_d = |x'y'' - y'x''| / (x'^2 + y'^2)^(3/2) [1/m] (Eq 15).

        Returns ``math.inf`` where the reference stands still (the curve has no tangent).
        """
        s = self.sample(t)
        u2 = s.dp[0] ** 2 + s.dp[1] ** 2
        if u2 == 0.0:
            return math.inf
        return float(abs(s.dp[0] * s.ddp[1] - s.dp[1] * s.ddp[0]) / u2**1.5)

    def yaw_rate(self, t: float) -> float:
        """Reference yaw rate r_d = (x' y'' - y' x'') / u_d^2 [rad/s].

        This is the corrected expression below Eq 19 (the paper repeats y_d'; see NOTES); it
        is the time derivative of Eq 17's psi_d.

        Raises:
            InfeasibleTrajectoryError: where u_d = 0 (heading undefined).
        """
        s = self.sample(t)
        u2 = s.dp[0] ** 2 + s.dp[1] ** 2
        if u2 == 0.0:
            raise InfeasibleTrajectoryError(
                f"trajectory '{self.name}' stands still at t={t} s: speed 0 m/s, "
                "yaw rate (below Eq 19) undefined"
            )
        return float((s.dp[0] * s.ddp[1] - s.dp[1] * s.ddp[0]) / u2)


# ----------------------------------------------------------------------------------------
# analytic curves flown at constant path speed
# ----------------------------------------------------------------------------------------
# A curve returns (c, c', c'', c''') at tau, each an (x, y) pair of floats or arrays, computed
# with the namespace ``m`` (``math`` for scalars, ``numpy`` for arrays).
_Pair = tuple[Any, Any]
_CurveDerivs = tuple[_Pair, _Pair, _Pair, _Pair]


def _polar(tau: Any, r: Any, r1: Any, r2: Any, r3: Any, m: Any) -> _CurveDerivs:
    """The curve c = r(tau) (cos tau, sin tau) and its tau-derivatives to third order.

    With u = (cos, sin), n = (-sin, cos): c' = r' u + r n, c'' = (r'' - r) u + 2 r' n,
    c''' = (r''' - 3 r') u + (3 r'' - r) n.
    """
    co = m.cos(tau)
    si = m.sin(tau)
    a1, b1 = r1, r
    a2, b2 = r2 - r, 2.0 * r1
    a3, b3 = r3 - 3.0 * r1, 3.0 * r2 - r
    return (
        (r * co, r * si),
        (a1 * co - b1 * si, a1 * si + b1 * co),
        (a2 * co - b2 * si, a2 * si + b2 * co),
        (a3 * co - b3 * si, a3 * si + b3 * co),
    )


class _TimeScaledCurve(Trajectory):
    """Base of the analytic curves: c(tau) flown at constant path speed (see module doc)."""

    _last_sample: RefSample | None = None  # the last :meth:`sample` (read-only arrays)

    def __init__(
        self,
        speed: float,
        tau0: float,
        origin: Any,
        rotation: float,
        t_max: float,
        min_dc: float,
    ) -> None:
        """Validate the common parameters and build the first chunk of the tau(t) table.

        Args:
            speed: constant path speed V [m/s].
            tau0: curve parameter at t = 0 [rad].
            origin: start point at t = 0 [m] (2 numbers).
            rotation: rotation of the curve about the start point [rad].
            t_max: length of one chunk of the tau(t) table [s]; the table is extended
                automatically (in further chunks) if sampled later than that.
            min_dc: lower bound of |c'(tau)| over all tau [m/rad] (sets the grid spacing).
        """
        n = self.name
        # the curve's own shape (set by the subclass before this call): the tau table's key
        self._shape = tuple(sorted((k, v) for k, v in vars(self).items() if not k.startswith("_")))
        self.path_speed = _real(n, "speed", speed, "m/s", positive=True)
        self.tau0 = _real(n, "tau0", tau0, "rad")
        self.origin = _point(n, "origin", origin)
        self.rotation = _real(n, "rotation", rotation, "rad")
        self.t_max = _real(n, "t_max", t_max, "s", positive=True)
        self._cos_r = math.cos(self.rotation)
        self._sin_r = math.sin(self.rotation)
        (self._c0x, self._c0y), *_ = self._curve(self.tau0, math)
        # Grid spacing: tau changes by at most _DTAU_PER_NODE between nodes (tau' <= V/min_dc).
        self._h = _DTAU_PER_NODE * min_dc / self.path_speed
        self._inv_h = 1.0 / self._h
        chunk_nodes = math.ceil(self.t_max / self._h)
        if chunk_nodes > _MAX_NODES:
            raise FishConfigError(
                f"{n}: speed {self.path_speed} m/s on this curve size needs "
                f"{chunk_nodes} tau-table nodes for t_max={self.t_max} s, limit {_MAX_NODES}; "
                "lower the speed or t_max, or enlarge the curve"
            )
        self._chunk_nodes = chunk_nodes
        self._tau_nodes = np.array([self.tau0])
        self._coef = np.empty((0, 6))
        self._coef_list: list[tuple[float, ...]] = []
        self._n = 0  # number of intervals in the table
        self._extend(self.t_max)

    # --- curve definition ----------------------------------------------------------------
    @abstractmethod
    def _curve(self, tau: Any, m: Any) -> _CurveDerivs:
        """(c, c', c'', c''') of the untransformed curve at tau, with namespace ``m``."""

    # --- time scaling ----------------------------------------------------------------------
    def _scaling(self, d1: _Pair, d2: _Pair, d3: _Pair, m: Any) -> tuple[Any, Any, Any]:
        """Speed factor g = V/|c'| and g', g'' (d/dtau) from c', c'', c''' (module docstring)."""
        (c1x, c1y), (c2x, c2y), (c3x, c3y) = d1, d2, d3
        q = c1x * c1x + c1y * c1y
        rq = 2.0 * (c1x * c2x + c1y * c2y) / q  # q'/q
        qdd = 2.0 * (c2x * c2x + c2y * c2y + c1x * c3x + c1y * c3y)
        g = self.path_speed / m.sqrt(q)
        gp = -0.5 * g * rq
        gpp = g * (0.75 * rq * rq - 0.5 * qdd / q)
        return g, gp, gpp

    def _tau_rate(self, _t: float, y: FloatArray) -> list[float]:
        """Right-hand side of tau' = V / |c'(tau)| for solve_ivp."""
        (c1x, c1y) = self._curve(float(y[0]), math)[1]
        return [self.path_speed / math.hypot(c1x, c1y)]

    def _extend(self, t_needed: float) -> None:
        """Extend the tau(t) table (in chunks of ``t_max``) so that it covers ``t_needed``."""
        h = self._h
        n_old = self._n
        n_new = max(n_old + self._chunk_nodes, math.ceil(t_needed * self._inv_h) + 1)
        if n_new - n_old > _MAX_NODES:
            raise FishConfigError(
                f"trajectory '{self.name}' sampled at t={t_needed} s needs {n_new - n_old} "
                f"further tau-table nodes at once, limit {_MAX_NODES}"
            )
        t_nodes: FloatArray = np.arange(n_old, n_new + 1, dtype=np.float64) * h
        tau = self._solve_tau(t_nodes) if n_old else self._first_chunk(t_nodes)
        tau[0] = self._tau_nodes[-1]  # exact continuity with the previous chunk
        _c, d1, d2, d3 = self._curve(tau, np)
        g, gp, _gpp = self._scaling(d1, d2, d3, np)
        y0, y1 = tau[:-1], tau[1:]
        v0, v1 = g[:-1], g[1:]
        s0, s1 = (gp * g)[:-1], (gp * g)[1:]
        # Quintic Hermite on [0, h] in the local time s: matches tau, tau', tau'' at both ends.
        a2 = 0.5 * s0
        dd = y1 - (y0 + v0 * h + a2 * h * h)
        ee = v1 - (v0 + 2.0 * a2 * h)
        ff = s1 - s0
        a3 = (10.0 * dd - 4.0 * ee * h + 0.5 * ff * h * h) / h**3
        a4 = (-15.0 * dd + 7.0 * ee * h - ff * h * h) / h**4
        a5 = (6.0 * dd - 3.0 * ee * h + 0.5 * ff * h * h) / h**5
        coef = np.column_stack([y0, v0, a2, a3, a4, a5])
        self._coef = np.vstack([self._coef, coef])
        self._coef_list.extend(map(tuple, coef.tolist()))
        self._tau_nodes = np.concatenate([self._tau_nodes, tau[1:]])
        self._n = n_new

    def _solve_tau(self, t_nodes: FloatArray) -> FloatArray:
        """Tau at ``t_nodes`` from the table's last node: tau' = V / |c'(tau)| by DOP853."""
        from scipy.integrate import solve_ivp  # lazily: scipy.integrate costs ~0.5 s to import

        sol = solve_ivp(
            self._tau_rate,
            (float(t_nodes[0]), float(t_nodes[-1])),
            [float(self._tau_nodes[-1])],
            method="DOP853",
            t_eval=t_nodes,
            rtol=_ODE_TOL,
            atol=_ODE_TOL,
        )
        if not sol.success:  # pragma: no cover - DOP853 on a smooth bounded rhs
            raise FishConfigError(f"trajectory '{self.name}': tau(t) integration failed")
        return np.asarray(sol.y[0], dtype=float)

    def _first_chunk(self, t_nodes: FloatArray) -> FloatArray:
        """:meth:`_solve_tau` of the first chunk, through a disk cache (issue 13).

        Every process of a run builds the same reference: fish-run's check, the guidance, the
        controller, the plant's start pose. The integration is quick, but importing
        scipy.integrate for it cost ~0.5 s of CPU in each, a fifth of the graph's start-up on
        two cores. The first build stores the solver's output (``.npy``: exact floats) under a
        key of the curve's shape, speed, start, grid, the source of this module and scipy's
        version; the others load it. A damaged or unwritable cache only means solving again.
        """
        key = repr(
            (
                type(self).__name__,
                self._shape,
                self.path_speed,
                self.tau0,
                self._h,
                len(t_nodes),
                _module_fingerprint(),
            )
        )
        path = cache_dir() / f"tau-{hashlib.sha256(key.encode()).hexdigest()[:20]}.npy"
        try:
            tau = np.load(path, allow_pickle=False)
            if tau.shape == t_nodes.shape and tau.dtype == np.float64:
                return np.array(tau)
        except (OSError, ValueError):
            pass
        tau = self._solve_tau(t_nodes)
        write_atomic(path, lambda tmp: np.save(tmp, tau, allow_pickle=False))
        return tau

    def tau(self, t: float) -> float:
        """Curve parameter tau [rad] at time t of the constant-speed parametrisation."""
        t = float(t)
        if not t >= 0.0:  # also rejects NaN
            raise FishConfigError(
                f"trajectory '{self.name}' sampled at t={t} s, valid range [0, inf) s"
            )
        i = int(t * self._inv_h)
        if i >= self._n:
            if t > self._n * self._h:
                self._extend(t)
            i = min(i, self._n - 1)
        s = t - i * self._h
        a0, a1, a2, a3, a4, a5 = self._coef_list[i]
        return a0 + s * (a1 + s * (a2 + s * (a3 + s * (a4 + s * a5))))

    def _tau_array(self, ts: FloatArray) -> FloatArray:
        if ts.size and not (np.all(np.isfinite(ts)) and ts.min() >= 0.0):
            bad = ts[~(np.isfinite(ts) & (ts >= 0.0))][0]
            raise FishConfigError(
                f"trajectory '{self.name}' sampled at t={bad} s, valid range [0, inf) s"
            )
        if ts.size and ts.max() > self._n * self._h:
            self._extend(float(ts.max()))
        idx = np.minimum((ts * self._inv_h).astype(np.int64), self._n - 1)
        s = ts - idx * self._h
        c = self._coef[idx]
        tau = c[:, 5]
        for j in (4, 3, 2, 1, 0):
            tau = c[:, j] + s * tau
        return tau

    def _eval(self, tau: Any, m: Any) -> tuple[Any, ...]:
        """(px, py, vx, vy, ax, ay, jx, jy) in the world frame at curve parameter tau."""
        (cx, cy), (c1x, c1y), (c2x, c2y), (c3x, c3y) = d = self._curve(tau, m)
        g, gp, gpp = self._scaling(d[1], d[2], d[3], m)
        t1 = g
        t2 = gp * g
        t3 = (gpp * g + gp * gp) * g
        t1s = t1 * t1
        vx, vy = c1x * t1, c1y * t1
        ax, ay = c2x * t1s + c1x * t2, c2y * t1s + c1y * t2
        k3, k2 = t1s * t1, 3.0 * t1 * t2
        jx = c3x * k3 + c2x * k2 + c1x * t3
        jy = c3y * k3 + c2y * k2 + c1y * t3
        dx, dy = cx - self._c0x, cy - self._c0y
        co, si = self._cos_r, self._sin_r
        ox, oy = self.origin
        return (
            ox + co * dx - si * dy,
            oy + si * dx + co * dy,
            co * vx - si * vy,
            si * vx + co * vy,
            co * ax - si * ay,
            si * ax + co * ay,
            co * jx - si * jy,
            si * jx + co * jy,
        )

    def sample(self, t: float) -> RefSample:
        """Position and analytic derivatives at time ``t`` >= 0 [s] (chain rule, module doc).

        The last sample is kept (its arrays read-only) and returned again for the same ``t``:
        acquisition projects from the time the previous step sampled (issue 13).
        """
        t = float(t)
        last = self._last_sample
        if last is not None and last.t == t:
            return last
        rows = np.array(self._eval(self.tau(t), math)).reshape(4, 2)  # p and 3 derivatives
        rows.flags.writeable = False  # and so are the row views
        sample = RefSample(t, rows[0], rows[1], rows[2], rows[3])
        self._last_sample = sample
        return sample

    def sample_array(self, ts: Any) -> SampleArrays:
        """Vectorised :meth:`sample` over times ``ts`` >= 0 [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        n = ts.size
        px, py, vx, vy, ax, ay, jx, jy = self._eval(self._tau_array(ts), np)
        return _vec(px, py, n), _vec(vx, vy, n), _vec(ax, ay, n), _vec(jx, jy, n)


class SineTrajectory(_TimeScaledCurve):
    """The paper's sine ``eta_d = [t, sin t]`` (Section 4) as ``c = (a tau, a sin tau)``.

    Flown at constant path speed. Curvature ``|sin tau| / (a (1 + cos^2 tau)^1.5)``, largest
    (``1/a``) at the crests.

    Args:
        amplitude: a [m]. Default 1.0 is the paper's curve (y = sin x in metres); its peak
            curvature 1/a = 1 1/m (turning radius 1 m) is what the turning envelope must allow.
        speed: path speed [m/s]. Default 0.08 m/s: inside Fig. 9's 0.05-0.15 m/s forward-speed
            band and below the 0.125 m/s cruise (fish_params.yaml), leaving surge margin.
        tau0: curve parameter at t = 0 [rad] (paper: 0).
        origin, rotation, t_max: see :class:`_TimeScaledCurve` (start point, rotation about it,
            chunk length of the tau table; 600 s is 20 x the paper's 30 s runs).
    """

    name = "sine"

    def __init__(
        self,
        amplitude: float = 1.0,
        speed: float = 0.08,
        tau0: float = 0.0,
        origin: Any = (0.0, 0.0),
        rotation: float = 0.0,
        t_max: float = 600.0,
    ) -> None:
        """The curve of the class docstring (Args there)."""
        self.amplitude = _real(self.name, "amplitude", amplitude, "m", positive=True)
        # |c'| = a sqrt(1 + cos^2 tau) >= a
        super().__init__(speed, tau0, origin, rotation, t_max, min_dc=self.amplitude)

    def _curve(self, tau: Any, m: Any) -> _CurveDerivs:
        a = self.amplitude
        co = m.cos(tau)
        si = m.sin(tau)
        return (a * tau, a * si), (a, a * co), (0.0, -a * si), (0.0, -a * co)


class SpiralTrajectory(_TimeScaledCurve):
    """The paper's Archimedean spiral ``r = 20 + 15 tau, (x, y) = 0.05 r (cos, sin)``.

    Here ``r = r0 + k tau`` [m], ``c = r (cos tau, sin tau)``, flown at constant path speed.
    Curvature ``(r^2 + 2 k^2) / (r^2 + k^2)^1.5``, decreasing as r grows.

    Args:
        r0: radius at tau = 0 [m]. Default 1.5 = 1.5 x the paper's 0.05 * 20 m.
        k: radial growth per radian [m/rad]. Default 1.125 = 1.5 x the paper's 0.05 * 15.
            The 1.5 x scaling keeps the paper's shape and brings the start curvature from
            1.09 1/m (paper) down to 0.725 1/m (turning radius 1.38 m).
        speed: path speed [m/s], default 0.08 (see :class:`SineTrajectory`).
        tau0, origin, rotation, t_max: see :class:`SineTrajectory`.
    """

    name = "spiral"

    def __init__(
        self,
        r0: float = 1.5,
        k: float = 1.125,
        speed: float = 0.08,
        tau0: float = 0.0,
        origin: Any = (0.0, 0.0),
        rotation: float = 0.0,
        t_max: float = 600.0,
    ) -> None:
        """The curve of the class docstring (Args there)."""
        self.r0 = _real(self.name, "r0", r0, "m", positive=True)
        self.k = _real(self.name, "k", k, "m/rad", positive=True)
        # |c'|^2 = r^2 + k^2 >= k^2
        super().__init__(speed, tau0, origin, rotation, t_max, min_dc=self.k)

    def _curve(self, tau: Any, m: Any) -> _CurveDerivs:
        return _polar(tau, self.r0 + self.k * tau, self.k, 0.0, 0.0, m)


class CloverleafTrajectory(_TimeScaledCurve):
    """The paper's four-leaf rose ``r = 10 sin(2 tau), (x, y) = r (cos, sin)``.

    Here ``r = R sin(2 tau)``, flown at constant path speed. ``|c'|^2 = r^2 + r'^2 >=
    R^2 > 0``, so the rose is regular everywhere, also where it passes through its centre
    (curvature 1/R there); the curvature peaks at the leaf tips at 5/R.

    Args:
        radius: R [m]. Default 4.0 (paper: 10): peak curvature 5/R = 1.25 1/m (turning radius
            0.8 m), leaves 4 m long so that a loop takes several minutes at 0.08 m/s.
        speed: path speed [m/s], default 0.08 (see :class:`SineTrajectory`).
        tau0: curve parameter at t = 0 [rad]. Default pi/8 starts inside the first leaf
            (r = R sin(pi/4)) rather than at the centre where the leaves cross.
        origin, rotation, t_max: see :class:`SineTrajectory`.
    """

    name = "cloverleaf"

    def __init__(
        self,
        radius: float = 4.0,
        speed: float = 0.08,
        tau0: float = math.pi / 8,
        origin: Any = (0.0, 0.0),
        rotation: float = 0.0,
        t_max: float = 600.0,
    ) -> None:
        """The curve of the class docstring (Args there)."""
        self.radius = _real(self.name, "radius", radius, "m", positive=True)
        super().__init__(speed, tau0, origin, rotation, t_max, min_dc=self.radius)

    def _curve(self, tau: Any, m: Any) -> _CurveDerivs:
        big_r = self.radius
        s2 = m.sin(2.0 * tau)
        c2 = m.cos(2.0 * tau)
        return _polar(tau, big_r * s2, 2.0 * big_r * c2, -4.0 * big_r * s2, -8.0 * big_r * c2, m)


class FigureEightTrajectory(_TimeScaledCurve):
    """A figure-eight, the lemniscate of Gerono ``c = (a sin tau, (b/2) sin 2 tau)`` (issue 9).

    Flown at constant path speed. ``|c'|^2 = a^2 cos^2 tau + b^2 cos^2 2tau > 0`` (the two
    cosines never vanish together); the curvature is 0 where the lobes cross and peaks near
    the lobe tips at about ``a / b^2``.

    Args:
        length: a [m], half the figure's length (tip to tip 2a). Default 4.0.
        width: b [m], each lobe is b wide. Default 3.0 (tip curvature ~0.44 1/m).
        speed, tau0, origin, rotation, t_max: see :class:`SineTrajectory`.
    """

    name = "figure_eight"

    def __init__(
        self,
        length: float = 4.0,
        width: float = 3.0,
        speed: float = 0.08,
        tau0: float = 0.0,
        origin: Any = (0.0, 0.0),
        rotation: float = 0.0,
        t_max: float = 600.0,
    ) -> None:
        """The curve of the class docstring (Args there)."""
        self.length = _real(self.name, "length", length, "m", positive=True)
        self.width = _real(self.name, "width", width, "m", positive=True)
        taus = np.linspace(0.0, 2.0 * math.pi, 20001)
        dc = np.hypot(self.length * np.cos(taus), self.width * np.cos(2.0 * taus))
        super().__init__(speed, tau0, origin, rotation, t_max, min_dc=float(0.99 * dc.min()))

    def _curve(self, tau: Any, m: Any) -> _CurveDerivs:
        a, b = self.length, self.width
        s1, c1 = m.sin(tau), m.cos(tau)
        s2, c2 = m.sin(2.0 * tau), m.cos(2.0 * tau)
        return (
            (a * s1, 0.5 * b * s2),
            (a * c1, b * c2),
            (-a * s1, -2.0 * b * s2),
            (-a * c1, -4.0 * b * c2),
        )


@functools.cache
def _module_fingerprint() -> str:
    """This module's source and scipy's version (the tau table cache's code key)."""
    try:
        scipy_version = metadata.version("scipy")
    except metadata.PackageNotFoundError:  # pragma: no cover - scipy is a dependency
        scipy_version = "?"
    return source_fingerprint([Path(__file__)], scipy_version)


def smootherstep(x: Any) -> Any:
    """6x^5 - 15x^4 + 10x^3 on [0, 1] (C2: zero first and second derivative at both ends)."""
    return x * x * x * (x * (6.0 * x - 15.0) + 10.0)


class CurvatureTrajectory(Trajectory):
    """A path given by its curvature along the arc length, flown at constant speed (issue 9).

    The curvature profile kappa(s) is a list of knots ``(s_i, kappa_i)``; between two knots it
    moves from one value to the next by a smootherstep (C2), so kappa, kappa' and with them the
    reference's third derivative are continuous: a straight is two knots of kappa 0, an arc two
    of 1/R, and the ramps between them are clothoid-like transitions. The heading is
    theta(s) = rotation + integral of kappa, the position p(s) = origin + integral of
    (cos theta, sin theta), both integrated once on a 2 mm grid (trapezoid rule) and
    interpolated by cubic Hermite with the exact slopes. With s = V t, T and N the unit
    tangent and normal: dp = V T, ddp = V^2 kappa N, dddp = V^3 (kappa' N - kappa^2 T), all
    from the closed-form kappa(s). Past the last knot the path goes on with the last curvature.

    Args:
        knots: ``[(s_0 = 0, kappa_0), (s_1, kappa_1), ...]`` [m, 1/m], s strictly increasing.
        speed: V [m/s].
        origin: start point [m].
        rotation: start heading [rad].
        name: a label for messages.
    """

    _DS = 0.002  # m, integration grid
    _last_sample: RefSample | None = None  # the last :meth:`sample` (read-only arrays)

    def __init__(
        self,
        knots: Sequence[Sequence[float]],
        speed: float = 0.08,
        origin: Any = (0.0, 0.0),
        rotation: float = 0.0,
        name: str = "curvature",
    ) -> None:
        """The path of the class docstring (Args there)."""
        self.name = name
        owner = f"trajectory '{name}'"
        self.path_speed = _real(owner, "speed", speed, "m/s", positive=True)
        self.origin = _point(owner, "origin", origin)
        self.rotation = _real(owner, "rotation", rotation, "rad")
        k = np.asarray(knots, dtype=float)
        if k.ndim != 2 or k.shape[1] != 2 or len(k) < 2:
            raise FishConfigError(f"{owner}: knots must be >= 2 pairs (s [m], kappa [1/m])")
        if not np.all(np.isfinite(k)) or k[0, 0] != 0.0 or np.any(np.diff(k[:, 0]) <= 0.0):
            raise FishConfigError(
                f"{owner}: knot arc lengths must start at 0 and strictly increase, got "
                f"{k[:, 0].tolist()}"
            )
        self._ks = k[:, 0].copy()
        self._kk = k[:, 1].copy()
        self.length = float(k[-1, 0])
        n = int(math.ceil(self.length / self._DS)) + 1
        s_grid = np.linspace(0.0, self.length, n)
        kap, _ = self.kappa_array(s_grid)
        h = np.diff(s_grid)
        theta = self.rotation + np.concatenate(([0.0], np.cumsum(0.5 * h * (kap[1:] + kap[:-1]))))
        cx, cy = np.cos(theta), np.sin(theta)
        px = self.origin[0] + np.concatenate(([0.0], np.cumsum(0.5 * h * (cx[1:] + cx[:-1]))))
        py = self.origin[1] + np.concatenate(([0.0], np.cumsum(0.5 * h * (cy[1:] + cy[:-1]))))
        self._s = s_grid
        self._h = float(s_grid[1] - s_grid[0])
        self._theta, self._kap = theta, kap
        self._px, self._py = px, py
        # the same tables as Python floats, for the scalar :meth:`sample` (issue 13)
        self._lists = tuple(a.tolist() for a in (s_grid, theta, kap, px, py))
        self._cos_sin = (np.cos(theta).tolist(), np.sin(theta).tolist())
        self._ks_list, self._kk_list = self._ks.tolist(), self._kk.tolist()
        self.t0 = 0.0
        self.t_end = math.inf

    def kappa_array(self, s: Any) -> tuple[FloatArray, FloatArray]:
        """kappa(s) [1/m] and kappa'(s) [1/m^2] (smootherstep between the knots)."""
        s = np.atleast_1d(np.asarray(s, dtype=float))
        ks, kk = self._ks, self._kk
        i = np.clip(np.searchsorted(ks, s, side="right") - 1, 0, len(ks) - 2)
        span = ks[i + 1] - ks[i]
        x = np.clip((s - ks[i]) / span, 0.0, 1.0)
        dk = kk[i + 1] - kk[i]
        kap = kk[i] + dk * smootherstep(x)
        dkap = np.where((x > 0.0) & (x < 1.0), dk * 30.0 * x * x * (1.0 - x) ** 2 / span, 0.0)
        return kap, dkap

    def _state(self, s: FloatArray) -> tuple[FloatArray, ...]:
        """(px, py, theta, kappa, kappa') at arc lengths s (beyond the end: last curvature)."""
        inside = np.minimum(s, self.length)
        j = np.clip((inside / self._h).astype(np.int64), 0, len(self._s) - 2)
        u = (inside - self._s[j]) / self._h
        h = self._h
        h00 = 2 * u**3 - 3 * u**2 + 1
        h10 = u**3 - 2 * u**2 + u
        h01 = -2 * u**3 + 3 * u**2
        h11 = u**3 - u**2
        th0, th1 = self._theta[j], self._theta[j + 1]
        k0, k1 = self._kap[j], self._kap[j + 1]
        theta = h00 * th0 + h10 * h * k0 + h01 * th1 + h11 * h * k1
        c0, s0 = np.cos(th0), np.sin(th0)
        c1, s1 = np.cos(th1), np.sin(th1)
        px = h00 * self._px[j] + h10 * h * c0 + h01 * self._px[j + 1] + h11 * h * c1
        py = h00 * self._py[j] + h10 * h * s0 + h01 * self._py[j + 1] + h11 * h * s1
        kap, dkap = self.kappa_array(inside)
        beyond = s - inside
        if np.any(beyond > 0.0):  # constant-curvature continuation past the last knot
            kl = float(self._kk[-1])
            th_e = theta
            if abs(kl) > 1e-12:
                theta = th_e + kl * beyond
                px = px + (np.sin(theta) - np.sin(th_e)) / kl
                py = py - (np.cos(theta) - np.cos(th_e)) / kl
            else:
                px = px + beyond * np.cos(th_e)
                py = py + beyond * np.sin(th_e)
            kap = np.where(beyond > 0.0, kl, kap)
            dkap = np.where(beyond > 0.0, 0.0, dkap)
        return px, py, theta, kap, dkap

    def sample_array(self, ts: Any) -> SampleArrays:
        """Vectorised :meth:`sample` over times ``ts`` >= 0 [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        if ts.size and not (np.all(np.isfinite(ts)) and ts.min() >= 0.0):
            raise FishConfigError(f"trajectory '{self.name}' sampled before t=0 s or at NaN")
        v = self.path_speed
        px, py, th, kap, dkap = self._state(v * ts)
        c, sn = np.cos(th), np.sin(th)
        n = ts.size
        v2, v3 = v * v, v * v * v
        return (
            _vec(px, py, n),
            _vec(v * c, v * sn, n),
            _vec(-v2 * kap * sn, v2 * kap * c, n),
            _vec(v3 * (-dkap * sn - kap * kap * c), v3 * (dkap * c - kap * kap * sn), n),
        )

    def _kappa_scalar(self, s: float) -> tuple[float, float]:
        """:meth:`kappa_array` of one arc length, operation for operation (bit-identical)."""
        ks, kk = self._ks_list, self._kk_list
        i = min(max(bisect.bisect_right(ks, s) - 1, 0), len(ks) - 2)
        span = ks[i + 1] - ks[i]
        x = min(max((s - ks[i]) / span, 0.0), 1.0)
        dk = kk[i + 1] - kk[i]
        kap = kk[i] + dk * smootherstep(x)
        y = 1.0 - x  # numpy's y ** 2 is y * y (np.square)
        dkap = dk * 30.0 * x * x * (y * y) / span if 0.0 < x < 1.0 else 0.0
        return kap, dkap

    def sample(self, t: float) -> RefSample:
        """Position and derivatives at time ``t`` >= 0 [s].

        One time in Python floats: the operations of :meth:`sample_array` / :meth:`_state` in
        the same order, so the values are bit-identical to it (``u**3`` through numpy's own
        ``power``, which is not libm's; ``u**2`` is numpy's square, ``u * u``); about 10x faster
        than the one-element array form, which cost a third of a campaign run on these paths
        (issue 13). The last sample is kept (read-only arrays) and returned for the same ``t``.
        """
        t = float(t)
        last = self._last_sample
        if last is not None and last.t == t:
            return last
        if not (math.isfinite(t) and t >= 0.0):
            raise FishConfigError(f"trajectory '{self.name}' sampled before t=0 s or at NaN")
        v = self.path_speed
        s = v * t
        inside = min(s, self.length)
        sg, thg, kg, pxg, pyg = self._lists
        cg, sng = self._cos_sin
        h = self._h
        j = min(max(int(inside / h), 0), len(sg) - 2)
        u = (inside - sg[j]) / h
        u2 = u * u
        u3 = float(np.power(u, 3.0))
        h00 = 2 * u3 - 3 * u2 + 1
        h10 = u3 - 2 * u2 + u
        h01 = -2 * u3 + 3 * u2
        h11 = u3 - u2
        theta = h00 * thg[j] + h10 * h * kg[j] + h01 * thg[j + 1] + h11 * h * kg[j + 1]
        px = h00 * pxg[j] + h10 * h * cg[j] + h01 * pxg[j + 1] + h11 * h * cg[j + 1]
        py = h00 * pyg[j] + h10 * h * sng[j] + h01 * pyg[j + 1] + h11 * h * sng[j + 1]
        kap, dkap = self._kappa_scalar(inside)
        beyond = s - inside
        if beyond > 0.0:  # constant-curvature continuation past the last knot
            kl = self._kk_list[-1]
            th_e = theta
            if abs(kl) > 1e-12:
                theta = th_e + kl * beyond
                px = px + (math.sin(theta) - math.sin(th_e)) / kl
                py = py - (math.cos(theta) - math.cos(th_e)) / kl
            else:
                px = px + beyond * math.cos(th_e)
                py = py + beyond * math.sin(th_e)
            kap, dkap = kl, 0.0
        c, sn = math.cos(theta), math.sin(theta)
        v2, v3 = v * v, v * v * v
        rows = np.array(
            (
                (px, py),
                (v * c, v * sn),
                (-v2 * kap * sn, v2 * kap * c),
                (v3 * (-dkap * sn - kap * kap * c), v3 * (dkap * c - kap * kap * sn)),
            )
        )
        rows.flags.writeable = False  # and so are the row views
        sample = RefSample(t, rows[0], rows[1], rows[2], rows[3])
        self._last_sample = sample
        return sample


def _turn_knots(
    s: float, kappa: float, angle: float, ramp: float
) -> tuple[list[list[float]], float]:
    """Knots of a turn by ``angle`` [rad] at curvature ``kappa`` with ramps of ``ramp`` [m].

    Each smootherstep ramp turns by kappa ramp / 2, so the arc between them is
    (|angle| - |kappa| ramp) / |kappa| long. Returns the knots after ``s`` and the end s.
    """
    arc = (abs(angle) - abs(kappa) * ramp) / abs(kappa)
    if arc < 0.0:
        raise FishConfigError(
            f"turn of {angle:.3g} rad at curvature {kappa:.3g} 1/m is shorter than its ramps "
            f"({ramp} m): lower the ramp or the curvature"
        )
    k = math.copysign(abs(kappa), angle)
    out = [[s + ramp, k], [s + ramp + arc, k], [s + 2 * ramp + arc, 0.0]]
    return out, s + 2 * ramp + arc


#: Length of the curvature ramps of the racetrack and the lawnmower [m]: 1.3 body lengths, so
#: the yaw rate builds up over ~7 s at 0.08 m/s, slower than the yaw loop (engineering choice).
RAMP = 0.6


def racetrack_knots(straight: float, radius: float, laps: int = 3) -> list[list[float]]:
    """A racetrack: straights of ``straight`` [m] and left half circles of ``radius`` [m]."""
    knots: list[list[float]] = [[0.0, 0.0]]
    s = 0.0
    for _ in range(2 * laps):
        s += straight
        knots.append([s, 0.0])
        more, s = _turn_knots(s, 1.0 / radius, math.pi, RAMP)
        knots.extend(more)
    return knots


def figure_eight_knots(radius: float, laps: int = 2) -> list[list[float]]:
    """A figure-eight of two circles of ``radius`` [m] joined by straights through a crossing.

    A left turn of 270 degrees, a straight of 2 radius through the crossing, a right turn of
    270 degrees, the straight back.

    With the circles' centres sqrt(2) radius either side of the crossing, the straights are
    their common tangents at +-45 degrees and 2 radius long; the smootherstep ramps make the
    closure approximate (the path need not close exactly, it stays smooth).
    """
    knots: list[list[float]] = [[0.0, 0.0]]
    s = 0.0
    straight = 2.0 * radius
    for i in range(2 * laps):
        angle = 1.5 * math.pi if i % 2 == 0 else -1.5 * math.pi
        s += 0.5 * straight if i == 0 else straight
        knots.append([s, 0.0])
        more, s = _turn_knots(s, 1.0 / radius, angle, RAMP)
        knots.extend(more)
    knots.append([s + 0.5 * straight, 0.0])
    return knots


def lawnmower_knots(leg: float, radii: Sequence[float], legs: int = 8) -> list[list[float]]:
    """A lawnmower survey: legs of ``leg`` [m] joined by U-turns alternating left and right.

    The turn radii cycle through ``radii`` [m] (the lane spacing is twice the radius).
    """
    knots: list[list[float]] = [[0.0, 0.0]]
    s = 0.0
    for i in range(legs):
        s += leg
        knots.append([s, 0.0])
        angle = math.pi if i % 2 == 0 else -math.pi
        more, s = _turn_knots(s, 1.0 / float(radii[i % len(radii)]), angle, RAMP)
        knots.extend(more)
    return knots


def random_knots(
    seed: int, length: float, max_curvature: float, spacing: float = 1.5
) -> list[list[float]]:
    """A seeded random smooth path: a curvature knot every ``spacing`` [m].

    Each kappa is uniform in +-``max_curvature`` [1/m] (numpy ``default_rng(seed)``); the
    first knot is straight.
    """
    rng = np.random.default_rng(int(seed))
    n = max(2, int(math.ceil(length / spacing)))
    knots = [[0.0, 0.0], [spacing, 0.0]]
    for i in range(2, n + 1):
        knots.append([i * spacing, float(rng.uniform(-max_curvature, max_curvature))])
    return knots


def _racetrack(
    straight: float = 4.0,
    radius: float = 2.0,
    laps: int = 3,
    speed: float = 0.08,
    origin: Any = (0.0, 0.0),
    rotation: float = 0.0,
) -> Trajectory:
    """make_trajectory's ``racetrack`` (:func:`racetrack_knots`)."""
    knots = racetrack_knots(float(straight), float(radius), int(laps))
    return CurvatureTrajectory(knots, speed, origin, rotation, name="racetrack")


def _figure_eight_circles(
    radius: float = 2.5,
    laps: int = 2,
    speed: float = 0.08,
    origin: Any = (0.0, 0.0),
    rotation: float = 0.0,
) -> Trajectory:
    """make_trajectory's ``figure_eight_circles`` (:func:`figure_eight_knots`)."""
    knots = figure_eight_knots(float(radius), int(laps))
    return CurvatureTrajectory(knots, speed, origin, rotation, name="figure_eight_circles")


def _lawnmower(
    leg: float = 5.0,
    radii: Sequence[float] = (1.5, 2.0, 2.5),
    legs: int = 8,
    speed: float = 0.08,
    origin: Any = (0.0, 0.0),
    rotation: float = 0.0,
) -> Trajectory:
    """make_trajectory's ``lawnmower`` (:func:`lawnmower_knots`)."""
    knots = lawnmower_knots(float(leg), [float(r) for r in radii], int(legs))
    return CurvatureTrajectory(knots, speed, origin, rotation, name="lawnmower")


def _random_path(
    seed: int = 0,
    length: float = 30.0,
    max_curvature: float = 0.3,
    spacing: float = 1.5,
    speed: float = 0.08,
    origin: Any = (0.0, 0.0),
    rotation: float = 0.0,
) -> Trajectory:
    """make_trajectory's ``random`` (:func:`random_knots`)."""
    knots = random_knots(int(seed), float(length), float(max_curvature), float(spacing))
    return CurvatureTrajectory(knots, speed, origin, rotation, name=f"random-{int(seed)}")


# ----------------------------------------------------------------------------------------
# tabulated trajectory
# ----------------------------------------------------------------------------------------
class CsvTrajectory(Trajectory):
    """A trajectory read from a CSV file with header ``t,x,y`` (s, m, m).

    The points are interpolated by a quintic spline (scipy ``make_interp_spline``, k = 5, C4),
    so that the three derivatives the controller needs are continuous. Times are used as in
    the file (no re-timing); the trajectory is valid on ``[t0, t_end]`` of the file and
    sampling outside raises FishConfigError.

    Args:
        path: the CSV file.
        origin: start point [m]. None keeps the file's coordinates; otherwise the curve is
            shifted so that it starts (at t0) at ``origin``.
        rotation: rotation about the start point [rad].
    """

    name = "csv"

    def __init__(self, path: str | Path, origin: Any = None, rotation: float = 0.0) -> None:
        """The curve of the class docstring (Args there)."""
        self.path = Path(path)
        owner = f"csv trajectory {str(self.path)!r}"
        self.rotation = _real(owner, "rotation", rotation, "rad")
        t, xy = self._read(self.path, owner)
        self.t0 = float(t[0])
        self.t_end = float(t[-1])
        start = (float(xy[0, 0]), float(xy[0, 1]))
        self.origin = start if origin is None else _point(owner, "origin", origin)
        self._start = start
        self._cos_r = math.cos(self.rotation)
        self._sin_r = math.sin(self.rotation)

        from scipy.interpolate import make_interp_spline  # lazily, as solve_ivp

        spl = make_interp_spline(t, xy, k=5)
        breaks = np.unique(spl.t[5:-5])
        left = breaks[:-1]
        # Local power-basis coefficients per interval: a_j = f^(j)(b_i) / j!, shape (m, 6, 2).
        fact = (1.0, 1.0, 2.0, 6.0, 24.0, 120.0)
        coef = np.stack([spl(left, nu=j) / fact[j] for j in range(6)], axis=1)
        self._breaks = breaks
        self._coef = coef
        self._breaks_list = breaks.tolist()
        # Per interval, for x and y, the Horner coefficients of p, p', p'', p''' (scalar path).
        self._coef_list = [tuple(c[:, 0].tolist()) + tuple(c[:, 1].tolist()) for c in coef]
        slack = _T_SLACK * max(1.0, abs(self.t0), abs(self.t_end))
        self._lo = self.t0 - slack
        self._hi = self.t_end + slack

    @staticmethod
    def _read(path: Path, owner: str) -> tuple[FloatArray, FloatArray]:
        """Parse and validate the file; returns t (n,) and xy (n, 2)."""
        if not path.is_file():
            raise FishConfigError(f"{owner}: file not found")
        with path.open(newline="", encoding="utf-8-sig") as fh:
            lines = list(csv.reader(fh))
        numbered = [(i + 1, row) for i, row in enumerate(lines) if any(c.strip() for c in row)]
        if not numbered:
            raise FishConfigError(f"{owner}: file is empty, expected header 't,x,y'")
        _, header = numbered[0]
        if [c.strip() for c in header] != ["t", "x", "y"]:
            raise FishConfigError(
                f"{owner}: header is {','.join(header)!r}, expected exactly 't,x,y'"
            )
        rows = numbered[1:]
        if len(rows) < _CSV_MIN_ROWS:
            raise FishConfigError(
                f"{owner}: {len(rows)} data rows, need at least {_CSV_MIN_ROWS} for the "
                "quintic spline (k=5)"
            )
        data = np.empty((len(rows), 3))
        for j, (line, row) in enumerate(rows):
            if len(row) != 3:
                raise FishConfigError(
                    f"{owner}: line {line} has {len(row)} cells, expected 3 (t,x,y)"
                )
            for col, (key, cell) in enumerate(zip("txy", row, strict=True)):
                try:
                    v = float(cell)
                except ValueError:
                    raise FishConfigError(
                        f"{owner}: line {line}, column '{key}': {cell.strip()!r} is not a number"
                    ) from None
                if not math.isfinite(v):
                    raise FishConfigError(
                        f"{owner}: line {line}, column '{key}': {cell.strip()!r} is not finite"
                    )
                data[j, col] = v
            if j > 0 and not data[j, 0] > data[j - 1, 0]:
                raise FishConfigError(
                    f"{owner}: line {line}: t={float(data[j, 0])!r} s is not greater than the "
                    f"previous t={float(data[j - 1, 0])!r} s (t must strictly increase)"
                )
        return data[:, 0].copy(), data[:, 1:].copy()

    def _out_of_range(self, t: float) -> FishConfigError:
        return FishConfigError(
            f"trajectory '{self.name}' ({self.path.name}) sampled at t={t} s, outside its "
            f"time range [{self.t0}, {self.t_end}] s"
        )

    def sample(self, t: float) -> RefSample:
        """Spline value and derivatives at ``t`` in [t0, t_end] [s]."""
        t = float(t)
        if not self._lo <= t <= self._hi:  # also rejects NaN
            raise self._out_of_range(t)
        i = bisect.bisect_right(self._breaks_list, t) - 1
        i = min(max(i, 0), len(self._coef_list) - 1)
        s = t - self._breaks_list[i]
        a0, a1, a2, a3, a4, a5, b0, b1, b2, b3, b4, b5 = self._coef_list[i]
        px = a0 + s * (a1 + s * (a2 + s * (a3 + s * (a4 + s * a5))))
        py = b0 + s * (b1 + s * (b2 + s * (b3 + s * (b4 + s * b5))))
        vx = a1 + s * (2.0 * a2 + s * (3.0 * a3 + s * (4.0 * a4 + s * 5.0 * a5)))
        vy = b1 + s * (2.0 * b2 + s * (3.0 * b3 + s * (4.0 * b4 + s * 5.0 * b5)))
        ax = 2.0 * a2 + s * (6.0 * a3 + s * (12.0 * a4 + s * 20.0 * a5))
        ay = 2.0 * b2 + s * (6.0 * b3 + s * (12.0 * b4 + s * 20.0 * b5))
        jx = 6.0 * a3 + s * (24.0 * a4 + s * 60.0 * a5)
        jy = 6.0 * b3 + s * (24.0 * b4 + s * 60.0 * b5)
        co, si = self._cos_r, self._sin_r
        dx, dy = px - self._start[0], py - self._start[1]
        ox, oy = self.origin
        return RefSample(
            t,
            np.array((ox + co * dx - si * dy, oy + si * dx + co * dy)),
            np.array((co * vx - si * vy, si * vx + co * vy)),
            np.array((co * ax - si * ay, si * ax + co * ay)),
            np.array((co * jx - si * jy, si * jx + co * jy)),
        )

    def sample_array(self, ts: Any) -> SampleArrays:
        """Vectorised :meth:`sample` over times ``ts`` in [t0, t_end] [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        ok = (ts >= self._lo) & (ts <= self._hi)
        if not np.all(ok):
            raise self._out_of_range(float(ts[~ok][0]))
        idx = np.clip(np.searchsorted(self._breaks, ts, side="right") - 1, 0, len(self._coef) - 1)
        s = (ts - self._breaks[idx])[:, None]
        a = self._coef[idx]  # (n, 6, 2)
        p = a[:, 0] + s * (a[:, 1] + s * (a[:, 2] + s * (a[:, 3] + s * (a[:, 4] + s * a[:, 5]))))
        v = a[:, 1] + s * (2 * a[:, 2] + s * (3 * a[:, 3] + s * (4 * a[:, 4] + s * 5 * a[:, 5])))
        acc = 2 * a[:, 2] + s * (6 * a[:, 3] + s * (12 * a[:, 4] + s * 20 * a[:, 5]))
        jerk = 6 * a[:, 3] + s * (24 * a[:, 4] + s * 60 * a[:, 5])
        rot = np.array([[self._cos_r, -self._sin_r], [self._sin_r, self._cos_r]])
        p = np.asarray(self.origin) + (p - np.asarray(self._start)) @ rot.T
        return p, v @ rot.T, acc @ rot.T, jerk @ rot.T


class Retimed(Trajectory):
    """``trajectory`` flown ``factor`` times slower: p(t) = p_0(t / factor) (``--retime``).

    Any trajectory spec may carry ``time_scale: factor`` (issue 9); make_trajectory wraps it.
    """

    def __init__(self, trajectory: Trajectory, factor: float) -> None:
        """The stretch of the class docstring; ``factor`` > 0."""
        self.base = trajectory
        self.factor = float(factor)
        self.name = f"{trajectory.name} (retimed x{self.factor:.3f})"
        self.t0 = trajectory.t0 * self.factor
        self.t_end = trajectory.t_end * self.factor

    def sample(self, t: float) -> RefSample:
        """The base sample at t / factor with its derivatives scaled by the chain rule."""
        k = self.factor
        s = self.base.sample(t / k)
        return RefSample(t, s.p, s.dp / k, s.ddp / k**2, s.dddp / k**3)

    def sample_array(self, ts: Any) -> SampleArrays:
        """Vectorised :meth:`sample`."""
        k = self.factor
        p, dp, ddp, dddp = self.base.sample_array(np.asarray(ts, dtype=float) / k)
        return p, dp / k, ddp / k**2, dddp / k**3


# ----------------------------------------------------------------------------------------
# factory and feasibility
# ----------------------------------------------------------------------------------------
_COMMON = ("speed", "tau0", "origin", "rotation", "t_max")
_FACTORIES: dict[str, tuple[Callable[..., Trajectory], tuple[str, ...]]] = {
    "sine": (SineTrajectory, ("amplitude", *_COMMON)),
    "spiral": (SpiralTrajectory, ("r0", "k", *_COMMON)),
    "cloverleaf": (CloverleafTrajectory, ("radius", *_COMMON)),
    "csv": (CsvTrajectory, ("path", "origin", "rotation")),
    # issue 9: the path family
    "figure_eight": (FigureEightTrajectory, ("length", "width", *_COMMON)),
    "figure_eight_circles": (
        _figure_eight_circles,
        ("radius", "laps", "speed", "origin", "rotation"),
    ),
    "racetrack": (_racetrack, ("straight", "radius", "laps", "speed", "origin", "rotation")),
    "lawnmower": (_lawnmower, ("leg", "radii", "legs", "speed", "origin", "rotation")),
    "random": (
        _random_path,
        ("seed", "length", "max_curvature", "spacing", "speed", "origin", "rotation"),
    ),
}


def make_trajectory(spec: Mapping[str, Any], *, base_dir: str | Path | None = None) -> Trajectory:
    """Build a trajectory from ``{"type": "sine"|"spiral"|"cloverleaf"|"csv", **params}``.

    Parameters are the constructor arguments of the classes above (SI units); ``origin`` may
    be a list of 2 numbers. A relative csv ``path`` is resolved against ``base_dir`` if given
    (e.g. the scenario file's folder), else against the working directory.

    Raises:
        FishConfigError: unknown type or key (the message lists the allowed ones), or a value
            outside its limits.
    """
    if not isinstance(spec, Mapping):
        raise FishConfigError(f"trajectory spec must be a mapping, got {spec!r}")
    allowed_types = ", ".join(sorted(_FACTORIES))
    if "type" not in spec:
        raise FishConfigError(f"trajectory spec has no 'type'; allowed: {allowed_types}")
    kind = spec["type"]
    if not isinstance(kind, str) or kind not in _FACTORIES:
        raise FishConfigError(f"unknown trajectory type {kind!r}; allowed: {allowed_types}")
    factory, keys = _FACTORIES[kind]
    params = {k: v for k, v in spec.items() if k not in ("type", "time_scale")}
    scale = spec.get("time_scale")  # issue 9 (--retime): the path flown this much slower
    if scale is not None:
        scale = _real("trajectory", "time_scale", scale, "", positive=True)
    for key in params:
        if key not in keys:
            raise FishConfigError(
                f"unknown key {key!r} for trajectory type {kind!r}; "
                f"allowed: {', '.join(sorted(keys))}"
            )
    if kind == "csv":
        if "path" not in params:
            raise FishConfigError("trajectory type 'csv' needs a 'path'")
        if not isinstance(params["path"], (str, Path)):
            raise FishConfigError(f"csv trajectory: path must be a string, got {params['path']!r}")
        path = Path(params["path"])
        if base_dir is not None and not path.is_absolute():
            path = Path(base_dir) / path
        params["path"] = path
    traj = factory(**params)
    return traj if scale is None or scale == 1.0 else Retimed(traj, scale)


def check_feasible(
    traj: Trajectory,
    duration: float,
    max_curvature: float,
    max_speed: float,
    dt: float = 0.01,
    min_speed: float = 1e-3,
) -> None:
    """Check the reference on t = 0, dt, ..., duration against the fish's envelope.

    Checks, at each grid time in order, ``min_speed <= u_d <= max_speed`` (below min_speed the
    heading of Eq 17 is undefined) and Eq 15, ``C_d <= max_curvature = 1 / xi_0``. The run is
    assumed to use simulation time directly as trajectory time, so [0, duration] must lie in
    [traj.t0, traj.t_end].

    Raises:
        InfeasibleTrajectoryError: naming the first offending time, the value and the limit.
        FishConfigError: bad limits, or [0, duration] not covered by the trajectory.
    """
    owner = "check_feasible"
    duration = _real(owner, "duration", duration, "s", positive=True)
    max_curvature = _real(owner, "max_curvature", max_curvature, "1/m", positive=True)
    max_speed = _real(owner, "max_speed", max_speed, "m/s", positive=True)
    dt = _real(owner, "dt", dt, "s", positive=True)
    min_speed = _real(owner, "min_speed", min_speed, "m/s")
    if not 0.0 <= min_speed < max_speed:
        raise FishConfigError(
            f"{owner}: min_speed must be in [0, max_speed={max_speed}) m/s, got {min_speed}"
        )
    if traj.t0 > 0.0 or duration > traj.t_end:
        raise FishConfigError(
            f"trajectory '{traj.name}' is defined on [{traj.t0}, {traj.t_end}] s, which does "
            f"not cover the run [0, {duration}] s"
        )
    n = int(math.floor(duration / dt + 1e-9))
    ts = np.arange(n + 1) * dt
    if ts[-1] < duration - 1e-9 * duration:
        ts = np.append(ts, duration)
    _p, dp, ddp, _j = traj.sample_array(ts)
    u2 = dp[:, 0] ** 2 + dp[:, 1] ** 2
    u = np.sqrt(u2)
    cross = np.abs(dp[:, 0] * ddp[:, 1] - dp[:, 1] * ddp[:, 0])
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(u2 > 0.0, cross / np.where(u2 > 0.0, u2, 1.0) ** 1.5, np.inf)
    bad_speed = ~np.isfinite(u) | (u < min_speed) | (u > max_speed)
    bad_kappa = ~(kappa <= max_curvature)
    bad = bad_speed | bad_kappa
    if not bad.any():
        return
    i = int(np.argmax(bad))
    digits = max(2, math.ceil(-math.log10(dt)))
    where = f"trajectory '{traj.name}' infeasible at t={ts[i]:.{digits}f} s"
    if bad_speed[i]:
        if u[i] < min_speed:
            raise InfeasibleTrajectoryError(
                f"{where}: speed {u[i]:.3g} m/s < minimum {min_speed:.3g} m/s "
                "(heading of Eq 17 undefined)"
            )
        raise InfeasibleTrajectoryError(
            f"{where}: speed {u[i]:.3g} m/s > limit {max_speed:.3g} m/s"
        )
    raise InfeasibleTrajectoryError(
        f"{where}: curvature {kappa[i]:.3g} 1/m > limit {max_curvature:.3g} 1/m "
        f"(Eq 15, minimum turning radius {1.0 / max_curvature:.3g} m)"
    )


if __name__ == "__main__":  # micro-benchmark: python -m fish_controller.trajectories
    with tempfile.TemporaryDirectory() as tmp:
        f = Path(tmp) / "traj.csv"
        tt = np.arange(0.0, 600.0, 0.5)
        f.write_text("t,x,y\n" + "".join(f"{a},{0.08 * a},{np.sin(0.05 * a)}\n" for a in tt))
        trajs: list[Trajectory] = [
            SineTrajectory(),
            SpiralTrajectory(),
            CloverleafTrajectory(),
            CsvTrajectory(f),
        ]
        for tr in trajs:
            times = np.random.default_rng(0).uniform(0.0, 590.0, 2000).tolist()
            for x in times:  # warm up (and extend any table)
                tr.sample(x)
            n_rep = 5

            def sample_all(tr: Trajectory = tr, times: list[float] = times) -> None:
                """Sample every time once (the timed call)."""
                for x in times:
                    tr.sample(x)

            best = min(timeit.repeat(sample_all, number=1, repeat=n_rep))
            print(f"{tr.name:10s} sample(): {1e6 * best / len(times):6.2f} us/call")
