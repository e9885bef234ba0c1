"""Features of the learned bandwidth allocator: what a vehicle knows when it splits B.

Built from exactly the allocator protocol's inputs — the vehicle's observation and the plan its
controller broadcasts this step — plus a memory of its own past plans, so the training env and
the deployed :class:`baselines.learned.PPOAllocator` compute them identically.

The central quantity is the mismatch of Ch. 7: a follower j that holds the plan sent d steps
ago sees ε_{t_k}(t) = x^{i,i}_{t_k}(t) − x^{i,i}_{t_{k−d}}(t) on the overlap of the two plans
(Fig. 7.2); Remark 7.1 (eq. 7.34) approximates its effect on [t_k, t_{k+1}] by
ε̄ = (ε(t_{k+1}) − ε(t_k)) / 2. Per follower slot the vector holds

    [exists, d_ij / d_max, ‖ε̄‖ at d = d_ij, mean_t ‖ε(t)‖ at d = d_ij]

and, for the fleet-independent lags ℓ in :data:`LAGS`, mean_t ‖ε(t)‖ at d = ℓ (what a
follower would see at other delays). Norms are compressed with log1p. Before ℓ past plans
exist, the mismatch at lag ℓ is 0.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

LAGS = (1, 2, 4, 8)
"""Delays (steps) at which the fleet-independent mismatch is reported."""
PER_SLOT = 4


def feature_size(max_followers: int) -> int:
    """Length of the feature vector for ``max_followers`` follower slots."""
    return PER_SLOT * max(max_followers, 1) + len(LAGS)


def feature_space(max_followers: int) -> spaces.Box:
    """The float32 Box of the features (all entries are finite and ≥ 0)."""
    return spaces.Box(0.0, np.inf, (feature_size(max_followers),), dtype=np.float32)


def plan_mismatch(new: np.ndarray, old: np.ndarray, d: int) -> tuple[float, float]:
    """(‖ε̄‖ of eq. 7.34, mean ‖ε(t)‖) between a plan and the one sent ``d`` steps earlier.

    Args:
        new: x^{i,i}_{t_k}(·), (N+1, n), sample h at t_{k+h}.
        old: x^{i,i}_{t_{k−d}}(·), (N+1, n), sample h at t_{k−d+h}.
        d: Age of ``old`` in steps (≥ 1; clipped to N so one sample always overlaps).
    """
    last = new.shape[0] - 1
    d = int(min(max(d, 1), last))
    eps = new[: last + 1 - d] - old[d:]  # ε(t_{k+h}), h = 0 … N − d
    bar = 0.5 * (eps[1] - eps[0]) if len(eps) > 1 else np.zeros_like(eps[0])
    return float(np.linalg.norm(bar)), float(np.linalg.norm(eps, axis=1).mean())


class MismatchFeatures:
    """The allocator's feature vector, with the memory of the vehicle's own past plans.

    Args:
        max_followers: F, the number of follower slots.
        max_delay: d_max in steps, the scale of the delay entries.
        history: Plans remembered (at least the largest delay of interest, ≥ max(LAGS)).
    """

    def __init__(self, max_followers: int, max_delay: float, history: int) -> None:
        self.fmax = max(max_followers, 1)
        self.max_delay = float(max(max_delay, 1.0))
        self.n_followers = self.fmax
        self._plans: deque[np.ndarray] = deque(maxlen=max(history, max(LAGS)) + 1)

    def reset(self, n_followers: int) -> None:
        """Forget the plans of the previous episode; slots ≥ ``n_followers`` are padding."""
        if not 0 <= n_followers <= self.fmax:
            raise ValueError(f"n_followers must be in [0, {self.fmax}], got {n_followers}")
        self.n_followers = n_followers
        self._plans.clear()

    def update(self, obs: Mapping[str, np.ndarray], plan: np.ndarray) -> np.ndarray:
        """Remember ``plan`` (sent this step) and return the features (float32)."""
        plan = np.array(plan, dtype=float)
        self._plans.appendleft(plan)  # index ℓ: the plan sent ℓ steps ago
        delays = np.asarray(obs["follower_delays"], dtype=float)
        out = np.zeros(feature_size(self.fmax), dtype=np.float32)
        for j in range(self.n_followers):
            bar, mean = self._mismatch(int(delays[j]))
            out[PER_SLOT * j : PER_SLOT * (j + 1)] = (
                1.0,
                delays[j] / self.max_delay,
                np.log1p(bar),
                np.log1p(mean),
            )
        base = PER_SLOT * self.fmax
        for k, lag in enumerate(LAGS):
            out[base + k] = np.log1p(self._mismatch(lag)[1])
        return out

    def _mismatch(self, d: int) -> tuple[float, float]:
        if d >= len(self._plans):
            return 0.0, 0.0
        return plan_mismatch(self._plans[0], self._plans[d], d)
