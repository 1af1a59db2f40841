"""Exact-model plant of the tail-fin robotic fish, its parameters and its disturbances."""

import fish_msgs_py.blas_threads  # noqa: F401  (one BLAS thread, before numpy loads)
from fish_plant.params import FishParams, load_fish_params

__all__ = ["FishParams", "load_fish_params"]
