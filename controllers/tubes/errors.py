"""The error every tube computation raises for bad input (it says what and why)."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


class TubeError(ValueError):
    """A tube that cannot be computed: bad μ or d, infeasible LMI, unsupported model."""


def check_delay(d: int | float) -> int:
    """Return the delay d (steps) as an int ≥ 0, or raise :class:`TubeError` naming the value."""
    if isinstance(d, bool) or not isinstance(d, (int, float, np.integer, np.floating)):
        raise TubeError(f"delay d must be a whole number of steps >= 0, got {d!r}")
    if not math.isfinite(float(d)) or float(d) < 0 or float(d) != int(d):
        raise TubeError(f"delay d must be a whole number of steps >= 0, got {d!r}")
    return int(d)


def check_mu(mu: float | Sequence[float] | np.ndarray, m: int) -> np.ndarray:
    """Return the manoeuvrability μ (eq. 5.16) as an (m,) array ≥ 0 (a scalar is broadcast).

    Raises:
        TubeError: for a negative or non-finite entry or a wrong length.
    """
    arr = np.asarray(mu, dtype=float)
    if arr.ndim == 0:
        arr = np.full(m, float(arr))
    if arr.shape != (m,):
        raise TubeError(f"manoeuvrability mu must be a scalar or have {m} entries, got {mu!r}")
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise TubeError(f"manoeuvrability mu must be finite and >= 0, got {arr.tolist()}")
    return arr
