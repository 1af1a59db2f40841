"""`fish-compare`: every controller on every scenario, same seed and disturbances.

The paper's comparison (Figs. 12-14) and its ablations (Figs. 4-5):

  fish-compare [--controllers dob_asmc,asmc,...] [--scenarios sine,spiral,cloverleaf]
               [--engine core] [--out DIR] [--workers 2] [--duration S] [--seed N]
               [--no-ablations] [--switch-time 15] [--ablation-scenario sine]

Writes into ``--out`` (default ``bags/<date-time>_compare``):

- ``results.csv`` and ``results.md``: one row per (scenario, controller) with the metrics of
  :func:`fish_system.metrics.compute_metrics` (steady state t >= 5 s) and the controller's
  compute time per step; ``results.md`` adds the ranking per scenario, where it differs from the
  paper's claim DOB-ASMC < DOB-MPC < DOB-PID < (PID, SMC), the two ablations and the wall time;
- ``summary.json``: the same numbers;
- ``fig12_sine.png``, ``fig13_spiral.png``, ``fig14_cloverleaf.png`` (Figs. 12-14: every
  controller's path over the reference with a zoom inset, and the tracking error over time;
  another scenario gives ``fig_<name>.png``);
- ``fig04_observer_ablation.png`` (Fig. 4): dob_asmc with the observer switched on at
  ``--switch-time`` against the same run with the observer on from 0 and off throughout;
- ``fig05_smc_vs_asmc.png`` (Fig. 5): the disturbance switched on at ``--switch-time``,
  dob_smc against dob_asmc;
- ``runs/<scenario>__<controller>/``: the bag and metrics.json of every run.

Every run of a scenario uses the scenario's seed (or ``--seed``), so all controllers meet the
same waves and currents. Runs go to a pool of ``--workers`` processes (default 2: this
machine's cores). ``--engine core`` runs in-process; ``inprocess`` and ``processes`` go
through the runner the orchestrator hands in (``launch_scripts.graph_runner``, one run at a
time).

Exit codes: 0 all runs done; 1 some run failed (its row says why); 2 bad option (unknown
controller or scenario, output directory not empty).
"""

from __future__ import annotations

import csv
import datetime as _dt
import json
import sys
import time
import traceback
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fish_controller.registry import CONTROLLERS
from fish_msgs_py import topics as T
from fish_msgs_py.errors import FishConfigError
from fish_system.analysis import plot_trajectories
from fish_system.bag import BagData, read_bag
from fish_system.core_runner import run_core
from fish_system.metrics import (
    LATE_FROM,
    SCORED_WINDOW,
    STEADY_FROM,
    after_switch_from,
    reduction_pct,
    reference_clock,
    tracking_error,
)
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict

#: All seven controllers, the paper's first (default of --controllers).
DEFAULT_CONTROLLERS = ("dob_asmc", "asmc", "dob_mpc", "dob_smc", "dob_pid", "smc", "pid")
#: The scored scenarios (default of --scenarios): the paper's three paths and the offshore
#: disturbances of issue 10.
DEFAULT_SCENARIOS = ("sine", "spiral", "cloverleaf", "offshore")
#: Length of every run [s] (issue 10: 60 s; the surge and lateral time constants are ~4.5 s).
DEFAULT_DURATION = 60.0
#: The observer every controller with an observer uses (issue 10: the same one for all; the
#: paper's first-order NDO stays reachable with ``--observer paper``).
DEFAULT_OBSERVER = "internal_model"
#: Scenario of the ablations (Figs. 4 and 5; issue 10: the offshore scenario).
DEFAULT_ABLATION_SCENARIO = "offshore"
#: Paper figure number of a scenario's comparison figure (Figs. 12-14).
FIGURE_NUMBERS = {"sine": 12, "spiral": 13, "cloverleaf": 14}
#: The paper's claimed order, best first (Section 4, Figs. 12-14); PID and SMC tie for last.
PAPER_ORDER = ("dob_asmc", "dob_mpc", "dob_pid", ("pid", "smc"))
#: Pairs (better, worse) that the paper's claim implies.
PAPER_PAIRS = (
    ("dob_asmc", "dob_mpc"),
    ("dob_mpc", "dob_pid"),
    ("dob_pid", "pid"),
    ("dob_pid", "smc"),
)
#: The paper's reductions of the steady-state tracking error (Section 4): Fig. 4 (observer),
#: Fig. 5 (inverse SMC with observer vs conventional SMC with observer).
PAPER_REDUCTION = {"fig4": 95.6, "fig5": 82.3}
#: Switch time of the ablations [s] (the paper's Fig. 4 switches the observer on at 15 s).
SWITCH_TIME = 15.0
#: observer.enabled_from that keeps the observer off for any run length [s].
NEVER = 1.0e9
#: Labels in the figures.
LABELS = {
    "dob_asmc": "DOB-ASMC",
    "asmc": "ASMC",
    "dob_mpc": "DOB-MPC",
    "dob_smc": "DOB-SMC",
    "dob_pid": "DOB-PID",
    "smc": "SMC",
    "pid": "PID",
}
#: Controllers that use the NDO (the others have no observer error to report).
OBSERVER_KINDS = ("dob_asmc", "dob_mpc", "dob_smc", "dob_pid")

