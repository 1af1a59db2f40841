"""Campaigns: a grid (or a seeded sample) of closed-loop runs on Dask, one table of results.

A campaign file (YAML; shipped ones in ``src/fish_system/campaigns/<name>.yaml``) names the
axes, how many points to take and what to keep::

    name: paper
    description: "..."
    duration: null              # s; null keeps each scenario's duration
    axes:
      scenarios: [sine, spiral, {scenario: offshore, optional: true}]   # names or paths
      paths: {family: any_path, fallback: shipped_random, count: 200, seed: 7, base: sine}
      controllers: all          # or a list of registry names (fish_controller.registry)
      variants: [default]       # FishParams files (relative to this file), "default", "shipped"
      disturbances:
        classes: [scenario]     # "scenario" (its own), "none", or {name: X, components: [...]}
        strengths: [1.0]        # factor on every component's magnitude (STRENGTH_KEYS)
      seeds: 20                 # int N (0..N-1) or a list of ints
    randomize:                  # what a seed changes besides the scenario's own random draws
      wave_phase: true          # every wave component (`wave`, `wave_orbital`, `wave_drift`)
                                # gets a phase uniform in [0, 2 pi)
      current_rotation_deg: 0.0 # the current (constant, stepped, turning, a tether's) turned
                                # by one uniform angle in +-this
      initial_offset: [0, 0, 0] # m, m, rad: uniform +-this added to the start offset
    sample: null                # {n: N, seed: S}: a seeded random sample of N grid points
    keep: {bags: failures, sample: 0, worst: 5}   # failures | all | none; worst: re-run for bags
    success: {rms_fraction_of_body: 0.03}          # success = tracking_rms_m <= 3 % of length

Exactly one of ``scenarios`` and ``paths`` is given. Each grid point is a :class:`RunSpec`: a
complete scenario dict plus the text of its FishParams file, keyed by a hash of those inputs
and the engine (:func:`run_key`). A run writes ``runs/<key>.json`` (its row) when it finishes,
so a killed campaign started again skips what is done (resumable); the table is rebuilt from
those rows. A run that raises, or gives a non-finite metric, is a row with ``ok = False`` and
its error and traceback, never a crashed campaign. A worker that dies loses only its run: it
is submitted once more, and a second loss is recorded as an error with the traceback.

Results (``--out DIR``): ``results.csv`` and ``results.parquet`` (one row per run: the axes,
the seed, every metric of ``metrics.json`` flattened with dots, ``ok``, ``success``,
``error``, ``wall_time_s``, ``version``), ``summary.html`` and ``summary.md`` (success rate
per axis value, median and 95th-percentile RMS per controller, error distributions, the worst
runs with links to their bags and ``fish-analyze`` reports), ``figures/*.png``, ``bags/<key>``
(kept bags) and ``reports/<key>`` (the worst runs' analyses).

Runs go to ``dask.distributed``: a ``LocalCluster`` with one single-threaded worker process
per core (one BLAS thread each) by default, or the cluster at ``scheduler`` (workers need only
this package installed; kept bags are written by the workers, so they need ``--out`` on a
shared file system). ``workers=0`` runs everything one after another in this process (the
reference of the scaling figure, docs/campaigns.md).
"""

from __future__ import annotations

import copy
import csv
import functools
import hashlib
import heapq
import html
import importlib.util
import json
import math
import os
import shutil
import sys
import tempfile
import time
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from fish_controller import acquisition
from fish_controller.feasibility import yaw_margin_for
from fish_controller.path_family import random_member
from fish_controller.registry import CONTROLLERS
from fish_controller.trajectories import check_feasible, make_trajectory
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_plant.envelope import Envelope, fish_envelope, manoeuvring_envelope
from fish_plant.params import FishParams, load_fish_params
from fish_system.analysis import analyze_bag
from fish_system.closed_loop import build_system
from fish_system.core_runner import run_core
from fish_system.family import base_current
from fish_system.scenario import TOP_KEYS as SCENARIO_KEYS
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict

#: Directory of the shipped campaign files.
CAMPAIGN_DIR = Path(__file__).resolve().parent / "campaigns"
#: Directory of the shipped fish variants (FishParams files), used by ``variants: shipped``.
VARIANT_DIR = Path(__file__).resolve().parent.parent / "fish_plant" / "data" / "variants"

TOP_KEYS = (
    "name",
    "description",
    "duration",
    "axes",
    "randomize",
    "sample",
    "keep",
    "success",
)
AXES_KEYS = ("scenarios", "paths", "controllers", "variants", "disturbances", "seeds")
PATHS_KEYS = ("family", "fallback", "count", "seed", "base")
DISTURBANCE_KEYS = ("classes", "strengths")
RANDOMIZE_KEYS = ("wave_phase", "current_rotation_deg", "initial_offset")
KEEP_KEYS = ("bags", "sample", "worst", "max_bags")
KEEP_BAGS = ("failures", "all", "none")
SUCCESS_KEYS = ("rms_fraction_of_body",)

#: Success threshold: tracking RMS (t >= 5 s) at most this fraction of the body length
#: (issue 13: 3 % of FishParams.length = 13.5 mm for the 0.45 m fish of Table 1).
DEFAULT_RMS_FRACTION = 0.03
#: Keys scaled by a disturbance strength, per component type (the magnitude of each; the
#: others are frequencies, times, geometry). A type missing here cannot be scaled.
STRENGTH_KEYS: dict[str, tuple[str, ...]] = {
    "wave": ("amplitude",),
    "random_wave": ("rms",),
    "current_constant": ("velocity",),
    "step_current": ("velocity",),
    "current_ramp": ("start", "end"),
    "current_gauss_markov": ("sigma", "mean"),
    "wave_orbital": ("height",),
    "swell": ("height",),
    "wave_drift": ("height",),
    "current_turning": ("speed",),
    "tether": ("tow_speed",),
    "fin_asymmetry": ("bias_offset", "thrust", "extra_yaw_torque"),
}
#: The axis columns of the table, in order.
AXIS_COLUMNS = ("scenario", "path", "controller", "variant", "disturbance", "strength", "seed")
#: Columns every row has, after the axes.
BASE_COLUMNS = (
    "key",
    "ok",
    "success",
    "tracking_rms_m",
    "error",
    "wall_time_s",
    "engine",
    "version",
    "bag",
)
RMS = "tracking_rms_m"
#: The scenario key a variant file goes into: the simulated plant's own parameters (issue 11:
#: the controller keeps the nominal fish, so a variant is model error), or, in an install
#: without that key, the scenario's parameters (then the controller knows the variant).
VARIANT_KEY = "plant_params_file" if "plant_params_file" in SCENARIO_KEYS else "params_file"

#: Runs one scenario into a bag directory and returns its metrics (the core engine by
#: default; ``launch_scripts.campaign`` hands in the in-process graph for ``--engine``).
Runner = Callable[[Scenario, Path], dict[str, Any]]


class CampaignError(FishConfigError):
    """A bad campaign file or option (the message names the key and the limit)."""


def software_version() -> str:
    """The installed package version (``robofish-dob-asmc``), or "unknown"."""
    try:
        return metadata.version("robofish-dob-asmc")
    except metadata.PackageNotFoundError:
        return "unknown"


#: the packages whose source decides a run's result (the ROS nodes and scripts do not enter a
#: core-engine run; the in-process engine runs the nodes, which only wrap these)
SOURCE_PACKAGES = ("fish_msgs_py", "fish_plant", "fish_observer", "fish_controller", "fish_system")


@functools.cache
def source_fingerprint() -> str:
    """Hash of the source a run is computed with (16 hex digits).

    Every ``.py``, ``.yaml``, ``.json`` and ``.csv`` file of :data:`SOURCE_PACKAGES` as this
    process imports them, by relative path and content. The package version alone does not
    change with the code (it stays 0.1.0 through every commit), so a campaign resumed after a
    change of the code would mix two versions' results under one table; each row records the
    fingerprint of the worker that ran it, and a resume runs every row of another source again.
    """
    h = hashlib.sha256()
    for name in SOURCE_PACKAGES:
        spec = importlib.util.find_spec(name)
        if spec is None or not spec.submodule_search_locations:
            h.update(f"{name}: missing\n".encode())
            continue
        root = Path(next(iter(spec.submodule_search_locations)))
        for f in sorted(root.rglob("*")):
            if f.suffix in (".py", ".yaml", ".json", ".csv") and "__pycache__" not in f.parts:
                h.update(f"{name}/{f.relative_to(root).as_posix()}\n".encode())
                h.update(f.read_bytes())
    return h.hexdigest()[:16]


