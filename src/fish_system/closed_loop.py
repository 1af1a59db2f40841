"""The whole control system as one in-process loop (no DDS): the `--engine core` runner.

One control step k at t_k = k / rate mirrors the node graph one to one:
  1. plant state s_k                       -> /fish/state/pose, /fish/state/twist
  2. injector: d(t_k, psi_k), v_f(t_k)     -> /fish/truth/disturbance, /fish/truth/current
  3. observer: tail-beat average of nu_k, NDO with the mean wrench of fin command k-1
                                           -> /fish/observer/disturbance
     3a. every tail_state_every-th step the servo's tail of s_k -> /fish/fin/state
  4. guidance: acquisition or the reference at its clock, current estimate (its crab
     feedforward reads the observer's estimate of step k-1, so 3. and 4. run side by side)
                                           -> /fish/reference/pose, /fish/reference/twist,
                                              /fish/observer/current, /fish/reference/phase
  5. controller: the law + fin inverse      -> /fish/control/wrench, /fish/fin/command
     (one interface for every law, fish_controller.blocks.ControllerBlock; which of its
     inputs a law reads: fish_controller.registry)
  6. plant integrates [t_k, t_k+1] with fin command k, d and v_f held.
Every message of step k carries the stamp t_k.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from fish_controller.blocks import ControlInputs, ControllerBlock, GuidanceBlock
from fish_controller.feasibility import check_envelope, yaw_margin_for
from fish_controller.trajectories import Trajectory
from fish_msgs_py.cdr import PlanarCodec
from fish_msgs_py.errors import InfeasibleTrajectoryError
from fish_msgs_py.lockstep import YawUnwrap
from fish_msgs_py.topics import POSE, REF_POSE, tail_state_every
from fish_observer.block import ObserverBlock
from fish_plant.blocks import InjectorBlock, PlantBlock
from fish_plant.envelope import manoeuvring_envelope
from fish_plant.params import FishParams
from fish_plant.vec import floats
from fish_system.ros_params import (
    build_controller,
    build_guidance,
    build_injector,
    build_observer,
    build_plant,
    check_trajectory,
    fish_params_of,
    node_values,
    run_parameters,
    trajectory_of,
)
from fish_system.scenario import Scenario, scenario_from_dict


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
    phase: tuple[float, float, float] = (1.0, 0.0, 0.0)  # /fish/reference/phase (issue 9)
    message: str = ""  # why the run must end here (divergence watch, failed acquisition)
    #: the servo's measured tail of this step (phi, f, bias), every tail_state_every steps
    #: (/fish/fin/state, recorded), else None
    tail: tuple[float, float, float] | None = None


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
    control: ControllerBlock
    #: The run's parameters sections the blocks were built from (``run_parameters`` of the
    #: scenario with this controller, lockstep): what the bag's parameters file holds.
    sections: dict[str, dict[str, Any]] | None = None

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate

    @property
    def n_steps(self) -> int:
        """Control steps of the run (duration x rate)."""
        return int(round(self.scenario.duration * self.rate))


def build_system(scenario: Scenario, controller: str | None = None) -> System:
    """Every block of the scenario, built the way each node builds its own.

    The scenario becomes the run's parameters sections (``fish_system.ros_params``), and each
    block is built from its node's section exactly as the node does, so a lockstep graph run
    equals this loop by construction. ``controller`` replaces the scenario's law (keeping the
    scenario's gains).

    Raises:
        FishConfigError: an unknown controller, a bad gain or a trajectory shorter than the run.
        InfeasibleTrajectoryError: a reference the fish cannot fly (names time and limit).
    """
    kind = controller or scenario.controller
    sections = run_parameters(scenario, controller=kind)
    # issue 11 hook: the plant builds from its own section's file (a variant fish), every
    # controller-side block from the /** file, as the nodes do
    plant_params = fish_params_of(node_values(sections, "plant"))
    params = fish_params_of(node_values(sections, "controller"))
    guidance = node_values(sections, "guidance")
    traj = trajectory_of(guidance)
    check_trajectory(traj, float(scenario.duration), params)
    injector = build_injector(node_values(sections, "disturbance"))
    # issue 9: the reference against the exact plant's manoeuvring envelope, through the
    # scenario's current (Eq 15 above stays as reported context)
    check_envelope(
        traj,
        0.0,
        float(scenario.duration),
        manoeuvring_envelope(params),
        injector.injector.steady_current_world,  # issue 10 hook: without the waves' orbital
        # velocity (zero-mean at the wave frequency: the fish is carried, it does not steer)
        yaw_margin=yaw_margin_for(
            float(injector.injector.max_force_amplitude()[2]),
            params.c_t * params.max_thrust * math.sin(params.bias_max),  # Tz = -c_t Fy (Eq 46)
        ),
    )
    return System(
        scenario=scenario,
        controller=kind,
        params=params,
        rate=float(scenario.control_rate),
        trajectory=traj,
        plant=build_plant(node_values(sections, "plant"), plant_params),  # issue 11 hook
        injector=injector,
        observer=build_observer(node_values(sections, "observer"), params),
        guidance=build_guidance(guidance, params, traj),
        control=build_controller(node_values(sections, "controller"), params, traj),
        sections=sections,
    )


#: Stretches ``--retime`` tries, in order (the first that passes is used).
RETIME_FACTORS = (1.05, 1.1, 1.2, 1.35, 1.5, 1.75, 2.0, 2.5, 3.0)


def retime_scenario(scenario: Scenario) -> tuple[Scenario, float | None]:
    """``--retime``: the scenario with its path stretched in time until the envelope accepts it.

    Returns the scenario unchanged and None if it is accepted as it is; else the first
    stretch of :data:`RETIME_FACTORS` that passes (trajectory spec ``time_scale``).

    Raises:
        InfeasibleTrajectoryError: no stretch helps (the message of the unstretched refusal).
    """
    try:
        build_system(scenario)
        return scenario, None
    except InfeasibleTrajectoryError as first:
        refusal = first
    for k in RETIME_FACTORS:
        d = scenario.to_dict()
        d["trajectory"] = {**d["trajectory"], "time_scale": k}
        candidate = scenario_from_dict(d, scenario.path)
        try:
            build_system(candidate)
        except InfeasibleTrajectoryError:
            continue
        return candidate, k
    raise refusal


class ClosedLoop:
    """All blocks in one loop; ``step`` is one control period (see the module docstring)."""

    def __init__(self, scenario: Any, controller: str | None = None) -> None:
        """The scenario's system (``controller`` replaces the scenario's law)."""
        self.system = build_system(scenario, controller)
        self.scenario = scenario
        self.controller = self.system.controller
        self.params = self.system.params
        self.dt = self.system.dt
        self.n_steps = self.system.n_steps
        self.k = 0
        self._tail_every = tail_state_every(1.0 / self.dt)
        self.fin_prev = (0.0, 0.0)
        # the observer's estimate of the step before: the guidance's crab feedforward reads it
        # (its 10 s low-pass makes one step of 0.01 s immaterial), so in the graph the observer
        # and the guidance run side by side on the state of step k (one hop less per step;
        # in real time the guidance takes the latest estimate, which is also that one)
        self.d_hat_prev = np.zeros(3)
        # what the nodes receive: poses through the contract's codec (yaw as a quaternion)
        self._pose_codec = PlanarCodec(POSE)
        self._ref_pose_codec = PlanarCodec(REF_POSE)
        self._unwrap = YawUnwrap()

    def step(self) -> StepRecord:
        """One control step k: publish everything of step k, then advance the plant."""
        s = self.system
        t = self.k * self.dt
        state = s.plant.state
        eta, nu = state.eta, state.nu  # 1. state of step k (copies)
        x, y, psi = self._pose_codec.received(*eta.tolist())  # as the nodes decode it
        psi = self._unwrap(psi)
        eta_rx = np.array((x, y, psi))
        d_true, v_f_true = s.injector.step(t, psi)  # 2.
        d_hat = s.observer.step(t, nu, self.fin_prev)  # 3.
        tail = None
        if self.k % self._tail_every == 0:  # 3a. the servo's measured tail (/fish/fin/state)
            tail = state.tail
            s.observer.tail_measurement(t, *tail)
        gd = s.guidance.step(t, eta_rx, nu, self.fin_prev, self.d_hat_prev)  # 4. (issue 10)
        out = gd.out
        x_d, y_d = floats(gd.ref.p)
        ref_pose = np.array((x_d, y_d, out.psi_d))  # gd.ref_pose
        ref_rx = np.array(self._ref_pose_codec.received(x_d, y_d, out.psi_d))
        t_ctl = time.perf_counter()
        inputs = ControlInputs(
            t, nu, out.u_r, out.r_r, d_hat, eta_rx, ref_rx, gd.t_ref, out.v_f_hat
        )
        ctl = s.control.step(inputs)  # 5.
        compute_time = time.perf_counter() - t_ctl
        cmd = ctl.command
        rec = StepRecord(
            t=t,
            eta=eta,
            nu=nu,
            ref_eta=ref_pose,
            ref_twist=np.array((out.u_r, out.r_r)),  # gd.ref_twist
            tau=ctl.tau,
            fin=np.array([cmd.freq, cmd.bias, cmd.amplitude]),
            d_hat=d_hat,
            v_f_hat=out.v_f_hat.copy(),
            d_true=d_true,
            v_f_true=v_f_true,
            residual=ctl.fin.residual,
            compute_time=compute_time,
            solve_time=ctl.solve_time,
            phase=gd.phase_vector,
            message=gd.message,
            tail=tail,
        )
        s.plant.step((cmd.freq, cmd.bias), d_true, v_f_true, self.dt)  # 6.
        self.fin_prev = (cmd.freq, cmd.bias)
        self.d_hat_prev = d_hat
        self.k += 1
        return rec
