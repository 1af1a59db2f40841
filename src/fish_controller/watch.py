"""Divergence watch: a pure detector of a tracking error that stays too large (issue 9).

If the tracking error |p - p_d| stays above ``bound`` (default 0.5 body length) for longer
than ``duration`` (default 10 s) while the reference clock runs, the watch fires: the guidance
then asks a safe command (u_r = 0, r_r = 0: the sliding mode stops the tail and centres the
bias), publishes the phase "diverged", and ``fish-run`` ends the run with its own exit code and
a message that names the time and the error. It never fires during acquisition (that has its
own timeout).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class WatchState:
    """Since when the error has been above the bound, and whether the watch has fired.

    Attributes:
        above_since: start of the current unbroken run above the bound [s] (None if below).
        fired_at: time the watch fired [s] (None if it has not).
        error_at_fire: the tracking error when it fired [m].
    """

    above_since: float | None = None
    fired_at: float | None = None
    error_at_fire: float | None = None


def watch_step(
    state: WatchState, t: float, error: float, bound: float, duration: float
) -> WatchState:
    """One step of the watch; pure. Once fired it stays fired.

    Args:
        state: the state before this step.
        t: time [s].
        error: tracking error |p - p_d| at t [m].
        bound: error bound [m].
        duration: how long the error may stay above the bound [s].
    """
    if state.fired_at is not None:
        return state
    if not error > bound:
        return WatchState()
    since = t if state.above_since is None else state.above_since
    if t - since > duration:
        return WatchState(above_since=since, fired_at=t, error_at_fire=error)
    return WatchState(above_since=since)


def divergence_message(state: WatchState, bound: float, duration: float) -> str:
    """What the watch says when it has fired (time, error, bound, duration)."""
    assert state.fired_at is not None and state.error_at_fire is not None
    return (
        f"divergence watch: tracking error {state.error_at_fire:.3f} m above the bound "
        f"{bound:.3f} m for more than {duration:g} s (since t={state.above_since:.2f} s), "
        f"fired at t={state.fired_at:.2f} s; holding a safe command (u_r = 0, r_r = 0)"
    )
