"""Scenario files: one YAML file describes one closed-loop run.

Shipped scenarios live in ``src/fish_system/scenarios/<name>.yaml``; ``load_scenario("sine")``
finds them by bare name, any other argument is a path. The schema (every key is validated, an
unknown key anywhere is an error that names it, its place and the allowed keys)::

    name: sine                  # str, required
    description: "..."          # str, optional
    duration: 30.0              # s, >= 2 control steps, <= 3600; default 30 (paper Section 4)
    control_rate: 100.0         # Hz, 10..1000; default 100
    seed: 1                     # int >= 0; default 0
    params_file: null           # FishParams YAML, relative to this file; null = packaged one
    plant_params_file: null     # the simulated plant's own FishParams (issue 11); null: the same
    trajectory: {type: sine, ...}   # required; passed as is to make_trajectory
    initial_state:
      offset: [0.005, 0.001, 0.005] # x, y [m] (|.| <= 100), psi [rad] (|.| <= 2 pi) added to
                                    # the reference pose at t = 0
      nu: [0.05, 0.01, 0.01]        # u, v [m/s] (|.| <= 10 L/s), r [rad/s] (|.| <= 2 pi f_max)
                                    # (paper Section 4 v0; bounds of fish_system.safety)
    controller:                 # required
      type: dob_asmc            # one of CONTROLLERS
      gains: {k_x: 1.35}        # str -> number >= 0 (or list of them); names checked by the law
    observer:
      K: 0.78                   # NDO gain [1/s], 0 < K <= 1000 (paper Section 4)
      enabled_from: 0.0         # s, observer output is zero before this (Fig. 4: 15 s)
    disturbances: []            # component dicts, see fish_plant.disturbances; current <= 3 m/s
    events: []                  # {t: s (< duration), action: ..., index: i, note: str}
    ratios: {}                  # documented ratios (numbers), kept as is
    start: acquire              # acquire (default: acquisition, then the reference clock) or
                                # paper (the clock runs from t = 0); fish_controller.acquisition

Physical upper limits (issue 12; each constant below says its reason): the observer gain,
the initial offset and twist, the injected current, at least two control steps, events
before the end. A key given twice in one mapping is refused (YAML would keep the last), and
so is a file that is not UTF-8 text.

Design decision (initial state): the paper gives ``eta0 = [0.005, 0.001, 0.005]`` next to a
reference that starts at ``[0, 0, pi/4]``; read literally the fish would start 0.8 rad off in
heading. The scenario's ``offset`` is therefore relative to the reference's start pose, which
keeps the paper's small initial error for every (time-scaled) trajectory.

Design decision (events): ``disturbance_on`` / ``disturbance_off`` events (all components, or
the one at ``index``) are folded into the components' ``onset`` / ``until`` by
``build_injector``, so the injector stays a pure function of t; a wave switched on at t_on
starts from zero phase there. At most one of each per component. ``observer_on`` /
``observer_off`` together with ``observer.enabled_from`` give ``observer_active(t)``.
"""

from __future__ import annotations

import copy
import dataclasses  # issue 10 hook (observer_options default)
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np
import yaml

from fish_controller.registry import REGISTRY, SHARED_GUIDANCE_GAINS
from fish_controller.trajectories import make_trajectory
from fish_msgs_py.errors import FishConfigError
from fish_observer.options import OBSERVER_OPTION_KEYS, check_observer_options  # issue 10
from fish_plant.disturbances import DisturbanceInjector
from fish_plant.params import FishParams, load_fish_params
from fish_system.safety import StateValidator

#: Directory of the shipped scenario files (looked up at call time, so tests may patch it).
SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"

#: Start modes (issue 9): acquisition onto the path's start (default), or the paper's literal
#: start (the reference clock runs from t = 0; fish_controller.acquisition).
START_MODES = ("acquire", "paper")

#: Event actions.
EVENT_ACTIONS = ("observer_on", "observer_off", "disturbance_on", "disturbance_off")