# ---------------------------------------------------------------------------------------------
# the campaign file
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Campaign:
    """One validated campaign file (build with :func:`load_campaign`)."""

    name: str
    data: dict[str, Any]
    path: Path | None = None
    description: str = ""

    @property
    def base_dir(self) -> Path:
        """Where relative paths of the file are resolved."""
        return self.path.parent if self.path is not None else Path.cwd()

    @property
    def rms_fraction(self) -> float:
        """Success threshold as a fraction of the body length."""
        return float(
            self.data.get("success", {}).get("rms_fraction_of_body", DEFAULT_RMS_FRACTION)
        )

    @property
    def keep(self) -> dict[str, Any]:
        """What to keep: bags (failures | all | none), a sample of N bags, worst N re-run.

        ``max_bags`` (default: no limit) caps the failures' bags: the worst ``max_bags`` are
        kept (:class:`BagBudget`); a sampled bag is never dropped.
        """
        k = {"bags": "failures", "sample": 0, "worst": 5, "max_bags": None}
        k.update(self.data.get("keep") or {})
        return k


def _keys(where: str, value: Any, allowed: Sequence[str]) -> dict[str, Any]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise CampaignError(f"{where}: {value!r} must be a mapping with keys {list(allowed)}")
    bad = [k for k in value if k not in allowed]
    if bad:
        raise CampaignError(f"{where}: unknown key(s) {bad}; allowed: {list(allowed)}")
    return dict(value)


def campaign_from_dict(data: Mapping[str, Any], path: Path | None = None) -> Campaign:
    """Validate a campaign mapping (every key; an unknown one names itself and the allowed)."""
    where = str(path) if path is not None else "<campaign>"
    top = _keys(where, data, TOP_KEYS)
    name = top.get("name")
    if not isinstance(name, str) or not name:
        raise CampaignError(f"{where}: name {name!r} must be a non-empty string")
    axes = _keys(f"{where}: axes", top.get("axes"), AXES_KEYS)
    if ("scenarios" in axes) == ("paths" in axes):
        raise CampaignError(f"{where}: axes needs exactly one of 'scenarios' and 'paths'")
    if "paths" in axes:
        paths = _keys(f"{where}: axes.paths", axes["paths"], PATHS_KEYS)
        count = paths.get("count", 10)
        if isinstance(count, bool) or not isinstance(count, int) or count < 1:
            raise CampaignError(f"{where}: axes.paths.count={count!r} must be an integer >= 1")
        for fam in (paths.get("family", "shipped_random"), paths.get("fallback")):
            if fam is not None and fam not in PATH_FAMILIES and fam != "any_path":
                raise CampaignError(
                    f"{where}: path family {fam!r} unknown; known: "
                    f"{sorted({*PATH_FAMILIES, 'any_path'})}"
                )
    _keys(f"{where}: axes.disturbances", axes.get("disturbances"), DISTURBANCE_KEYS)
    _keys(f"{where}: randomize", top.get("randomize"), RANDOMIZE_KEYS)
    sample = _keys(f"{where}: sample", top.get("sample"), ("n", "seed"))
    if sample and (not isinstance(sample.get("n"), int) or sample["n"] < 1):
        raise CampaignError(f"{where}: sample.n={sample.get('n')!r} must be an integer >= 1")
    keep = _keys(f"{where}: keep", top.get("keep"), KEEP_KEYS)
    if keep.get("bags", "failures") not in KEEP_BAGS:
        raise CampaignError(f"{where}: keep.bags={keep['bags']!r} must be one of {KEEP_BAGS}")
    mb = keep.get("max_bags")
    if mb is not None and (isinstance(mb, bool) or not isinstance(mb, int) or mb < 0):
        raise CampaignError(f"{where}: keep.max_bags={mb!r} must be an integer >= 0 or null")
    success = _keys(f"{where}: success", top.get("success"), SUCCESS_KEYS)
    frac = success.get("rms_fraction_of_body", DEFAULT_RMS_FRACTION)
    if not isinstance(frac, (int, float)) or not 0.0 < float(frac) <= 1.0:
        raise CampaignError(f"{where}: success.rms_fraction_of_body={frac!r} must be in (0, 1]")
    duration = top.get("duration")
    if duration is not None and (not isinstance(duration, (int, float)) or duration <= 0):
        raise CampaignError(f"{where}: duration={duration!r} must be null or > 0 s")
    return Campaign(
        name=name, data=copy.deepcopy(top), path=path, description=str(top.get("description", ""))
    )


def list_campaigns() -> list[str]:
    """Names of the shipped campaigns (stems of ``src/fish_system/campaigns/*.yaml``)."""
    return sorted(p.stem for p in CAMPAIGN_DIR.glob("*.yaml"))


def load_campaign(name_or_path: str | Path) -> Campaign:
    """A shipped campaign by name ("paper") or a campaign file by path."""
    text = str(name_or_path)
    shipped = CAMPAIGN_DIR / f"{text}.yaml"
    path = shipped if (Path(text).suffix == "" and shipped.is_file()) else Path(text)
    if not path.is_file():
        raise CampaignError(
            f"campaign {text!r} not found (no file {path}); shipped: {list_campaigns()}"
        )
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise CampaignError(f"{path}: not valid YAML: {exc}") from exc
    return campaign_from_dict(data or {}, path.resolve())


# ---------------------------------------------------------------------------------------------
# the grid
# ---------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """One run: its axis values, its complete scenario and the text of its fish parameters."""

    key: str
    axes: dict[str, Any]
    scenario: dict[str, Any]
    source: str | None  # the scenario's file (relative paths inside it resolve from there)
    params_yaml: str | None  # FishParams file text (None: the packaged parameters)
    engine: str
    keep_bag: bool = False


