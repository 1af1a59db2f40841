"""SI values <-> the scaled integers of the fish dialect's messages (fish.xml).

Pure functions, no I/O. Every field of FISH_STATE and FISH_FIN_COMMAND is a scaled integer (the
link budget at 115200 baud, docs/serial_protocol.md); the scales are the constants below and the
``[...]`` units of fish.xml. A value beyond its integer's range is saturated and, for a state,
flagged (``FISH_STATE_FLAG_SATURATED``): a receiver must not use such a state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fish_msgs_py.errors import FishConfigError

TWO_PI = 2.0 * math.pi

# --- scales (fish.xml) ------------------------------------------------------------------------
#: Position x, y [m per count] (units="mm").
POS_SCALE = 1e-3
#: Yaw psi [rad per count].
ANGLE_SCALE = 1e-4
#: Surge, sway [m/s per count].
SPEED_SCALE = 1e-4
#: Yaw rate [rad/s per count].
RATE_SCALE = 1e-4
#: Tail phase [rad per count] (a full turn is 65536 counts).
PHASE_SCALE = TWO_PI / 65536.0
#: Tail frequency and commanded frequency [Hz per count] (mHz).
FREQ_SCALE = 1e-3
#: Fin bias and amplitude [rad per count].
FIN_ANGLE_SCALE = 1e-4

# --- FISH_STATE_FLAG and FISH_FAULT (fish.xml) --------------------------------------------------
FLAG_ARMED = 1
FLAG_FAILSAFE = 2
FLAG_CLIPPED = 4
FLAG_SATURATED = 8

FAULT_CMD_TIMEOUT = 1
FAULT_CMD_REJECTED = 2
FAULT_CMD_CLIPPED = 4
FAULT_LINK_RX = 8
FAULT_BOOT = 16
FAULT_TX_OVERRUN = 32

FAULT_NAMES = {
    FAULT_CMD_TIMEOUT: "cmd_timeout",
    FAULT_CMD_REJECTED: "cmd_rejected",
    FAULT_CMD_CLIPPED: "cmd_clipped",
    FAULT_LINK_RX: "link_rx_errors",
    FAULT_BOOT: "boot",
    FAULT_TX_OVERRUN: "tx_overrun",
}

_I16 = (-32768, 32767)
_U16 = (0, 65535)
_I32 = (-(2**31), 2**31 - 1)
_U32 = (0, 2**32 - 1)


def fault_names(faults: int) -> list[str]:
    """The names of the FISH_FAULT bits set in ``faults``."""
    return [name for bit, name in FAULT_NAMES.items() if faults & bit]


def _scaled(value: float, scale: float, limits: tuple[int, int]) -> tuple[int, bool]:
    """round(value / scale) within ``limits``; True if it had to be saturated (or not finite)."""
    if not math.isfinite(value):
        return (limits[0] if value < 0 else limits[1]) if not math.isnan(value) else 0, True
    n = round(value / scale)
    if n < limits[0]:
        return limits[0], True
    if n > limits[1]:
        return limits[1], True
    return int(n), False


def wrap_angle(angle: float) -> float:
    """``angle`` wrapped into (-pi, pi] [rad]."""
    a = math.fmod(angle + math.pi, TWO_PI)
    if a <= 0.0:
        a += TWO_PI
    return a - math.pi


@dataclass(frozen=True)
class FishState:
    """One FISH_STATE in SI units (world ENU pose, body velocity through the water).

    Attributes:
        time_boot_ms: time of the measurement since the fish booted [ms].
        x: position east [m].
        y: position north [m].
        psi: yaw about +z [rad], 0 = facing east.
        u: surge velocity [m/s].
        v: sway velocity [m/s] (y left).
        r: yaw rate [rad/s].
        flags: FISH_STATE_FLAG bits.
    """

    time_boot_ms: int
    x: float
    y: float
    psi: float
    u: float
    v: float
    r: float
    flags: int = 0

    @property
    def armed(self) -> bool:
        """The fin follows commands."""
        return bool(self.flags & FLAG_ARMED)

    @property
    def failsafe(self) -> bool:
        """The failsafe is latched (fin at neutral)."""
        return bool(self.flags & FLAG_FAILSAFE)

    @property
    def saturated(self) -> bool:
        """A field was saturated by its encoding: the state is not usable."""
        return bool(self.flags & FLAG_SATURATED)


@dataclass(frozen=True)
class FishTail:
    """One FISH_TAIL in SI units (the tail as the fin servo measures it).

    Attributes:
        time_boot_ms: time of the measurement since boot [ms].
        phase: tail-beat phase phi [rad] in [0, 2 pi).
        frequency: tail-beat frequency [Hz].
        bias: tail bias delta0 the servo is at [rad].
    """

    time_boot_ms: int
    phase: float
    frequency: float
    bias: float


def tail_fields(t: FishTail) -> dict[str, int]:
    """The FISH_TAIL fields of ``t`` (values beyond the encoding saturate)."""
    phase = math.fmod(t.phase, TWO_PI) if math.isfinite(t.phase) else 0.0
    return {
        "time_boot_ms": int(t.time_boot_ms) & 0xFFFFFFFF,
        "tail_phase": round((phase + TWO_PI if phase < 0 else phase) / PHASE_SCALE) % 65536,
        "tail_freq": _scaled(t.frequency, FREQ_SCALE, _U16)[0],
        "tail_bias": _scaled(t.bias, FIN_ANGLE_SCALE, _I16)[0],
    }


def tail_from_fields(m: object) -> FishTail:
    """The FishTail of a decoded FISH_TAIL message (pymavlink message object)."""
    g = m.__getattribute__
    return FishTail(
        time_boot_ms=int(g("time_boot_ms")),
        phase=g("tail_phase") * PHASE_SCALE,
        frequency=g("tail_freq") * FREQ_SCALE,
        bias=g("tail_bias") * FIN_ANGLE_SCALE,
    )


@dataclass(frozen=True)
class FinCommand:
    """One FISH_FIN_COMMAND in SI units.

    Attributes:
        state_time_boot_ms: time_boot_ms of the FISH_STATE it answers [ms].
        frequency: tail-beat frequency f [Hz].
        bias: tail bias delta0 [rad].
        amplitude: tail-beat amplitude deltaA [rad].
        valid_ms: validity window after the answered state's time [ms].
    """

    state_time_boot_ms: int
    frequency: float
    bias: float
    amplitude: float
    valid_ms: int


def state_fields(s: FishState) -> dict[str, int]:
    """The FISH_STATE fields of ``s`` (saturated values set FLAG_SATURATED)."""
    sat = False
    fields: dict[str, int] = {}
    for name, value, scale, limits in (
        ("x", s.x, POS_SCALE, _I32),
        ("y", s.y, POS_SCALE, _I32),
        ("psi", wrap_angle(s.psi) if math.isfinite(s.psi) else s.psi, ANGLE_SCALE, _I16),
        ("u", s.u, SPEED_SCALE, _I16),
        ("v", s.v, SPEED_SCALE, _I16),
        ("r", s.r, RATE_SCALE, _I16),
    ):
        fields[name], hit = _scaled(value, scale, limits)
        sat = sat or hit
    fields["time_boot_ms"] = int(s.time_boot_ms) & 0xFFFFFFFF
    fields["flags"] = (s.flags | (FLAG_SATURATED if sat else 0)) & 0xFF
    return fields


def state_from_fields(m: object) -> FishState:
    """The FishState of a decoded FISH_STATE message (pymavlink message object)."""
    g = m.__getattribute__
    return FishState(
        time_boot_ms=int(g("time_boot_ms")),
        x=g("x") * POS_SCALE,
        y=g("y") * POS_SCALE,
        psi=g("psi") * ANGLE_SCALE,
        u=g("u") * SPEED_SCALE,
        v=g("v") * SPEED_SCALE,
        r=g("r") * RATE_SCALE,
        flags=int(g("flags")),
    )


def command_fields(c: FinCommand) -> dict[str, int]:
    """The FISH_FIN_COMMAND fields of ``c``.

    Raises:
        FishConfigError: a value is not finite or beyond its encoding (names value and limit):
            a command is never saturated silently.
    """
    out: dict[str, int] = {}
    for name, value, scale, limits in (
        ("frequency", c.frequency, FREQ_SCALE, _U16),
        ("bias", c.bias, FIN_ANGLE_SCALE, _I16),
        ("amplitude", c.amplitude, FIN_ANGLE_SCALE, _U16),
    ):
        out[name], hit = _scaled(value, scale, limits)
        if hit:
            raise FishConfigError(
                f"fin command {name} = {value!r} cannot be encoded: must be finite and within "
                f"{limits[0] * scale:g} .. {limits[1] * scale:g}"
            )
    if not _U16[0] <= c.valid_ms <= _U16[1]:
        raise FishConfigError(f"fin command valid_ms = {c.valid_ms} must be within 0 .. 65535 ms")
    if not _U32[0] <= c.state_time_boot_ms <= _U32[1]:
        raise FishConfigError(
            f"fin command state_time_boot_ms = {c.state_time_boot_ms} must be within 0 .. 2^32-1"
        )
    out["state_time_boot_ms"] = int(c.state_time_boot_ms)
    out["valid_ms"] = int(c.valid_ms)
    return out


def command_from_fields(m: object) -> FinCommand:
    """The FinCommand of a decoded FISH_FIN_COMMAND message (pymavlink message object)."""
    g = m.__getattribute__
    return FinCommand(
        state_time_boot_ms=int(g("state_time_boot_ms")),
        frequency=g("frequency") * FREQ_SCALE,
        bias=g("bias") * FIN_ANGLE_SCALE,
        amplitude=g("amplitude") * FIN_ANGLE_SCALE,
        valid_ms=int(g("valid_ms")),
    )
