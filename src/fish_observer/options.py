"""The observer's scenario options beyond the paper's K and enabled_from (issue 10).

``observer: {kind: internal_model, frequencies: [1.0], bandwidth: 0.8,
estimate_frequency: false, fin_map: true, fin_phase: false, tail_sync: true}`` in a scenario;
every key is optional and the defaults are those of :class:`fish_observer.block.ObserverConfig`
(kind ``paper``).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from fish_msgs_py.errors import FishConfigError
from fish_observer.block import ObserverConfig

#: Scenario keys of the observer section beyond K and enabled_from.
OBSERVER_OPTION_KEYS = (
    "kind",
    "frequencies",
    "bandwidth",
    "estimate_frequency",
    "fin_map",
    "fin_phase",
    "tail_sync",
)


def config_from_options(gain: float, options: Mapping[str, Any]) -> ObserverConfig:
    """The :class:`ObserverConfig` of the paper's K plus the scenario's options.

    Raises:
        FishConfigError: an unknown key, a wrong type or a value out of range (names it).
    """
    unknown = sorted(k for k in options if k not in OBSERVER_OPTION_KEYS)
    if unknown:
        raise FishConfigError(
            f"{unknown[0]}: unknown observer key; allowed: K, enabled_from, "
            f"{', '.join(OBSERVER_OPTION_KEYS)}"
        )
    base = ObserverConfig(gain=float(gain))
    kwargs: dict[str, Any] = {}
    if "kind" in options:
        if not isinstance(options["kind"], str):
            raise FishConfigError(f"kind={options['kind']!r} must be a string")
        kwargs["kind"] = options["kind"]
    if "frequencies" in options:
        f = options["frequencies"]
        if isinstance(f, (int, float)) and not isinstance(f, bool):
            f = [f]
        if not isinstance(f, (list, tuple)) or not all(
            isinstance(x, (int, float)) and not isinstance(x, bool) for x in f
        ):
            raise FishConfigError(f"frequencies={f!r} must be a list of numbers in rad/s")
        kwargs["frequencies"] = tuple(float(x) for x in f)
    if "bandwidth" in options:
        b = options["bandwidth"]
        if isinstance(b, bool) or not isinstance(b, (int, float)):
            raise FishConfigError(f"bandwidth={b!r} must be a number in rad/s")
        kwargs["bandwidth"] = float(b)
    for key in ("estimate_frequency", "fin_map", "fin_phase", "tail_sync"):
        if key in options:
            if not isinstance(options[key], bool):
                raise FishConfigError(f"{key}={options[key]!r} must be true or false")
            kwargs[key] = options[key]
    return ObserverConfig(**{**{f: getattr(base, f) for f in base.__dataclass_fields__}, **kwargs})


def check_observer_options(options: Mapping[str, Any]) -> None:
    """Raise FishConfigError if the options do not make a valid observer (names the key)."""
    config_from_options(0.78, options)