TOP_KEYS = (
    "name",
    "description",
    "duration",
    "control_rate",
    "seed",
    "params_file",
    "plant_params_file",  # issue 11: the simulated plant's own parameters (model error)
    "trajectory",
    "initial_state",
    "controller",
    "observer",
    "disturbances",
    "events",
    "ratios",
    "start",  # issue 9: "acquire" (default) or "paper"
)
REQUIRED_TOP_KEYS = ("name", "trajectory", "controller")
INITIAL_STATE_KEYS = ("offset", "nu")
CONTROLLER_KEYS = ("type", "gains")
OBSERVER_KEYS = ("K", "enabled_from", *OBSERVER_OPTION_KEYS)  # issue 10 hook: + the options
EVENT_KEYS = ("t", "action", "index", "note")

DEFAULT_DURATION = 30.0  # s, paper Section 4 ("the simulation time is set to 30 s")
MAX_DURATION = 3600.0  # s, one hour: bounds run time and the Gauss-Markov grid memory
DEFAULT_CONTROL_RATE = 100.0  # Hz, 30 control steps per tail beat at f_max = 3.3 Hz (Fig. 11)
CONTROL_RATE_LIMITS = (10.0, 1000.0)  # Hz, 3 steps per beat .. twice the 500 Hz plant step
DEFAULT_SEED = 0
DEFAULT_OFFSET = (0.005, 0.001, 0.005)  # m, m, rad: paper Section 4 eta0 (relative, see above)
DEFAULT_NU = (0.05, 0.01, 0.01)  # m/s, m/s, rad/s: paper Section 4 v0
DEFAULT_OBSERVER_GAIN = 0.78  # 1/s, paper Section 4 K
DEFAULT_OBSERVER_ENABLED_FROM = 0.0  # s, observer on from the start

# --- physical upper limits (issue 12: refused up front, exit 2; docs/safety.md) ---------------
#: NDO gain K [1/s]: the observer node's parameter range (1e-3 .. 1e3, fish_nodes.observer_node);
#: above it the discretised observer amplifies the measurement noise (K = 1e9 made the estimate
#: diverge to 2.5e5 N).
MAX_OBSERVER_GAIN = 1.0e3
#: Initial offset from the reference's start, |x|, |y| [m]: a start 100 m off the path is a
#: different mission (the guidance converges from a few body lengths).
MAX_INITIAL_OFFSET = 100.0
#: Initial heading offset |psi| [rad]: one full turn either way (more is the same heading).
MAX_INITIAL_HEADING = 2.0 * math.pi
#: Largest water current a scenario may inject [m/s]: the strongest ocean currents (the Gulf
#: Stream's core, about 2.5 m/s) with a margin; 20 times the fish's cruise speed.
MAX_CURRENT_SPEED = 3.0
#: Fewest control steps a run may have (metrics need a difference: 2 states).
MIN_STEPS = 2