#: Table columns: (key in CSV and summary.json, header in Markdown, format).
COLUMNS: tuple[tuple[str, str, str], ...] = (
    ("scenario", "scenario", "s"),
    ("controller", "controller", "s"),
    ("acq_s", "acquisition [s]", ".2f"),
    (
        "win_rms_mm",
        f"RMS clock {STEADY_FROM:g}-{STEADY_FROM + SCORED_WINDOW:g} s [mm]",
        ".2f",
    ),
    ("rms_mm", "RMS error [mm]", ".2f"),
    ("max_mm", "max error [mm]", ".2f"),
    ("late_rms_mm", f"RMS t >= {LATE_FROM:g} s [mm]", ".2f"),
    ("settling_s", "settling [s]", ".2f"),
    ("obs_fx_mN", "NDO RMS err Fx [mN]", ".2f"),
    ("obs_fy_mN", "NDO RMS err Fy [mN]", ".2f"),
    ("obs_tz_mNm", "NDO RMS err Tz [mN m]", ".3f"),
    ("effort_N2s", "effort [N^2 s]", ".4f"),
    ("freq_sat_pct", "f saturated [%]", ".1f"),
    ("bias_sat_pct", "bias saturated [%]", ".1f"),
    ("chatter_per_s", "bias reversals [1/s]", ".2f"),
    ("ctrl_ms", "control step mean [ms]", ".3f"),
    ("ctrl_p99_ms", "control step p99 [ms]", ".2f"),
    ("ctrl_max_ms", "control step max [ms]", ".2f"),
    ("over_period_pct", "steps over one period [%]", ".2f"),
    ("solve_ms", "QP solve mean [ms]", ".3f"),
    ("solve_max_ms", "QP solve max [ms]", ".2f"),
    ("wall_s", "run wall [s]", ".1f"),
    ("ended", "ended early", "s"),
    ("error", "error", "s"),
)


class CompareError(FishConfigError):
    """A bad option of fish-compare (the message names it)."""


@dataclass(frozen=True)
class Job:
    """One run: a validated scenario (controller set), its directory name and its role."""

    name: str
    scenario: Scenario
    role: str  # "table", "fig4_switch", "fig4_off", "fig4_on", "fig5_smc", "fig5_asmc"


# ---------------------------------------------------------------------------------------------
# jobs
# ---------------------------------------------------------------------------------------------
def _known_controllers() -> tuple[str, ...]:

    return tuple(CONTROLLERS)


def parse_list(text: str | Sequence[str], what: str) -> list[str]:
    """The names of a comma-separated option (CompareError if empty or with a repeat)."""
    items = text.split(",") if isinstance(text, str) else list(text)
    out = [s.strip() for s in items if s.strip()]
    if not out:
        raise CompareError(f"--{what}: empty list")
    dup = sorted({s for s in out if out.count(s) > 1})
    if dup:
        raise CompareError(f"--{what}: {dup} given twice")
    return out


def check_controllers(controllers: Sequence[str]) -> None:
    """FishConfigError naming every unknown controller and the known ones."""
    known = _known_controllers()
    bad = [c for c in controllers if c not in known]
    if bad:
        raise CompareError(f"unknown controller(s) {bad}; known: {list(known)}")


def with_start(scenario: Scenario, start: str | None) -> Scenario:
    """The scenario with its ``start`` mode set (None keeps the scenario's own).

    One start for every run keeps the comparison fair: ``acquire`` (issue 9's acquisition,
    scored from the reference clock) or ``paper`` (the clock from t = 0).
    """
    if start is None or start == scenario.start:
        return scenario
    d = scenario.to_dict()
    d["start"] = start
    return scenario_from_dict(d, scenario.path)


def with_observer(scenario: Scenario, kind: str | None, fin_phase: bool | None = None) -> Scenario:
    """The scenario with ``observer.kind`` set (None keeps the scenario's own observer).

    Every controller that uses an observer then gets this same observer (its frequencies and
    bandwidth as the scenario gives them), so the comparison is fair. ``fin_phase`` (None:
    the scenario's own) sets the internal model's tail-phase fin (docs/design.md 5a).
    """
    if kind is None and fin_phase is None:
        return scenario
    d = scenario.to_dict()
    if kind is not None:
        d["observer"]["kind"] = kind
    if fin_phase is not None:
        d["observer"]["fin_phase"] = bool(fin_phase)
    return scenario_from_dict(d, scenario.path)


