"""Tube-violation bookkeeping a controller can do from its own observations alone.

A plan x^{j,j}_{t_s}(·) starts at j's measured state (eq. 2.34a), so when a newer plan of j
arrives, its first sample is where j really was at its send time t_s′. The monitor compares that
position with the tube it predicted from the previous plan (centre: that plan's sample s′ − s,
radius α at that sample) and counts a violation when any position axis is outside (eq. 5.8).
"""

from __future__ import annotations

from collections.abc import KeysView

import numpy as np

_Prediction = tuple[int, np.ndarray, np.ndarray]  # send step, centre (N + 1, p), radii (N + 1, p)


class TubeMonitor:
    """Counts checks and violations of the tubes predicted for each leader slot.

    Attributes:
        checks: Predictions compared with a later true position.
        violations: Comparisons where the true position was outside the tube.
        worst_excess: Largest (|ξ − ξ_plan| − α) seen in m (negative: always inside).
    """

    def __init__(self, tol: float = 1e-6) -> None:
        self.tol = tol
        self.checks = 0
        self.violations = 0
        self.worst_excess = -np.inf
        self._pred: dict[int, _Prediction] = {}

    def update(
        self,
        slot: int,
        send_step: int,
        positions: np.ndarray,
        alpha: np.ndarray | None,
    ) -> None:
        """Check the stored prediction of ``slot`` against a plan sent at ``send_step``.

        Args:
            slot: Leader slot.
            send_step: Step t_s′/δ at which the held plan was sent.
            positions: (N + 1, p) the held plan's positions (row 0: the true position then).
            alpha: (N + 1, p) the tube radius now predicted around it, or ``None`` (no tube).

        The monitor keeps ``positions`` and ``alpha`` as given (no copy): pass arrays that are
        not written to afterwards (a fresh slice, a read-only tube table).
        """
        old = self._pred.get(slot)
        if old is not None:
            sent, centre, radius = old
            if send_step == sent:  # the same plan again: nothing to check or store
                return
            s = send_step - sent
            if 0 < s < len(centre):
                # a few position axes: Python floats beat NumPy's per-call overhead here
                excess = max(
                    abs(p - c) - r
                    for p, c, r in zip(
                        positions[0].tolist(), centre[s].tolist(), radius[s].tolist(), strict=True
                    )
                )
                self.checks += 1
                self.violations += int(excess > self.tol)
                self.worst_excess = max(self.worst_excess, excess)
        if alpha is None:
            self._pred.pop(slot, None)
        else:
            self._pred[slot] = (send_step, positions, alpha)

    def pending_slots(self) -> KeysView[int]:
        """Slots with a stored prediction (on other slots, ``update`` without a tube is a no-op)."""
        return self._pred.keys()

    def counters(self) -> dict[str, float]:
        """``tube_checks``, ``tube_violations``."""
        return {"tube_checks": float(self.checks), "tube_violations": float(self.violations)}