class _Check:
    """Validation helpers whose messages name the file, the key path, the value and the limit."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, key: str, value: Any, rule: str) -> NoReturn:
        raise FishConfigError(f"{self.source}: {key}={value!r} {rule}")

    def mapping(self, key: str, value: Any) -> dict[str, Any]:
        if not isinstance(value, Mapping):
            self.fail(key, value, "must be a mapping")
        for k in value:
            if not isinstance(k, str):
                self.fail(f"{key}.{k}", k, "key must be a string")
        return dict(value)

    def keys(
        self, value: Any, key: str, allowed: tuple[str, ...], required: tuple[str, ...] = ()
    ) -> dict[str, Any]:
        """``value`` as a dict with only ``allowed`` keys and all ``required`` ones."""
        place = key or "the top level"
        if not isinstance(value, Mapping):
            self.fail(key or "scenario", value, "must be a mapping")
        for k in value:
            if k not in allowed:
                path = f"{key}.{k}" if key else str(k)
                raise FishConfigError(
                    f"{self.source}: unknown key {k!r} in {place} ({path}); "
                    f"allowed keys: {', '.join(allowed)}"
                )
        for k in required:
            if k not in value:
                path = f"{key}.{k}" if key else k
                raise FishConfigError(
                    f"{self.source}: required key {path} is missing in {place}; "
                    f"allowed keys: {', '.join(allowed)}"
                )
        return dict(value)

    def number(
        self,
        key: str,
        value: Any,
        *,
        gt: float | None = None,
        ge: float | None = None,
        le: float | None = None,
        unit: str = "",
    ) -> float:
        """A finite float within the limits (``gt`` exclusive, ``ge`` and ``le`` inclusive)."""
        limits = []
        if gt is not None:
            limits.append(f"> {gt:g}")
        if ge is not None:
            limits.append(f">= {ge:g}")
        if le is not None:
            limits.append(f"<= {le:g}")
        rule = f"must be {' and '.join(limits)}{' ' + unit if unit else ''}" if limits else ""
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            hint = " (YAML 1.1 reads 1e-3 as text: write 1.0e-3)" if isinstance(value, str) else ""
            self.fail(key, value, f"must be a finite number{hint}{'; ' + rule if rule else ''}")
        x = float(value)
        if not math.isfinite(x):
            self.fail(key, value, f"must be a finite number{'; ' + rule if rule else ''}")
        if (
            (gt is not None and x <= gt)
            or (ge is not None and x < ge)
            or (le is not None and x > le)
        ):
            self.fail(key, value, f"is outside its limits: {rule}")
        return x

    def vector(self, key: str, value: Any, n: int) -> tuple[float, ...]:
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, (list, tuple)):
            self.fail(key, value, f"must be a list of {n} numbers")
        if len(value) != n:
            self.fail(key, value, f"must have exactly {n} entries, has {len(value)}")
        return tuple(self.number(f"{key}[{i}]", v) for i, v in enumerate(value))

    def string(self, key: str, value: Any, non_empty: bool = True) -> str:
        if not isinstance(value, str) or (non_empty and not value.strip()):
            self.fail(
                key, value, "must be a non-empty string" if non_empty else "must be a string"
            )
        return value

    def integer(self, key: str, value: Any, ge: int = 0) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(key, value, f"must be an integer >= {ge}")
        if value < ge:
            self.fail(key, value, f"is outside its limits: must be an integer >= {ge}")
        return int(value)


@dataclass(frozen=True)
class Scenario:
    """One validated scenario. Build with ``load_scenario`` or ``scenario_from_dict``."""

    name: str
    duration: float  # s
    control_rate: float  # Hz
    seed: int
    trajectory: dict[str, Any]  # spec for fish_controller.trajectories.make_trajectory
    controller: str  # one of CONTROLLERS
    gains: dict[str, Any]  # gain name -> number (or list of numbers), checked by the law
    observer_gain: float  # NDO gain K [1/s]
    observer_enabled_from: float  # s
    initial_offset: tuple[float, float, float]  # x [m], y [m], psi [rad] relative to eta_d(0)
    initial_nu: tuple[float, float, float]  # u [m/s], v [m/s], r [rad/s]
    disturbances: list[dict[str, Any]]  # component specs, see fish_plant.disturbances
    events: list[dict[str, Any]]  # normalised {t, action[, index][, note]}
    ratios: dict[str, float]
    description: str = ""
    params_file: str | None = None  # as written; relative to the scenario file
    path: Path | None = None  # source file, None for a scenario built from a dict
    plant_params_file: str | None = None  # issue 11: the plant's own file (None: params_file)
    start: str = "acquire"  # issue 9: "acquire" (acquisition, the default) or "paper"
    observer_options: dict[str, Any] = dataclasses.field(default_factory=dict)  # issue 10 hook

    # --- derived -------------------------------------------------------------------------
    @property
    def source(self) -> str:
        """Where the scenario came from, for messages."""
        return str(self.path) if self.path is not None else f"<scenario {self.name}>"

    @property
    def dt(self) -> float:
        """Control period [s]."""
        return 1.0 / self.control_rate

    @property
    def n_steps(self) -> int:
        """Number of control steps in the run."""
        return int(round(self.duration * self.control_rate))

    def resolve(self, path: str | Path) -> Path:
        """A path from the scenario file, made absolute relative to the file's directory."""
        p = Path(path).expanduser()
        if p.is_absolute():
            return p
        base = self.path.parent if self.path is not None else Path.cwd()
        return (base / p).resolve()

    def params_path(self) -> Path | None:
        """Resolved ``params_file`` (None: the packaged default parameters)."""
        return None if self.params_file is None else self.resolve(self.params_file)

    # --- issue 11 hook: the simulated plant's own parameters -------------------------------
    def plant_params_path(self) -> Path | None:
        """Resolved ``plant_params_file`` (None: the plant uses ``params_file`` too)."""
        return None if self.plant_params_file is None else self.resolve(self.plant_params_file)

    # --- end of issue 11 hook -----------------------------------------------------------

    # --- builders ------------------------------------------------------------------------
    def fish_params(self) -> FishParams:
        """The fish parameters of this scenario."""
        return load_fish_params(self.params_path())

    def disturbance_specs(self) -> list[dict[str, Any]]:
        """Disturbance specs with the disturbance_on/off events folded into onset/until."""
        specs = copy.deepcopy(self.disturbances)
        for ev in self.events:
            action = ev["action"]
            if action not in ("disturbance_on", "disturbance_off"):
                continue
            targets = [ev["index"]] if "index" in ev else range(len(specs))
            for i in targets:
                spec = specs[i]
                if action == "disturbance_on":
                    spec["onset"] = max(float(spec.get("onset", 0.0)), ev["t"])
                else:
                    until = spec.get("until")
                    spec["until"] = ev["t"] if until is None else min(float(until), ev["t"])
        return specs

    def build_injector(self) -> DisturbanceInjector:
        """The plant's disturbance injector, seeded from ``seed``."""
        try:
            return DisturbanceInjector.from_specs(self.disturbance_specs(), seed=self.seed)
        except FishConfigError as exc:
            raise FishConfigError(f"{self.source}: {exc}") from None

    def build_trajectory(self) -> Any:
        """The reference trajectory (``make_trajectory`` of fish_controller.trajectories).

        A relative ``path`` in the trajectory spec is resolved against the scenario file.
        """
        spec = copy.deepcopy(self.trajectory)
        if isinstance(spec.get("path"), str):
            spec["path"] = str(self.resolve(spec["path"]))
        return make_trajectory(spec)

    def initial_conditions(self, reference_pose: Any) -> tuple[np.ndarray, np.ndarray]:
        """(eta0, nu0): the reference's start pose plus ``initial_offset``, and ``initial_nu``."""
        ref = np.asarray(reference_pose, dtype=float).reshape(3)
        return ref + np.asarray(self.initial_offset), np.asarray(self.initial_nu, dtype=float)

    def observer_active(self, t: float) -> bool:
        """Whether the observer output is used at time t [s].

        Off before ``observer.enabled_from``, on from it; then every observer_on/off event at
        or before t switches it (events at the same time apply in file order, after
        enabled_from).
        """
        switches = [(self.observer_enabled_from, 0, True)]
        for i, ev in enumerate(self.events):
            if ev["action"] in ("observer_on", "observer_off"):
                switches.append((ev["t"], i + 1, ev["action"] == "observer_on"))
        state = False
        for when, _, on in sorted(switches):
            if when <= t:
                state = on
        return state

    def computed_ratios(self, params: FishParams | None = None) -> dict[str, float]:
        """Disturbance bounds relative to the fish's authority (NOTES "Disturbance").

        ``force_x_over_max_thrust`` and ``force_y_over_max_thrust``: per-axis bound of the
        force over ``FishParams.max_thrust``; ``current_over_cruise_speed``: bound of the
        current speed (3-sigma for Gauss-Markov) over ``FishParams.cruise_speed``.
        """
        p = params if params is not None else self.fish_params()
        inj = self.build_injector()
        force = inj.max_force_amplitude()
        return {
            "force_x_over_max_thrust": float(force[0] / p.max_thrust),
            "force_y_over_max_thrust": float(force[1] / p.max_thrust),
            "current_over_cruise_speed": float(inj.max_current_speed() / p.cruise_speed),
        }

    # --- conversion ----------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """The YAML schema as a plain dict; ``scenario_from_dict(s.to_dict(), s.path) == s``."""
        return {
            "name": self.name,
            "description": self.description,
            "duration": self.duration,
            "control_rate": self.control_rate,
            "seed": self.seed,
            "params_file": self.params_file,
            "plant_params_file": self.plant_params_file,  # issue 11 hook
            "trajectory": copy.deepcopy(self.trajectory),
            "initial_state": {"offset": list(self.initial_offset), "nu": list(self.initial_nu)},
            "controller": {"type": self.controller, "gains": copy.deepcopy(self.gains)},
            "observer": {
                "K": self.observer_gain,
                "enabled_from": self.observer_enabled_from,
                **copy.deepcopy(self.observer_options),  # issue 10 hook: kind, frequencies, ...
            },
            "disturbances": copy.deepcopy(self.disturbances),
            "events": copy.deepcopy(self.events),
            "ratios": copy.deepcopy(self.ratios),
            "start": self.start,
        }

    def with_overrides(
        self,
        duration: float | None = None,
        seed: int | None = None,
        controller: str | None = None,
        gains: Mapping[str, Any] | None = None,
        trajectory_csv: str | Path | None = None,
        params_file: str | Path | None = None,
        plant_params_file: str | Path | None = None,
    ) -> Scenario:
        """A new, re-validated Scenario with some values replaced (None keeps a value).

        A new ``controller`` type drops the old gains (they belong to the old law; the new law
        uses its defaults) unless ``gains`` is given too; the shared guidance gains
        (``fish_controller.registry.SHARED_GUIDANCE_GAINS``: current estimate, acquisition,
        divergence watch, the same for every law, issue 10) are kept. ``trajectory_csv``
        replaces the trajectory with ``{type: csv, path: <absolute path>}`` (relative to the
        working dir).
        ``params_file`` (the controller side's FishParams) and ``plant_params_file`` (the
        simulated plant's, issue 11) are made absolute relative to the working dir.
        """
        d = self.to_dict()
        if duration is not None:
            d["duration"] = duration
        if seed is not None:
            d["seed"] = seed
        if controller is not None:
            if controller != self.controller:
                d["controller"]["gains"] = {
                    k: v for k, v in d["controller"]["gains"].items() if k in SHARED_GUIDANCE_GAINS
                }
            d["controller"]["type"] = controller
        if gains is not None:
            d["controller"]["gains"] = dict(gains)
        if trajectory_csv is not None:
            d["trajectory"] = {"type": "csv", "path": str(Path(trajectory_csv).resolve())}
        if params_file is not None:
            d["params_file"] = str(Path(params_file).expanduser().resolve())
        if plant_params_file is not None:
            d["plant_params_file"] = str(Path(plant_params_file).expanduser().resolve())
        # a shorter --duration may cut off the file's events (they were checked against the
        # file's own duration): allowed, the run simply ends first
        return _from_dict(
            d, self.path, f"{self.source} (with overrides)", events_in_run=duration is None
        )


