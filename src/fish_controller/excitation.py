"""The identification excitation programme as an open-loop law of the registry (issue 11).

``fish-identify`` measures a fish by flying a fixed programme of fin commands (straight runs at
several frequencies, releases, steady turns at several biases, bias reversals) and fitting the
averaged agent model to the motion (``fish_system.identify``). The programme is open loop: the
command at time t is a function of t alone. As a block of the controller registry
(``excitation``) it flies through the normal node graph against any plant process, the graph's
``fish-plant`` or a ``--plant-cmd`` bridge to the real fish, in lockstep or in real time, and
the recorded bag is what the fit reads (``fish-identify --realtime --plant-cmd CMD``).

The programme (:func:`excitation_programme`, table in docs/bringing_up_a_fish.md) is built
from the controller side's FishParams: frequencies are fractions of ``f_max``, biases fractions
of ``bias_max``; ``time_scale`` stretches or shortens every segment (a shorter programme for a
quick check; the documented one is ``time_scale = 1``, 152 s).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fish_controller.blocks import ControlInputs, ControlStep, initial_fin_command
from fish_controller.fin_inverse import FinCommand, FinInverseResult
from fish_msgs_py.errors import FishConfigError
from fish_plant.fin import mean_fin_wrench
from fish_plant.params import FishParams

#: -, the programme's frequencies as fractions of f_max (1.5 / 2.2 / 2.8 / 3.3 Hz nominal):
#: four points of the quadratic thrust map, the lowest above the fit's 1.2 Hz beat floor.
FREQ_FRACTIONS = (0.45, 0.67, 0.85, 1.0)
#: -, the steady turns' biases as fractions of bias_max (each both ways at f_max).
BIAS_FRACTIONS = (0.3, 0.6, 1.0)
#: Bounds of ``ExcitationGains.time_scale``: shorter, the reversals and turns leave few valid
#: samples between the fit's masks for the yaw inertia (on the nominal fish, core engine,
#: every coefficient within 0.04 % at 0.6, 0.4 % at 0.5, n_rdot -17 % at 0.4 with the fit's
#: event columns; before them -7 % at 0.6 and -99 % at 0.5, which set this bound; docs/
#: bringing_up_a_fish.md); above 4 the programme exceeds 10 min of swimming.
TIME_SCALE_RANGE = (0.6, 4.0)


@dataclass(frozen=True)
class Segment:
    """One step of the excitation programme: a fin command held for ``duration`` seconds."""

    duration: float  # s
    freq: float  # Hz
    bias: float  # rad
    purpose: str


def excitation_programme(params: FishParams, time_scale: float = 1.0) -> tuple[Segment, ...]:
    """The documented excitation programme for a fish with these fin limits (152 s at scale 1).

    Frequencies are fractions of ``f_max`` (1.5 / 2.2 / 2.8 / 3.3 Hz on the nominal fish),
    biases fractions of ``bias_max``; every duration is multiplied by ``time_scale``.

    Raises:
        FishConfigError: ``time_scale`` outside :data:`TIME_SCALE_RANGE`.
    """
    lo, hi = TIME_SCALE_RANGE
    if not (isinstance(time_scale, (int, float)) and lo <= time_scale <= hi):
        raise FishConfigError(
            f"excitation time_scale={time_scale!r} must be within [{lo:g}, {hi:g}] (below, the "
            f"bias reversals are shorter than the fit's masks; above, over 10 min of swimming)"
        )
    k = float(time_scale)
    fm, bm = params.f_max, params.bias_max
    f = [round(fm * x, 3) for x in FREQ_FRACTIONS]
    seg = [Segment(12.0 * k, fi, 0.0, f"straight run at {fi:g} Hz") for fi in f]
    seg.append(Segment(10.0 * k, 0.0, 0.0, "release: the tail stops, coast-down"))
    seg.append(Segment(8.0 * k, fm, 0.0, "straight run at f_max (restart)"))
    for x in BIAS_FRACTIONS:
        for sign in (1.0, -1.0):
            b = sign * x * bm
            seg.append(Segment(8.0 * k, fm, b, f"steady turn at bias {b:+.2f} rad"))
    for x in (0.6, 1.0):
        seg.append(
            Segment(8.0 * k, f[1], x * bm, f"steady turn at {f[1]:g} Hz, bias {x * bm:+.2f}")
        )
    for i in range(4):
        b = (1.0 if i % 2 == 0 else -1.0) * bm
        seg.append(Segment(3.0 * k, fm, b, f"bias reversal to {b:+.2f} rad"))
    seg.append(Segment(10.0 * k, 0.0, 0.0, "release from a turn"))
    return tuple(seg)


def programme_duration(programme: Sequence[Segment]) -> float:
    """Total length of a programme [s]."""
    return float(sum(s.duration for s in programme))


def command_at(programme: Sequence[Segment], t: float) -> tuple[float, float]:
    """The programme's fin command (freq [Hz], bias [rad]) at time t [s] (last one after)."""
    end = 0.0
    for s in programme:
        end += s.duration
        if t < end:
            return s.freq, s.bias
    return programme[-1].freq, programme[-1].bias