def acquisition_timeout(duration: float) -> float:
    """The acquisition's time limit in a run of ``duration`` [s] (issue 10's fixed window).

    The run must still hold the whole scoring window after the clock starts:
    ``duration - STEADY_FROM - SCORED_WINDOW`` (30 s of a 60 s run). A controller that has
    not acquired by then is reported as never acquiring (its run ends with the reason).
    """
    return max(duration - STEADY_FROM - SCORED_WINDOW, 0.0)


def _with(
    scenario: Scenario, controller: str, duration: float | None, seed: int | None, edit: Any = None
) -> Scenario:
    s = scenario.with_overrides(duration=duration, seed=seed, controller=controller)
    d = s.to_dict()  # (the scenario's shared guidance gains survive the change of law)
    if d.get("start", "acquire") == "acquire":  # the fixed window must fit (issue 10)
        d["controller"]["gains"] = {
            **d["controller"]["gains"],
            "acq_timeout": acquisition_timeout(float(d["duration"])),
        }
    if edit is not None:
        edit(d)
    return scenario_from_dict(d, s.path)


def build_jobs(
    controllers: Sequence[str],
    scenarios: Sequence[Scenario],
    duration: float | None = None,
    seed: int | None = None,
    ablations: bool = True,
    ablation_scenario: Scenario | None = None,
    switch_time: float = SWITCH_TIME,
) -> list[Job]:
    """The table's runs, then the ablations' (Fig. 4: three dob_asmc runs; Fig. 5: two)."""
    jobs = [
        Job(f"{s.name}__{c}", _with(s, c, duration, seed), "table")
        for s in scenarios
        for c in controllers
    ]
    if not ablations:
        return jobs
    base = ablation_scenario if ablation_scenario is not None else scenarios[0]
    length = duration if duration is not None else base.duration
    if after_switch_from(switch_time) >= length:
        raise CompareError(
            f"--switch-time {switch_time:g} s leaves no steady window (needs {STEADY_FROM:g} s)"
            f" before the end of the {length:g} s ablation run; shorten it or use "
            "--no-ablations"
        )

    def observer_from(t: float) -> Any:
        def edit(d: dict[str, Any]) -> None:
            d["observer"]["enabled_from"] = t

        return edit

    b = base.name
    jobs += [
        Job(
            f"fig4_{b}__observer_on_at_{switch_time:g}s",
            _with(base, "dob_asmc", duration, seed, observer_from(switch_time)),
            "fig4_switch",
        ),
        Job(
            f"fig4_{b}__observer_off",
            _with(base, "dob_asmc", duration, seed, observer_from(NEVER)),
            "fig4_off",
        ),
    ]
    if not any(
        j.role == "table" and j.scenario.name == b and j.scenario.controller == "dob_asmc"
        for j in jobs
    ):
        jobs.append(
            Job(
                f"fig4_{b}__observer_on",
                _with(base, "dob_asmc", duration, seed, observer_from(0.0)),
                "fig4_on",
            )
        )
    for kind, role in (("dob_smc", "fig5_smc"), ("dob_asmc", "fig5_asmc")):
        if not any(
            j.role == "table" and j.scenario.name == b and j.scenario.controller == kind
            for j in jobs
        ):  # Fig. 5: the same disturbances throughout; the table's run when it has one
            jobs.append(Job(f"fig5_{b}__{kind}", _with(base, kind, duration, seed), role))
    return jobs


# ---------------------------------------------------------------------------------------------
# running
# ---------------------------------------------------------------------------------------------
#: Runs one scenario into a bag directory and returns its metrics (``run_core`` by default;
#: the orchestrator hands in its graph engines, ``launch_scripts.graph_runner.scenario_runner``).
Runner = Callable[[Scenario, Path], dict[str, Any]]


def run_core_quiet(scenario: Scenario, out: Path) -> dict[str, Any]:
    """The core engine without progress lines (the default :data:`Runner`)."""
    return run_core(scenario, out, progress=False)