# --- building and loading ----------------------------------------------------------------------
def scenario_from_dict(data: Mapping[str, Any], source: str | Path | None = None) -> Scenario:
    """Validate a scenario mapping; ``source`` is its file (for relative paths and messages)."""
    path = Path(source).resolve() if source is not None else None
    label = str(path) if path is not None else "<scenario dict>"
    return _from_dict(data, path, label)


def _from_dict(data: Any, path: Path | None, label: str, events_in_run: bool = True) -> Scenario:
    c = _Check(label)
    top = c.keys(data, "", TOP_KEYS, REQUIRED_TOP_KEYS)

    name = c.string("name", top["name"])
    description = c.string("description", top.get("description", ""), non_empty=False)
    duration = c.number(
        "duration", top.get("duration", DEFAULT_DURATION), gt=0.0, le=MAX_DURATION, unit="s"
    )
    lo, hi = CONTROL_RATE_LIMITS
    control_rate = c.number(
        "control_rate", top.get("control_rate", DEFAULT_CONTROL_RATE), ge=lo, le=hi, unit="Hz"
    )
    seed = c.integer("seed", top.get("seed", DEFAULT_SEED))

    params_file = top.get("params_file")
    if params_file is not None:
        params_file = c.string("params_file", params_file)
        p = Path(params_file).expanduser()
        resolved = p if p.is_absolute() else (path.parent if path else Path.cwd()) / p
        if not resolved.is_file():
            c.fail("params_file", params_file, f"resolves to {resolved}, which does not exist")
    plant_params_file = top.get("plant_params_file")  # issue 11 hook: checked as params_file
    if plant_params_file is not None:
        plant_params_file = c.string("plant_params_file", plant_params_file)
        pp = Path(plant_params_file).expanduser()
        resolved = pp if pp.is_absolute() else (path.parent if path else Path.cwd()) / pp
        if not resolved.is_file():
            c.fail(
                "plant_params_file",
                plant_params_file,
                f"resolves to {resolved}, which does not exist",
            )

    trajectory = c.mapping("trajectory", top["trajectory"])
    if "type" not in trajectory:
        raise FishConfigError(f"{label}: required key trajectory.type is missing")
    c.string("trajectory.type", trajectory["type"])

    init = c.keys(top.get("initial_state", {}), "initial_state", INITIAL_STATE_KEYS)
    offset = c.vector("initial_state.offset", init.get("offset", list(DEFAULT_OFFSET)), 3)
    nu = c.vector("initial_state.nu", init.get("nu", list(DEFAULT_NU)), 3)
    _physical_initial_state(c, offset, nu)  # issue 12: physical limits

    ctrl = c.keys(top["controller"], "controller", CONTROLLER_KEYS, ("type",))
    controller = ctrl["type"]
    if controller not in REGISTRY:  # the closed-loop laws and the open-loop programme
        c.fail("controller.type", controller, f"is not one of {', '.join(REGISTRY)}")
    gains = _gains(c, ctrl.get("gains", {}))

    obs = c.keys(top.get("observer", {}), "observer", OBSERVER_KEYS)
    k_obs = c.number(
        "observer.K",
        obs.get("K", DEFAULT_OBSERVER_GAIN),
        gt=0.0,
        le=MAX_OBSERVER_GAIN,
        unit="1/s (the observer node's range)",
    )
    enabled_from = c.number(
        "observer.enabled_from",
        obs.get("enabled_from", DEFAULT_OBSERVER_ENABLED_FROM),
        ge=0.0,
        unit="s",
    )

    disturbances = top.get("disturbances", [])
    if disturbances is None:
        disturbances = []
    if not isinstance(disturbances, list):
        c.fail("disturbances", disturbances, "must be a list of component mappings")
    disturbances = copy.deepcopy(disturbances)

    events = _events(c, top.get("events", []), len(disturbances))
    n_steps = int(round(duration * control_rate))
    if n_steps < MIN_STEPS:  # issue 12: a run that would leave an empty bag
        c.fail(
            "duration",
            duration,
            f"gives {n_steps} control steps at {control_rate:g} Hz: must be >= "
            f"{MIN_STEPS / control_rate:g} s ({MIN_STEPS} steps)",
        )
    for i, ev in enumerate(events):  # issue 12: an event after the end never happens
        if events_in_run and ev["t"] >= duration:
            c.fail(
                f"events[{i}].t",
                ev["t"],
                f"is outside its limits: must be < {duration:g} s (the duration)",
            )

    ratios_raw = top.get("ratios", {})
    ratios = c.mapping("ratios", ratios_raw if ratios_raw is not None else {})
    for k, v in ratios.items():
        c.number(f"ratios.{k}", v)

    start = top.get("start", "acquire")  # issue 9 hook: acquisition or the paper's start
    if start not in START_MODES:
        c.fail("start", start, f"is not one of {', '.join(START_MODES)}")
    scenario = Scenario(
        start=start,
        name=name,
        duration=duration,
        control_rate=control_rate,
        seed=seed,
        trajectory=copy.deepcopy(trajectory),
        controller=controller,
        gains=gains,
        observer_gain=k_obs,
        observer_enabled_from=enabled_from,
        observer_options=observer_options(c, obs),  # issue 10 hook
        initial_offset=offset,  # type: ignore[arg-type]
        initial_nu=nu,  # type: ignore[arg-type]
        disturbances=disturbances,
        events=events,
        ratios=copy.deepcopy(ratios),
        description=description,
        params_file=params_file,
        path=path,
        plant_params_file=plant_params_file,
    )
    try:  # validates every component (cheap: random draws are lazy or small)
        injector = DisturbanceInjector.from_specs(scenario.disturbance_specs(), seed=seed)
    except FishConfigError as exc:
        raise FishConfigError(f"{label}: {exc}") from None
    current = float(injector.max_current_speed())
    if not current <= MAX_CURRENT_SPEED:  # issue 12: physical limit (NaN refused too)
        c.fail(
            "disturbances",
            f"a current of up to {current:g} m/s",
            f"is outside its limits: the injected current must be <= {MAX_CURRENT_SPEED:g} m/s "
            f"(the strongest ocean currents, about 2.5 m/s)",
        )
    return scenario


