"""Acquisition: bring the fish onto the path's start in trim, then start the reference clock.

Issue 9.

A run starts with the fish wherever it is (at rest or moving, any heading). Until it is in
trim on the path, the reference is not a moving point in time but the point of the path
nearest the fish (path following): the reference time tau is the path time of the fish's
projection onto the path, extended before its start by the start tangent (the lead-in line
``p_d(0) + tau p_d'(0)`` for tau < 0). The guidance flies that reference with its usual law
(Eq 16-22), so the along-track error is zero by construction and the fish is steered onto the
path at the path's own speed, crabbed into the estimated current.

The reference clock starts at the first step from which, for ``hold`` seconds without a break,

- the fish is on the path proper (tau >= 0),
- the cross-track error is within ``tol_position``,
- the course error psi_e (Eq 18, the trimmed course against psi_d) is within ``tol_heading``,
- the beat-averaged surge speed is within ``tol_speed`` of the trimmed surge speed,
- the beat-averaged yaw rate is within ``tol_yaw_rate`` of r_d;

with ``acq_window`` > 0 the last four are judged on their trailing mean over that window
(:class:`TrimWindow`: the mean track in waves, docs/design.md 6a "In waves").

From then on the reference time is ``tau(t) = tau_c + (t - t_c)``: continuous at the switch, so
the reference point starts where the fish is. If the conditions are not met within
``timeout`` seconds, acquisition fails (phase :data:`PHASE_FAILED`) and the run ends with a
message naming the time and the unmet condition.

The paper's literal start (``start: paper`` in a scenario) skips all this: the clock runs from
t = 0 (phase :data:`PHASE_TRACKING` at once).

Everything here is pure: :func:`project_time` and :func:`acquisition_step` return new values
and keep no hidden state.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from fish_controller.trajectories import RefSample, Trajectory
from fish_plant.vec import Vector, floats

#: Phase codes as published on /fish/reference/phase (vector.x).
PHASE_ACQUIRING = 0
PHASE_TRACKING = 1
PHASE_DIVERGED = 2
PHASE_FAILED = 3
PHASE_NAMES = {
    PHASE_ACQUIRING: "acquiring",
    PHASE_TRACKING: "tracking",
    PHASE_DIVERGED: "diverged",
    PHASE_FAILED: "acquisition failed",
}

#: Newton iterations of the projection at the first step (afterwards one per step: the fish
#: moves at most ~1 mm per 10 ms step, the projection converges quadratically).
_FIRST_ITERATIONS = 20
#: Largest change of the path time per Newton iteration [s]: 2 s of path is 0.16 m at the
#: 0.08 m/s reference speed; it keeps the projection local on a path that crosses itself.
_MAX_NEWTON_STEP = 2.0


@dataclass(frozen=True)
class AcquisitionTolerances:
    """When the fish counts as in trim on the path's start (module docstring).

    Attributes:
        position: cross-track error bound [m].
        heading: course error bound [rad].
        speed: surge-speed error bound [m/s].
        yaw_rate: yaw-rate error bound [rad/s].
        hold: time the bounds must hold without a break [s].
        timeout: acquisition gives up after this time [s].
    """

    position: float
    heading: float
    speed: float
    yaw_rate: float
    hold: float
    timeout: float


@dataclass(frozen=True)
class AcquisitionState:
    """Phase, reference time and clock of one run.

    Attributes:
        phase: one of the ``PHASE_*`` codes.
        tau: reference (path) time of the last step [s].
        t_clock: time the reference clock started [s] (None until it does).
        tau_clock: reference time at the start of the clock [s] (None until then).
        in_trim_since: start of the current unbroken run of in-trim steps [s] (None if not).
        reason: why acquisition is not done yet (the first unmet condition), for messages.
    """

    phase: int = PHASE_ACQUIRING
    tau: float = 0.0
    t_clock: float | None = None
    tau_clock: float | None = None
    in_trim_since: float | None = None
    reason: str = "not started"


def paper_start() -> AcquisitionState:
    """The paper's literal start: the reference clock runs from t = 0."""
    return AcquisitionState(phase=PHASE_TRACKING, tau=0.0, t_clock=0.0, tau_clock=0.0, reason="")


