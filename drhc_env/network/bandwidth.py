"""The bandwidth model of thesis Ch. 7 (eqs. 7.37–7.39), written once for every user of it.

A plan of K bytes sent at r bytes/s takes ⌈K / (r δ)⌉ steps (eq. 7.38); to arrive in σ steps it
needs the share s = K / (δ σ B) of the vehicle's bandwidth B (eq. 7.39), and the shares of one
vehicle's followers must fit its B (eq. 7.37: Σ_j s_j ≤ 1). The network, the Healthy signals,
the allocators and the learned allocator's delay menu all go through these two functions, so a
share chosen for σ steps is delivered in exactly σ steps.
"""

from __future__ import annotations

from typing import Any

import numpy as np

CEIL_TOL = 1e-9
"""Slack of ⌈·⌉ in :func:`delivery_steps`: a rate from :func:`bandwidth_share` for σ steps can
come out a few ulps short, which must not cost a whole step."""


def delivery_steps(packet_bytes: Any, rate: Any, dt: float) -> Any:
    """⌈K / (r δ)⌉ (eq. 7.38): steps a message of ``packet_bytes`` takes at ``rate`` bytes/s.

    Broadcasts like NumPy; a rate of 0 gives inf (call it under ``np.errstate(divide=...)``).
    Returns floats (``int(...)`` them for one message).
    """
    k = np.asarray(packet_bytes, dtype=float)
    return np.ceil(k / (np.asarray(rate, dtype=float) * dt) - CEIL_TOL)


def bandwidth_share(packet_bytes: Any, delay_steps: Any, dt: float, bandwidth: float) -> Any:
    """K / (δ σ B) (eq. 7.39): the share of B that delivers ``packet_bytes`` in σ steps.

    Broadcasts like NumPy (e.g. followers × candidate delays).
    """
    sigma = np.asarray(delay_steps, dtype=float)
    return np.asarray(packet_bytes, dtype=float) / (dt * sigma * bandwidth)
