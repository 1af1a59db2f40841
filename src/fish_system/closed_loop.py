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
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fish_controller.asmc import SmcGains
from fish_controller.baselines import BASELINES, BaselineBlock, baseline_gains
from fish_controller.blocks import (
    CONTROLLER_FACTORIES,
    ControllerBlock,
    GuidanceBlock,
    uses_observer,
)
from fish_controller.guidance import GuidanceGains
from fish_controller.trajectories import Trajectory, check_feasible
from fish_msgs_py.errors import FishConfigError
from fish_observer.block import ObserverBlock
from fish_plant.blocks import InjectorBlock, PlantBlock
from fish_plant.envelope import fish_envelope
from fish_plant.params import FishParams

#: Controllers this loop knows: the paper's law, its ablation and the baselines (registered in
#: CONTROLLER_FACTORIES by fish_controller.baselines, docs/baselines.md).
CONTROLLERS = ("dob_asmc", "asmc", *BASELINES)


BOOL_GAINS = ("adapt_current", "use_sideslip", "sideslip_feedforward", "lag_sideslip")


def split_gains(gains: dict[str, Any], controller: str) -> tuple[GuidanceGains, Any]:
    """Split a scenario's flat gains mapping into guidance and controller gains.

    A baseline's gains are all its own, validated by its dataclass (fish_controller.
    baselines); its guidance runs without the adaptive current estimate of Eq 35, which is
    part of the paper's law, so it only publishes the reference."""
    if controller in CONTROLLER_FACTORIES:
        return GuidanceGains(adapt_current=False), baseline_gains(controller, gains)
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
    residual: np.ndarray | None = None  # (3,) fin inverse: requested - achieved mean wrench
    compute_time: float = 0.0  # s, wall time of the controller block's step
    solve_time: float | None = None  # s, optimiser time of the step (the MPC), else None


@dataclass
class System:
    """The blocks of one scenario, as the nodes of the graph hold them (one per node)."""

    scenario: Any
    controller: str
    params: FishParams
    rate: float
    trajectory: Trajectory
    plant: PlantBlock
    injector: InjectorBlock
    observer: ObserverBlock
    guidance: GuidanceBlock
    control: ControllerBlock | BaselineBlock  # same step() signature

    @property
    def dt(self) -> float:
        return 1.0 / self.rate

    @property
    def n_steps(self) -> int:
        return int(round(self.scenario.duration * self.rate))


def turning_limits(params: FishParams) -> tuple[float, float]:
    """(max curvature [1/m], max speed [m/s]) a reference may ask (Eq 15 and speed)."""
    env = fish_envelope(params)
    return env.max_curvature, env.max_reference_speed


def build_trajectory_checked(scenario: Any, params: FishParams) -> Trajectory:
    """The scenario's reference, refused before the run if the fish cannot fly it."""
    traj: Trajectory = scenario.build_trajectory()
    if traj.t_end < scenario.duration:
        raise FishConfigError(
            f"trajectory ends at t={traj.t_end} s, before the run's duration {scenario.duration} s"
        )
    kappa, vmax = turning_limits(params)
    check_feasible(traj, scenario.duration, kappa, vmax)
    return traj


def observer_schedule(scenario: Any, controller: str) -> Any:
    """t -> observer on? (`asmc`, `pid` and `smc` never use the observer)."""
    if not uses_observer(controller):
        return lambda t: False
    return scenario.observer_active


def initial_pose(scenario: Any, trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(eta0, nu0): the reference's start pose plus the scenario's offset."""
    ref0 = trajectory.sample(0.0)
    psi_d0 = math.atan2(ref0.dp[1], ref0.dp[0])
    eta0, nu0 = scenario.initial_conditions([ref0.p[0], ref0.p[1], psi_d0])
    return np.asarray(eta0, float), np.asarray(nu0, float)


def build_system(scenario: Any, controller: str | None = None) -> System:
    """Every block of the scenario, built from one FishParams."""
    kind = controller or scenario.controller
    if kind not in CONTROLLERS:
        raise FishConfigError(f"controller '{kind}' unknown; known: {list(CONTROLLERS)}")
    params: FishParams = scenario.fish_params()
    rate = float(scenario.control_rate)
    traj = build_trajectory_checked(scenario, params)
    g_gains, s_gains = split_gains(dict(scenario.gains or {}), kind)
    eta0, nu0 = initial_pose(scenario, traj)
    factory = CONTROLLER_FACTORIES.get(kind)
    control: ControllerBlock | BaselineBlock = (
        ControllerBlock(params, s_gains, rate)
        if factory is None
        else factory(params, dict(scenario.gains or {}), rate, traj)  # type: ignore[operator]
    )
    return System(
        scenario=scenario,
        controller=kind,
        params=params,
        rate=rate,
        trajectory=traj,
        plant=PlantBlock(params, eta0, nu0),
        injector=InjectorBlock(scenario.build_injector()),
        observer=ObserverBlock(
            params, float(scenario.observer_gain), rate, observer_schedule(scenario, kind)
        ),
        guidance=GuidanceBlock(params, g_gains, traj, rate),
        control=control,
    )


class ClosedLoop:
    """All blocks in one loop; ``step`` is one control period (see the module docstring)."""

    def __init__(self, scenario: Any, controller: str | None = None) -> None:
        self.system = build_system(scenario, controller)
        self.scenario = scenario
        self.controller = self.system.controller
        self.params = self.system.params
        self.dt = self.system.dt
        self.n_steps = self.system.n_steps
        self.k = 0
        self.fin_prev = (0.0, 0.0)

    def step(self) -> StepRecord:
        s = self.system
        t = self.k * self.dt
        eta, nu = s.plant.eta, s.plant.nu  # 1. state of step k
        d_true, v_f_true = s.injector.step(t, float(eta[2]))  # 2.
        d_hat = s.observer.step(t, nu, self.fin_prev)  # 3.
        gd = s.guidance.step(t, eta, nu, self.fin_prev)  # 4.
        t_ctl = time.perf_counter()
        ctl = s.control.step(t, nu, gd.out.u_r, gd.out.r_r, d_hat, eta, gd.ref_pose)  # 5.
        compute_time = time.perf_counter() - t_ctl
        cmd = ctl.command
        rec = StepRecord(
            t=t,
            eta=eta,
            nu=nu,
            ref_eta=gd.ref_pose,
            ref_twist=gd.ref_twist,
            tau=ctl.tau,
            fin=np.array([cmd.freq, cmd.bias, cmd.amplitude]),
            d_hat=d_hat,
            v_f_hat=gd.out.v_f_hat.copy(),
            d_true=d_true,
            v_f_true=v_f_true,
            residual=ctl.fin.residual,
            compute_time=compute_time,
            solve_time=getattr(ctl, "solve_time", None),
        )
        s.plant.step((cmd.freq, cmd.bias), d_true, v_f_true, self.dt)  # 6.
        self.fin_prev = (cmd.freq, cmd.bias)
        self.k += 1
        return rec