def run_job(job: Job, runs_dir: Path, runner: Runner = run_core_quiet) -> dict[str, Any]:
    """Run one job into runs_dir/job.name; the metrics, or {"error": ...} if it failed."""
    out = runs_dir / job.name
    t0 = time.perf_counter()
    try:
        metrics = runner(job.scenario, out)
        metrics["error"] = None
    except Exception as exc:  # one failed run must not stop the comparison
        metrics = {
            "error": f"{type(exc).__name__}: {exc}",
            "traceback": traceback.format_exc(limit=4),
        }
    metrics["job"] = job.name
    metrics["role"] = job.role
    metrics["scenario"] = job.scenario.name
    metrics["controller"] = job.scenario.controller
    metrics["job_wall_s"] = time.perf_counter() - t0
    return metrics


def run_jobs(
    jobs: Sequence[Job],
    runs_dir: Path,
    runner: Runner | None = None,
    workers: int = 2,
    stream: Any = None,
) -> list[dict[str, Any]]:
    """All jobs (slowest first), returned in job order.

    ``workers`` core runs at a time, or one at a time through ``runner`` (a graph engine).
    """
    stream = stream or sys.stderr
    runs_dir.mkdir(parents=True, exist_ok=True)

    def cost(job: Job) -> float:  # the MPC is the slow one: start it first
        return job.scenario.duration * (6.0 if job.scenario.controller == "dob_mpc" else 1.0)

    order = sorted(range(len(jobs)), key=lambda i: -cost(jobs[i]))
    results: list[dict[str, Any] | None] = [None] * len(jobs)

    def report(i: int, m: dict[str, Any]) -> None:
        done = sum(r is not None for r in results)
        rms = m.get("tracking_rms_m")
        what = (
            m["error"]
            if m.get("error")
            else (f"RMS {1e3 * rms:.2f} mm" if rms is not None else "no tracking error")
        )
        print(
            f"  [{done}/{len(jobs)}] {jobs[i].name}: {what} ({m['job_wall_s']:.1f} s)",
            file=stream,
            flush=True,
        )

    if runner is not None or workers <= 1:
        for i in order:
            results[i] = run_job(jobs[i], runs_dir, runner or run_core_quiet)
            report(i, results[i])  # type: ignore[arg-type]
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            futures = {pool.submit(run_job, jobs[i], runs_dir): i for i in order}
            for fut, i in futures.items():
                results[i] = fut.result()
                report(i, results[i])  # type: ignore[arg-type]
    return [r for r in results if r is not None]


# ---------------------------------------------------------------------------------------------
# tables
# ---------------------------------------------------------------------------------------------
def _mm(v: Any) -> float | None:
    return None if v is None else 1e3 * float(v)


def table_row(m: Mapping[str, Any]) -> dict[str, Any]:
    """One row of the table from a run's metrics (None where a value does not apply)."""
    obs = m.get("observer") or {}
    uses_obs = m.get("controller") in OBSERVER_KINDS

    def obs_err(axis: str) -> float | None:
        v = (obs.get(axis) or {}).get("rms_error")
        return None if (v is None or not uses_obs) else 1e3 * float(v)

    def pct(v: Any) -> float | None:
        return None if v is None else 100.0 * float(v)

    stopped = m.get("stopped") or {}
    return {
        "scenario": m.get("scenario"),
        "controller": m.get("controller"),
        "acq_s": m.get("acquisition_time_s"),
        "win_rms_mm": _mm(m.get("tracking_rms_window_m")),
        "ended": stopped.get("message"),
        "rms_mm": _mm(m.get("tracking_rms_m")),
        "max_mm": _mm(m.get("tracking_max_m")),
        "late_rms_mm": _mm(m.get("tracking_rms_late_m")),
        "settling_s": m.get("settling_time_s"),
        "obs_fx_mN": obs_err("fx"),
        "obs_fy_mN": obs_err("fy"),
        "obs_tz_mNm": obs_err("tz"),
        "effort_N2s": m.get("control_effort"),
        "freq_sat_pct": pct(m.get("freq_saturated_fraction")),
        "bias_sat_pct": pct(m.get("bias_saturated_fraction")),
        "chatter_per_s": m.get("bias_reversals_per_s"),
        "ctrl_ms": m.get("controller_time_mean_ms"),
        "ctrl_p99_ms": m.get("controller_time_p99_ms"),
        "ctrl_max_ms": m.get("controller_time_max_ms"),
        "over_period_pct": pct(m.get("controller_over_period_fraction")),
        "solve_ms": m.get("solve_time_mean_ms"),
        "solve_max_ms": m.get("solve_time_max_ms"),
        "wall_s": m.get("wall_time_s", m.get("job_wall_s")),
        "error": m.get("error"),
    }


def _cell(v: Any, fmt: str, missing: str = "-") -> str:
    if v is None:
        return missing
    if fmt == "s":
        return str(v)
    return format(float(v), fmt)


