"""The controller registry (fish_controller.registry): complete, consistent, and the only list.

Every name builds a block with the one interface; each flag says what the block really reads
(checked by perturbing that input of one step); the scenario loader, the closed loop and the
comparison accept exactly the registry's names.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from fish_controller.baselines import PidGains, SmcGains
from fish_controller.blocks import ControlInputs, ControlStep
from fish_controller.fin_inverse import FinCommand
from fish_controller.guidance import GuidanceGains
from fish_controller.mpc import MpcGains
from fish_controller.registry import (
    BASELINES,
    CONTROLLERS,
    REGISTRY,
    SHARED_GUIDANCE_GAINS,
    ControllerInfo,
    controller_gains,
    controller_info,
    default_gains,
)
from fish_controller.trajectories import Trajectory, make_trajectory
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams, load_fish_params
from fish_system import comparison
from fish_system.closed_loop import build_system
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict

pytestmark = pytest.mark.unit

#: The table's order: the paper's law, its ablation, the baselines (issue 8).
NAMES = ("dob_asmc", "asmc", "pid", "smc", "dob_pid", "dob_smc", "dob_mpc")
#: Every row: the closed-loop laws, then the open-loop identification programme (issue 11).
ALL = (*NAMES, "excitation")
RATE = 100.0  # Hz, the shipped control rate
T0 = 10.0  # s, a step well inside the sine reference


@pytest.fixture(scope="module")
def params() -> FishParams:
    return load_fish_params()


@pytest.fixture(scope="module")
def traj() -> Trajectory:
    return make_trajectory({"type": "sine"})


@pytest.fixture(scope="module")
def sine() -> Scenario:
    return load_scenario("sine")


def _inputs(traj: Trajectory, **change: Any) -> ControlInputs:
    """One step's inputs: the fish 20 mm off the reference at t = T0, slightly slow."""
    ref = traj.sample(T0)
    psi_d = math.atan2(ref.dp[1], ref.dp[0])
    base = ControlInputs(
        t=T0,
        nu=np.array([0.07, 0.005, 0.01]),
        u_r=0.08,
        r_r=0.02,
        d_hat=np.zeros(3),
        eta=np.array([ref.p[0] + 0.02, ref.p[1] - 0.02, psi_d + 0.05]),
        ref_pose=np.array([ref.p[0], ref.p[1], psi_d]),
    )
    return dataclasses.replace(base, **change)


def _tau(info: ControllerInfo, params: FishParams, traj: Trajectory, **change: Any) -> np.ndarray:
    """tau of the first step of a fresh block of ``info`` with the inputs changed."""
    block = info.factory(params, {}, RATE, traj)
    return block.step(_inputs(traj, **change)).tau


# --- the table ---------------------------------------------------------------------------------
def test_names_and_order() -> None:
    assert tuple(REGISTRY) == ALL
    assert CONTROLLERS == NAMES
    assert {n for n, i in REGISTRY.items() if i.open_loop} == {"excitation"}
    assert BASELINES == ("pid", "smc", "dob_pid", "dob_smc", "dob_mpc")
    for name, info in REGISTRY.items():
        assert info.name == name
        assert info.description and "\n" not in info.description
        assert dataclasses.is_dataclass(info.gains_class)
        assert isinstance(info.default_gains, info.gains_class)
        assert default_gains(name) is info.default_gains
        assert controller_info(name) is info
    with pytest.raises(TypeError):
        REGISTRY["lqr"] = REGISTRY["pid"]  # type: ignore[index]


def test_flags_of_each_law() -> None:
    observer = {n for n, i in REGISTRY.items() if i.uses_observer}
    assert observer == {"dob_asmc", "dob_pid", "dob_smc", "dob_mpc"}
    assert all(n.startswith("dob_") == (n in observer) for n in NAMES)
    pose = {n for n, i in REGISTRY.items() if i.needs_pose}
    estimate = {n for n, i in REGISTRY.items() if i.uses_current_estimate}
    assert estimate == {"dob_asmc", "asmc"}
    assert pose == set(NAMES) - estimate == set(BASELINES)


