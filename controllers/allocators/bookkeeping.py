"""Algorithm 7.1 step 3.a: which of my past plans is each follower using now?

Vehicle i keeps, per follower j, the history of its send steps and the delay each message
travelled with. At step k the follower holds the newest plan that has arrived, i.e. the plan sent
at the largest s with s + d_s ≤ k, so d_ij = k − s. The thesis's example (δ = 0.5 s): sends at
T = {0.5, 1.0, 1.5, 2.0} s with delays D = {4, 1, 2, 3} steps give d_ij = 2 at t = 2.5 s. When two
messages qualify the newest wins, and older entries are removed: they can never be held again.

The delays are read from the observation key ``follower_delays`` (the delay of the message sent
the step before, as the network applied it, faults and jitter included). A message the loss model
drops is not known to the sender, so the book then assumes it arrived (the thesis assumes no loss).
"""

from __future__ import annotations

from collections import deque

import numpy as np


class DelayBook:
    """Per-follower history of (send step, delay) and my own past plans.

    Args:
        n_followers: Number of followers F.
        capacity: Most entries kept per follower (bounded memory on links that never deliver).
    """

    def __init__(self, n_followers: int, capacity: int = 256) -> None:
        self.n_followers = n_followers
        self.capacity = capacity
        self.sent: list[deque[tuple[int, int]]] = [deque() for _ in range(n_followers)]
        self.held: list[int | None] = [None] * n_followers
        self.plans: dict[int, np.ndarray] = {}

    def record(self, step: int, delays: np.ndarray) -> None:
        """Note that the message sent at ``step`` travels ``delays[j]`` steps to follower j."""
        for j in range(self.n_followers):
            q = self.sent[j]
            q.append((step, int(delays[j])))
            if len(q) > self.capacity:
                q.popleft()

    def remember_plan(self, step: int, plan: np.ndarray) -> None:
        """Keep the plan broadcast at ``step`` (until no follower can hold it any more)."""
        self.plans[step] = plan

    def held_step(self, step: int) -> list[int | None]:
        """Send step of the plan each follower holds at ``step`` (``None``: nothing arrived)."""
        for j in range(self.n_followers):
            q = self.sent[j]
            newest = self.held[j]
            for s, d in q:
                if s + d <= step and (newest is None or s > newest):
                    newest = s
            self.held[j] = newest
            if newest is not None:
                while q and q[0][0] < newest:  # older messages can never be held again
                    q.popleft()
        self._forget_plans()
        return list(self.held)

    def ages(self, step: int) -> list[int | None]:
        """d_ij = k − s for every follower (``None`` before the first arrival)."""
        return [None if s is None else step - s for s in self.held_step(step)]

    def _forget_plans(self) -> None:
        """Drop plans older than anything a follower holds or may still receive."""
        needed = [q[0][0] for q in self.sent if q] + [h for h in self.held if h is not None]
        if not needed:
            return
        oldest = min(needed)
        for s in [s for s in self.plans if s < oldest]:
            del self.plans[s]
