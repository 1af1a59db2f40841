"""Small vectors as Python floats, for the blocks' per-step code (issue 13, a faster core).

A control step handles 2- and 3-vectors; as numpy arrays each operation costs about a
microsecond of dispatch for a nanosecond of arithmetic. The per-step code therefore computes
in Python floats, operation by operation as the array form would (IEEE double either way),
so the values are the same to the last bit; arrays are made only where a block hands a
vector out.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeAlias

import numpy as np

_FLOAT64 = np.dtype(np.float64)  # the dtype of a float array (compared by identity first)

#: A small vector as the blocks take it: a float array, or a sequence of floats.
Vector: TypeAlias = np.ndarray | Sequence[float]


def floats(values: Any) -> list[float]:
    """The numbers of a vector (numpy array, tuple or list) as a list of Python floats.

    The values ``np.asarray(values, dtype=float).tolist()`` gives, without making an array
    for the common kinds.
    """
    kind = type(values)
    if kind is np.ndarray and (values.dtype is _FLOAT64 or values.dtype == _FLOAT64):
        out: list[float] = values.tolist()
        return out
    if kind is list or kind is tuple:
        return [float(v) for v in values]
    converted: list[float] = np.asarray(values, dtype=float).tolist()
    return converted