def _physical_initial_state(c: _Check, offset: tuple[float, ...], nu: tuple[float, ...]) -> None:
    """Issue 12: the initial state within what the fish and the state validation accept."""
    for i, axis in enumerate("xy"):
        if abs(offset[i]) > MAX_INITIAL_OFFSET:
            c.fail(
                f"initial_state.offset[{i}]",
                offset[i],
                f"is outside its limits: |{axis}| must be <= {MAX_INITIAL_OFFSET:g} m",
            )
    if abs(offset[2]) > MAX_INITIAL_HEADING:
        c.fail(
            "initial_state.offset[2]",
            offset[2],
            f"is outside its limits: |psi| must be <= {MAX_INITIAL_HEADING:.4g} rad (one turn)",
        )
    validator = StateValidator(FishParams())
    speed, rate = validator.max_speed, validator.max_yaw_rate
    for i, (name, bound, unit) in enumerate(
        (("u", speed, "m/s"), ("v", speed, "m/s"), ("r", rate, "rad/s"))
    ):
        if abs(nu[i]) > bound:
            c.fail(
                f"initial_state.nu[{i}]",
                nu[i],
                f"is outside its limits: |{name}| must be <= {bound:.4g} {unit} (the state "
                f"validation's bound, fish_system.safety)",
            )


