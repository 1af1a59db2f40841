"""The run's standard ROS 2 parameters file, and each node's block built from its section.

``fish-run`` resolves a scenario once and writes one parameters file for the run::

    /**:                      # every node
      ros__parameters: {fish_params_file, control_rate, duration, lockstep, expect_recorder,
                        controller, safety: {max_stamp_jump, speed_factor, yaw_rate_beats,
                        max_position, position_noise}}
    /fish/plant:       {ros__parameters: {initial_pose, initial_twist, safety: {cmd_timeout}}}
    /fish/disturbance: {ros__parameters: {seed, disturbances}}
    /fish/observer:    {ros__parameters: {observer_gain, switch_times, switch_on,
                        observer_kind, observer_frequencies, observer_bandwidth,
                        observer_estimate_frequency, observer_fin_map,
                        observer_fin_phase, observer_tail_sync}}
    /fish/guidance:    {ros__parameters: {trajectory, gains: {...}}}
    /fish/controller:  {ros__parameters: {trajectory, gains: {...}, safety: {state_timeout}}}

Every node is started with ``--ros-args --params-file FILE`` and builds only its own block from
its own section (:func:`build_plant` ... :func:`build_controller`) and the shared
``FishParams`` file; the core engine builds all of them from the same sections
(:func:`system_blocks`), so a lockstep graph run equals a core run by construction. The
controller side of the real fish starts from the same file, without a scenario file. The bag
of every run keeps the file (``ros_params.yaml``).

Values are typed as ROS parameters (double, integer, bool, string, double[] and bool[]); the
structured ones (trajectory, disturbance components) are JSON strings that the blocks' own
schemas validate. Gains are nested (``gains.k_x``), one typed parameter per field of the law's
gains dataclass. No rclpy here.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fish_controller.blocks import GuidanceBlock
from fish_controller.gain_rule import rescaled_gains
from fish_controller.guidance import GuidanceGains
from fish_controller.registry import controller_gains, controller_info
from fish_controller.trajectories import Trajectory, check_feasible, make_trajectory
from fish_msgs_py.errors import FishConfigError
from fish_msgs_py.graph import NAMESPACE
from fish_observer.block import ObserverBlock, observer_config
from fish_observer.options import config_from_options  # issue 10
from fish_plant.blocks import InjectorBlock, PlantBlock
from fish_plant.disturbances import DisturbanceInjector
from fish_plant.envelope import fish_envelope
from fish_plant.params import FishParams, load_fish_params
from fish_system.safety import safety_parameters
from fish_system.scenario import Scenario

#: Section of the parameters every node reads.
ALL_NODES = "/**"
#: Name of the parameters file inside a bag directory.
BAG_PARAMS_FILE = "ros_params.yaml"


def section(node: str) -> str:
    """The parameters-file section of node ``node`` (its fully qualified name)."""
    return f"/{NAMESPACE}/{node}"


# --- from a scenario -------------------------------------------------------------------------
def initial_pose(scenario: Scenario, trajectory: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """(eta0, nu0): the reference's start pose plus the scenario's offset.

    The start heading is the reference's direction at t = 0 (Eq 17: psi_d = atan2(y_d', x_d')).
    """
    ref0 = trajectory.sample(0.0)
    psi_d0 = math.atan2(ref0.dp[1], ref0.dp[0])
    eta0, nu0 = scenario.initial_conditions([ref0.p[0], ref0.p[1], psi_d0])
    return np.asarray(eta0, float), np.asarray(nu0, float)


def observer_switches(scenario: Scenario, uses_observer: bool) -> tuple[list[float], list[bool]]:
    """Switch times [s] and on/off states of the observer, as two parallel lists.

    They come in the order ``Scenario.observer_active`` applies them (by time, then file order);
    a law without observer gets one "off" at 0.
    """
    if not uses_observer:
        return [0.0], [False]
    switches = [(scenario.observer_enabled_from, 0, True)]
    for i, ev in enumerate(scenario.events):
        if ev["action"] in ("observer_on", "observer_off"):
            switches.append((float(ev["t"]), i + 1, ev["action"] == "observer_on"))
    switches.sort()
    return [float(t) for t, _, _ in switches], [on for _, _, on in switches]


def trajectory_spec(scenario: Scenario) -> dict[str, Any]:
    """The scenario's trajectory spec with a CSV path made absolute."""
    spec = dict(scenario.trajectory)
    if isinstance(spec.get("path"), str):
        spec["path"] = str(scenario.resolve(spec["path"]))
    return spec