def reference_sample(trajectory: Trajectory, tau: float) -> RefSample:
    """The path at reference time ``tau`` [s], extended before its start by the lead-in line.

    For tau < t0 the point is ``p_d(t0) + (tau - t0) p_d'(t0)`` moving at ``p_d'(t0)`` with no
    acceleration; beyond the trajectory's end it is held at the end sample (a CSV path).
    """
    t0 = max(trajectory.t0, 0.0)
    if tau >= t0:
        s = trajectory.sample(min(tau, trajectory.t_end))
        if type(tau) is float and type(s.t) is float and s.t == tau != 0.0:
            return s  # the same fields (a sample is immutable, its arrays read-only)
        return RefSample(tau, s.p, s.dp, s.ddp, s.dddp)
    s0 = trajectory.sample(t0)
    zero = np.zeros(2)
    return RefSample(tau, s0.p + (tau - t0) * s0.dp, s0.dp.copy(), zero, zero.copy())


def project_time(trajectory: Trajectory, tau: float, p: Vector, iterations: int = 1) -> float:
    """The path time of the point nearest ``p`` [m], by Newton steps from ``tau`` [s].

    Each step solves (p - p_d(tau)) . p_d'(tau) = 0 to first order,
    tau <- tau + (p - p_d) . p_d' / |p_d'|^2, limited to +-2 s per step so that the projection
    stays on the local branch of a self-crossing path. Never beyond the trajectory's end.
    """
    px, py = float(p[0]), float(p[1])
    for _ in range(iterations):
        s = reference_sample(trajectory, tau)
        (x, y), (vx, vy) = floats(s.p), floats(s.dp)
        v2 = vx**2 + vy**2
        if v2 <= 0.0:
            break
        step = ((px - x) * vx + (py - y) * vy) / v2
        step = min(max(step, -_MAX_NEWTON_STEP), _MAX_NEWTON_STEP)
        tau = min(tau + step, trajectory.t_end)
        if abs(step) < 1e-9:
            break
    return tau


def first_projection(trajectory: Trajectory, p: Vector) -> float:
    """The path time nearest ``p`` at the first step, searched from the path's start."""
    return project_time(trajectory, 0.0, p, _FIRST_ITERATIONS)


#: The trim conditions, in the order :func:`unmet` checks them (its messages start with these;
#: the campaign summary counts runs by them, fish_system.campaign.no_score_reason).
LEAD_IN = "still on the lead-in line"
TRIM_CONDITIONS = ("cross-track error", "course error", "surge-speed error", "yaw-rate error")
#: The reason at the timeout when every condition held, but not for the hold time.
SHORT_HOLD = "in trim for less than the hold time"
#: The reason while the trim window (``acq_window``) is not full yet.
FILLING = "averaging the trim errors over the window"


@dataclass(frozen=True)
class TrimErrors:
    """The errors acquisition compares with its tolerances at one step."""

    tau: float  # s, reference time (the fish's projection)
    cross_track: float  # m
    heading: float  # rad
    speed: float  # m/s
    yaw_rate: float  # rad/s
    filling: float = 0.0  # s, of the trim window still to fill (TrimWindow): the gate waits


