"""Per-episode diagnosis metrics: detection latency, false positives, false negatives.

A vehicle is *identified* as faulty at step k when it concludes so itself or a neighbour blames
it (rule 3 of §3.2.1, or a missing acknowledgment). Ground truth: its TX or RX device is on the
backup channel at t_k. Only changes are stored, so recording costs two comparisons per step.

Definitions (per episode):

- ``diagnosis_latency_mean`` / ``_max`` (s): for each scored fault event, the time from the first
  step at which the fault is active to the first step at which its vehicle is identified
  (1 step for Healthy-signal detection, 2 for a TX fault found by a missing acknowledgment);
- ``diagnosis_false_negatives``: scored fault events whose vehicle is never identified while the
  fault is active; an event is scored when it is active for at least 3 recorded steps (enough for
  the slowest rule; more with a longer acknowledgment timeout);
- ``diagnosis_false_positives``: false alarms, i.e. maximal runs of steps in which a vehicle is
  identified while its device is healthy at every step of the run and at the step before (a
  belief that outlives a recovery by one step is not an alarm).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from drhc_env.network.faults import FaultEvent

SCORED_MIN_STEPS = 3
"""A fault event is scored when it is active for at least this many recorded steps."""


class DiagnosisRecord:
    """Identified and true fault states of every vehicle, stored at the steps where they change."""

    def __init__(
        self,
        n_vehicles: int,
        events: tuple[FaultEvent, ...],
        dt: float,
        min_steps: int = SCORED_MIN_STEPS,
    ) -> None:
        self.n_vehicles = n_vehicles
        self.min_steps = min_steps
        self.events = events
        self.dt = dt
        self.steps: list[int] = []
        self.identified: list[np.ndarray] = []
        self.truth: list[np.ndarray] = []
        self.last_step = -1

    def add(self, step: int, identified: np.ndarray, truth: np.ndarray) -> None:
        """Record step ``step`` (steps come in increasing order)."""
        self.last_step = step
        if self.steps and (
            np.array_equal(identified, self.identified[-1])
            and np.array_equal(truth, self.truth[-1])
        ):
            return
        self.steps.append(step)
        self.identified.append(identified.copy())
        self.truth.append(truth.copy())

    def dense(self, last: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(identified, truth) as (K + 1, N_v) boolean arrays for steps 0 … ``last``."""
        last = self.last_step if last is None else last
        ident = np.zeros((last + 1, self.n_vehicles), dtype=bool)
        truth = np.zeros_like(ident)
        bounds = [*self.steps, last + 1]
        for r, start in enumerate(self.steps):
            if start > last:
                break
            stop = min(bounds[r + 1], last + 1)
            ident[start:stop] = self.identified[r]
            truth[start:stop] = self.truth[r]
        return ident, truth

    def metrics(self, last: int | None = None) -> dict[str, Any]:
        """The diagnosis metrics of the episode up to step ``last`` (default: the last recorded)."""
        ident, truth = self.dense(last)
        k_end = len(ident) - 1
        latencies: list[float] = []
        missed = 0
        for e in self.events:
            k0 = math.ceil(e.start / self.dt - 1e-9)
            k1 = (
                k_end + 1
                if math.isinf(e.end)
                else min(math.ceil(e.end / self.dt - 1e-9), k_end + 1)
            )
            if k1 - k0 < self.min_steps:
                continue
            hits = np.flatnonzero(ident[k0:k1, e.vehicle])
            if hits.size:
                latencies.append(float(hits[0]) * self.dt)
            else:
                missed += 1
        return {
            "diagnosis_latency_mean": float(np.mean(latencies)) if latencies else float("nan"),
            "diagnosis_latency_max": float(np.max(latencies)) if latencies else float("nan"),
            "diagnosis_false_positives": false_alarms(ident, truth),
            "diagnosis_false_negatives": missed,
        }


def false_alarms(identified: np.ndarray, truth: np.ndarray) -> int:
    """Runs of identified steps with the device healthy at every step of the run and the one before.

    Args:
        identified: (K + 1, N_v) identified as faulty.
        truth: (K + 1, N_v) device faulty.
    """
    before = np.vstack([np.zeros_like(truth[:1]), truth[:-1]])
    touched = truth | before
    count = 0
    for v in range(identified.shape[1]):
        run = identified[:, v]
        if not run.any():
            continue
        edges = np.diff(np.concatenate([[0], run.astype(np.int8), [0]]))
        starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
        count += sum(1 for a, b in zip(starts, stops, strict=True) if not touched[a:b, v].any())
    return count