def run_key(scenario: Mapping[str, Any], params_yaml: str | None, engine: str) -> str:
    """Hash of a run's inputs: the scenario (as run), the FishParams text and the engine."""
    d = dict(scenario)
    d.pop(VARIANT_KEY, None)  # its text is hashed instead (the path differs per machine)
    blob = json.dumps(
        {"scenario": d, "params": params_yaml, "engine": engine}, sort_keys=True, default=str
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _scale(value: Any, s: float) -> Any:
    if isinstance(value, list):
        return [float(v) * s for v in value]
    return float(value) * s


def _disturbance_classes(axes: Mapping[str, Any]) -> list[tuple[str, list[dict[str, Any]] | None]]:
    """(name, components) per class; components None = the scenario's own."""
    dist = axes.get("disturbances") or {}
    out: list[tuple[str, list[dict[str, Any]] | None]] = []
    for c in dist.get("classes", ["scenario"]):
        if c == "scenario":
            out.append(("scenario", None))
        elif c == "none":
            out.append(("none", []))
        elif isinstance(c, Mapping) and isinstance(c.get("name"), str):
            comps = c.get("components", [])
            if not isinstance(comps, list):
                raise CampaignError(f"disturbance class {c['name']!r}: components must be a list")
            out.append((c["name"], copy.deepcopy(list(comps))))
        else:
            raise CampaignError(
                f"disturbance class {c!r} must be 'scenario', 'none' or {{name, components}}"
            )
    return out


def apply_strength(components: list[dict[str, Any]], strength: float) -> list[dict[str, Any]]:
    """The components with every magnitude key (STRENGTH_KEYS) multiplied by ``strength``."""
    if not (math.isfinite(strength) and strength >= 0.0):
        raise CampaignError(f"disturbance strength {strength!r} must be finite and >= 0")
    out = []
    for comp in components:
        kind = comp.get("type")
        if kind not in STRENGTH_KEYS:
            raise CampaignError(
                f"disturbance type {kind!r} has no magnitude to scale; scalable: "
                f"{sorted(STRENGTH_KEYS)}"
            )
        c = copy.deepcopy(comp)
        if strength != 1.0:
            for k in STRENGTH_KEYS[kind]:
                if k in c:
                    c[k] = _scale(c[k], strength)
        out.append(c)
    return out


def randomize(d: dict[str, Any], rules: Mapping[str, Any], seed: int) -> None:
    """What the campaign's seed changes in scenario dict ``d`` (in place), drawn from ``seed``."""
    rng = np.random.default_rng([seed, 13])
    d["seed"] = int(seed)
    if rules.get("wave_phase"):
        for comp in d["disturbances"]:
            if comp.get("type") == "wave":
                ph = float(rng.uniform(0.0, 2.0 * math.pi))
                comp["phase"] = [ph, ph, ph]  # one phase on every axis, as the paper's F
            elif comp.get("type") in ("wave_orbital", "wave_drift"):
                # issue 10's wave classes: each wave system (a swell, a chop, the drift's
                # group envelope) has its own phase
                comp["phase"] = float(rng.uniform(0.0, 2.0 * math.pi))
    rot = float(rules.get("current_rotation_deg", 0.0))
    if rot:
        # one water current, one direction: every component that carries it (a constant or
        # stepped current, a turning current's heading at onset, the current a tether is
        # dragged through) is turned by the same angle, drawn once
        a: float | None = None
        for comp in d["disturbances"]:
            kind = comp.get("type")
            key = {"current_constant": "velocity", "step_current": "velocity"}.get(kind or "")
            if kind == "tether" and "current" in comp:
                key = "current"
            if key is None and kind != "current_turning":
                continue
            if a is None:
                a = math.radians(float(rng.uniform(-rot, rot)))
            if kind == "current_turning":
                comp["heading"] = float(comp["heading"]) + a
                continue
            vx, vy = (float(v) for v in comp[key])
            comp[key] = [
                vx * math.cos(a) - vy * math.sin(a),
                vx * math.sin(a) + vy * math.cos(a),
            ]
    box = rules.get("initial_offset")
    if box:
        off = d["initial_state"]["offset"]
        d["initial_state"]["offset"] = [
            float(o) + float(rng.uniform(-float(b), float(b))) for o, b in zip(off, box)
        ]


# --- generated paths ---------------------------------------------------------------------------
@functools.lru_cache(maxsize=8)
def _envelope(params: FishParams) -> Envelope:
    """The envelope of a parameter set, computed once per expansion (it runs the plant)."""
    return fish_envelope(params)


def shipped_random_path(seed: int, index: int, base: Scenario) -> dict[str, Any]:
    """A seeded random path of the shipped curve types (sine, spiral, cloverleaf), feasible.

    Speed uniform in 40-80 % of the envelope's reference speed, curvature at most 80 % of the
    tightest turn (``fish_plant.envelope``), random heading and phase; drawn again (up to 100
    times) until ``check_feasible`` and every check of building the base scenario's system
    with it (``closed_loop.build_system``: the run's own refusals, through the base's current)
    accept it.
    """
    env = _envelope(base.fish_params())
    rng = np.random.default_rng([seed, index])
    r_min = 1.0 / (0.8 * env.max_curvature)  # m, the tightest radius allowed (80 % of Eq 15)

    def draw() -> dict[str, Any]:
        kind = ("sine", "spiral", "cloverleaf")[int(rng.integers(3))]
        spec: dict[str, Any] = {
            "type": kind,
            "speed": float(rng.uniform(0.4, 0.8) * env.max_reference_speed),
            "rotation": float(rng.uniform(-math.pi, math.pi)),
        }
        if kind == "sine":
            spec.update(amplitude=float(rng.uniform(r_min, 4.0 * r_min)))
            spec["tau0"] = float(rng.uniform(0.0, 2.0 * math.pi))
        elif kind == "spiral":
            spec.update(r0=float(rng.uniform(r_min, 4.0 * r_min)), k=float(rng.uniform(0.3, 1.5)))
        else:
            spec.update(radius=float(rng.uniform(2.0 * r_min, 8.0 * r_min)))
        traj = make_trajectory(spec)
        check_feasible(traj, float(base.duration), env.max_curvature, env.max_reference_speed)
        return spec

    return _first_buildable(draw, base, f"random path (seed {seed}, {index})")


def _first_buildable(
    draw: Callable[[], dict[str, Any]], base: Scenario, what: str
) -> dict[str, Any]:
    """The first of up to 100 ``draw()`` specs that the base scenario's system accepts.

    ``draw`` may refuse a spec itself (InfeasibleTrajectoryError or FishConfigError); then
    building the base scenario's system with it makes every refusal a run would make.
    """
    last: Exception | None = None
    for _ in range(100):
        try:
            spec = draw()
            d = base.to_dict()
            d["trajectory"] = spec
            build_system(scenario_from_dict(d, base.path))
        except (InfeasibleTrajectoryError, FishConfigError) as exc:
            last = exc
            continue
        return spec
    raise CampaignError(f"no feasible {what} in 100 draws: {last}")


def any_path(seed: int, index: int, base: Scenario) -> dict[str, Any]:
    """A random member of the any-path family (issue 9, fish_controller.path_family).

    The member's curvature bound comes from the base scenario's fish, its largest current
    and its yaw-torque margin, as ``fish-fly-family`` draws them (fish_system.family); the
    member seed is drawn from ``(seed, index)``. Drawn again (up to 100 times) until every
    check of building the base scenario's system with it accepts it. The run keeps the base
    scenario's duration (the campaign's ``duration``), not the member's own.
    """
    params = base.fish_params()
    env = manoeuvring_envelope(params)
    torque = float(base.build_injector().max_force_amplitude()[2])
    margin = yaw_margin_for(torque, params.c_t * params.max_thrust * math.sin(params.bias_max))
    current = base_current(base)
    rng = np.random.default_rng([seed, index])
    return _first_buildable(
        lambda: dict(random_member(int(rng.integers(2**31)), env, current, margin).spec),
        base,
        f"any-path member (seed {seed}, {index})",
    )


#: Path generators by family name: (seed, index, base scenario) -> trajectory spec.
PATH_FAMILIES: dict[str, Callable[[int, int, Scenario], dict[str, Any]]] = {
    "any_path": any_path,
    "shipped_random": shipped_random_path,
}


def path_family(paths: Mapping[str, Any]) -> str:
    """The family actually used: ``family`` if this install has it, else ``fallback``."""
    fam = str(paths.get("family", "shipped_random"))
    if fam in PATH_FAMILIES:
        return fam
    fallback = paths.get("fallback")
    if fallback is None or fallback not in PATH_FAMILIES:
        raise CampaignError(
            f"path family {fam!r} is not in this install (known: {sorted(PATH_FAMILIES)}) "
            "and no usable 'fallback' is given"
        )
    return str(fallback)


# --- expansion ---------------------------------------------------------------------------------
@dataclass
class Expansion:
    """The grid of a campaign and what was left out (with the reason)."""

    specs: list[RunSpec]
    notes: list[str] = field(default_factory=list)
    grid_size: int = 0


def _variants(camp: Campaign, axes: Mapping[str, Any]) -> list[tuple[str, str | None]]:
    """(name, FishParams text or None) per variant."""
    out: list[tuple[str, str | None]] = []
    raw = axes.get("variants", ["default"])
    for v in [raw] if isinstance(raw, str) else raw:
        if v == "default":
            out.append(("default", None))
        elif v == "shipped":
            out.append(("default", None))
            if VARIANT_DIR.is_dir():
                for f in sorted(VARIANT_DIR.glob("*.yaml")):
                    out.append((f.stem, f.read_text()))
        else:
            p = Path(str(v)).expanduser()
            p = p if p.is_absolute() else camp.base_dir / p
            if not p.is_file():
                raise CampaignError(f"variant {v!r}: no file {p}")
            load_fish_params(p)  # validated here, not on a worker
            out.append((p.stem, p.read_text()))
    names = [n for n, _ in out]
    return [x for i, x in enumerate(out) if x[0] not in names[:i]]


def _seeds(axes: Mapping[str, Any]) -> list[int]:
    s = axes.get("seeds", 1)
    if isinstance(s, int) and not isinstance(s, bool) and s >= 1:
        return list(range(s))
    if isinstance(s, list) and s and all(isinstance(x, int) and x >= 0 for x in s):
        return [int(x) for x in s]
    raise CampaignError(f"axes.seeds={s!r} must be an integer >= 1 or a list of integers >= 0")


def _controllers(axes: Mapping[str, Any]) -> list[str]:
    c = axes.get("controllers", "all")
    if c == "all":
        return list(CONTROLLERS)
    if not isinstance(c, list) or not c:
        raise CampaignError(f"axes.controllers={c!r} must be 'all' or a list of names")
    bad = [x for x in c if x not in CONTROLLERS]
    if bad:
        raise CampaignError(f"unknown controller(s) {bad}; known: {list(CONTROLLERS)}")
    return [str(x) for x in c]


def _bases(camp: Campaign, axes: Mapping[str, Any], notes: list[str]) -> list[tuple[str, Any]]:
    """(scenario label, path label, Scenario) per scenario or generated path."""
    out: list[tuple[str, Any]] = []
    if "scenarios" in axes:
        for item in axes["scenarios"]:
            optional = False
            if isinstance(item, Mapping):
                optional = bool(item.get("optional", False))
                item = item.get("scenario")
            ref = str(item)
            local = camp.base_dir / ref
            try:
                sc = load_scenario(local if local.suffix and local.is_file() else ref)
            except FishConfigError as exc:
                if not optional:
                    raise
                notes.append(f"scenario {ref!r} left out: not in this install ({exc})")
                continue
            out.append((sc.name, (None, sc)))
        return out
    paths = axes["paths"]
    base = load_scenario(str(paths.get("base", "sine")))
    fam = path_family(paths)
    if fam != paths.get("family", "shipped_random"):
        notes.append(
            f"path family {paths.get('family')!r} is not in this install: "
            f"the fallback {fam!r} is flown instead"
        )
    seed = int(paths.get("seed", 0))
    for i in range(int(paths.get("count", 10))):
        out.append((base.name, (f"{fam}_{i:03d}", _PathScenario(fam, seed, i, base))))
    return out


class _PathScenario:
    """The base scenario flying generated path ``index``, drawn when first needed.

    A sample of a large grid thus draws only the paths it uses.
    """

    def __init__(self, family: str, seed: int, index: int, base: Scenario) -> None:
        self.family, self.seed, self.index, self.base = family, seed, index, base
        self._scenario: Scenario | None = None

    def __call__(self) -> Scenario:
        if self._scenario is None:
            d = self.base.to_dict()
            d["trajectory"] = PATH_FAMILIES[self.family](self.seed, self.index, self.base)
            d["name"] = f"{self.family}_{self.index:03d}"
            self._scenario = scenario_from_dict(d, self.base.path)
        return self._scenario


def expand(
    camp: Campaign, engine: str = "core", limit: int | None = None, sample: int | None = None
) -> Expansion:
    """Every run of the campaign (the full grid, or its seeded sample), at most ``limit``.

    ``sample`` replaces the file's ``sample.n`` (same seed): a seeded random subset.
    """
    data = camp.data
    axes = data["axes"]
    notes: list[str] = []
    bases = _bases(camp, axes, notes)
    controllers = _controllers(axes)
    variants = _variants(camp, axes)
    classes = _disturbance_classes(axes)
    strengths = [float(s) for s in (axes.get("disturbances") or {}).get("strengths", [1.0])]
    seeds = _seeds(axes)
    rules = data.get("randomize") or {}
    duration = data.get("duration")
    grid = [
        (b, c, v, dc, s, seed)
        for b in bases
        for c in controllers
        for v in variants
        for dc in classes
        for s in strengths
        for seed in seeds
    ]
    n_grid = len(grid)
    sample_spec = dict(data.get("sample") or {})
    if sample is not None:
        sample_spec["n"] = sample
    if sample_spec:
        rng = np.random.default_rng(int(sample_spec.get("seed", 0)))
        n = min(int(sample_spec["n"]), n_grid)
        grid = [grid[i] for i in sorted(rng.choice(n_grid, size=n, replace=False))]
    if limit is not None:
        grid = grid[: max(0, limit)]
    keep = camp.keep
    k_sample = int(keep.get("sample", 0))
    keep_idx = set(
        np.random.default_rng(99).choice(len(grid), size=min(k_sample, len(grid)), replace=False)
        if k_sample and grid
        else []
    )
    specs = []
    for i, ((label, (path_label, sc)), ctl, (vname, vtext), (dname, comps), s, seed) in enumerate(
        grid
    ):
        if isinstance(sc, _PathScenario):
            sc = sc()
        sc2 = sc.with_overrides(controller=ctl, duration=duration)
        d = sc2.to_dict()
        d["disturbances"] = apply_strength(
            copy.deepcopy(d["disturbances"]) if comps is None else comps, s
        )
        if comps is not None:
            d["events"] = [e for e in d["events"] if not e["action"].startswith("disturbance_")]
        randomize(d, rules, seed)
        if vtext is not None:
            d.pop(VARIANT_KEY, None)
        scenario_from_dict(d, sc.path)  # a bad grid point fails here, not on a worker
        axes_row = {
            "scenario": label,
            "path": path_label,
            "controller": ctl,
            "variant": vname,
            "disturbance": dname,
            "strength": s,
            "seed": seed,
        }
        specs.append(
            RunSpec(
                key=run_key(d, vtext, engine),
                axes=axes_row,
                scenario=d,
                source=str(sc.path) if sc.path is not None else None,
                params_yaml=vtext,
                engine=engine,
                keep_bag=keep["bags"] == "all" or i in keep_idx,
            )
        )
    unique = list({s.key: s for s in reversed(specs)}.values())[::-1]  # first one of a key
    if len(unique) < len(specs):
        notes.append(
            f"{len(specs) - len(unique)} grid points repeat an earlier point's inputs (e.g. "
            "disturbance 'none' at several strengths) and are run once"
        )
    return Expansion(specs=unique, notes=notes, grid_size=n_grid)


# ---------------------------------------------------------------------------------------------
# one run (on a worker)
# ---------------------------------------------------------------------------------------------
def flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested metrics as one level, keys joined by dots (``observer.fx.rms_error``).

    Numbers, booleans, strings and None are kept; lists become JSON text.
    """
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(flatten(v, name + "."))
        elif isinstance(v, (list, tuple)):
            out[name] = json.dumps(v, default=str)
        elif isinstance(v, (np.floating, np.integer, np.bool_)):
            out[name] = v.item()
        else:
            out[name] = v
    return out


def non_finite(row: Mapping[str, Any]) -> list[str]:
    """Names of the float values of ``row`` that are NaN or inf."""
    return [k for k, v in row.items() if isinstance(v, float) and not math.isfinite(v)]


def threshold_m(spec: RunSpec, fraction: float) -> float:
    """The success threshold of this run [m]: ``fraction`` of its fish's body length."""
    if spec.params_yaml is None:
        return fraction * load_fish_params(None).length
    with tempfile.NamedTemporaryFile("w", suffix=".yaml", delete=False) as f:
        f.write(spec.params_yaml)
    try:
        return fraction * load_fish_params(Path(f.name)).length
    finally:
        os.unlink(f.name)


def run_core_quiet(scenario: Scenario, out: Path) -> dict[str, Any]:
    """The core engine without progress lines (the default :data:`Runner`)."""
    return run_core(scenario, out, progress=False)


def execute(
    spec: RunSpec,
    out_dir: str,
    rms_fraction: float = DEFAULT_RMS_FRACTION,
    runner: Runner | None = None,
    keep_failures: bool = True,
) -> dict[str, Any]:
    """Run one spec and return its row; never raises for a failure of the run itself.

    The bag goes to a temporary directory and is moved to ``out_dir/bags/<key>`` if the spec
    keeps it, or if the run failed and ``keep_failures``.
    """
    t0 = time.perf_counter()
    cpu0 = time.thread_time()
    row: dict[str, Any] = {**spec.axes, "key": spec.key, "engine": spec.engine}
    row["version"] = software_version()
    row["source"] = source_fingerprint()
    tmp = Path(tempfile.mkdtemp(prefix=f"fish-campaign-{spec.key}-"))
    error: str | None = None
    tb: str | None = None
    metrics: dict[str, Any] = {}
    try:
        d = copy.deepcopy(spec.scenario)
        if spec.params_yaml is not None:
            pf = tmp / "fish_params.yaml"
            pf.write_text(spec.params_yaml)
            d[VARIANT_KEY] = str(pf)
        scenario = scenario_from_dict(d, spec.source)
        metrics = (runner or run_core_quiet)(scenario, tmp / "bag")
        bad = non_finite(flatten(metrics))
        if bad:
            error = f"NonFiniteMetric: {bad[:6]} are NaN or inf"
    except Exception as exc:  # one failed run is a row, never a crashed campaign
        error = f"{type(exc).__name__}: {exc}"
        tb = traceback.format_exc(limit=8)
    flat = flatten(metrics)
    for k in ("engine", "controller", "scenario"):
        flat.pop(k, None)
    row.update({k: v for k, v in flat.items() if k not in row})
    rms = row.get(RMS)
    row["ok"] = error is None
    try:
        limit = threshold_m(spec, rms_fraction)
    except Exception:  # the params already failed above; the row says why
        limit = math.nan
    row["success"] = bool(error is None and isinstance(rms, float) and rms <= limit)
    row["threshold_m"] = limit
    row["error"] = error
    row["traceback"] = tb
    row["bag"] = None
    keep = spec.keep_bag or (keep_failures and not row["success"])
    bag = tmp / "bag"
    if keep and bag.is_dir():
        dest = Path(out_dir) / "bags" / spec.key
        try:
            if dest.exists():
                shutil.rmtree(dest)
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.move(str(bag), str(dest))
            row["bag"] = f"bags/{spec.key}"
            row["bag_kept"] = "sample" if spec.keep_bag else "failure"
        except OSError as exc:  # e.g. no shared file system with the client
            row["bag_note"] = f"bag not kept: {exc}"
    shutil.rmtree(tmp, ignore_errors=True)
    row["wall_time_s"] = time.perf_counter() - t0
    row["cpu_time_s"] = time.thread_time() - cpu0  # this thread's CPU: wall minus contention
    return row


def lost_row(spec: RunSpec, exc: BaseException, tb: str) -> dict[str, Any]:
    """The row of a run whose worker died twice (or whose task was lost another way)."""
    return {
        **spec.axes,
        "key": spec.key,
        "engine": spec.engine,
        "version": software_version(),
        "source": source_fingerprint(),
        "ok": False,
        "success": False,
        "error": f"{type(exc).__name__}: {exc} (worker lost twice)",
        "traceback": tb,
        "bag": None,
        "wall_time_s": None,
    }


# ---------------------------------------------------------------------------------------------
# the result store (resumable)
# ---------------------------------------------------------------------------------------------
class Store:
    """``DIR/runs/<key>.json``: one finished row per run, written atomically."""

    def __init__(self, out: Path) -> None:
        self.out = out
        self.runs = out / "runs"
        self.runs.mkdir(parents=True, exist_ok=True)

    def done(self) -> dict[str, dict[str, Any]]:
        """Every recorded row by key (a half-written file from a kill is ignored)."""
        rows = {}
        for f in self.runs.glob("*.json"):
            try:
                rows[f.stem] = json.loads(f.read_text())
            except (OSError, json.JSONDecodeError):
                continue
        return rows

    def save(self, row: Mapping[str, Any]) -> None:
        """Write one row (tmp file + rename: a kill never leaves half a row)."""
        tmp = self.runs / f".{row['key']}.tmp"
        tmp.write_text(json.dumps(row, default=str))
        tmp.replace(self.runs / f"{row['key']}.json")


def badness(row: Mapping[str, Any]) -> tuple[int, float]:
    """Sort key of a run, worst last: a run that raised, then the largest tracking RMS."""
    rms = row.get(RMS)
    return (0 if row.get("ok") else 1, float(rms) if isinstance(rms, float) else math.inf)


class BagBudget:
    """At most ``max_bags`` failure bags in ``store``: the worst ones (``keep.max_bags``).

    A campaign that fails often would otherwise keep a bag per failure (the robustness
    campaign: about 70 % of 9600 runs at ~11 MB each, more than the disk). Every finished row
    is offered; once over the limit, the least bad kept failure loses its bag, and its row
    says so (``bag_note``). Sampled bags (``keep.sample``) do not count and are never dropped.
    Resumes from the rows already in the store.
    """

    def __init__(self, store: Store, max_bags: int | None) -> None:
        self.store, self.max_bags = store, max_bags
        self.kept: list[tuple[tuple[int, float], str]] = []
        if max_bags is not None:
            for row in store.done().values():
                self._add(row)
            self._trim()

    def _add(self, row: Mapping[str, Any]) -> None:
        if row.get("bag") and row.get("bag_kept") == "failure":
            heapq.heappush(self.kept, (badness(row), str(row["key"])))

    def offer(self, row: Mapping[str, Any]) -> None:
        """Count ``row``'s bag (if it kept one for its failure) and trim to the limit."""
        if self.max_bags is None:
            return
        self._add(row)
        self._trim()

    def _trim(self) -> None:
        assert self.max_bags is not None
        while len(self.kept) > self.max_bags:
            _, key = heapq.heappop(self.kept)  # the least bad
            path = self.store.runs / f"{key}.json"
            try:
                row = json.loads(path.read_text())
            except (OSError, json.JSONDecodeError):
                continue
            shutil.rmtree(self.store.out / "bags" / key, ignore_errors=True)
            row["bag"] = None
            row["bag_note"] = (
                f"bag dropped: keep.max_bags = {self.max_bags} keeps the worst failures' bags"
            )
            self.store.save(row)


# ---------------------------------------------------------------------------------------------
# running on Dask
# ---------------------------------------------------------------------------------------------
class Progress:
    """One status line: runs done, failures, rate and ETA (a line every 5 % off a terminal)."""

    def __init__(self, total: int, stream: Any, skipped: int = 0) -> None:
        self.total, self.stream, self.skipped = total, stream, skipped
        self.done = 0
        self.failed = 0
        self.t0 = time.perf_counter()
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._step = max(1, total // 20)

    def update(self, row: Mapping[str, Any]) -> None:
        """Count one finished row and print the line."""
        self.done += 1
        self.failed += 0 if row.get("ok") else 1
        if not self.tty and self.done % self._step and self.done != self.total:
            return
        el = time.perf_counter() - self.t0
        eta = el / self.done * (self.total - self.done)
        width = 30
        fill = int(width * self.done / max(1, self.total))
        bar = "#" * fill + "." * (width - fill)
        line = (
            f"[{bar}] {self.done}/{self.total} runs, {self.failed} failed, "
            f"{self.done / el if el > 0 else 0.0:.2f} runs/s, ETA {_hms(eta)}"
        )
        end = "" if self.tty and self.done < self.total else "\n"
        print(("\r" if self.tty else "") + line, end=end, file=self.stream, flush=True)


def _hms(s: float) -> str:
    s = int(round(s))
    return f"{s // 3600:d}:{s // 60 % 60:02d}:{s % 60:02d}"


def worker_env() -> dict[str, str]:
    """Environment of a local worker: one BLAS/OpenMP thread (fish_msgs_py.blas_threads)."""
    return {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def local_cluster(workers: int | None = None) -> Any:
    """A LocalCluster: ``workers`` (default: one per core) single-threaded worker processes.

    The scheduler is told to give up on a task after its first worker death
    (``allowed-failures = 0``), so that :func:`run_specs` retries it exactly once, and to hand
    a worker one task per thread at a time (``worker-saturation = 1.0``): a task queued on a
    worker that dies would count that death too, so a dying worker would take innocent runs
    with it. The workers' statistical profiler is off: it samples the run's thread every
    10 ms, a few per cent of CPU and GIL taken from pure-Python runs (docs/campaigns.md).
    """
    import dask  # lazy: a run without Dask (workers=0, tests of the grid) does not load it
    from distributed import LocalCluster

    n = workers or os.cpu_count() or 1
    dask.config.set(
        {
            "distributed.scheduler.allowed-failures": 0,
            "distributed.scheduler.worker-saturation": 1.0,
            "distributed.worker.profile.enabled": False,  # the nanny hands it to the workers
        }
    )
    return LocalCluster(
        n_workers=n,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",  # a free port: never collides with another cluster
        env=worker_env(),
    )


def run_specs(
    specs: Sequence[RunSpec],
    store: Store,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    rms_fraction: float = DEFAULT_RMS_FRACTION,
    runner: Runner | None = None,
    stream: Any = None,
    keep_failures: bool = True,
    max_bags: int | None = None,
) -> list[dict[str, Any]]:
    """Run every spec not yet in ``store``; return the rows of all specs (in spec order).

    ``workers=0`` runs them in this process one after another (no Dask); otherwise on the
    cluster at ``scheduler`` or a :func:`local_cluster`. A task whose worker dies is
    submitted once more; a second loss becomes a :func:`lost_row`. ``max_bags``: at most
    that many failure bags are kept, the worst (:class:`BagBudget`).
    """
    stream = stream or sys.stderr
    done = store.done()
    source = source_fingerprint()
    stale = [s for s in specs if s.key in done and done[s.key].get("source") != source]
    todo = [s for s in specs if s.key not in done or done[s.key].get("source") != source]
    if len(todo) < len(specs) or stale:
        print(
            f"resuming: {len(specs) - len(todo)} of {len(specs)} runs already recorded by "
            f"this source ({source})"
            + (
                f"; {len(stale)} recorded by another source (or before sources were recorded) "
                f"run again"
                if stale
                else ""
            ),
            file=stream,
        )
    progress = Progress(len(todo), stream)
    budget = BagBudget(store, max_bags)
    out = str(store.out)
    if todo and workers == 0 and scheduler is None:
        for s in todo:
            row = execute(s, out, rms_fraction, runner, keep_failures)
            store.save(row)
            budget.offer(row)
            progress.update(row)
    elif todo:
        _run_dask(
            todo, store, scheduler, workers, rms_fraction, runner, progress, keep_failures, budget
        )
    rows = store.done()
    return [rows[s.key] for s in specs if s.key in rows]


def _run_dask(
    todo: Sequence[RunSpec],
    store: Store,
    scheduler: str | None,
    workers: int | None,
    rms_fraction: float,
    runner: Runner | None,
    progress: Progress,
    keep_failures: bool,
    budget: BagBudget,
) -> None:
    from distributed import Client, as_completed

    cluster = None if scheduler else local_cluster(workers)
    client = Client(scheduler) if scheduler else Client(cluster)
    out = str(store.out)
    try:
        attempts: dict[str, int] = {}

        def submit(spec: RunSpec) -> Any:
            n = attempts.get(spec.key, 0) + 1
            attempts[spec.key] = n
            return client.submit(
                execute,
                spec,
                out,
                rms_fraction,
                runner,
                keep_failures,
                key=f"fish-run-{spec.key}-{n}",
                pure=False,
            )

        by_future = {submit(s): s for s in todo}
        queue = as_completed(list(by_future))
        for fut in queue:
            spec = by_future.pop(fut)
            try:
                row = fut.result()
            except Exception as exc:  # the worker died (KilledWorker) or the task was lost
                if attempts[spec.key] < 2:
                    new = submit(spec)
                    by_future[new] = spec
                    queue.add(new)
                    continue
                row = lost_row(spec, exc, traceback.format_exc(limit=8))
            fut.release()
            store.save(row)
            budget.offer(row)
            progress.update(row)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ---------------------------------------------------------------------------------------------
# the table and the summary
# ---------------------------------------------------------------------------------------------
def columns(rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Axis columns, the base columns, then every other key in first-seen order."""
    cols = [*AXIS_COLUMNS, *BASE_COLUMNS]
    seen = set(cols)
    for r in rows:
        for k in r:
            if k not in seen and k != "traceback":
                seen.add(k)
                cols.append(k)
    return [*cols, "traceback"]


def write_table(rows: Sequence[Mapping[str, Any]], out: Path) -> list[Path]:
    """``results.csv`` and (if pyarrow is installed) ``results.parquet``; the paths written."""
    cols = columns(rows)
    csv_path = out / "results.csv"
    with csv_path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k) for k in cols})
    written = [csv_path]
    try:
        import pyarrow as pa  # lazy: optional for the core, in the default install
        import pyarrow.parquet as pq
    except ImportError:
        return written
    table: dict[str, list[Any]] = {}
    for k in cols:
        vals = [r.get(k) for r in rows]
        kinds = {type(v) for v in vals if v is not None}
        if kinds - {int, float, bool, str} or len(kinds) > 1:
            if kinds <= {int, float}:
                vals = [None if v is None else float(v) for v in vals]
            else:
                vals = [None if v is None else str(v) for v in vals]
        table[k] = vals
    pq.write_table(pa.table(table), out / "results.parquet")
    written.append(out / "results.parquet")
    return written


def _pct(values: Sequence[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if len(values) else None


def _mm(v: float | None) -> str:
    return "-" if v is None else f"{1e3 * v:.1f}"


def axis_table(rows: Sequence[Mapping[str, Any]], axis: str) -> list[dict[str, Any]]:
    """Per value of ``axis``: runs, ok, success rate, median and p95 RMS (ok runs) [m]."""
    out = []
    values = sorted({str(r.get(axis)) for r in rows})
    for v in values:
        sub = [r for r in rows if str(r.get(axis)) == v]
        rms = [float(r[RMS]) for r in sub if r.get("ok") and isinstance(r.get(RMS), float)]
        out.append(
            {
                axis: v,
                "runs": len(sub),
                "ok": sum(bool(r.get("ok")) for r in sub),
                "no_score": sum(
                    bool(r.get("ok")) and not isinstance(r.get(RMS), float) for r in sub
                ),
                "success_rate": sum(bool(r.get("success")) for r in sub) / len(sub),
                "rms_median_m": _pct(rms, 50),
                "rms_p95_m": _pct(rms, 95),
            }
        )
    return out


#: The acquisition's unmet trim conditions (fish_controller.acquisition.unmet), in its order.
_TRIM_CONDITIONS = (
    acquisition.LEAD_IN,
    acquisition.FILLING,
    *acquisition.TRIM_CONDITIONS,
    acquisition.SHORT_HOLD,
)


def no_score_reason(row: Mapping[str, Any]) -> str:
    """Why a run that ran to the end has no tracking score, as a short label.

    From the run's ``stopped.message`` / ``guidance_end``: the acquisition's first unmet trim
    condition when the reference clock never started ("acquisition: cross-track error"), the
    divergence watch, or the start of another message.
    """
    msg = str(row.get("stopped.message") or row.get("guidance_end.message") or "")
    if "acquisition did not finish" in msg:
        for cond in _TRIM_CONDITIONS:
            if cond in msg:
                return f"acquisition: {cond}"
        return "acquisition: did not finish"
    if row.get("guidance_end.phase") == 2 or "divergence watch" in msg:
        return "the divergence watch fired"
    return msg[:60] or "no scored window (too little of the run after the clock started)"


def no_score_table(rows: Sequence[Mapping[str, Any]], axis: str | None) -> list[dict[str, Any]]:
    """Per :func:`no_score_reason`: the count of flown runs without a score, by ``axis``.

    Returns rows ``{"reason", "runs", "by": {axis value: count}}``, most frequent first.
    """
    flown = [r for r in rows if r.get("ok") and not isinstance(r.get(RMS), float)]
    values = sorted({str(r.get(axis)) for r in rows}) if axis else []
    table: dict[str, dict[str, Any]] = {}
    for r in flown:
        t = table.setdefault(no_score_reason(r), {"runs": 0, "by": dict.fromkeys(values, 0)})
        t["runs"] += 1
        if axis:
            t["by"][str(r.get(axis))] += 1
    return [{"reason": k, **v} for k, v in sorted(table.items(), key=lambda kv: -kv[1]["runs"])]


def _no_score_axis(rows: Sequence[Mapping[str, Any]]) -> str | None:
    """The axis the no-score table is broken down by: the disturbance strength if it varies."""
    axes = varying_axes(rows)
    return next((a for a in ("strength", "disturbance", "variant") if a in axes), None)


def varying_axes(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The axes that take more than one value in ``rows``."""
    return [a for a in AXIS_COLUMNS if len({str(r.get(a)) for r in rows}) > 1]


def worst_runs(rows: Sequence[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """The ``n`` worst: failed runs first, then the largest tracking RMS (:func:`badness`)."""
    return sorted(rows, key=badness, reverse=True)[:n]


def worst_flown(rows: Sequence[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """The ``n`` worst of the runs that ran to the end: no tracking score, then largest RMS.

    These get bags and ``fish-analyze`` reports. (A run refused before its first step has
    no bag to show; with :func:`worst_runs` a campaign with more than ``n`` refusals never
    re-ran a flown run for its bag.)
    """
    return worst_runs([r for r in rows if r.get("ok")], n)


def summary_worst(rows: Sequence[dict[str, Any]], n: int) -> list[dict[str, Any]]:
    """The summary's worst-runs table: the ``n`` worst flown runs, then up to ``n`` that raised."""
    return worst_flown(rows, n) + [r for r in rows if not r.get("ok")][:n]


def draw_figures(rows: Sequence[Mapping[str, Any]], fig_dir: Path, threshold: float) -> list[Path]:
    """Error distributions: RMS per value of each varying axis (box plots, log scale)."""
    import matplotlib  # lazy: only the summary draws

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for axis in varying_axes(rows) or ["controller"]:
        groups = axis_table(rows, axis)
        labels = [g[axis] for g in groups]
        data = [
            [
                1e3 * float(r[RMS])
                for r in rows
                if str(r.get(axis)) == lab and r.get("ok") and isinstance(r.get(RMS), float)
            ]
            for lab in labels
        ]
        if axis in ("path", "seed") or not any(data):
            continue
        fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(labels) + 2), 3.6))
        ax.boxplot([d if d else [math.nan] for d in data], showfliers=True)
        ax.set_xticks(range(1, len(labels) + 1), labels, rotation=30, ha="right")
        ax.axhline(1e3 * threshold, color="tab:red", lw=1, ls="--", label="success threshold")
        ax.set_yscale("log")
        ax.set_ylabel("tracking RMS, t >= 5 s [mm]")
        ax.set_title(f"tracking error by {axis}")
        ax.legend(loc="upper left", fontsize=8)
        fig.tight_layout()
        p = fig_dir / f"rms_by_{axis}.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    ok = [1e3 * float(r[RMS]) for r in rows if r.get("ok") and isinstance(r.get(RMS), float)]
    if ok:
        fig, ax = plt.subplots(figsize=(5.0, 3.4))
        edges = np.logspace(np.log10(max(min(ok), 1e-3)), np.log10(max(ok)) + 1e-9, 30)
        ax.hist(ok, bins=[float(b) for b in edges])
        ax.set_xscale("log")
        ax.axvline(1e3 * threshold, color="tab:red", lw=1, ls="--")
        ax.set_xlabel("tracking RMS, t >= 5 s [mm]")
        ax.set_ylabel("runs")
        ax.set_title("distribution of the tracking error (all runs)")
        fig.tight_layout()
        p = fig_dir / "rms_histogram.png"
        fig.savefig(p, dpi=110)
        plt.close(fig)
        paths.append(p)
    return paths


def reports_for(rows: Sequence[Mapping[str, Any]], out: Path) -> dict[str, str]:
    """``fish-analyze`` reports of the rows' kept bags: key -> report path (relative to out)."""
    made = {}
    for r in rows:
        bag = r.get("bag")
        if not bag or not (out / bag).is_dir():
            continue
        dest = out / "reports" / str(r["key"])
        try:
            res = analyze_bag(out / bag, dest)
        except Exception:  # a report is a convenience: the row stays
            continue
        made[str(r["key"])] = str(Path(res["report"]).relative_to(out))
    return made


def headline(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Success rate, median and p95 RMS per controller, and the totals."""
    return {
        "runs": len(rows),
        "ok": sum(bool(r.get("ok")) for r in rows),
        "success": sum(bool(r.get("success")) for r in rows),
        "per_controller": axis_table(rows, "controller"),
    }


def summary_markdown(
    camp: Campaign,
    rows: Sequence[Mapping[str, Any]],
    figures: Sequence[Path],
    worst: Sequence[Mapping[str, Any]],
    reports: Mapping[str, str],
    info: Mapping[str, Any],
    fig_prefix: str = "figures/",
) -> str:
    """The summary as Markdown (docs/results/campaign_<name>.md is this text)."""
    h = headline(rows)
    thr = {float(r["threshold_m"]) for r in rows if isinstance(r.get("threshold_m"), float)}
    lines = [
        f"# Campaign `{camp.name}`",
        "",
        camp.description.strip(),
        "",
        f"- runs: {h['runs']} ({h['ok']} ran to the end, {h['runs'] - h['ok']} failed); "
        f"success (tracking RMS t >= 5 s <= {100 * camp.rms_fraction:g} % of the body length"
        + (f" = {', '.join(f'{1e3 * t:.1f} mm' for t in sorted(thr))}" if thr else "")
        + f"): {h['success']} ({100 * h['success'] / max(1, h['runs']):.1f} %)",
    ]
    for k, v in info.items():
        lines.append(f"- {k}: {v}")
    for axis in ["controller", *[a for a in varying_axes(rows) if a not in ("controller",)]]:
        if axis in ("path", "seed"):
            continue
        lines += [
            "",
            f"## By {axis}",
            "",
            f"| {axis} | runs | ok | ok, no tracking score | success | median RMS [mm] "
            "| p95 RMS [mm] |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for g in axis_table(rows, axis):
            lines.append(
                f"| {g[axis]} | {g['runs']} | {g['ok']} | {g['no_score']} "
                f"| {100 * g['success_rate']:.0f} % | "
                f"{_mm(g['rms_median_m'])} | {_mm(g['rms_p95_m'])} |"
            )
    by_axis = _no_score_axis(rows)
    reasons = no_score_table(rows, by_axis)
    if reasons:
        values = list(reasons[0]["by"])
        lines += [
            "",
            "## Why flown runs have no tracking score",
            "",
            "The reference clock never started (the acquisition's first unmet trim condition at "
            "its timeout), or the run ended first (docs/campaigns.md)."
            + (f" By {by_axis}." if by_axis else ""),
            "",
            "| reason | runs |" + "".join(f" {by_axis} {v} |" for v in values),
            "|---|---:|" + "---:|" * len(values),
        ]
        for t in reasons:
            lines.append(
                f"| {t['reason']} | {t['runs']} |" + "".join(f" {t['by'][v]} |" for v in values)
            )
    if figures:
        lines += ["", "## Error distributions", ""]
        lines += [f"![{p.stem}]({fig_prefix}{p.name})" for p in figures]
    lines += [
        "",
        "## Worst runs",
        "",
        "| key | scenario | path | controller | variant | disturbance x strength | seed "
        "| RMS [mm] | error | bag | report |",
        "|---|---|---|---|---|---|---:|---:|---|---|---|",
    ]
    for r in worst:
        err = (str(r.get("error") or "")).replace("|", "/")[:80]
        rms = r.get(RMS)
        lines.append(
            f"| {r['key']} | {r.get('scenario')} | {r.get('path') or ''} | {r.get('controller')} "
            f"| {r.get('variant')} | {r.get('disturbance')} x {r.get('strength')} "
            f"| {r.get('seed')} | {_mm(rms if isinstance(rms, float) else None)} | {err} "
            f"| {r.get('bag') or '-'} | {reports.get(str(r['key']), '-')} |"
        )
    return "\n".join(lines) + "\n"


def summary_html(
    camp: Campaign,
    rows: Sequence[Mapping[str, Any]],
    figures: Sequence[Path],
    worst: Sequence[Mapping[str, Any]],
    reports: Mapping[str, str],
    info: Mapping[str, Any],
) -> str:
    """A self-contained HTML page (figures by relative link) with the same content."""
    e = html.escape
    h = headline(rows)
    parts = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>campaign {e(camp.name)}</title>",
        "<style>body{font-family:sans-serif;max-width:1100px;margin:auto}"
        "table{border-collapse:collapse}td,th{border:1px solid #ccc;padding:2px 6px}"
        "td.n{text-align:right}</style></head><body>",
        f"<h1>Campaign {e(camp.name)}</h1><p>{e(camp.description)}</p><ul>",
        f"<li>{h['runs']} runs, {h['ok']} ran to the end, {h['success']} successes "
        f"(tracking RMS &le; {100 * camp.rms_fraction:g} % of the body length)</li>",
    ]
    parts += [f"<li>{e(str(k))}: {e(str(v))}</li>" for k, v in info.items()]
    parts.append("</ul>")
    for axis in ["controller", *[a for a in varying_axes(rows) if a != "controller"]]:
        if axis in ("path", "seed"):
            continue
        parts.append(
            f"<h2>By {e(axis)}</h2><table><tr><th>{e(axis)}</th><th>runs</th><th>ok</th>"
            "<th>ok, no tracking score</th><th>success</th><th>median RMS [mm]</th>"
            "<th>p95 RMS [mm]</th></tr>"
        )
        for g in axis_table(rows, axis):
            parts.append(
                f"<tr><td>{e(g[axis])}</td><td class=n>{g['runs']}</td><td class=n>{g['ok']}"
                f"</td><td class=n>{g['no_score']}</td>"
                f"<td class=n>{100 * g['success_rate']:.0f} %</td>"
                f"<td class=n>{_mm(g['rms_median_m'])}</td><td class=n>{_mm(g['rms_p95_m'])}"
                "</td></tr>"
            )
        parts.append("</table>")
    by_axis = _no_score_axis(rows)
    reasons = no_score_table(rows, by_axis)
    if reasons:
        values = list(reasons[0]["by"])
        parts.append(
            "<h2>Why flown runs have no tracking score</h2><table><tr><th>reason</th>"
            "<th>runs</th>"
            + "".join(f"<th>{e(str(by_axis))} {e(v)}</th>" for v in values)
            + "</tr>"
        )
        for t in reasons:
            parts.append(
                f"<tr><td>{e(t['reason'])}</td><td class=n>{t['runs']}</td>"
                + "".join(f"<td class=n>{t['by'][v]}</td>" for v in values)
                + "</tr>"
            )
        parts.append("</table>")
    parts.append("<h2>Error distributions</h2>")
    parts += [f"<p><img src='figures/{e(p.name)}' alt='{e(p.stem)}'></p>" for p in figures]
    parts.append(
        "<h2>Worst runs</h2><table><tr><th>key</th><th>axes</th><th>RMS [mm]</th>"
        "<th>error</th><th>bag</th><th>report</th></tr>"
    )
    for r in worst:
        axes = ", ".join(f"{a}={r.get(a)}" for a in AXIS_COLUMNS if r.get(a) is not None)
        rms = r.get(RMS)
        bag = r.get("bag")
        rep = reports.get(str(r["key"]))
        parts.append(
            f"<tr><td>{e(str(r['key']))}</td><td>{e(axes)}</td>"
            f"<td class=n>{_mm(rms if isinstance(rms, float) else None)}</td>"
            f"<td>{e(str(r.get('error') or ''))}</td>"
            f"<td>{f'<a href={chr(39)}{e(bag)}{chr(39)}>bag</a>' if bag else '-'}</td>"
            f"<td>{f'<a href={chr(39)}{e(rep)}{chr(39)}>report</a>' if rep else '-'}</td></tr>"
        )
    parts.append("</table></body></html>")
    return "\n".join(parts)


def summarize(
    camp: Campaign,
    rows: Sequence[dict[str, Any]],
    out: Path,
    info: Mapping[str, Any],
    reports: Mapping[str, str] | None = None,
) -> dict[str, Path]:
    """Table, figures, HTML and Markdown summary into ``out``; the paths written."""
    written = write_table(rows, out)
    thr = [float(r["threshold_m"]) for r in rows if isinstance(r.get("threshold_m"), float)]
    figures = draw_figures(rows, out / "figures", thr[0] if thr else math.nan)
    worst = summary_worst(rows, int(camp.keep.get("worst", 5)) or 10)
    reports = dict(reports or {})
    (out / "summary.html").write_text(summary_html(camp, rows, figures, worst, reports, info))
    (out / "summary.md").write_text(summary_markdown(camp, rows, figures, worst, reports, info))
    (out / "summary.json").write_text(
        json.dumps(
            {"headline": headline(rows), "info": dict(info), "keys": [r["key"] for r in rows]},
            indent=2,
            default=str,
        )
    )
    return {
        "csv": written[0],
        "html": out / "summary.html",
        "md": out / "summary.md",
        **({"parquet": written[1]} if len(written) > 1 else {}),
    }


@dataclass
class CampaignResult:
    """What :func:`run_campaign` did."""

    rows: list[dict[str, Any]]
    paths: dict[str, Path]
    notes: list[str]
    wall_s: float


def run_campaign(
    camp: Campaign,
    out: Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    limit: int | None = None,
    engine: str = "core",
    runner: Runner | None = None,
    stream: Any = None,
    sample: int | None = None,
) -> CampaignResult:
    """Expand, run (resuming), re-run the worst runs for their bags, write table and summary."""
    stream = stream or sys.stderr
    t0 = time.perf_counter()
    exp = expand(camp, engine=engine, limit=limit, sample=sample)
    for note in exp.notes:
        print(f"fish-campaign: note: {note}", file=stream)
    print(
        f"campaign {camp.name}: {len(exp.specs)} runs"
        + (f" (sample of a {exp.grid_size}-point grid)" if len(exp.specs) < exp.grid_size else ""),
        file=stream,
    )
    out.mkdir(parents=True, exist_ok=True)
    store = Store(out)
    keep_failures = camp.keep["bags"] != "none"
    rows = run_specs(
        exp.specs,
        store,
        scheduler=scheduler,
        workers=workers,
        rms_fraction=camp.rms_fraction,
        runner=runner,
        stream=stream,
        keep_failures=keep_failures,
        max_bags=camp.keep.get("max_bags"),
    )
    wall = time.perf_counter() - t0
    # the worst runs get their bags (the core engine is deterministic: a re-run is the run)
    n_worst = int(camp.keep.get("worst", 5))
    by_key = {s.key: s for s in exp.specs}
    for r in worst_flown(rows, n_worst):
        if r.get("bag") or r["key"] not in by_key:
            continue
        spec = by_key[r["key"]]
        again = execute(
            RunSpec(**{**spec.__dict__, "keep_bag": True}),
            str(out),
            camp.rms_fraction,
            runner,
        )
        if again.get("bag"):
            r["bag"] = again["bag"]
            store.save(r)
    reports = reports_for(summary_worst(rows, n_worst), out)
    info = {
        "engine": engine,
        "software version": software_version(),
        "grid points": exp.grid_size,
        "wall time of this invocation": f"{wall:.0f} s",
        **{f"note {i + 1}": n for i, n in enumerate(exp.notes)},
    }
    paths = summarize(camp, rows, out, info, reports)
    return CampaignResult(rows=rows, paths=paths, notes=exp.notes, wall_s=wall)


def summarize_recorded(
    camp: Campaign,
    out: Path,
    *,
    engine: str = "core",
    limit: int | None = None,
    sample: int | None = None,
    stream: Any = None,
) -> CampaignResult:
    """The summary of the runs recorded so far in ``out``, running none (``--summary-only``).

    For a campaign still running, or stopped and not yet resumed: the table and the summary
    of every grid point that has a row, whichever source recorded it (the info names each
    source fingerprint and its count, and says how many grid points are still missing).
    """
    stream = stream or sys.stderr
    t0 = time.perf_counter()
    exp = expand(camp, engine=engine, limit=limit, sample=sample)
    done = Store(out).done()
    rows = [done[s.key] for s in exp.specs if s.key in done]
    if not rows:
        raise CampaignError(f"{out}: no recorded runs of campaign {camp.name} to summarise")
    sources: dict[str, int] = {}
    for r in rows:
        sources[str(r.get("source"))] = sources.get(str(r.get("source")), 0) + 1
    missing = len(exp.specs) - len(rows)
    print(
        f"campaign {camp.name}: {len(rows)} of {len(exp.specs)} runs recorded, {missing} "
        "still to run (summary only)",
        file=stream,
    )
    info = {
        "engine": engine,
        "software version": software_version(),
        "grid points": exp.grid_size,
        "recorded runs": f"{len(rows)} of {len(exp.specs)} (partial: {missing} still to run)"
        if missing
        else f"{len(rows)} of {len(exp.specs)}",
        "recorded by source": ", ".join(f"{k} ({n})" for k, n in sorted(sources.items())),
        **{f"note {i + 1}": n for i, n in enumerate(exp.notes)},
    }
    reports = reports_for(summary_worst(rows, int(camp.keep.get("worst", 5))), out)
    paths = summarize(camp, rows, out, info, reports)
    return CampaignResult(rows=rows, paths=paths, notes=exp.notes, wall_s=time.perf_counter() - t0)


def export_summary(camp: Campaign, out: Path, dest: Path) -> Path:
    """The summary of campaign output ``out`` as ``dest/campaign_<name>.md`` plus its figures.

    For docs/results/: figures copied as ``campaign_<name>_<figure>.png``, no bags (the
    worst runs' bag and report columns name paths inside ``out``).
    """
    summary = json.loads((out / "summary.json").read_text())
    done = Store(out).done()
    rows = [done[k] for k in summary.get("keys", sorted(done)) if k in done]  # the last run's
    if not rows:
        raise CampaignError(f"{out}: no recorded runs to summarise")
    dest.mkdir(parents=True, exist_ok=True)
    figures = []
    for p in sorted((out / "figures").glob("*.png")):
        target = dest / f"campaign_{camp.name}_{p.name}"
        shutil.copyfile(p, target)
        figures.append(target)
    info = summary.get("info", {})
    worst = summary_worst(rows, int(camp.keep.get("worst", 5)) or 10)
    reports = {
        str(r["key"]): f"reports/{r['key']}/report.html"
        for r in worst
        if (out / "reports" / str(r["key"]) / "report.html").is_file()
    }
    text = summary_markdown(camp, rows, [], worst, reports, info)
    text += "\n## Figures\n\n" + "\n".join(f"![{p.stem}]({p.name})" for p in figures) + "\n"
    text += (
        f"\nBag and report paths are inside the campaign's output directory; re-create it with "
        f"`fish-campaign {camp.name} --out DIR` (resumable).\n"
    )
    md = dest / f"campaign_{camp.name}.md"
    md.write_text(text)
    return md
