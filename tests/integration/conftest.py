"""Helpers of the process-level tests: an own ROS_DOMAIN_ID per test, fish-run as a process."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable

import pytest

from launch_scripts.graph_runner import pick_domain_id


@pytest.fixture
def domain_id() -> int:
    """A free ROS_DOMAIN_ID for this test only."""
    return pick_domain_id()


@pytest.fixture
def fish_env(domain_id: int) -> dict[str, str]:
    """Environment of the test's processes (own domain, discovery on this host only)."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain_id)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _fish_run(
    args: list[str], env: dict[str, str], timeout: float = 120.0
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "launch_scripts.run", *args],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def fish_run() -> Callable[..., subprocess.CompletedProcess[str]]:
    """``fish_run(args, env)``: fish-run ARGS as a child process (same interpreter), output
    captured."""
    return _fish_run