def _typed(cls: Any, values: Mapping[str, Any]) -> dict[str, Any]:
    """Field values of dataclass ``cls`` typed as its defaults (a float field stays a double)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(cls):
        v = values[f.name]
        kind = type(f.default)
        out[f.name] = kind(v) if kind in (bool, int, float, str) else v
    return out


def run_parameters(
    scenario: Scenario,
    *,
    lockstep: bool = True,
    expect_recorder: bool = True,
    controller: str | None = None,
) -> dict[str, dict[str, Any]]:
    """Every section of the run's parameters file (``section -> parameter -> value``).

    ``controller`` replaces the scenario's law (its gains mapping is kept).

    Raises:
        FishConfigError: the scenario's controller or gains are invalid (names the value).
    """
    kind = controller or scenario.controller
    info = controller_info(kind)
    # --- issue 11 hook: gains of another fish by the gain rule (the scenario's own win) ---
    rule = (
        rescaled_gains(load_fish_params(scenario.params_path()), load_fish_params(None))
        if info.uses_current_estimate and scenario.params_path() is not None
        else {}
    )
    plant_path = scenario.plant_params_path()
    plant_section: dict[str, Any] = (
        {} if plant_path is None else {"fish_params_file": str(plant_path)}
    )  # the /fish/plant section overrides the /** file: the simulated fish's own parameters
    # --- end of issue 11 hook ---
    g_gains, c_gains = controller_gains(kind, {**rule, **dict(scenario.gains or {})})
    # issue 9: the scenario's start mode is the guidance's ``acquire`` switch
    # (an open-loop law, issue 11, follows no path: its guidance never acquires)
    g_gains = dataclasses.replace(
        g_gains, acquire=scenario.start == "acquire" and not info.open_loop
    )
    params_path = scenario.params_path()
    traj_spec = trajectory_spec(scenario)
    eta0, nu0 = initial_pose(scenario, make_trajectory(dict(traj_spec)))
    times, on = observer_switches(scenario, info.uses_observer)
    traj_json = json.dumps(traj_spec, sort_keys=True)
    return {
        ALL_NODES: {
            "fish_params_file": "" if params_path is None else str(params_path),
            "control_rate": float(scenario.control_rate),
            "duration": float(scenario.duration),
            "lockstep": bool(lockstep),
            "expect_recorder": bool(expect_recorder),
            "controller": kind,
            "safety": safety_parameters("*"),  # rule V/T bounds (fish_system.safety)
        },
        section("plant"): {
            **plant_section,  # issue 11 hook
            "initial_pose": [float(x) for x in eta0],
            "initial_twist": [float(x) for x in nu0],
            "safety": safety_parameters("plant"),  # cmd_timeout (rule P)
        },
        section("disturbance"): {
            "seed": int(scenario.seed),
            "disturbances": json.dumps(scenario.disturbance_specs(), sort_keys=True),
        },
        section("observer"): {
            "observer_gain": float(scenario.observer_gain),
            "switch_times": times,
            "switch_on": on,
            **observer_parameters(scenario),  # issue 10 hook: kind, frequencies, ...
        },
        section("guidance"): {
            "trajectory": traj_json,
            "gains": _typed(GuidanceGains, dataclasses.asdict(g_gains)),
        },
        section("controller"): {
            "trajectory": traj_json,
            "gains": _typed(type(c_gains), dataclasses.asdict(c_gains)),
            "safety": safety_parameters("controller"),  # state_timeout (rule C)
        },
    }


# --- the file ----------------------------------------------------------------------------------
def write_params_file(path: Path, sections: Mapping[str, Mapping[str, Any]]) -> Path:
    """Write ``sections`` as a standard ROS 2 parameters file; returns ``path``."""
    doc = {name: {"ros__parameters": dict(values)} for name, values in sections.items()}
    text = "# fish-run: the run's parameters (ros2 run ... --ros-args --params-file THIS)\n"
    path.write_text(text + yaml.safe_dump(doc, sort_keys=False, width=1000))
    return path


def _flatten(values: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in values.items():
        if isinstance(v, Mapping):
            out.update(_flatten(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def read_params_file(path: Path) -> dict[str, dict[str, Any]]:
    """Read a ROS 2 parameters file as ``section -> flat parameter name -> value``.

    Nested names are joined with dots, as rcl does.

    Raises:
        FishConfigError: the file is not a parameters file (names the file and the problem).
    """
    try:
        doc = yaml.safe_load(Path(path).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise FishConfigError(f"parameters file {path}: cannot read it: {exc}") from None
    if not isinstance(doc, Mapping):
        raise FishConfigError(f"parameters file {path}: must map node names to sections")
    out: dict[str, dict[str, Any]] = {}
    for name, body in doc.items():
        if not isinstance(body, Mapping) or not isinstance(body.get("ros__parameters"), Mapping):
            raise FishConfigError(
                f"parameters file {path}: section {name!r} has no 'ros__parameters' mapping"
            )
        out[str(name)] = _flatten(body["ros__parameters"])
    return out


def node_values(sections: Mapping[str, Mapping[str, Any]], node: str) -> dict[str, Any]:
    """The parameters node ``node`` gets: the ``/**`` section overlaid by its own (flat)."""
    return {
        **_flatten(sections.get(ALL_NODES, {})),
        **_flatten(sections.get(section(node), {})),
    }


# --- blocks from a node's parameters ------------------------------------------------------------
def fish_params_of(values: Mapping[str, Any]) -> FishParams:
    """The shared ``FishParams`` (``fish_params_file``; '' = the packaged parameters)."""
    path = str(values.get("fish_params_file", ""))
    return load_fish_params(path or None)


def gains_of(values: Mapping[str, Any]) -> dict[str, Any]:
    """The ``gains.*`` parameters as a mapping of gain name -> value."""
    return {k[len("gains.") :]: v for k, v in values.items() if k.startswith("gains.")}


def _json(values: Mapping[str, Any], name: str) -> Any:
    try:
        return json.loads(str(values[name]))
    except KeyError:
        raise FishConfigError(f"parameter {name} is missing") from None
    except json.JSONDecodeError as exc:
        raise FishConfigError(f"parameter {name} = {values[name]!r} is not JSON: {exc}") from None


def trajectory_of(values: Mapping[str, Any]) -> Trajectory:
    """The reference of the ``trajectory`` parameter (a JSON trajectory spec)."""
    spec = _json(values, "trajectory")
    if not isinstance(spec, dict):
        raise FishConfigError(f"parameter trajectory = {spec!r} must be a JSON object")
    return make_trajectory(spec)


def check_trajectory(trajectory: Trajectory, duration: float, params: FishParams) -> None:
    """Refuse a reference the fish cannot fly, before the run (Eq 15 and the speed limit).

    Raises:
        FishConfigError: the reference ends before ``duration`` [s].
        InfeasibleTrajectoryError: it is too curved or too fast (names the time and limit).
    """
    if trajectory.t_end < duration:
        raise FishConfigError(
            f"trajectory ends at t={trajectory.t_end} s, before the run's duration {duration} s"
        )
    env = fish_envelope(params)
    check_feasible(trajectory, duration, env.max_curvature, env.max_reference_speed)


def build_plant(values: Mapping[str, Any], params: FishParams) -> PlantBlock:
    """The exact plant at ``initial_pose`` / ``initial_twist``."""
    eta0 = np.asarray(values["initial_pose"], dtype=float).reshape(3)
    nu0 = np.asarray(values["initial_twist"], dtype=float).reshape(3)
    return PlantBlock(params, eta0, nu0)


def build_injector(values: Mapping[str, Any]) -> InjectorBlock:
    """The disturbance injector of the ``disturbances`` components, seeded by ``seed``."""
    specs = _json(values, "disturbances")
    if not isinstance(specs, list):
        raise FishConfigError(f"parameter disturbances = {specs!r} must be a JSON list")
    return InjectorBlock(DisturbanceInjector.from_specs(specs, seed=int(values["seed"])))


@dataclass(frozen=True)
class ObserverSchedule:
    """t -> observer on? from switch times (applied in order) and their on/off values."""

    times: tuple[float, ...]
    on: tuple[bool, ...]

    def __call__(self, t: float) -> bool:
        """Whether the observer output is used at time t [s]."""
        state = False
        for when, on in zip(self.times, self.on, strict=True):
            if when <= t:
                state = on
        return state


def build_observer(values: Mapping[str, Any], params: FishParams) -> ObserverBlock:
    """The NDO block with gain ``observer_gain`` and the on/off schedule."""
    times = tuple(float(t) for t in values["switch_times"])
    on = tuple(bool(x) for x in values["switch_on"])
    if len(times) != len(on):
        raise FishConfigError(
            f"parameters switch_times ({len(times)} values) and switch_on ({len(on)} values) "
            f"must have the same length"
        )
    rate = float(values["control_rate"])
    gain = float(values["observer_gain"])
    # issue 10 hook: the observer kind and its options (defaults: the paper's NDO)
    config = observer_config(
        str(values.get("observer_kind", "paper")),
        gain,
        [float(w) for w in values.get("observer_frequencies", (1.0,))],
        float(values.get("observer_bandwidth", 0.8)),
        bool(values.get("observer_estimate_frequency", False)),
        bool(values.get("observer_fin_map", True)),
        bool(values.get("observer_fin_phase", False)),
        bool(values.get("observer_tail_sync", True)),
    )
    return ObserverBlock(params, gain, rate, ObserverSchedule(times, on), config)


# --- issue 10 hook: the observer section's options -----------------------------------------
def observer_parameters(scenario: Scenario) -> dict[str, Any]:
    """The observer node's parameters for the scenario's ``observer`` options (issue 10)."""
    cfg = config_from_options(scenario.observer_gain, scenario.observer_options)
    return {
        "observer_kind": cfg.kind,
        "observer_frequencies": [float(w) for w in cfg.frequencies],
        "observer_bandwidth": float(cfg.bandwidth),
        "observer_estimate_frequency": bool(cfg.estimate_frequency),
        "observer_fin_map": bool(cfg.fin_map),
        "observer_fin_phase": bool(cfg.fin_phase),
        "observer_tail_sync": bool(cfg.tail_sync),
    }


# --- end of issue 10 hook ---------------------------------------------------------------


def build_guidance(
    values: Mapping[str, Any], params: FishParams, trajectory: Trajectory | None = None
) -> GuidanceBlock:
    """The guidance block with its ``gains.*`` (GuidanceGains) on ``trajectory``."""
    traj = trajectory if trajectory is not None else trajectory_of(values)
    gains = GuidanceGains(**gains_of(values))
    return GuidanceBlock(params, gains, traj, float(values["control_rate"]))


def build_controller(
    values: Mapping[str, Any], params: FishParams, trajectory: Trajectory | None = None
) -> Any:
    """The control law ``controller`` (registry) with its ``gains.*``."""
    info = controller_info(str(values["controller"]))
    traj = trajectory if trajectory is not None else trajectory_of(values)
    return info.factory(params, gains_of(values), float(values["control_rate"]), traj)


__all__ = [
    "ALL_NODES",
    "BAG_PARAMS_FILE",
    "ObserverSchedule",
    "build_controller",
    "build_guidance",
    "build_injector",
    "build_observer",
    "build_plant",
    "check_trajectory",
    "fish_params_of",
    "gains_of",
    "initial_pose",
    "node_values",
    "observer_switches",
    "read_params_file",
    "run_parameters",
    "section",
    "trajectory_of",
    "write_params_file",
]
