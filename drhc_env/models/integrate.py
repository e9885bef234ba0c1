"""Time discretization: exact zero-order hold for LTI models, RK4 for the rest."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from scipy.linalg import expm


def zoh_matrices(a: np.ndarray, b: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH discretization of ẋ = A x + B u over ``dt`` seconds.

    Uses the block exponential exp([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]].

    Returns:
        (A_d, B_d) with A_d = e^{A dt} and B_d = ∫₀^dt e^{A s} ds B.
    """
    n, m = b.shape
    block = np.zeros((n + m, n + m))
    block[:n, :n] = a
    block[:n, n:] = b
    e = expm(block * dt)
    return e[:n, :n].copy(), e[:n, n:].copy()


def rk4_step(f: Callable[[Any, Any], Any], x: Any, u: Any, h: float) -> Any:
    """One classical Runge–Kutta step of ẋ = f(x, u) with u held constant; any back-end."""
    k1 = f(x, u)
    k2 = f(x + (h / 2) * k1, u)
    k3 = f(x + (h / 2) * k2, u)
    k4 = f(x + h * k3, u)
    return x + (h / 6) * (k1 + 2 * k2 + 2 * k3 + k4)