def write_csv(rows: Sequence[Mapping[str, Any]], path: Path) -> None:
    """``results.csv``: one line per row, the columns of :data:`COLUMNS` (empty for None)."""
    with path.open("w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow([c[0] for c in COLUMNS])
        for r in rows:
            w.writerow(["" if r.get(k) is None else r.get(k) for k, _, _ in COLUMNS])


def markdown_table(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """The lines of the Markdown table.

    The error and early-end columns only where some run has one; an acquisition that never
    finished shows ``never``.
    """
    cols = [c for c in COLUMNS if c[0] not in ("error", "ended") or any(r.get(c[0]) for r in rows)]
    lines = [
        "| " + " | ".join(c[1] for c in cols) + " |",
        "|" + "|".join("---" if c[2] == "s" else "---:" for c in cols) + "|",
    ]
    for r in rows:
        cells = []
        for k, _, fmt in cols:
            v = r.get(k)
            never = (k == "settling_s" and v is None and r.get("rms_mm") is not None) or (
                k == "acq_s" and v is None and not r.get("error")
            )
            cells.append("never" if never else _cell(v, fmt))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def ranking(rows: Sequence[Mapping[str, Any]], key: str = "win_rms_mm") -> dict[str, list[str]]:
    """Controllers per scenario with a score ``key``, best (lowest) first.

    ``key`` is by default the RMS error over the fixed window. Runs without it (failed, or the
    acquisition never finished) are not ranked: :func:`unranked` lists them.
    """
    out: dict[str, list[str]] = {}
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        rs = [r for r in rows if r["scenario"] == scen and r.get(key) is not None]
        rs.sort(key=lambda r: r[key])
        out[scen] = [r["controller"] for r in rs]
    return out


def unranked(rows: Sequence[Mapping[str, Any]], key: str = "win_rms_mm") -> dict[str, list[str]]:
    """Controllers per scenario without a score ``key`` (failed or never acquired)."""
    out: dict[str, list[str]] = {}
    for scen in dict.fromkeys(r["scenario"] for r in rows):
        out[scen] = [r["controller"] for r in rows if r["scenario"] == scen and r.get(key) is None]
    return out


def paper_differences(order: Sequence[str]) -> list[str]:
    """Where an order (best first) contradicts the paper's claimed pairs."""
    pos = {c: i for i, c in enumerate(order)}
    diffs = []
    for better, worse in PAPER_PAIRS:
        if better in pos and worse in pos and pos[better] > pos[worse]:
            diffs.append(f"{LABELS[worse]} beats {LABELS[better]}")
    return diffs


# ---------------------------------------------------------------------------------------------
# ablations
# ---------------------------------------------------------------------------------------------
def error_series(data: BagData) -> tuple[np.ndarray, np.ndarray]:
    """``(t, |p - p_d|)`` of a bag [s, m]: :func:`fish_system.metrics.tracking_error`.

    Raises:
        CompareError: the bag lacks the pose or the reference pose (the message names it).
    """
    e = tracking_error(data)
    if e is None:
        raise CompareError(
            f"bag {data.path} has no tracking error: needs {T.POSE.name} and {T.REF_POSE.name}"
        )
    return e.t, e.norm


def ablations(
    results: Sequence[Mapping[str, Any]], runs_dir: Path, switch_time: float
) -> dict[str, Any]:
    """The reductions of Figs. 4 and 5 over the fixed scoring window (issue 10).

    Every run starts by acquisition, so the scores are RMS errors over the same span of each
    run's own reference clock (``tracking_rms_window_m``), not over a span of absolute time.
    Fig. 4: DOB-ASMC with the observer on from 0 against off throughout (the run with the
    observer switched on at ``switch_time`` is drawn, not scored: with the acquisition start
    its switch falls at a different clock time for each run). Fig. 5: DOB-ASMC against
    DOB-SMC on the same disturbances (the table's runs of the ablation scenario when there).

    Args:
        results: every job's metrics (:func:`run_jobs`).
        runs_dir: where the jobs' bags are (unused; kept for the runner's signature).
        switch_time: the drawn switch time [s].

    Returns:
        ``switch_time_s``, ``window_s`` and per figure the window RMS [mm], the acquisition
        times [s], the reductions [%] and the jobs.
    """
    del runs_dir
    by_role = {m["role"]: m for m in results if m.get("error") is None}
    sw = by_role.get("fig4_switch") or by_role.get("fig4_off")
    base = sw["scenario"] if sw is not None else None

    def table(controller: str) -> Mapping[str, Any] | None:
        return next(
            (
                m
                for m in results
                if m["role"] == "table"
                and m.get("error") is None
                and m["scenario"] == base
                and m["controller"] == controller
            ),
            None,
        )

    runs = {
        "switch": by_role.get("fig4_switch"),
        "off": by_role.get("fig4_off"),
        "on": by_role.get("fig4_on") or table("dob_asmc"),
        "smc": by_role.get("fig5_smc") or table("dob_smc"),
        "asmc": by_role.get("fig5_asmc") or table("dob_asmc"),
    }
    rms = {k: (None if m is None else m.get("tracking_rms_window_m")) for k, m in runs.items()}
    acq = {k: (None if m is None else m.get("acquisition_time_s")) for k, m in runs.items()}
    out: dict[str, Any] = {
        "switch_time_s": switch_time,
        "window_s": [STEADY_FROM, STEADY_FROM + SCORED_WINDOW],
        "scenario": base,
    }
    out["fig4"] = {
        "rms_mm": {k: _mm(rms[k]) for k in ("switch", "off", "on")},
        "acquisition_s": {k: acq[k] for k in ("switch", "off", "on")},
        "reduction_pct": reduction_pct(rms["on"], rms["off"]),
        "paper_pct": PAPER_REDUCTION["fig4"],
        "runs": {
            k: (m["job"] if m else None) for k, m in runs.items() if k in ("switch", "off", "on")
        },
    }
    out["fig5"] = {
        "rms_mm": {k: _mm(rms[k]) for k in ("smc", "asmc")},
        "acquisition_s": {k: acq[k] for k in ("smc", "asmc")},
        "reduction_pct": reduction_pct(rms["asmc"], rms["smc"]),
        "paper_pct": PAPER_REDUCTION["fig5"],
        "runs": {k: (m["job"] if m else None) for k, m in runs.items() if k in ("smc", "asmc")},
    }
    return out


# ---------------------------------------------------------------------------------------------
# figures
# ---------------------------------------------------------------------------------------------
def _figure(width: float, height: float) -> tuple[Any, Any, Any]:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width, height), dpi=100)
    FigureCanvasAgg(fig)
    gs = fig.add_gridspec(1, 2, width_ratios=(1.25, 1.0))
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.1, top=0.9, wspace=0.22)
    return fig, fig.add_subplot(gs[0]), fig.add_subplot(gs[1])


