"""The shipped path family (issue 9): figure-eights, racetracks, a lawnmower, random paths.

Each member is a trajectory spec for :func:`fish_controller.trajectories.make_trajectory`
with a name and a run duration. The fixed members are chosen to span the envelope (sizes,
speeds, turn radii); three of them are meant to be refused (a figure-eight and a racetrack
whose circles are tighter than the fish turns at their speed through the current, and a
Gerono lemniscate whose lobe tops are), so the refusal path is part of the family. The
random members are seeded smooth paths: per seed a speed in 0.05-0.08 m/s and a curvature
profile bounded by :data:`RANDOM_CURVATURE_SHARE` of the tightest curvature the envelope
allows at the slowest speed through the water
(:func:`fish_controller.feasibility.max_curvature_at`, speed minus the current).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fish_controller.feasibility import max_curvature_at
from fish_plant.envelope import ManoeuvringEnvelope

#: Share of the envelope's curvature at the slowest speed through the water that a random
#: path may ask (the rest is for the feedback; the check margins come on top).
RANDOM_CURVATURE_SHARE = 0.7
#: Random speeds [m/s]: inside Fig. 9's 0.05-0.15 m/s band, below the 0.11 m/s speed limit.
RANDOM_SPEEDS = (0.05, 0.08)
#: Path length of a random member [m] and its knot spacing [m] (3 body lengths: the
#: curvature changes over ~20 s at 0.07 m/s, slower than the lateral loop's 5 s).
RANDOM_LENGTH = 14.0
RANDOM_SPACING = 1.5


@dataclass(frozen=True)
class FamilyMember:
    """One path of the family: a name, a trajectory spec and a run duration [s]."""

    name: str
    spec: dict[str, Any] = field(default_factory=dict)
    duration: float = 150.0


FIXED: tuple[FamilyMember, ...] = (
    FamilyMember(
        "eight_r3.0_v0.07", {"type": "figure_eight_circles", "radius": 3.0, "speed": 0.07}
    ),
    FamilyMember(
        "eight_r3.5_v0.08", {"type": "figure_eight_circles", "radius": 3.5, "speed": 0.08}
    ),
    FamilyMember(
        "eight_r2.5_v0.05",
        {"type": "figure_eight_circles", "radius": 2.5, "speed": 0.05},
        duration=240.0,
    ),
    FamilyMember(
        "eight_r2.0_v0.08", {"type": "figure_eight_circles", "radius": 2.0, "speed": 0.08}
    ),
    FamilyMember(
        "gerono_9x6_v0.08", {"type": "figure_eight", "length": 9.0, "width": 6.0, "speed": 0.08}
    ),
    FamilyMember(
        "racetrack_r2.5_v0.08",
        {"type": "racetrack", "straight": 4.0, "radius": 2.5, "speed": 0.08},
    ),
    FamilyMember(
        "racetrack_r2.0_v0.06",
        {"type": "racetrack", "straight": 4.0, "radius": 2.0, "speed": 0.06},
    ),
    FamilyMember(
        "racetrack_r1.5_v0.08",
        {"type": "racetrack", "straight": 4.0, "radius": 1.5, "speed": 0.08},
    ),
    FamilyMember(
        "lawnmower_v0.07",
        {"type": "lawnmower", "leg": 5.0, "radii": [2.0, 2.5, 3.0], "speed": 0.07},
        duration=240.0,
    ),
)


def random_member(
    seed: int, env: ManoeuvringEnvelope, current: float, yaw_margin: float
) -> FamilyMember:
    """The random member of ``seed`` (module docstring).

    ``current`` [m/s] and ``yaw_margin`` (:func:`fish_controller.feasibility.yaw_margin_for`)
    set its curvature bound.
    """
    rng = np.random.default_rng(10_000 + int(seed))
    speed = float(rng.uniform(*RANDOM_SPEEDS))
    kappa = RANDOM_CURVATURE_SHARE * max_curvature_at(env, max(speed - current, 0.02), yaw_margin)
    spec = {
        "type": "random",
        "seed": int(seed),
        "length": RANDOM_LENGTH,
        "max_curvature": round(kappa, 4),
        "spacing": RANDOM_SPACING,
        "speed": round(speed, 4),
    }
    return FamilyMember(f"random_{seed:02d}", spec, duration=RANDOM_LENGTH / speed + 40.0)


def family(
    env: ManoeuvringEnvelope, current: float, yaw_margin: float, n_random: int = 20
) -> tuple[FamilyMember, ...]:
    """The fixed members and ``n_random`` random ones (seeds 0 .. n_random - 1)."""
    return FIXED + tuple(random_member(i, env, current, yaw_margin) for i in range(n_random))
