"""What every node of the graph builds its block from: one scenario, resolved the same way.

The node parameters ``scenario``, ``controller``, ``trajectory``, ``duration``, ``seed``,
``control_rate`` (and the observer's ``observer_gain``) map onto :class:`GraphParams`;
:meth:`GraphParams.resolve` applies them to the scenario file exactly as ``fish-run`` applies
its options, and :func:`build_node_system` builds the blocks with
``fish_system.closed_loop.build_system``, so every node holds the same ``FishParams``, the
same trajectory and the same block construction as ``--engine core``. No ROS imports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from fish_controller.blocks import CONTROLLER_FACTORIES
from fish_system.closed_loop import System, build_system
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict


@dataclass(frozen=True)
class GraphParams:
    """The scenario-level node parameters. Neutral values keep the scenario's own value.

    Attributes:
        scenario: shipped scenario name or path of a scenario YAML file.
        controller: control law ("" = the scenario's).
        trajectory: CSV reference replacing the scenario's ("" = keep).
        duration: run length [s] (0.0 = the scenario's).
        seed: random seed (-1 = the scenario's).
        control_rate: control rate [Hz] (0.0 = the scenario's).
        observer_gain: NDO gain K [1/s] (0.0 = the scenario's).
    """

    scenario: str = "sine"
    controller: str = ""
    trajectory: str = ""
    duration: float = 0.0
    seed: int = -1
    control_rate: float = 0.0
    observer_gain: float = 0.0

    def resolve(self) -> Scenario:
        """The scenario with these overrides (re-validated; FishConfigError names bad values)."""
        base = load_scenario(self.scenario)
        s = base.with_overrides(
            duration=self.duration if self.duration > 0.0 else None,
            seed=self.seed if self.seed >= 0 else None,
            controller=self.controller or None,
            trajectory_csv=self.trajectory or None,
        )
        if self.control_rate > 0.0 or self.observer_gain > 0.0:
            d: dict[str, Any] = s.to_dict()
            if self.control_rate > 0.0:
                d["control_rate"] = self.control_rate
            if self.observer_gain > 0.0:
                d["observer"]["K"] = self.observer_gain
            s = scenario_from_dict(d, s.path)
        return s

    @classmethod
    def of(cls, scenario: Scenario, source: str, trajectory: str = "") -> GraphParams:
        """Parameters that make every node resolve to ``scenario``.

        ``source`` is the scenario file it was loaded from, ``trajectory`` the CSV that replaced
        its reference (if any); the other values are taken from ``scenario`` itself.
        """
        return cls(
            scenario=source,
            controller=scenario.controller,
            trajectory=trajectory,
            duration=float(scenario.duration),
            seed=int(scenario.seed),
            control_rate=float(scenario.control_rate),
        )


def controller_uses_pose(kind: str) -> bool:
    """Whether the controller block of ``kind`` reads eta and ref_pose in ``step``.

    The sliding-mode ``ControllerBlock`` ignores both (its docstring); every block built by a
    ``CONTROLLER_FACTORIES`` entry (the baselines) acts on position errors. The controller node
    joins /fish/state/pose and /fish/reference/pose only in that case, so the paper's graph
    carries no message it does not need.
    """
    return kind in CONTROLLER_FACTORIES


def build_node_system(scenario: Scenario) -> System:
    """All blocks of the scenario; a node keeps the one it wraps (``System.plant`` ...)."""
    return build_system(scenario)