def draw_comparison(
    path: Path, title: str, bags: Mapping[str, Path], switch_time: float | None = None
) -> None:
    """Paths (with inset) on the left, tracking error over time on the right.

    Args:
        path: the PNG to write.
        title: the figure's title.
        bags: label -> bag directory, one curve each.
        switch_time: a dotted line at the ablation's switch [s], if given.
    """
    fig, ax_xy, ax_e = _figure(13.0, 5.5)
    runs = {label: read_bag(p) for label, p in bags.items()}
    plot_trajectories(ax_xy, runs)
    for i, (label, data) in enumerate(runs.items()):
        t, e = error_series(data)
        ax_e.plot(t, 1e3 * e, color=f"C{i % 10}", lw=1.0, label=label)
        t_clock = reference_clock(data)  # each run's scored window starts at its own clock
        if t_clock is not None:
            ax_e.axvline(t_clock + STEADY_FROM, color=f"C{i % 10}", ls="--", lw=0.8, alpha=0.6)
    if switch_time is not None:
        ax_e.axvline(switch_time, color="0.4", ls=":", lw=1.0)
    ax_e.set_yscale("log")
    ax_e.set_xlabel("t [s]")
    ax_e.set_ylabel("|p - p_d| [mm]")
    ax_e.grid(True, which="both", alpha=0.3)
    ax_e.legend(fontsize=8)
    fig.suptitle(title)
    fig.savefig(path)


def figure_name(scenario: str) -> str:
    """The comparison figure's file: ``fig12_sine.png`` ... or ``fig_<scenario>.png``."""
    n = FIGURE_NUMBERS.get(scenario)
    return f"fig{n}_{scenario}.png" if n else f"fig_{scenario}.png"


