"""Algorithm 7.1 step 3.a: which of my past plans is each follower using now?

Vehicle i keeps, per follower j, the history of its send steps and the delay each message
travelled with. At step k the follower holds the newest plan that has arrived, i.e. the plan sent
at the largest s with s + d_s ≤ k, so d_ij = k − s. The thesis's example (δ = 0.5 s): sends at
T = {0.5, 1.0, 1.5, 2.0} s with delays D = {4, 1, 2, 3} steps give d_ij = 2 at t = 2.5 s. When two
messages qualify the newest wins, and older entries are dropped: they can never be held again.

The plans are kept in a ring of ``capacity`` send steps and the messages in flight in a heap by
arrival step (memory stays bounded); a message whose delay reaches the capacity would outlive its
plan and is treated as never delivered, as the network treats messages past its largest delay.
The plan each follower holds is copied out when it changes, so a follower stuck with an old plan
keeps a correct reference.

The delays are read from the observation key ``follower_delays`` (the delay of the message sent
the step before, as the network applied it, faults and jitter included). A message the loss model
drops is not known to the sender, so the book then assumes it arrived (the thesis assumes no loss).
"""

from __future__ import annotations

import heapq

import numpy as np


class DelayBook:
    """Per-follower history of (send step, delay) and my own past plans.

    Args:
        n_followers: Number of followers F.
        capacity: Send steps whose plans are kept (a ring); a message with a longer delay is
            treated as never delivered.
    """

    def __init__(self, n_followers: int, capacity: int = 64) -> None:
        self.n_followers = n_followers
        self.capacity = capacity
        self.held = np.full(n_followers, -1, dtype=np.int64)
        """Send step of the plan each follower holds (−1: none yet)."""
        self.held_plan: np.ndarray | None = None
        """(F, N + 1, n) copy of the plan each follower holds."""
        self._plans: np.ndarray | None = None
        self._sent = np.full(capacity, -1, dtype=np.int64)  # send step held by each ring slot
        self._due: list[tuple[int, int, int]] = []  # heap of (arrival step, −send step, follower)

    def remember_plan(self, step: int, plan: np.ndarray) -> None:
        """Keep the plan broadcast at ``step``; its delays follow with :meth:`record`."""
        if self._plans is None:
            self._plans = np.zeros((self.capacity, *plan.shape))
            self.held_plan = np.zeros((self.n_followers, *plan.shape))
        slot = step % self.capacity
        self._plans[slot] = plan
        self._sent[slot] = step

    def record(self, step: int, delays: np.ndarray) -> None:
        """Note that the message sent at ``step`` travels ``delays[j]`` steps to follower j."""
        for j, d in enumerate(np.asarray(delays).tolist()):
            d = int(d)
            if 1 <= d < self.capacity:  # longer: its plan leaves the ring before it arrives
                heapq.heappush(self._due, (step + d, -step, j))

    def held_step(self, step: int) -> np.ndarray:
        """Send step of the plan each follower holds at ``step`` (−1: nothing arrived yet).

        The newest arrived message wins; older entries are dropped from the heap as they are
        read, so the history only holds messages still in flight.
        """
        due = self._due
        while due and due[0][0] <= step:
            _, neg_sent, j = heapq.heappop(due)
            sent = -neg_sent
            if sent > self.held[j]:
                self.held[j] = sent
                slot = sent % self.capacity
                plans, held_plan = self._plans, self.held_plan
                if plans is not None and held_plan is not None and self._sent[slot] == sent:
                    held_plan[j] = plans[slot]
        return self.held

    def ages(self, step: int) -> list[int | None]:
        """d_ij = k − s for every follower (``None`` before the first arrival)."""
        return [None if s < 0 else step - int(s) for s in self.held_step(step)]