def _gains(c: _Check, raw: Any) -> dict[str, Any]:
    gains = c.mapping("controller.gains", raw if raw is not None else {})
    out: dict[str, Any] = {}
    for k, v in gains.items():
        key = f"controller.gains.{k}"
        if isinstance(v, bool) or (isinstance(v, str) and v.isidentifier()):
            out[k] = v  # switches (e.g. sideslip_feedforward) and mode names; the law checks
        elif isinstance(v, list):
            for i, x in enumerate(v):
                c.number(f"{key}[{i}]", x, ge=0.0)
            out[k] = list(v)
        else:
            c.number(key, v, ge=0.0)
            out[k] = v
    return copy.deepcopy(out)


def _events(c: _Check, raw: Any, n_disturbances: int) -> list[dict[str, Any]]:
    if raw is None:
        return []
    if not isinstance(raw, list):
        c.fail("events", raw, "must be a list of {t, action} mappings")
    out = []
    per_component: dict[tuple[str, int], float] = {}
    for i, item in enumerate(raw):
        key = f"events[{i}]"
        ev = c.keys(item, key, EVENT_KEYS, ("t", "action"))
        t = c.number(f"{key}.t", ev["t"], ge=0.0, unit="s")
        action = ev["action"]
        if action not in EVENT_ACTIONS:
            c.fail(f"{key}.action", action, f"is not one of {', '.join(EVENT_ACTIONS)}")
        norm: dict[str, Any] = {"t": t, "action": action}
        if "index" in ev:
            if not action.startswith("disturbance_"):
                c.fail(f"{key}.index", ev["index"], "is only allowed for disturbance_* actions")
            idx = c.integer(f"{key}.index", ev["index"])
            if idx >= n_disturbances:
                c.fail(
                    f"{key}.index",
                    idx,
                    f"is outside its limits: must be < {n_disturbances} (number of disturbances)",
                )
            norm["index"] = idx
        if "note" in ev:
            norm["note"] = c.string(f"{key}.note", ev["note"], non_empty=False)
        if action.startswith("disturbance_"):
            targets = [norm["index"]] if "index" in norm else range(n_disturbances)
            for j in targets:
                if (action, j) in per_component:
                    c.fail(
                        f"{key}.action",
                        action,
                        f"is the second {action} for disturbances[{j}]; at most one per "
                        f"component (use several components with onset/until instead)",
                    )
                per_component[(action, j)] = t
        out.append(norm)
    for (action, j), t_on in per_component.items():
        t_off = per_component.get(("disturbance_off", j))
        if action == "disturbance_on" and t_off is not None and t_off <= t_on:
            c.fail(
                "events",
                f"disturbance_off at {t_off} s",
                f"must come after disturbance_on at {t_on} s for disturbances[{j}]",
            )
    return out