def draw_figures(
    results: Sequence[Mapping[str, Any]], runs_dir: Path, out: Path, abl: Mapping[str, Any] | None
) -> list[str]:
    """All PNGs; returns their file names."""
    files = []
    ok = [m for m in results if m.get("error") is None]
    for scen in dict.fromkeys(m["scenario"] for m in ok if m["role"] == "table"):
        bags = {
            LABELS.get(m["controller"], m["controller"]): runs_dir / m["job"]
            for m in ok
            if m["role"] == "table" and m["scenario"] == scen
        }
        name = figure_name(scen)
        n = FIGURE_NUMBERS.get(scen)
        prefix = f"Fig. {n}: " if n else ""
        draw_comparison(
            out / name, f"{prefix}{scen}: all controllers (same seed and disturbances)", bags
        )
        files.append(name)
    if abl:
        sw = abl["switch_time_s"]
        f4, f5 = abl["fig4"]["runs"], abl["fig5"]["runs"]
        ablation_figures = (
            (
                "fig04_observer_ablation.png",
                f"Fig. 4: DOB-ASMC, observer switched on at {sw:g} s",
                (
                    (f"observer on at {sw:g} s", f4["switch"]),
                    ("observer off", f4["off"]),
                    ("observer on from 0 s", f4["on"]),
                ),
            ),
            (
                "fig05_smc_vs_asmc.png",
                "Fig. 5: DOB-SMC against DOB-ASMC, same disturbances throughout",
                (("DOB-SMC", f5["smc"]), ("DOB-ASMC", f5["asmc"])),
            ),
        )
        for name, title, labelled in ablation_figures:
            bags = {label: runs_dir / job for label, job in labelled if job}
            if bags:
                draw_comparison(out / name, title, bags, sw if name.startswith("fig04") else None)
                files.append(name)
    return files


# ---------------------------------------------------------------------------------------------
# report
# ---------------------------------------------------------------------------------------------
def _pct(v: float | None) -> str:
    return "n/a" if v is None else f"{v:.1f} %"


def report_markdown(
    rows: Sequence[Mapping[str, Any]],
    ranks: Mapping[str, list[str]],
    abl: Mapping[str, Any] | None,
    info: Mapping[str, Any],
) -> str:
    """``results.md``: the table, the ranking against the paper's, the ablations, figures."""
    lines = [
        "# fish-compare results",
        "",
        f"Engine {info['engine']}, {info['workers']} worker(s), seed "
        f"{info['seed'] if info['seed'] is not None else 'of each scenario'}; wall time "
        f"{info['wall_s']:.1f} s for {info['runs']} runs.",
        "",
        f"Steady state: t >= {STEADY_FROM:g} s. Effort: integral of Fx^2 + Fy^2 of the "
        "requested wrench. Bias reversals: sign changes of the bias rate per second "
        "(chattering). Control step: wall time of the controller block per control step "
        "(10 ms at 100 Hz); steps over one period: those that took longer (a late command in "
        "real time); QP solve: the MPC's linearisation, QP update and OSQP solve.",
        "",
        "## Table",
        "",
        *markdown_table(rows),
        "",
        f"Every run starts by acquisition (its time is the acquisition column; `never`: not "
        f"within {acquisition_timeout(DEFAULT_DURATION):g} s of a {DEFAULT_DURATION:g} s run) "
        f"and is scored over the same fixed window of its reference clock, "
        f"{STEADY_FROM:g}-{STEADY_FROM + SCORED_WINDOW:g} s (the RMS clock column). RMS "
        "error: from clock time 5 s to the end of the run.",
        "",
        "## Ranking (RMS tracking error over the fixed window, best first)",
        "",
        "Paper's claim (Figs. 12-14): DOB-ASMC < DOB-MPC < DOB-PID < (PID, SMC).",
        "",
    ]
    missing = unranked(rows)
    for scen, order in ranks.items():
        diffs = paper_differences(order)
        gone = missing.get(scen, [])
        lines.append(
            f"- **{scen}**: "
            + (" < ".join(LABELS.get(c, c) for c in order) or "none scored")
            + (
                f" — differs from the paper: {'; '.join(diffs)}"
                if diffs
                else " — no pair of these contradicts the paper's order"
            )
            + (
                "; not ranked (never acquired or failed): "
                + ", ".join(LABELS.get(c, c) for c in gone)
                if gone
                else ""
            )
        )
    late = ranking(rows, "late_rms_mm")
    if any(r.get("late_rms_mm") is not None for r in rows):
        lines += [
            "",
            f"Late window only (clock time >= {LATE_FROM:g} s to the end of the run):",
            "",
        ]
        lines += [
            f"- {scen}: " + (" < ".join(LABELS.get(c, c) for c in order) or "none scored")
            for scen, order in late.items()
        ]
    if abl:
        f4, f5 = abl["fig4"], abl["fig5"]
        w0, w1 = abl["window_s"]

        def mm(v: float | None) -> str:
            return "n/a" if v is None else f"{v:.2f} mm"

        def acq(v: float | None) -> str:
            return "never acquired" if v is None else f"acquired at {v:.1f} s"

        lines += [
            "",
            f"## Ablations ({abl.get('scenario')})",
            "",
            f"RMS tracking error over the fixed window, reference-clock time {w0:g}-{w1:g} s "
            "of each run (every run starts by acquisition).",
            "",
            f"- Fig. 4 (observer on from 0 s against off throughout): "
            f"{mm(f4['rms_mm']['on'])} ({acq(f4['acquisition_s']['on'])}) against "
            f"{mm(f4['rms_mm']['off'])} ({acq(f4['acquisition_s']['off'])}): reduction "
            f"**{_pct(f4['reduction_pct'])}** (paper {f4['paper_pct']} %). The run with the "
            f"observer switched on at {abl['switch_time_s']:g} s is drawn: "
            f"{mm(f4['rms_mm']['switch'])} ({acq(f4['acquisition_s']['switch'])}).",
            f"- Fig. 5 (the same disturbances throughout): DOB-ASMC "
            f"{mm(f5['rms_mm']['asmc'])} ({acq(f5['acquisition_s']['asmc'])}) against DOB-SMC "
            f"{mm(f5['rms_mm']['smc'])} ({acq(f5['acquisition_s']['smc'])}): reduction "
            f"**{_pct(f5['reduction_pct'])}** (paper {f5['paper_pct']} %).",
        ]
    if info.get("figures"):
        lines += ["", "## Figures", ""] + [f"- ![{f}]({f})" for f in info["figures"]]
    return "\n".join(lines) + "\n"


