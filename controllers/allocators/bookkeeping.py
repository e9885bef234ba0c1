"""Algorithm 7.1 step 3.a: which of my past plans is each follower using now?

Vehicle i keeps, per follower j, the history of its send steps and the delay each message
travelled with. At step k the follower holds the newest plan that has arrived, i.e. the plan sent
at the largest s with s + d_s ≤ k, so d_ij = k − s. The thesis's example (δ = 0.5 s): sends at
T = {0.5, 1.0, 1.5, 2.0} s with delays D = {4, 1, 2, 3} steps give d_ij = 2 at t = 2.5 s. When two
messages qualify the newest wins, and older entries are dropped: they can never be held again.

The history is a ring of ``capacity`` send steps (memory stays bounded); a message whose delay
exceeds the capacity leaves the ring before it arrives and is treated as never delivered, as the
network treats messages past its largest delay. The plan each follower holds is copied out when
it changes, so a follower stuck with an old plan keeps a correct reference.

The delays are read from the observation key ``follower_delays`` (the delay of the message sent
the step before, as the network applied it, faults and jitter included). A message the loss model
drops is not known to the sender, so the book then assumes it arrived (the thesis assumes no loss).
"""

from __future__ import annotations

import numpy as np

NEVER = np.iinfo(np.int64).max // 2
"""Arrival step of a message whose delay is not known yet."""


class DelayBook:
    """Per-follower history of (send step, delay) and my own past plans.

    Args:
        n_followers: Number of followers F.
        capacity: Send steps remembered (a ring; also the plans kept).
    """

    def __init__(self, n_followers: int, capacity: int = 64) -> None:
        self.n_followers = n_followers
        self.capacity = capacity
        self.send_step = np.full(capacity, -1, dtype=np.int64)
        self.arrival = np.full((capacity, n_followers), NEVER, dtype=np.int64)
        self.held = np.full(n_followers, -1, dtype=np.int64)
        """Send step of the plan each follower holds (−1: none yet)."""
        self.held_plan: np.ndarray | None = None
        """(F, N + 1, n) copy of the plan each follower holds."""
        self._plans: np.ndarray | None = None
        self._rows = np.arange(n_followers)

    def remember_plan(self, step: int, plan: np.ndarray) -> None:
        """Keep the plan broadcast at ``step``; its delays follow with :meth:`record`."""
        if self._plans is None:
            self._plans = np.zeros((self.capacity, *plan.shape))
            self.held_plan = np.zeros((self.n_followers, *plan.shape))
        slot = step % self.capacity
        self._plans[slot] = plan
        self.send_step[slot] = step
        self.arrival[slot] = NEVER

    def record(self, step: int, delays: np.ndarray) -> None:
        """Note that the message sent at ``step`` travels ``delays[j]`` steps to follower j."""
        slot = step % self.capacity
        if self.send_step[slot] != step:  # a send whose plan was not remembered
            self.send_step[slot] = step
            self.arrival[slot] = NEVER
        self.arrival[slot] = step + np.asarray(delays, dtype=np.int64)

    def held_step(self, step: int) -> np.ndarray:
        """Send step of the plan each follower holds at ``step`` (−1: nothing arrived yet)."""
        arrived = np.where(self.arrival <= step, self.send_step[:, None], -1).max(axis=0)
        newer = arrived > self.held
        if newer.any():
            self.held = np.where(newer, arrived, self.held)
            if self._plans is not None and self.held_plan is not None:
                idx = np.flatnonzero(newer)
                self.held_plan[idx] = self._plans[self.held[idx] % self.capacity]
        return self.held

    def ages(self, step: int) -> list[int | None]:
        """d_ij = k − s for every follower (``None`` before the first arrival)."""
        return [None if s < 0 else step - int(s) for s in self.held_step(step)]
