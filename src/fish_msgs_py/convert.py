"""Pure-math conversions between the fish's quantities and message fields (no ROS imports).

Yaw <-> quaternion for planar poses, seconds <-> ``builtin_interfaces/Time`` stamps with exact
integer nanoseconds, and the finiteness check every publisher and the bag writer apply before a
value leaves a block.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from fish_msgs_py.errors import NonFiniteError

#: Nanoseconds per second.
NS_PER_S = 1_000_000_000
#: Largest ``builtin_interfaces/Time.sec`` (int32).
MAX_STAMP_SEC = 2**31 - 1


def yaw_to_quaternion(psi: float) -> tuple[float, float, float, float]:
    """Quaternion ``(x, y, z, w)`` of a rotation by yaw ``psi`` [rad] about the z axis.

    ``(0, 0, sin(psi/2), cos(psi/2))``; any real ``psi`` is accepted (no wrapping needed).

    Raises:
        NonFiniteError: ``psi`` is NaN or infinite.
    """
    if not math.isfinite(psi):
        msg = f"yaw psi = {psi!r} is not finite"
        raise NonFiniteError(msg)
    half = 0.5 * psi
    return (0.0, 0.0, math.sin(half), math.cos(half))


def quaternion_to_yaw(x: float, y: float, z: float, w: float) -> float:
    """Yaw [rad] in ``[-pi, pi]`` of quaternion ``(x, y, z, w)`` (ZYX Euler yaw).

    ``atan2(2 (w z + x y), w^2 + x^2 - y^2 - z^2)``: unaffected by the quaternion's norm, and
    the exact inverse of :func:`yaw_to_quaternion` for a pure yaw rotation (psi = +-pi included).

    Raises:
        NonFiniteError: a component is NaN or infinite.
        ValueError: the quaternion is zero.
    """
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z) and math.isfinite(w)):
        check_finite("quaternion", (x, y, z, w))  # raises, naming the component
    if x == 0.0 and y == 0.0 and z == 0.0 and w == 0.0:
        msg = "quaternion (0, 0, 0, 0) has no orientation"
        raise ValueError(msg)
    return math.atan2(2.0 * (w * z + x * y), w * w + x * x - y * y - z * z)


def stamp_from_seconds(t: float) -> tuple[int, int]:
    """``(sec, nanosec)`` of time ``t`` [s] since run start, exact to the nanosecond.

    ``round(t * 1e9)`` integer nanoseconds, split by ``divmod``: ``t = 1.23`` gives
    ``(1, 230000000)``.

    Raises:
        NonFiniteError: ``t`` is NaN or infinite.
        ValueError: ``t < 0`` or ``sec`` would not fit an int32.
    """
    if not math.isfinite(t):
        msg = f"stamp time t = {t!r} s is not finite"
        raise NonFiniteError(msg)
    if t < 0.0:
        msg = f"stamp time t = {t!r} s must be >= 0 (time since run start)"
        raise ValueError(msg)
    sec, nanosec = divmod(round(t * 1e9), NS_PER_S)
    if sec > MAX_STAMP_SEC:
        msg = f"stamp time t = {t!r} s exceeds the int32 limit of {MAX_STAMP_SEC} s"
        raise ValueError(msg)
    return sec, nanosec


def ns_from_seconds(t: float) -> int:
    """Integer nanoseconds ``round(t * 1e9)`` of ``t`` [s], checked as in stamp_from_seconds."""
    sec, nanosec = stamp_from_seconds(t)
    return sec * NS_PER_S + nanosec


def seconds_from_stamp(sec: int, nanosec: int) -> float:
    """Time [s] of stamp ``(sec, nanosec)``: ``(sec * 10**9 + nanosec) / 1e9``.

    The integer sum is exact and the one division rounds correctly, so a ``t`` given to a
    whole nanosecond (e.g. ``k / 100``) comes back as the same float.

    Raises:
        ValueError: ``nanosec`` outside ``[0, 10**9)``.
    """
    if not 0 <= nanosec < NS_PER_S:
        msg = f"nanosec = {nanosec!r} must be in [0, {NS_PER_S})"
        raise ValueError(msg)
    return (sec * NS_PER_S + nanosec) / 1e9


def check_finite(name: str, values: float | Iterable[float]) -> None:
    """Raise if ``values`` (a number or an iterable of numbers) holds a NaN or an inf.

    Args:
        name: name of the field, used in the message, e.g. ``"/fish/fin/command.x"``.
        values: one number, or a sequence / numpy array of numbers.

    Raises:
        NonFiniteError: naming the field (with the index for a sequence) and the value.
    """
    try:
        items = iter(values)  # type: ignore[arg-type]
    except TypeError:  # one number (a numpy 0-d array is not iterable either)
        if not math.isfinite(values):  # type: ignore[arg-type]
            msg = f"{name} = {values!r} is not finite"
            raise NonFiniteError(msg) from None
        return
    for i, value in enumerate(items):
        if not math.isfinite(value):
            msg = f"{name}[{i}] = {value!r} is not finite"
            raise NonFiniteError(msg)


def all_finite_vector(values: Iterable[float]) -> bool:
    """True if every number of a 1-D sequence or numpy vector is finite (no NaN, no inf).

    The blocks' per-step input check: ``math.isfinite`` over ``tolist()`` costs a tenth of
    ``np.all(np.isfinite(v))`` for a 3-vector, with the same answer.
    """
    tolist = getattr(values, "tolist", None)
    return all(map(math.isfinite, values if tolist is None else tolist()))