class TrimWindow:
    """Trailing mean of the trim errors over ``window`` seconds (``acq_window``; 0: none).

    In waves the fish swings about its mean track at the wave period: the first-order wave
    of the sine scenario (1 rad/s, 0.02 N) moves it +-10-20 mm across the path and +-5 mm/s
    in surge after the beat average, beyond the tolerances at every instant, so an
    instantaneous gate never holds (the robustness campaign: 5499 of 9280 flown runs never
    started the clock, docs/results/campaign_robustness.md). Trim is a property of the mean
    track: the errors are averaged over one wave period before the tolerances judge them,
    and the swing the fish cannot reject stays in the tracking score.

    The lead-in (tau < 0) is judged on the instantaneous reference time, and the gate waits
    until the window is full (``filling``, the seconds still to go).

    Not :class:`fish_plant.filters.TailBeatFilter`: that one follows a moving window length
    (the beat) and so re-sums the whole window every step, bit-exact; this window is fixed,
    so a running sum (re-summed once per window length against rounding drift) makes a step
    O(1) instead of O(628) on the guidance's per-step path.
    """

    def __init__(self, window: float, rate: float) -> None:
        """A window of ``window`` [s] at ``rate`` [Hz] (at least one sample)."""
        self.rate = float(rate)
        self.size = max(1, round(window * rate))
        self._samples: deque[tuple[float, float, float, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._since_resum = 0

    @property
    def full(self) -> bool:
        """The window holds ``size`` samples."""
        return len(self._samples) >= self.size

    def step(self, errors: TrimErrors) -> TrimErrors:
        """Push this step's errors; return their trailing mean (tau unchanged)."""
        x = (errors.cross_track, errors.heading, errors.speed, errors.yaw_rate)
        self._samples.append(x)
        sums = self._sums
        for i in range(4):
            sums[i] += x[i]
        if len(self._samples) > self.size:
            old = self._samples.popleft()
            for i in range(4):
                sums[i] -= old[i]
        self._since_resum += 1
        if self._since_resum >= self.size:  # bound the running sums' rounding drift
            self._sums = sums = [math.fsum(c) for c in zip(*self._samples, strict=True)]
            self._since_resum = 0
        n = len(self._samples)
        return TrimErrors(
            errors.tau,
            sums[0] / n,
            sums[1] / n,
            sums[2] / n,
            sums[3] / n,
            filling=(self.size - n) / self.rate,
        )


def unmet(errors: TrimErrors, tol: AcquisitionTolerances) -> str:
    """The first unmet trim condition as text ('' when the fish is in trim)."""
    if errors.tau < 0.0:
        return f"{LEAD_IN}, {-errors.tau:.1f} s of path before the start"
    if errors.filling > 0.0:
        return f"{FILLING}, {errors.filling:.1f} s to go"
    values = (
        (abs(errors.cross_track), tol.position, "m"),
        (abs(errors.heading), tol.heading, "rad"),
        (abs(errors.speed), tol.speed, "m/s"),
        (abs(errors.yaw_rate), tol.yaw_rate, "rad/s"),
    )
    for name, (value, bound, unit) in zip(TRIM_CONDITIONS, values, strict=True):
        if not value <= bound:
            return f"{name} {value:.3g} {unit} > tolerance {bound:.3g} {unit}"
    return ""


def acquisition_step(
    state: AcquisitionState, t: float, errors: TrimErrors, tol: AcquisitionTolerances
) -> AcquisitionState:
    """One step of the acquisition state machine (module docstring); pure.

    Args:
        state: the state before this step (phase ``PHASE_ACQUIRING``; others are returned
            unchanged).
        t: time of the step [s].
        errors: this step's trim errors, taken against the projection reference.
        tol: the tolerances, hold time and timeout.

    Returns:
        The new state: still acquiring, tracking (clock started at ``t``: ``t_clock = t``,
        ``tau_clock = errors.tau``) or failed (after ``timeout``).
    """
    if state.phase != PHASE_ACQUIRING:
        return state
    why = unmet(errors, tol)
    since = state.in_trim_since
    if why:
        since = None
    elif since is None:
        since = t
    if since is not None and t - since >= tol.hold - 1e-9:
        return AcquisitionState(
            phase=PHASE_TRACKING, tau=errors.tau, t_clock=t, tau_clock=errors.tau, reason=""
        )
    if t >= tol.timeout:
        return AcquisitionState(
            phase=PHASE_FAILED,
            tau=errors.tau,
            in_trim_since=None,
            reason=(
                f"acquisition did not finish within {tol.timeout:g} s (t={t:.2f} s): "
                f"{why or SHORT_HOLD}"
            ),
        )
    return AcquisitionState(
        phase=PHASE_ACQUIRING,
        tau=errors.tau,
        in_trim_since=since,
        reason=why or f"in trim since t={since:.2f} s, hold {tol.hold:g} s",
    )


#: Acquisition is reported slow from this fraction of its timeout on: a warning before giving
#: up, so that the user hears of a fish that does not settle before the run ends. A rule with a
#: measured margin: the nominal fish acquires the shipped scenarios in 8-33 s and the twelve
#: flown paths of the path family (fly_family --random 6) in 32-46 s, against 60 s of the
#: default 90 s timeout (docs/bringing_up_a_fish.md); a fish whose lever arm is 30 % short does
#: not acquire the sine at all while the model watch stays silent.
SLOW_FRACTION = 2.0 / 3.0
#: What a slow acquisition can mean, in the warning.
SLOW_ADVICE = (
    "the path may ask more than this fish has (fish-run --retime flies it slower), or the fish "
    "does not respond like its model (fish-identify)"
)


def slow_acquisition(state: AcquisitionState, t: float, tol: AcquisitionTolerances) -> str:
    """The warning once acquisition has run ``SLOW_FRACTION`` of its timeout ('' before, after).

    Names the time, the timeout, the condition not met at this step and the advice.
    """
    if state.phase != PHASE_ACQUIRING or t < SLOW_FRACTION * tol.timeout:
        return ""
    return (
        f"still acquiring at t = {t:.1f} s (gives up at {tol.timeout:g} s): {state.reason}: "
        f"{SLOW_ADVICE}"
    )


def tracking_time(state: AcquisitionState, t: float) -> float:
    """Reference time at t once the clock runs: tau_c + (t - t_c) [s]."""
    assert state.t_clock is not None and state.tau_clock is not None
    return state.tau_clock + (t - state.t_clock)


def wrap(a: float) -> float:
    """An angle wrapped to (-pi, pi] [rad]."""
    return math.remainder(a, 2.0 * math.pi)