@dataclass(frozen=True)
class ExcitationGains:
    """The open-loop programme's one setting (it has no feedback gains)."""

    time_scale: float = 1.0  # -, every segment's duration times this (docs/bringing_up_a_fish.md)

    def __post_init__(self) -> None:
        """``time_scale`` within :data:`TIME_SCALE_RANGE` (FishConfigError naming it)."""
        lo, hi = TIME_SCALE_RANGE
        v = self.time_scale
        if isinstance(v, bool) or not (isinstance(v, (int, float)) and math.isfinite(v)):
            raise FishConfigError(f"excitation gain time_scale={v!r} must be a number")
        if not lo <= v <= hi:
            raise FishConfigError(f"excitation gain time_scale={v!r} must be within [{lo}, {hi}]")


class ExcitationBlock:
    """The excitation programme as a controller block: the command is a function of t only.

    It reads nothing of the fish (no twist, no pose, no estimate, no guidance output): the
    programme is the same whatever the fish does, which is what makes the fit's data
    independent of any controller. ``tau`` is the mean wrench the command gives the model
    (Eq 43 averaged), so the bag's wrench topic shows what the model expects of it.
    """

    def __init__(self, params: FishParams, gains: ExcitationGains, rate: float) -> None:
        """The programme of ``params`` (fin limits) at ``gains.time_scale``; ``rate`` [Hz]."""
        del rate  # the command depends on t only
        self.params = params
        self.programme = excitation_programme(params, gains.time_scale)
        self.initial_command = initial_fin_command(params)

    @property
    def duration(self) -> float:
        """Length of the programme [s]."""
        return programme_duration(self.programme)

    def step(self, inputs: ControlInputs) -> ControlStep:
        """The programme's command at inputs.t (nothing else of the inputs is read)."""
        freq, bias = command_at(self.programme, float(inputs.t))
        cmd = FinCommand(freq=freq, bias=bias, amplitude=self.params.delta_a)
        tau = mean_fin_wrench(self.params, freq, bias)
        fin = FinInverseResult(
            command=cmd,
            tau_requested=tau,
            tau_achieved=tau,
            residual=np.zeros(3),
            saturated_freq=freq >= self.params.f_max - 1e-9,
            saturated_bias=abs(bias) >= self.params.bias_max - 1e-9,
        )
        return ControlStep(tau=tau, command=cmd, fin=fin)


__all__ = [
    "BIAS_FRACTIONS",
    "FREQ_FRACTIONS",
    "TIME_SCALE_RANGE",
    "ExcitationBlock",
    "ExcitationGains",
    "Segment",
    "command_at",
    "excitation_programme",
    "programme_duration",
]
