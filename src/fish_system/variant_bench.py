"""Fly the shipped paths on the variant fish, with and without identification (issue 11).

One row per (variant, controller, controller-side parameters, path): the core engine flies the
scenario with the variant as the plant (``plant_params_file``) and either the nominal
parameters on the controller side (no identification: the stability margin) or the ones
``fish-identify`` found for that variant (``params_file``, gains by the gain rule). Each row
holds the tracking figures of ``metrics.json``, a bias limit-cycle count, and the model
watch's verdict (fish_controller.model_watch) over the recorded estimate and fin command.
"""

from __future__ import annotations

import json
import os
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

import fish_controller.excitation as excitation
import fish_system.identify as identify
from fish_msgs_py import topics as T
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_plant.cache import source_fingerprint
from fish_plant.envelope import code_fingerprint, params_fingerprint
from fish_plant.params import FishParams, load_fish_params
from fish_system.bag import read_bag
from fish_system.closed_loop import retime_scenario
from fish_system.core_runner import run_core
from fish_system.identify import fit_agent_model, run_core_excitation, weighed_base
from fish_system.identify import write_params_file as write_identified
from fish_system.model_check import watch_bag
from fish_system.scenario import load_scenario, scenario_from_dict

#: m, body length of the fish (Table 1 l), the unit of the issue's targets.
BODY_LENGTH = 0.45


@dataclass
class BenchRow:
    """One flight (module docstring)."""

    variant: str
    deviation: float  # largest |factor - 1| of the variant
    controller: str
    side: str  # "nominal" (no identification) or "identified"
    path: str
    refused: str = ""  # the feasibility check's reason, if the run was refused
    rms_mm: float | None = None
    max_mm: float | None = None
    rms_bl_percent: float | None = None
    final_mm: float | None = None  # tracking error at the end of the run
    acquisition_s: float | None = None
    stopped: str = ""  # the guidance's own end (divergence watch, acquisition timeout)
    bias_swings_per_min: float | None = None
    watch_fired_s: float | None = None
    watch_message: str = ""
    #: peak e_x, e_psi, saturation, yaw drag error (model_watch)
    watch_peak: list[float] | None = None
    retime_factor: float | None = None  # --retime: the path flown this many times slower


def bias_swings_per_minute(t: np.ndarray, bias: np.ndarray, bias_max: float, t0: float) -> float:
    """Full swings of the bias between +-0.8 bias_max per minute after t0 (limit cycles)."""
    sel = t >= t0
    level = 0
    swings = 0
    for b in bias[sel]:
        if b > 0.8 * bias_max and level <= 0:
            swings += level < 0
            level = 1
        elif b < -0.8 * bias_max and level >= 0:
            swings += level > 0
            level = -1
    span = float(t[sel][-1] - t[sel][0]) if sel.sum() > 1 else 0.0
    return 60.0 * swings / span if span > 0 else 0.0


def identified_path(work: Path, name: str, plant: FishParams) -> Path:
    """Where the bench keeps ``plant``'s identified parameters under ``work``.

    The name carries the fingerprints of the variant's parameters and of the code that
    identifies it (fish_plant, the fit and the excitation programme), so a file left by
    another tree or another fish under the same name is never reused: it is identified again.
    """
    code = source_fingerprint(
        [Path(identify.__file__), Path(excitation.__file__)], code_fingerprint()
    )
    return work / "identified" / f"{name}-{params_fingerprint(plant)[:8]}-{code[:8]}.yaml"


def identify_variant(plant: FishParams, out: Path) -> Path:
    """Identify ``plant`` on the core engine (the shipped programme) into ``out``; returns it."""
    base = weighed_base(load_fish_params(), plant.mass, plant.izz)
    result = fit_agent_model([run_core_excitation(plant)], base, plant)
    return write_identified(out, result)


