"""The whole control system as one in-process loop (no DDS): the `--engine core` runner.

One control step k at t_k = k / rate mirrors the node graph one to one:
  1. plant state s_k                       -> /fish/state/pose, /fish/state/twist
  2. injector: d(t_k, psi_k), v_f(t_k)     -> /fish/truth/disturbance, /fish/truth/current
  3. observer: tail-beat average of nu_k, NDO with the mean wrench of fin command k-1
                                           -> /fish/observer/disturbance
  4. guidance: averaged pose, reference at t_k, current estimate
                                           -> /fish/reference/pose, /fish/reference/twist,
                                              /fish/observer/current
  5. controller: sliding mode + fin inverse -> /fish/control/wrench, /fish/fin/command
  6. plant integrates [t_k, t_k+1] with fin command k, d and v_f held.
Every message of step k carries the stamp t_k.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fish_controller.asmc import InverseSlidingModeController, SmcGains, SmcState
from fish_controller.filters import TailBeatFilter
from fish_controller.fin_inverse import FinCommand, FinInverse
from fish_controller.guidance import Guidance, GuidanceGains, GuidanceState
from fish_controller.trajectories import Trajectory, check_feasible
from fish_observer.ndo import DisturbanceObserver, NdoState
from fish_plant.agent_model import AgentModel
from fish_plant.envelope import fish_envelope
from fish_plant.errors import FishConfigError
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams
from fish_plant.plant import ExactPlant, PlantState

#: Controllers this loop knows; issue-4 baselines register here too.
CONTROLLERS = ("dob_asmc", "asmc")


BOOL_GAINS = ("adapt_current", "use_sideslip", "sideslip_feedforward")


def split_gains(gains: dict[str, Any], controller: str) -> tuple[GuidanceGains, SmcGains]:
    """Split a scenario's flat gains mapping into guidance and sliding-mode gains."""
    g_names = {f.name for f in dataclasses.fields(GuidanceGains)}
    s_names = {f.name for f in dataclasses.fields(SmcGains)}
    unknown = sorted(set(gains) - g_names - s_names)
    if unknown:
        raise FishConfigError(
            f"controller.gains: unknown gain(s) {unknown} for controller '{controller}'; "
            f"known: {sorted(g_names | s_names)}"
        )
    for key, value in gains.items():
        if key == "current_law":
            continue
        if isinstance(value, bool) and key not in BOOL_GAINS:
            raise FishConfigError(f"controller.gains.{key}={value!r} must be a number")
        if not isinstance(value, bool) and not (
            isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0
        ):
            raise FishConfigError(f"controller.gains.{key}={value!r} must be a finite number >= 0")
    g = GuidanceGains(**{k: v for k, v in gains.items() if k in g_names})
    s = SmcGains(**{k: v for k, v in gains.items() if k in s_names})
    return g, s


@dataclass
class StepRecord:
    """What one control step publishes (all at stamp t)."""

    t: float
    eta: np.ndarray  # (3,) x, y, psi
    nu: np.ndarray  # (3,) u, v, r
    ref_eta: np.ndarray  # (3,) x_d, y_d, psi_d
    ref_twist: np.ndarray  # (2,) u_r, r_r
    tau: np.ndarray  # (3,)
    fin: np.ndarray  # (3,) f [Hz], bias [rad], amplitude [rad]
    d_hat: np.ndarray  # (3,)
    v_f_hat: np.ndarray  # (2,)
    d_true: np.ndarray  # (3,)
    v_f_true: np.ndarray  # (2,)


@dataclass
class LoopState:
    plant: PlantState
    ndo: NdoState
    guidance: GuidanceState
    smc: SmcState
    fin: FinCommand
    observer_on: bool
    k: int = 0
    extra: dict[str, Any] = field(default_factory=dict)