# --- issue 10 hook: the observer's options (fish_observer.options checks them) -------------
def observer_options(c: _Check, obs: Mapping[str, Any]) -> dict[str, Any]:
    """The ``observer`` keys beyond K and enabled_from (kind, frequencies, ...), checked."""
    opts = {k: copy.deepcopy(v) for k, v in obs.items() if k in OBSERVER_OPTION_KEYS}
    try:
        check_observer_options(opts)
    except FishConfigError as exc:
        raise FishConfigError(f"{c.source}: observer.{exc}") from None
    return opts


# --- end of issue 10 hook -------------------------------------------------------------------


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML's SafeLoader refusing a key given twice in one mapping (the last would win)."""


def _unique_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False) -> Any:
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        try:
            first = seen.setdefault(key, key_node.start_mark.line + 1)
        except TypeError:
            continue  # an unhashable key: the schema refuses it later
        if first != key_node.start_mark.line + 1:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"duplicate key {key!r} (first on line {first}): the last would silently win",
                key_node.start_mark,
            )
    return loader.construct_mapping(node, deep=deep)


_UniqueKeyLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _unique_mapping)


def list_scenarios() -> list[str]:
    """Names of the shipped scenarios (stems of ``src/fish_system/scenarios/*.yaml``)."""
    directory = SCENARIO_DIR
    if not directory.is_dir():
        return []
    return sorted(p.stem for p in directory.glob("*.yaml") if p.is_file())


