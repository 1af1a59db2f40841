"""The one table of controllers: name -> how its block is built and what it reads.

Every place that needs the controller names (the scenario schema, the closed loop and the
node graph, the comparison, the tuning sweep, the tests) reads :data:`REGISTRY`; a new
controller is added by one row here. Order: the paper's law, its ablation, the baselines.

The flags say which inputs of :class:`~fish_controller.blocks.ControlInputs` the block reads:

- ``needs_pose``: the pose eta (the baselines act on position errors; their reference point
  comes from the trajectory itself, the point the reference pose of Eq 17 carries); the
  controller node joins /fish/state/pose and /fish/reference/pose only for these;
- ``uses_observer``: d_hat of the NDO (Eq 9); the observer runs only for these. A baseline
  with the observer (``dob_pid``, ``dob_smc``, ``dob_mpc``) also reads the guidance's current
  estimate v_f_hat (``ControlInputs.v_f_hat``, /fish/observer/current): every controller with
  an observer uses the same observer output and the same current estimate (issue 10);
- ``uses_current_estimate``: the velocity correction u_r, r_r (Eq 22), computed by the
  guidance with its current estimate (Eq 35 or the kinematic law). Only for these the
  guidance takes all its gains (``GuidanceGains``) from the scenario's gains; for the others
  it takes only the shared ones (:data:`SHARED_GUIDANCE_GAINS`: the current estimate, the
  acquisition and the divergence watch) and its defaults for the rest.
- ``open_loop`` (issue 11): a programme of commands in time, not a feedback law (the
  identification excitation, ``fish_controller.excitation``). It reads nothing; the guidance
  publishes a reference it does not follow, so the guidance starts its clock at once and its
  divergence watch is off (there is no path to diverge from), and the model watch does not run
  (the programme holds the fin at its limits on purpose). Open-loop laws are in
  :data:`REGISTRY` but not in :data:`CONTROLLERS`, the closed-loop laws that the comparison,
  the campaigns and the tuning cover.

The guidance runs the current estimate for every controller (issue 10): the acquisition's
trim test needs it (in a cross current the heading that holds the path is crabbed into the
current, so a course error taken against the path's own direction can never close), and the
observer-using baselines read it. A law without an observer (``pid``, ``smc``) ignores it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from fish_controller.asmc import InverseSlidingModeGains
from fish_controller.baselines import (
    DOB_PID_GAINS,
    DOB_SMC_GAINS,
    PidBlock,
    PidGains,
    SmcBlock,
    SmcGains,
)
from fish_controller.blocks import ControllerBlock, InverseSlidingModeBlock
from fish_controller.excitation import ExcitationBlock, ExcitationGains
from fish_controller.guidance import GuidanceGains
from fish_controller.mpc import DEFAULT_MPC_GAINS, MpcBlock
from fish_controller.trajectories import Trajectory
from fish_msgs_py.errors import FishConfigError
from fish_plant.params import FishParams

#: build(params, validated gains, rate [Hz], trajectory, use_observer) -> block
BlockBuilder = Callable[[FishParams, Any, float, Trajectory, bool], ControllerBlock]


@dataclass(frozen=True)
class ControllerInfo:
    """One controller: its block, its gains and the inputs it reads (module docstring).

    Attributes:
        name: the controller's name (the key of :data:`REGISTRY`).
        description: one line, the paper's name of the law.
        gains_class: the frozen dataclass of its own gains (not the guidance's).
        default_gains: its default gains (tuned on the ``tuning`` scenario).
        build: builds the block from validated gains (use :meth:`factory`).
        needs_pose: reads the pose eta (refuses a step without it).
        uses_observer: reads (compensates) d_hat.
        uses_current_estimate: reads u_r, r_r of the adaptive guidance.
        open_loop: a programme of commands in time, not a feedback law (module docstring).
    """

    name: str
    description: str
    gains_class: type[Any]
    default_gains: Any
    build: BlockBuilder
    needs_pose: bool
    uses_observer: bool
    uses_current_estimate: bool
    open_loop: bool = False

    def gains(self, values: Mapping[str, Any]) -> Any:
        """The default gains with ``values`` replacing some (validated by the dataclass).

        Raises:
            FishConfigError: a name is not a field of ``gains_class`` (names it and the known
                ones), or a value is out of range.
        """
        known = [f.name for f in dataclasses.fields(self.gains_class)]
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise FishConfigError(
                f"controller.gains: unknown gain(s) {unknown} for controller '{self.name}'; "
                f"known: {sorted(known)}"
            )
        return dataclasses.replace(self.default_gains, **dict(values))

    def factory(
        self,
        params: FishParams,
        gains: Mapping[str, Any],
        rate: float,
        trajectory: Trajectory,
    ) -> ControllerBlock:
        """The block of this controller at ``rate`` [Hz] on ``trajectory``.

        ``gains`` holds only this law's own gains (names of ``gains_class``); see
        :func:`controller_gains` for a scenario's mixed mapping.
        """
        return self.build(params, self.gains(gains), rate, trajectory, self.uses_observer)


def _inverse_sliding_mode(
    params: FishParams, gains: Any, rate: float, trajectory: Trajectory, use_observer: bool
) -> ControllerBlock:
    del trajectory  # the velocity correction (guidance) carries the reference
    return InverseSlidingModeBlock(params, gains, rate, use_observer)


def _pid(
    params: FishParams, gains: Any, rate: float, trajectory: Trajectory, use_observer: bool
) -> ControllerBlock:
    return PidBlock(params, gains, rate, trajectory, use_observer)


def _smc(
    params: FishParams, gains: Any, rate: float, trajectory: Trajectory, use_observer: bool
) -> ControllerBlock:
    return SmcBlock(params, gains, rate, trajectory, use_observer)


def _mpc(
    params: FishParams, gains: Any, rate: float, trajectory: Trajectory, use_observer: bool
) -> ControllerBlock:
    return MpcBlock(params, gains, rate, trajectory, use_observer)


def _excitation(
    params: FishParams, gains: Any, rate: float, trajectory: Trajectory, use_observer: bool
) -> ControllerBlock:
    del trajectory, use_observer  # open loop: the programme is a function of time only
    return ExcitationBlock(params, gains, rate)


def _paper(name: str, description: str, observer: bool) -> ControllerInfo:
    return ControllerInfo(
        name=name,
        description=description,
        gains_class=InverseSlidingModeGains,
        default_gains=InverseSlidingModeGains(),
        build=_inverse_sliding_mode,
        needs_pose=False,
        uses_observer=observer,
        uses_current_estimate=True,
    )


def _baseline(
    name: str, description: str, gains: Any, build: BlockBuilder, observer: bool
) -> ControllerInfo:
    return ControllerInfo(
        name=name,
        description=description,
        gains_class=type(gains),
        default_gains=gains,
        build=build,
        needs_pose=True,
        uses_observer=observer,
        uses_current_estimate=False,
    )


_ROWS = (
    _paper(
        "dob_asmc",
        "the paper's DOB-ASMC: adaptive inverse sliding mode with the NDO (Section 3)",
        observer=True,
    ),
    _paper("asmc", "the same without the NDO (the ablation of Fig. 4)", observer=False),
    _baseline("pid", "PID on the along-track and LOS heading errors", PidGains(), _pid, False),
    _baseline(
        "smc",
        "conventional sliding mode on the same errors (Fig. 5)",
        SmcGains(),
        _smc,
        False,
    ),
    _baseline("dob_pid", "PID with the NDO estimate subtracted", DOB_PID_GAINS, _pid, True),
    _baseline(
        "dob_smc",
        "conventional sliding mode with the NDO estimate subtracted (Fig. 5)",
        DOB_SMC_GAINS,
        _smc,
        True,
    ),
    _baseline(
        "dob_mpc",
        "LTV MPC along the reference, NDO estimate in the prediction (OSQP)",
        DEFAULT_MPC_GAINS,
        _mpc,
        True,
    ),
    ControllerInfo(  # issue 11: the identification programme, flown through the graph
        name="excitation",
        description="open-loop excitation programme of fish-identify (fin commands in time)",
        gains_class=ExcitationGains,
        default_gains=ExcitationGains(),
        build=_excitation,
        needs_pose=False,
        uses_observer=False,
        uses_current_estimate=False,
        open_loop=True,
    ),
)

#: name -> ControllerInfo, the one table of controllers (read-only).
REGISTRY: Mapping[str, ControllerInfo] = MappingProxyType({row.name: row for row in _ROWS})
#: The closed-loop controller names, in the table's order (the comparison's and campaigns').
CONTROLLERS: tuple[str, ...] = tuple(n for n, info in REGISTRY.items() if not info.open_loop)
#: The baselines of the comparison (the controllers without the paper's adaptive guidance),
#: the ones the tuning sweep (fish_system.tuning) tunes.
BASELINES: tuple[str, ...] = tuple(n for n in CONTROLLERS if not REGISTRY[n].uses_current_estimate)
#: m, the guidance's divergence bound for an open-loop law: no path is followed, so no
#: error bound applies (the safety watchdogs of docs/safety.md still do).
OPEN_LOOP_WATCH_BOUND = 1.0e6


def controller_info(name: str) -> ControllerInfo:
    """The registry entry of ``name``.

    Raises:
        FishConfigError: ``name`` is not in the registry (the message lists the known ones).
    """
    info = REGISTRY.get(name)
    if info is None:
        raise FishConfigError(f"controller '{name}' unknown; known: {list(CONTROLLERS)}")
    return info


def default_gains(name: str) -> Any:
    """The default gains of controller ``name`` (FishConfigError if unknown)."""
    return controller_info(name).default_gains


def _fields_of_type(cls: type[Any], kind: type) -> set[str]:
    """Names of the fields of dataclass ``cls`` annotated as ``kind`` (bool, str)."""
    return {f.name for f in dataclasses.fields(cls) if f.type in (kind.__name__, kind)}


#: GuidanceGains every controller's guidance takes from the scenario (issue 10): the current
#: estimate, the acquisition's trim test and the divergence watch, which are the same for
#: every controller of a comparison. None collides with a baseline's own gain name.
SHARED_GUIDANCE_GAINS: frozenset[str] = frozenset(
    {"gamma", "current_law", "v_f_max", "adapt_current", "current_cutoff", "pose_filter"}
    | {f.name for f in dataclasses.fields(GuidanceGains) if f.name.startswith(("acq_", "watch_"))}
)


def controller_gains(name: str, gains: Mapping[str, Any]) -> tuple[GuidanceGains, Any]:
    """Split a scenario's flat gains mapping into the guidance's and the controller's gains.

    For a controller with ``uses_current_estimate`` (the paper's law) the mapping holds both
    the ``GuidanceGains`` and the law's own gains; every value must be a finite number >= 0
    except the switches (bool fields) and ``current_law``. For the others (the baselines)
    the names of :data:`SHARED_GUIDANCE_GAINS` go to the guidance (defaults for the rest of
    ``GuidanceGains``) and every other gain is the law's own, validated by its dataclass.

    Raises:
        FishConfigError: an unknown controller or gain name, or a bad value (names it).
    """
    info = controller_info(name)
    own = {k: v for k, v in gains.items() if k not in SHARED_GUIDANCE_GAINS}
    if info.open_loop:  # issue 11: the reference is published, not followed
        g = GuidanceGains(adapt_current=False, acquire=False, watch_bound=OPEN_LOOP_WATCH_BOUND)
        # the scenario's shared guidance gains (its acquisition, current estimate and watch:
        # sine.yaml's acq_window, offshore.yaml's acq_tol_position) do not apply: none runs
        return g, info.gains(own)
    if not info.uses_current_estimate:
        shared = {k: v for k, v in gains.items() if k in SHARED_GUIDANCE_GAINS}
        return GuidanceGains(**shared), info.gains(own)
    g_names = {f.name for f in dataclasses.fields(GuidanceGains)}
    c_names = {f.name for f in dataclasses.fields(info.gains_class)}
    unknown = sorted(set(gains) - g_names - c_names)
    if unknown:
        raise FishConfigError(
            f"controller.gains: unknown gain(s) {unknown} for controller '{name}'; "
            f"known: {sorted(g_names | c_names)}"
        )
    switches = _fields_of_type(GuidanceGains, bool) | _fields_of_type(info.gains_class, bool)
    words = _fields_of_type(GuidanceGains, str) | _fields_of_type(info.gains_class, str)
    for key, value in gains.items():
        if key in words:
            continue
        if isinstance(value, bool) and key not in switches:
            raise FishConfigError(f"controller.gains.{key}={value!r} must be a number")
        if not isinstance(value, bool) and not (
            isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0
        ):
            raise FishConfigError(f"controller.gains.{key}={value!r} must be a finite number >= 0")
    g = GuidanceGains(**{k: v for k, v in gains.items() if k in g_names})
    c = info.gains({k: v for k, v in gains.items() if k in c_names})
    return g, c