class ClosedLoop:
    """Plant, injector, observer, guidance and controller of one scenario, in one loop."""

    def __init__(self, scenario: Any, controller: str | None = None) -> None:
        self.scenario = scenario
        self.controller = controller or scenario.controller
        if self.controller not in CONTROLLERS:
            raise FishConfigError(
                f"controller '{self.controller}' unknown; known: {list(CONTROLLERS)}"
            )
        self.params: FishParams = scenario.fish_params()
        self.rate = float(scenario.control_rate)
        self.dt = 1.0 / self.rate
        self.n_steps = int(round(scenario.duration * self.rate))
        self.trajectory: Trajectory = scenario.build_trajectory()
        if self.trajectory.t_end < scenario.duration:
            raise FishConfigError(
                f"trajectory ends at t={self.trajectory.t_end} s, before the run's "
                f"duration {scenario.duration} s"
            )
        self.injector = scenario.build_injector()
        self.plant = ExactPlant(self.params)
        self.model = AgentModel(self.params)
        gains = dict(scenario.gains or {})
        self.guidance_gains, self.smc_gains = split_gains(gains, self.controller)
        self.observer_gain = float(scenario.observer_gain)
        self.ndo = DisturbanceObserver(self.model, self.observer_gain)
        self.guidance = Guidance(self.guidance_gains, self.params)
        self.fin_inverse = FinInverse(self.params)
        self.smc = InverseSlidingModeController(self.model, self.smc_gains, self.fin_inverse)
        self.check_trajectory()
        # tail-beat filters: one per consuming block, as in the node graph
        self.obs_filter = TailBeatFilter(3, self.rate)
        self.gd_filter = TailBeatFilter(3, self.rate)
        self.ctl_filter = TailBeatFilter(3, self.rate)

    # --- checks and schedules ---------------------------------------------------------
    def turning_limits(self) -> tuple[float, float]:
        """(max curvature [1/m], max speed [m/s]) the reference may ask (Eq 15, speed)."""
        env = fish_envelope(self.params)
        return env.max_curvature, env.max_reference_speed

    def check_trajectory(self) -> None:
        kappa, vmax = self.turning_limits()
        check_feasible(self.trajectory, self.scenario.duration, kappa, vmax)

    def observer_enabled(self, t: float) -> bool:
        """Whether the NDO output is used at t (the `asmc` ablation never uses it)."""
        if self.controller == "asmc":
            return False
        return bool(self.scenario.observer_active(t))

    # --- the loop -----------------------------------------------------------------------
    def initial_state(self) -> LoopState:
        ref0 = self.trajectory.sample(0.0)
        psi_d0 = math.atan2(ref0.dp[1], ref0.dp[0])
        eta0, nu0 = self.scenario.initial_conditions([ref0.p[0], ref0.p[1], psi_d0])
        fin0 = FinCommand(freq=0.0, bias=0.0, amplitude=self.params.delta_a)
        plant = self.plant.initial_state(eta0, nu0, freq0=0.0, bias0=0.0)
        return LoopState(
            plant=plant, ndo=self.ndo.initial_state(), guidance=self.guidance.initial_state(),
            smc=self.smc.initial_state(fin0), fin=fin0, observer_on=self.observer_enabled(0.0),
        )

    def step(self, st: LoopState) -> tuple[LoopState, StepRecord]:
        dt = self.dt
        t = st.k * dt
        ps = st.plant
        eta = ps.x[0:3].copy()
        nu = ps.x[3:6].copy()
        # 2. injector
        ds = self.injector.evaluate(t, float(eta[2]))
        d_true = np.asarray(ds.d_body, float)
        v_f_true = np.asarray(ds.current_world, float)
        f_prev = st.fin.freq
        # 3. observer
        nu_obs = self.obs_filter.step(nu, f_prev)
        on = self.observer_enabled(t)
        ndo_state = st.ndo
        if on and not st.observer_on:
            ndo_state = self.ndo.initial_state()  # switched on now (Fig. 4): start from 0
        tau_prev = mean_fin_wrench(self.params, st.fin.freq, st.fin.bias)
        if on:
            ndo_state, d_hat = self.ndo.step(ndo_state, nu_obs, tau_prev, dt)
        else:
            d_hat = np.zeros(3)
        # 4. guidance
        # the pose ripples by < 1 mm and < 0.005 rad over a beat: guidance takes the raw pose
        # (an average would lag it by half a beat, 10-20 mm at the reference speed) and the
        # averaged velocity (whose beat ripple is as large as the steering yaw rates)
        nu_gd = self.gd_filter.step(nu, f_prev)
        ref = self.trajectory.sample(t)
        gd_state, gd = self.guidance.step(st.guidance, eta, nu_gd, ref, dt)
        # 5. controller
        nu_ctl = self.ctl_filter.step(nu, f_prev)
        smc_state, out = self.smc.step(st.smc, nu_ctl, gd.u_r, gd.r_r, d_hat, dt)
        fin = out.fin.command
        rec = StepRecord(
            t=t, eta=eta, nu=nu, ref_eta=np.array([ref.p[0], ref.p[1], gd.psi_d]),
            ref_twist=np.array([gd.u_r, gd.r_r]), tau=out.tau,
            fin=np.array([fin.freq, fin.bias, fin.amplitude]), d_hat=d_hat,
            v_f_hat=gd.v_f_hat.copy(), d_true=d_true, v_f_true=v_f_true,
        )
        # 6. plant
        new_plant = self.plant.step(ps, (fin.freq, fin.bias), d_true, v_f_true, dt)
        new = LoopState(
            plant=new_plant, ndo=ndo_state, guidance=gd_state, smc=smc_state, fin=fin,
            observer_on=on, k=st.k + 1,
        )
        return new, rec
