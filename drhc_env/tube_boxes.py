"""The boxes the tubes of thesis Ch. 5 are drawn as (``render``, ``--plot``, ``--gif``)."""

from __future__ import annotations

import numpy as np

CORNERS = np.array([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])
"""The corners of the unit box, counter-clockwise."""


def tube_boxes(centres: np.ndarray, alpha: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Corners of the boxes |ξ − ξ^i| ≤ α^i per position axis (eq. 5.8), one per vehicle.

    Args:
        centres: Positions ξ^i (N_v, 2) in m.
        alpha: Tube half-widths α^i (N_v, 2) in m; 0 where a vehicle has no tube.

    Returns:
        Corners (M, 4, 2) for the M vehicles with a tube and a finite position, and their
        indices (M,).
    """
    c = np.asarray(centres, dtype=float)
    a = np.asarray(alpha, dtype=float).reshape(c.shape)
    idx = np.flatnonzero(
        np.isfinite(c).all(axis=1) & np.isfinite(a).all(axis=1) & (a > 0).any(axis=1)
    )
    return c[idx, None, :] + CORNERS[None] * a[idx, None, :], idx
