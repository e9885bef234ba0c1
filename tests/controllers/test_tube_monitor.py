"""TubeMonitor (eq. 5.8): a newer plan's first sample is checked against the older plan's tube."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.tubes.monitor import TubeMonitor


def _plan(start: tuple[float, float], steps: int = 5) -> np.ndarray:
    """Positions (steps + 1, 2) moving +1 m per step along x from ``start``."""
    return np.array([[start[0] + h, start[1]] for h in range(steps + 1)])


def test_inside_outside_and_the_worst_excess() -> None:
    mon = TubeMonitor()
    radius = np.tile([[0.5, 0.2]], (6, 1))
    mon.update(0, send_step=10, positions=_plan((0.0, 0.0)), alpha=radius)
    # sent 2 steps later: the old plan's sample 2 is (2, 0); the vehicle was at (2.4, 0.1)
    mon.update(0, send_step=12, positions=_plan((2.4, 0.1)), alpha=radius)
    assert (mon.checks, mon.violations) == (1, 0)
    assert mon.worst_excess == pytest.approx(max(0.4 - 0.5, 0.1 - 0.2))
    # next: the sample 1 of the plan sent at 12 is (3.4, 0.1); at (3.4, 0.35) y is 0.05 outside
    mon.update(0, send_step=13, positions=_plan((3.4, 0.35)), alpha=None)
    assert (mon.checks, mon.violations) == (2, 1)
    assert mon.worst_excess == pytest.approx(0.05)
    assert 0 not in mon.pending_slots()  # no tube now: nothing is predicted any more


def test_the_same_plan_again_and_stale_or_too_old_plans_are_not_checked() -> None:
    mon = TubeMonitor()
    radius = np.full((6, 2), 0.1)
    mon.update(1, send_step=10, positions=_plan((0.0, 0.0)), alpha=radius)
    mon.update(1, send_step=10, positions=_plan((9.0, 9.0)), alpha=radius)  # same plan held
    assert mon.checks == 0
    mon.update(1, send_step=20, positions=_plan((9.0, 9.0)), alpha=radius)  # beyond its horizon
    assert mon.checks == 0
    mon.update(1, send_step=15, positions=_plan((9.0, 9.0)), alpha=radius)  # older than held
    assert mon.checks == 0
    assert mon.counters() == {"tube_checks": 0.0, "tube_violations": 0.0}
