"""Fly the path family (issue 9): one core-engine run per member, one line per path.

Every member runs in the environment of a base scenario (default ``sine``: the paper's wave
force and a 0.02 m/s cross current) with the member's trajectory and duration, from the
acquisition start. A member the envelope refuses is reported with the reason and not run.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fish_controller.feasibility import yaw_margin_for
from fish_controller.path_family import FamilyMember, family
from fish_msgs_py.errors import FishConfigError, InfeasibleTrajectoryError
from fish_plant.envelope import manoeuvring_envelope
from fish_system.core_runner import run_core
from fish_system.scenario import Scenario, load_scenario, scenario_from_dict

#: The family's targets (issue 9): RMS <= 3 % of the body length, max <= 10 %.
FAMILY_RMS_M = 0.0135
FAMILY_MAX_M = 0.045
#: Chatter target: bias reversals per second.
FAMILY_REVERSALS = 2.0


@dataclass(frozen=True)
class FamilyResult:
    """What one member gave: refused (with the reason) or its metrics."""

    member: FamilyMember
    refused: str | None
    metrics: dict[str, Any] | None

    def line(self) -> str:
        """One line for the terminal."""
        name = f"{self.member.name:20s}"
        if self.refused is not None:
            return f"{name} REFUSED  {self.refused}"
        m = self.metrics or {}

        def mm(key: str) -> str:
            v = m.get(key)
            return "   n/a" if v is None else f"{1000 * v:6.2f}"

        acq = m.get("acquisition_time_s")
        stopped = m.get("stopped")
        verdict = "DIVERGED" if stopped else ("ok" if self.meets() else "MISSED")
        return (
            f"{name} {verdict:8s} acq {'never' if acq is None else f'{acq:5.1f}'} s  "
            f"RMS {mm('tracking_rms_m')} mm  max {mm('tracking_max_m')} mm  "
            f"rev {m.get('bias_reversals_per_s') or 0.0:4.2f}/s  "
            f"TV(f) {m.get('freq_total_variation_hz_per_s') or 0.0:4.2f} Hz/s"
            + (f"  ({stopped['message']})" if stopped else "")
        )

    def meets(self) -> bool:
        """Whether the run met the family's tracking targets (not the chatter one)."""
        m = self.metrics or {}
        rms, mx = m.get("tracking_rms_m"), m.get("tracking_max_m")
        return (
            not m.get("stopped")
            and rms is not None
            and mx is not None
            and rms <= FAMILY_RMS_M
            and mx <= FAMILY_MAX_M
        )


def member_scenario(base: Scenario, member: FamilyMember) -> Scenario:
    """The base scenario with the member's trajectory, duration and name."""
    d = base.to_dict()
    d["name"] = f"family_{member.name}"
    d["trajectory"] = dict(member.spec)
    d["duration"] = float(member.duration)
    d["start"] = "acquire"
    return scenario_from_dict(d, base.path)


def base_current(base: Scenario) -> float:
    """The largest current of the base scenario [m/s] (the random members' margin)."""
    inj = base.build_injector()
    return float(inj.max_current_speed())


def fly_family(
    out_dir: Path,
    base_name: str = "sine",
    n_random: int = 20,
    only: Sequence[str] | None = None,
    echo: Callable[[str], None] | None = None,
    keep_bags: bool = True,
) -> list[FamilyResult]:
    """Fly every member (or those named in ``only``), one line each through ``echo``."""
    base = load_scenario(base_name)
    params = base.fish_params()
    env = manoeuvring_envelope(params)
    torque = float(base.build_injector().max_force_amplitude()[2])
    margin = yaw_margin_for(torque, params.c_t * params.max_thrust * math.sin(params.bias_max))
    members = family(env, base_current(base), margin, n_random)
    results = []
    for member in members:
        if only and member.name not in only:
            continue
        try:
            sc = member_scenario(base, member)
            bag = out_dir / member.name
            if bag.exists():
                shutil.rmtree(bag)
            metrics = run_core(sc, bag, progress=False)
            res = FamilyResult(member, None, metrics)
            if not keep_bags:
                shutil.rmtree(bag, ignore_errors=True)
        except InfeasibleTrajectoryError as exc:
            res = FamilyResult(member, str(exc), None)
        except FishConfigError as exc:
            res = FamilyResult(member, f"bad spec: {exc}", None)
        results.append(res)
        if echo is not None:
            echo(res.line())
    return results


def summary(results: Sequence[FamilyResult]) -> str:
    """The family's totals: accepted, met, diverged, refused, worst figures."""
    flown = [r for r in results if r.metrics is not None]
    refused = [r for r in results if r.refused is not None]
    met = [r for r in flown if r.meets()]
    diverged = [r for r in flown if (r.metrics or {}).get("stopped")]

    def worst(key: str) -> float:
        vals = [(r.metrics or {}).get(key) for r in flown]
        good = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
        return max(good) if good else math.nan

    return (
        f"{len(results)} paths: {len(flown)} flown ({len(met)} met RMS <= "
        f"{1000 * FAMILY_RMS_M:.1f} mm and max <= {1000 * FAMILY_MAX_M:.0f} mm, "
        f"{len(diverged)} diverged), {len(refused)} refused before the run; worst RMS "
        f"{1000 * worst('tracking_rms_m'):.2f} mm, worst max {1000 * worst('tracking_max_m'):.2f} "
        f"mm, worst bias reversals {worst('bias_reversals_per_s'):.2f}/s"
    )
