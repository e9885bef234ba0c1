"""``equal``: every follower gets the same share of the bandwidth (eq. 7.40)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from drhc_env.controller import ControllerError
from drhc_env.spec import AgentSpec


def equal_shares(spec: AgentSpec) -> np.ndarray:
    """B_ij = B / N_f^i, i.e. s_j = 1 / N_f^i on the follower slots, 0 on padding (eq. 7.40)."""
    out = np.zeros(max(spec.max_followers, 1))
    n_f = len(spec.followers)
    if n_f:
        out[:n_f] = 1.0 / n_f
    return out


class EqualAllocator:
    """Eq. 7.40: the same share B / N_f^i for every follower, whatever happens.

    Takes no settings.
    """

    name = "equal"

    def __init__(self, **settings: Any) -> None:
        if settings:
            raise ControllerError(f"equal: takes no settings, got {sorted(settings)}")
        self._shares: np.ndarray | None = None

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Compute the equal split once."""
        self._shares = equal_shares(spec)

    def allocate(self, obs: Mapping[str, np.ndarray], plan: np.ndarray) -> np.ndarray:
        """Return the equal split (a fresh copy)."""
        if self._shares is None:
            raise RuntimeError("equal: call reset(spec) before allocate()")
        return self._shares.copy()
