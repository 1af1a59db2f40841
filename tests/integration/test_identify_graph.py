"""fish-identify through the node graph (issue 11): the excitation law of the registry flown by
fish-run's orchestrator, its bag fitted.

- lockstep, ``--engine processes`` (the graph's own fish-plant, one process per node): the bag
  is the core engine's (lockstep graphs equal the core loop), so the fit is the core's fit;
- real time through ``--plant-cmd`` (a separate fish-plant process started as the plant
  command, the way the real fish's bridge is; SCHED_FIFO where allowed, as a loaded machine
  otherwise starves the controller into its failsafe): the record holds the whole programme
  as commanded and its fit recovers the nominal coefficients within 10 % (the core engine's
  fit of the same programme: within 7.4 %, the yaw inertia the weakest;
  docs/bringing_up_a_fish.md).

Both fly the programme at ``--time-scale 0.6`` (91 s of swimming), the shortest the fit
accepts (fish_controller.excitation.TIME_SCALE_RANGE).
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fish_controller.excitation import excitation_programme
from fish_plant.params import load_fish_params
from fish_system.identify import programme_flown, record_from_bag, run_core_excitation

pytestmark = [pytest.mark.integration, pytest.mark.slow]

TIME_SCALE = 0.6
TOLERANCE = 0.10  # the target for every coefficient


def _identify(
    args: list[str], env: dict[str, str], timeout: float
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "launch_scripts.identify", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def _errors(out: Path) -> dict[str, float]:
    side = json.loads(Path(str(out) + ".fit.json").read_text())
    return {k: float(c["error"]) for k, c in side["coefficients"].items()}


def test_lockstep_graph_programme_is_the_core_record(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    out, bag = tmp_path / "fish.yaml", tmp_path / "bag"
    r = _identify(
        [
            "--engine",
            "processes",
            "--time-scale",
            str(TIME_SCALE),
            "--no-maps",
            "--domain-id",
            str(domain_id),
            "--record",
            str(bag),
            "--out",
            str(out),
        ],
        fish_env,
        timeout=600.0,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    p = load_fish_params()
    core = run_core_excitation(p, excitation_programme(p, TIME_SCALE))
    graph = record_from_bag(bag)
    np.testing.assert_array_equal(graph.fin, core.fin)
    np.testing.assert_allclose(graph.nu, core.nu, atol=1e-9)
    errors = _errors(out)
    assert max(abs(e) for e in errors.values()) < TOLERANCE, errors
    assert "fly it: fish-run --params" in r.stdout


def test_realtime_plant_cmd_identifies_the_nominal_fish(
    tmp_path: Path, fish_env: dict[str, str], domain_id: int
) -> None:
    out, bag = tmp_path / "fish.yaml", tmp_path / "bag"
    plant = f"{sys.executable} -m fish_nodes.plant_node"  # fish-plant, as a plant command
    r = _identify(
        [
            "--engine",
            "processes",
            "--realtime",
            "--rt-priority",
            "10",  # SCHED_FIFO where allowed (a warning and normal scheduling elsewhere)
            "--plant-cmd",
            plant,
            "--plant-params",
            "nominal",  # what the plant command simulates: the errors against it are reported
            "--time-scale",
            str(TIME_SCALE),
            "--no-maps",
            "--domain-id",
            str(domain_id),
            "--record",
            str(bag),
            "--out",
            str(out),
        ],
        fish_env,
        timeout=600.0,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    assert "real time: state-to-command latency" in r.stderr
    p = load_fish_params()
    flown, why = programme_flown(record_from_bag(bag), excitation_programme(p, TIME_SCALE))
    assert why == "" and flown.duration == pytest.approx(91.2, abs=0.02)  # flown whole
    errors = _errors(out)
    assert max(abs(e) for e in errors.values()) < TOLERANCE, errors
