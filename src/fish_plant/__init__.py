"""Exact-model plant of the tail-fin robotic fish, its parameters and its disturbances."""

from fish_plant.params import FishParams, load_fish_params

__all__ = ["FishParams", "load_fish_params"]
