"""`python -m launch_scripts.observer_decomposition`: the replays reproduce the run (issue 10)."""

from __future__ import annotations

import re

import pytest

from launch_scripts.observer_decomposition import main

pytestmark = pytest.mark.unit


def _rows(text: str) -> dict[str, list[float]]:
    out = {}
    for line in text.splitlines():
        m = re.match(r"\s+(.+?)\s+([\d.]+) /\s+([\d.]+) /\s+([\d.]+) %$", line)
        if m:
            out[m.group(1)] = [float(m.group(i)) for i in (2, 3, 4)]
    return out


def test_offshore_decomposition(capsys: pytest.CaptureFixture[str]) -> None:
    """The shipped model replayed gives the run's own estimate (so the replays are the
    observer), and with the plant's own fin wrench the averaged increments beat the moving
    average on every axis (docs/design.md 5a)."""
    assert main(["--scenario", "offshore"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert rows["shipped model, replayed"] == rows["closed loop (the run's own estimate)"]
    inc, avg = rows["exact fin, averaged increments"], rows["exact fin, moving average"]
    assert all(a < b for a, b in zip(inc, avg)), (inc, avg)
    assert rows["injected d alone, exact model"][2] < 5.0  # the yaw truth is tracked


def test_unknown_scenario_exits_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--scenario", "no_such_scenario"]) == 2
    err = capsys.readouterr().err
    assert "no_such_scenario" in err and "Traceback" not in err