def default_out_dir(root: Path | None = None) -> Path:
    """``<root>/<date-time>_compare`` (root default ``bags``)."""
    root = root or Path("bags")
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return root / f"{stamp}_compare"


def compare(
    controllers: Sequence[str] = DEFAULT_CONTROLLERS,
    scenarios: Sequence[str] = DEFAULT_SCENARIOS,
    out: Path | None = None,
    engine: str = "core",
    workers: int = 2,
    duration: float | None = DEFAULT_DURATION,
    seed: int | None = None,
    ablations_on: bool = True,
    switch_time: float = SWITCH_TIME,
    ablation_scenario: str | None = DEFAULT_ABLATION_SCENARIO,
    figures: bool = True,
    stream: Any = None,
    runner: Runner | None = None,
    observer: str | None = DEFAULT_OBSERVER,
    start: str | None = "acquire",
    fin_phase: bool | None = None,
) -> dict[str, Any]:
    """Run the comparison and write the report; returns summary.json's content.

    ``engine`` names the engine in the report; a graph engine's ``runner`` must be given
    (``launch_scripts.graph_runner.scenario_runner``), ``core`` needs none. ``observer``
    sets the observer kind of every scenario, ``start`` its start mode, ``fin_phase`` the
    internal model's tail-phase fin (None: each scenario's own).
    """
    if engine != "core" and runner is None:
        raise CompareError(f"engine {engine!r} needs a runner (fish-compare supplies it)")
    stream = stream or sys.stderr
    check_controllers(controllers)
    loaded = [
        with_start(with_observer(load_scenario(s), observer, fin_phase), start) for s in scenarios
    ]
    abl_base = with_start(
        with_observer(
            load_scenario(ablation_scenario)
            if ablation_scenario
            else (next((s for s in loaded if s.name == "sine"), None) or load_scenario("sine")),
            observer,
            fin_phase,
        ),
        start,
    )
    out = out or default_out_dir()
    if out.exists() and any(out.iterdir()):
        raise CompareError(f"output directory {out} is not empty; choose another --out")
    jobs = build_jobs(controllers, loaded, duration, seed, ablations_on, abl_base, switch_time)
    out.mkdir(parents=True, exist_ok=True)
    runs_dir = out / "runs"
    print(
        f"fish-compare: {len(jobs)} runs ({len(controllers)} controllers x "
        f"{len(loaded)} scenarios{' + ablations' if ablations_on else ''}), engine {engine},"
        f" {workers} worker(s) -> {out}",
        file=stream,
        flush=True,
    )
    t0 = time.perf_counter()
    results = run_jobs(jobs, runs_dir, runner, workers, stream)
    rows = [table_row(m) for m in results if m["role"] == "table"]
    ranks = ranking(rows)
    abl = ablations(results, runs_dir, switch_time) if ablations_on else None
    files = draw_figures(results, runs_dir, out, abl) if figures else []
    wall = time.perf_counter() - t0
    info = {
        "engine": engine,
        "workers": workers,
        "seed": seed,
        "wall_s": wall,
        "runs": len(jobs),
        "figures": files,
        "out": str(out),
    }
    write_csv(rows, out / "results.csv")
    (out / "results.md").write_text(report_markdown(rows, ranks, abl, info))
    summary = {
        "info": info,
        "rows": rows,
        "ranking": ranks,
        "unranked": unranked(rows),
        "paper_differences": {s: paper_differences(o) for s, o in ranks.items()},
        "ablations": abl,
        "failed": [m["job"] for m in results if m.get("error")],
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str))
    return summary