def test_unknown_name_is_a_clear_error() -> None:
    with pytest.raises(FishConfigError, match=r"controller 'lqr' unknown; known: .*dob_mpc"):
        controller_info("lqr")
    with pytest.raises(FishConfigError, match="'lqr'"):
        default_gains("lqr")


# --- every name builds a block with the one interface --------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_every_name_builds_and_steps(name: str, params: FishParams, traj: Trajectory) -> None:
    block = REGISTRY[name].factory(params, {}, RATE, traj)
    assert block.initial_command == FinCommand(freq=0.0, bias=0.0, amplitude=params.delta_a)
    out = block.step(_inputs(traj, d_hat=np.array([0.004, 0.0, 2e-4])))
    assert isinstance(out, ControlStep)
    assert out.tau.shape == (3,) and np.all(np.isfinite(out.tau))
    assert out.command is out.fin.command
    assert 0.0 <= out.command.freq <= params.f_max and abs(out.command.bias) <= params.bias_max
    if name == "dob_mpc":
        assert out.solve_time is not None and out.solve_time > 0.0
    else:
        assert out.solve_time is None


@pytest.mark.parametrize("name", ALL)
def test_factory_validates_its_gains(name: str, params: FishParams, traj: Trajectory) -> None:
    info = REGISTRY[name]
    with pytest.raises(FishConfigError, match=rf"unknown gain\(s\) \['nope'\].*'{name}'"):
        info.factory(params, {"nope": 1.0}, RATE, traj)
    first = dataclasses.fields(info.gains_class)[0].name
    value = 0.75 if info.open_loop else 0.5  # the programme's time_scale is within [0.6, 4]
    assert info.gains({first: value}) == dataclasses.replace(info.default_gains, **{first: value})


# --- the flags match what the block reads ---------------------------------------------------
@pytest.mark.parametrize("name", ALL)
def test_needs_pose_matches_the_block(name: str, params: FishParams, traj: Trajectory) -> None:
    info = REGISTRY[name]
    ref = traj.sample(T0)
    moved = np.array([ref.p[0] - 0.03, ref.p[1] + 0.04, 0.3])
    if info.needs_pose:
        with pytest.raises(FishConfigError, match="pose eta"):
            info.factory(params, {}, RATE, traj).step(_inputs(traj, eta=None, ref_pose=None))
        assert not np.array_equal(_tau(info, params, traj), _tau(info, params, traj, eta=moved))
    else:
        without = _tau(info, params, traj, eta=None, ref_pose=None)
        np.testing.assert_array_equal(without, _tau(info, params, traj))
        np.testing.assert_array_equal(without, _tau(info, params, traj, eta=moved))
    # no law reads ref_pose: the baselines take the same reference point from the trajectory
    np.testing.assert_array_equal(
        _tau(info, params, traj), _tau(info, params, traj, ref_pose=moved)
    )


@pytest.mark.parametrize("name", ALL)
def test_uses_observer_matches_the_block(name: str, params: FishParams, traj: Trajectory) -> None:
    info = REGISTRY[name]
    d_hat = np.array([0.01, 0.0, 5e-4])  # N, N, N m: half the wave of the shipped scenarios
    same = np.array_equal(_tau(info, params, traj), _tau(info, params, traj, d_hat=d_hat))
    assert same == (not info.uses_observer)


@pytest.mark.parametrize("name", ALL)
def test_uses_current_estimate_matches_the_block(
    name: str, params: FishParams, traj: Trajectory
) -> None:
    info = REGISTRY[name]
    changed = _tau(info, params, traj, u_r=0.06, r_r=-0.03)
    same = np.array_equal(_tau(info, params, traj), changed)
    assert same == (not info.uses_current_estimate)


@pytest.mark.parametrize("name", ALL)
def test_closed_loop_wires_the_flags(name: str, sine: Scenario) -> None:
    info = REGISTRY[name]
    s = build_system(sine, name)
    assert bool(s.observer.active(20.0)) == info.uses_observer
    # one current estimate for every closed-loop law; an open-loop programme follows no path
    assert s.guidance.guidance.gains.adapt_current is (not info.open_loop)
    assert isinstance(s.control, type(info.factory(s.params, {}, s.rate, s.trajectory)))