def fly(
    variant: str,
    plant_file: Path,
    deviation: float,
    controller: str,
    side: str,
    params_file: Path | None,
    path: str,
    duration: float,
    work: Path,
    start: str | None = None,
    retime: bool = False,
    without: tuple[str, ...] = (),
) -> BenchRow:
    """One flight of ``path`` (a shipped scenario) in the core engine; the bag is removed.

    ``start`` replaces the scenario's start mode (issue 9: "acquire" or "paper"). ``retime``:
    a path outside the controller side's envelope is flown slower, as ``fish-run --retime``
    does (the first stretch the feasibility check accepts; ``retime_factor``), instead of
    being refused: a slow or weak fish flies the shipped shapes at the speed it has.
    ``without`` removes the scenario's disturbance components of these types (a diagnostic:
    a bias that swings in the wave and not without it is forced by the wave, not a limit
    cycle of the loop).
    """
    row = BenchRow(variant, deviation, controller, side, path)
    scenario = load_scenario(path).with_overrides(
        duration=duration,
        controller=controller,
        params_file=params_file,
        plant_params_file=plant_file,
    )
    if start is not None or without:
        d = scenario.to_dict()
        if start is not None:
            d["start"] = start
        d["disturbances"] = [c for c in d["disturbances"] if c.get("type") not in without]
        scenario = scenario_from_dict(d, scenario.path)
    # the process id keeps two benches on the same work directory out of each other's bags
    out = work / f"{variant}__{controller}__{side}__{path}__{os.getpid()}"
    if out.exists():
        shutil.rmtree(out)
    try:
        if retime:
            scenario, row.retime_factor = retime_scenario(scenario)
        m = run_core(scenario, out, progress=False)
    except (InfeasibleTrajectoryError, FishConfigError) as exc:
        row.refused = str(exc)
        return row
    try:
        rms = m.get("tracking_rms_m")
        row.rms_mm = None if rms is None else 1000.0 * float(rms)
        mx = m.get("tracking_max_m")
        row.max_mm = None if mx is None else 1000.0 * float(mx)
        row.rms_bl_percent = None if rms is None else 100.0 * float(rms) / BODY_LENGTH
        final = m.get("tracking_final_m")
        row.final_mm = None if final is None else 1000.0 * float(final)
        row.acquisition_s = m.get("acquisition_time_s")
        stopped = m.get("stopped")
        row.stopped = "" if not stopped else str(stopped.get("message", stopped))
        bag = read_bag(out)
        fin = bag[T.FIN.name]
        params = scenario.fish_params()
        t0 = float(row.acquisition_s or 0.0)
        row.bias_swings_per_min = bias_swings_per_minute(fin["t"], fin["y"], params.bias_max, t0)
        state = watch_bag(bag, params)
        if state is not None:
            row.watch_fired_s = state.fired_at
            row.watch_message = state.message
            row.watch_peak = [float(x) for x in state.peak]
    finally:
        shutil.rmtree(out, ignore_errors=True)
    return row


def format_rows(rows: list[BenchRow]) -> str:
    """The rows as a fixed-width table."""
    head = (
        f"{'variant':<13} {'dev':>4} {'controller':<9} {'side':<10} {'path':<10} "
        f"{'RMS mm':>7} {'%BL':>5} {'max mm':>7} {'final':>6} {'acq s':>6} {'swing/min':>9} "
        f"{'watch s':>7} {'peak x/psi/sat/drag':>19}  note"
    )
    out = [head]

    def f(v: float | None, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    for r in rows:
        note = r.refused[:70] or r.stopped[:70]
        if r.retime_factor is not None:
            note = f"retimed x{r.retime_factor:g} " + note
        peak = "/".join(f"{x:.2f}" for x in r.watch_peak) if r.watch_peak else "-"
        out.append(
            f"{r.variant:<13} {r.deviation:4.1f} {r.controller:<9} {r.side:<10} {r.path:<10} "
            f"{f(r.rms_mm, '7.1f')} {f(r.rms_bl_percent, '5.1f')} {f(r.max_mm, '7.1f')} "
            f"{f(r.final_mm, '6.1f')} "
            f"{f(r.acquisition_s, '6.1f')} {f(r.bias_swings_per_min, '9.1f')} "
            f"{f(r.watch_fired_s, '7.1f')} {peak}  {note}"
        )
    return "\n".join(out)


def rows_json(rows: list[BenchRow]) -> str:
    """The rows as JSON lines."""
    return "\n".join(json.dumps(asdict(r)) for r in rows)


def load_rows(path: Path) -> list[dict[str, Any]]:
    """Rows written by :func:`rows_json`."""
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


__all__ = [
    "BODY_LENGTH",
    "BenchRow",
    "bias_swings_per_minute",
    "fly",
    "format_rows",
    "identify_variant",
    "load_rows",
    "rows_json",
]
