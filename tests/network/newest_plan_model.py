"""Test helpers shared by the network tests: a plain-Python "newest plan per link" model and the
conservation law every counter set must satisfy."""

from __future__ import annotations

import numpy as np

NONE = -1
COUNTERS = ("sent", "delivered", "superseded", "dropped_loss", "dropped_fault", "dropped_overdue")


def assert_conserved(stats: dict[str, int]) -> None:
    """sent = delivered + superseded + dropped_* + in_flight, with nothing negative in flight."""
    assert stats["in_flight"] >= 0
    assert stats["sent"] == (
        stats["delivered"]
        + stats["superseded"]
        + stats["dropped_loss"]
        + stats["dropped_fault"]
        + stats["dropped_overdue"]
        + stats["in_flight"]
    ), stats


class NewestPlanModel:
    """Reference: per link, the pending messages by arrival step and the newest one held.

    A message sent at step s with delay d arrives at s + d unless dropped (fault before loss
    before overdue); the receiver keeps it if it is newer than what it holds.
    """

    def __init__(self, n_links: int, capacity: int) -> None:
        self.capacity = capacity
        self.pending: list[dict[int, list[int]]] = [{} for _ in range(n_links)]
        self.held = [NONE] * n_links
        self.delay_of: dict[tuple[int, int], int] = {}
        self.counts = dict.fromkeys(COUNTERS, 0)

    def send(self, k, delay, lost, blocked, active=None) -> None:
        for li in range(len(self.held)):
            if active is not None and not active[li]:
                continue
            self.counts["sent"] += 1
            if blocked[li]:
                self.counts["dropped_fault"] += 1
            elif lost[li]:
                self.counts["dropped_loss"] += 1
            elif delay[li] > self.capacity:
                self.counts["dropped_overdue"] += 1
            else:
                self.pending[li].setdefault(k + int(delay[li]), []).append(k)
                self.delay_of[li, k] = int(delay[li])

    def deliver(self, k) -> np.ndarray:
        changed = np.zeros(len(self.held), dtype=bool)
        for li in range(len(self.held)):
            arriving = self.pending[li].pop(k, [])
            if not arriving:
                continue
            newest = max(arriving)
            if newest > self.held[li]:
                self.held[li] = newest
                self.counts["delivered"] += 1
                self.counts["superseded"] += len(arriving) - 1
                changed[li] = True
            else:
                self.counts["superseded"] += len(arriving)
        return changed

    @property
    def in_flight(self) -> int:
        return sum(len(v) for p in self.pending for v in p.values())
