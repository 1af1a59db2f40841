"""The graph's Fast DDS settings: a participant profile that makes start-up discovery quick.

:data:`PROFILE` (``fastdds_graph.xml``, shipped with this package) shortens the participant's
periodic announcement from Fast DDS's 3 s to 0.25 s; the file says why and what it measured.
:func:`dds_env` adds it to an environment unless the user named a profile file of their own.
Every process of a run gets that environment (``launch_scripts.graph_runner.graph_env``),
fish-run's own recorder included.
"""

from __future__ import annotations

from collections.abc import MutableMapping
from pathlib import Path

#: The graph's participant profile (Fast DDS XML).
PROFILE = Path(__file__).with_name("fastdds_graph.xml")

#: The variables through which Fast DDS 2.x (Jazzy) and 3.x read a default profile file.
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def dds_env(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """Name :data:`PROFILE` in ``env`` (in place) unless a profile file is named already."""
    if not any(env.get(name) for name in PROFILE_VARIABLES):
        env[PROFILE_VARIABLES[0]] = str(PROFILE)
    return env
