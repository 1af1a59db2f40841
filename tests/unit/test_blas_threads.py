"""Every package sets one BLAS thread before numpy loads, unless the user chose a number."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

pytestmark = pytest.mark.unit

CHECK = (
    "import {pkg}, os, numpy\n"
    "print(os.environ.get('OPENBLAS_NUM_THREADS'), os.environ.get('OMP_NUM_THREADS'))\n"
)


def _run(pkg: str, **env: str) -> str:
    base = {
        k: v
        for k, v in os.environ.items()
        if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
    }
    out = subprocess.run(
        [sys.executable, "-c", CHECK.format(pkg=pkg)],
        env={**base, **env},
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    return out.stdout.strip()


@pytest.mark.parametrize(
    "pkg", ["fish_plant", "fish_controller", "fish_observer", "fish_msgs_py", "launch_scripts"]
)
def test_one_blas_thread_by_default(pkg: str) -> None:
    assert _run(pkg) == "1 1"


def test_the_users_choice_wins() -> None:
    assert _run("fish_controller", OPENBLAS_NUM_THREADS="2") == "2 1"
