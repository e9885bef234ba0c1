"""Packet-loss processes, one independent draw per link and step from the episode's RNG."""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np


class LossModel(ABC):
    """Decides which of ``n_links`` packets sent this step are lost."""

    @abstractmethod
    def reset(self, n_links: int, rng: np.random.Generator) -> None:
        """Start a new episode."""

    @abstractmethod
    def draw(self, rng: np.random.Generator) -> np.ndarray | None:
        """Return a boolean mask of lost packets, or ``None`` when nothing can be lost."""


class NoLoss(LossModel):
    """A lossless network."""

    def reset(self, n_links: int, rng: np.random.Generator) -> None:
        """Nothing to reset."""

    def draw(self, rng: np.random.Generator) -> np.ndarray | None:
        """Nothing is lost."""
        return None


class BernoulliLoss(LossModel):
    """Each packet is lost independently with probability ``p``."""

    def __init__(self, p: float) -> None:
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"network.loss.p must be in [0, 1], got {p}")
        self.p = float(p)
        self._n = 0

    def reset(self, n_links: int, rng: np.random.Generator) -> None:
        """Remember the number of links."""
        self._n = n_links

    def draw(self, rng: np.random.Generator) -> np.ndarray | None:
        """Independent Bernoulli draws."""
        return rng.random(self._n) < self.p


class GilbertElliottLoss(LossModel):
    """Burst loss: a two-state Markov chain per link (Gilbert–Elliott).

    Args:
        p_good_bad: Probability per step of switching from the good to the bad state.
        p_bad_good: Probability per step of switching back.
        loss_good: Loss probability in the good state.
        loss_bad: Loss probability in the bad state.
    """

    def __init__(
        self, p_good_bad: float, p_bad_good: float, loss_good: float = 0.0, loss_bad: float = 1.0
    ) -> None:
        for key, v in {
            "p_good_bad": p_good_bad,
            "p_bad_good": p_bad_good,
            "loss_good": loss_good,
            "loss_bad": loss_bad,
        }.items():
            if not 0.0 <= v <= 1.0:
                raise ValueError(f"network.loss.{key} must be in [0, 1], got {v}")
        self.p_gb, self.p_bg = float(p_good_bad), float(p_bad_good)
        self.loss_good, self.loss_bad = float(loss_good), float(loss_bad)
        self.bad = np.zeros(0, dtype=bool)

    def reset(self, n_links: int, rng: np.random.Generator) -> None:
        """Every link starts in the good state."""
        self.bad = np.zeros(n_links, dtype=bool)

    def draw(self, rng: np.random.Generator) -> np.ndarray | None:
        """Advance each link's chain one step, then draw losses in the new state."""
        u = rng.random((2, self.bad.size))
        self.bad = np.where(self.bad, u[0] >= self.p_bg, u[0] < self.p_gb)
        lost: np.ndarray = u[1] < np.where(self.bad, self.loss_bad, self.loss_good)
        return lost