# --- gains of a scenario ------------------------------------------------------------------------
def test_controller_gains_split_for_the_paper_law() -> None:
    g, c = controller_gains("dob_asmc", {"k_x": 1.0, "h_u": 0.7, "sideslip_feedforward": False})
    assert g == GuidanceGains(k_x=1.0, sideslip_feedforward=False)
    assert c == dataclasses.replace(REGISTRY["dob_asmc"].default_gains, h_u=0.7)
    with pytest.raises(FishConfigError, match="must be a number"):
        controller_gains("asmc", {"k_x": True})
    with pytest.raises(FishConfigError, match="must be a finite number >= 0"):
        controller_gains("asmc", {"h_r": -1.0})


def test_open_loop_guidance_publishes_without_acquiring_or_watching(sine: Scenario) -> None:
    """The excitation programme follows no path: its guidance starts the clock and never fires."""
    g, c = controller_gains("excitation", {"time_scale": 0.75})
    assert g.adapt_current is False and g.acquire is False
    assert g.watch_bound >= 1e3  # m: no path, no divergence bound (the safety limits remain)
    assert c.time_scale == 0.75
    # a scenario's shared guidance gains (acquisition, current estimate) do not apply to it
    g2, c2 = controller_gains("excitation", {"acq_window": 6.3, "current_cutoff": 0.2})
    assert g2 == g and c2 == REGISTRY["excitation"].default_gains
    with pytest.raises(FishConfigError, match="unknown gain"):
        controller_gains("excitation", {"k_x": 1.0})
    s = build_system(sine, "excitation")  # the scenario's acquire start is overridden too
    assert s.guidance.gains.acquire is False
    with pytest.raises(FishConfigError, match=r"time_scale=0.1 must be within \[0.6, 4.0\]"):
        controller_gains("excitation", {"time_scale": 0.1})


def test_baseline_gains_are_their_own_but_the_shared_ones() -> None:
    g, c = controller_gains("smc", {"k_x": 0.01})  # the SMC's k_x, not the guidance's
    assert g == GuidanceGains()
    assert c == dataclasses.replace(REGISTRY["smc"].default_gains, k_x=0.01)
    # the shared guidance gains (current estimate, acquisition) reach a baseline's guidance
    g, c = controller_gains("dob_pid", {"gamma": 0.5, "acq_timeout": 30.0, "kp_x": 0.3})
    assert g == GuidanceGains(gamma=0.5, acq_timeout=30.0)
    assert c == dataclasses.replace(REGISTRY["dob_pid"].default_gains, kp_x=0.3)
    own = {f.name for cls in (PidGains, SmcGains, MpcGains) for f in dataclasses.fields(cls)}
    assert not own & SHARED_GUIDANCE_GAINS  # no name means two things


@pytest.mark.parametrize("gone", ["use_sideslip", "lag_sideslip", "tau_beta", "sigma_y"])
def test_removed_experiments_are_unknown_gains(gone: str) -> None:
    """The guidance experiments removed in issue 8 (docs/design.md) are refused by name."""
    with pytest.raises(FishConfigError, match=rf"unknown gain\(s\) \['{gone}'\]"):
        controller_gains("dob_asmc", {gone: 0.0})


# --- the other readers accept exactly the registry's names -----------------------------------
def test_scenario_loader_accepts_exactly_the_registry(sine: Scenario) -> None:
    for name in ALL:
        assert sine.with_overrides(controller=name).controller == name
    d = sine.to_dict()
    d["controller"]["type"] = "lqr"
    with pytest.raises(FishConfigError, match="controller.type"):
        scenario_from_dict(d)


def test_comparison_accepts_exactly_the_registry() -> None:
    comparison.check_controllers(NAMES)
    with pytest.raises(FishConfigError, match=r"unknown controller\(s\) \['lqr'\]"):
        comparison.check_controllers(["dob_asmc", "lqr"])
    assert set(comparison.DEFAULT_CONTROLLERS) == set(NAMES)
    assert set(comparison.LABELS) == set(NAMES)
    assert set(comparison.OBSERVER_KINDS) == {n for n in NAMES if REGISTRY[n].uses_observer}
