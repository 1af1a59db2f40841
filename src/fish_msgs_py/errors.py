"""Errors raised by the ROS-free core. Every message names the bad value and its limit."""


class FishConfigError(ValueError):
    """A parameter, scenario or trajectory file holds a value outside its limits."""


class InfeasibleTrajectoryError(ValueError):
    """A reference trajectory asks more than the fish can do (Eq 15 or the speed limit)."""


class NonFiniteError(ValueError):
    """A NaN or inf reached a block that must never pass one on (fin, wrench, state)."""