def scenario_path(name_or_path: str | Path) -> Path:
    """The file a scenario name or path refers to; missing -> FishConfigError naming shipped."""
    text = str(name_or_path)
    p = Path(text).expanduser()
    bare = not isinstance(name_or_path, Path) and p.suffix == "" and len(p.parts) == 1
    tried = []
    if bare:
        shipped = SCENARIO_DIR / f"{text}.yaml"
        if shipped.is_file():
            return shipped.resolve()
        tried.append(str(shipped))
    if p.is_file():
        return p.resolve()
    tried.append(str(p))
    names = list_scenarios()
    raise FishConfigError(
        f"scenario {text!r} not found (looked for {' and '.join(tried)}); shipped scenarios: "
        f"{', '.join(names) if names else '(none)'}; pass one of those names or a path to a "
        f"scenario YAML file"
    )


def load_scenario(name_or_path: str | Path) -> Scenario:
    """Load and validate a scenario by shipped name ("sine") or by path."""
    path = scenario_path(name_or_path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise FishConfigError(
            f"{path}: not a text file (byte {exc.start} is not UTF-8); a scenario is YAML text"
        ) from None
    except OSError as exc:
        raise FishConfigError(f"{path}: cannot be read: {exc.strerror}") from None
    try:
        data = yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        raise FishConfigError(f"{path}: not valid YAML: {exc}") from None
    if data is None:
        raise FishConfigError(f"{path}: the file is empty; required keys: {REQUIRED_TOP_KEYS}")
    return scenario_from_dict(data, path)
