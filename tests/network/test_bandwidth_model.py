"""The bandwidth model (eqs. 7.38–7.39): a share chosen for σ steps is delivered in σ steps."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from drhc_env.network.bandwidth import bandwidth_share, delivery_steps


def test_hand_values() -> None:
    # K = 1000 B at 500 B/s with δ = 1 s: 2 s, 2 steps; at 400 B/s: 2.5 s, 3 steps.
    assert delivery_steps(1000.0, 500.0, 1.0) == 2
    assert delivery_steps(1000.0, 400.0, 1.0) == 3
    # σ = 4 steps of δ = 1 s for K = 1000 B needs 250 B/s, half of B = 500 B/s.
    assert bandwidth_share(1000.0, 4, 1.0, 500.0) == 0.5
    with np.errstate(divide="ignore"):
        assert np.isinf(delivery_steps(1000.0, 0.0, 1.0))


@given(
    k=st.floats(1.0, 1e6),
    band=st.floats(1.0, 1e7),
    dt=st.floats(1e-3, 2.0),
    sigma=st.integers(1, 500),
)
def test_a_share_for_sigma_steps_is_delivered_in_sigma_steps(
    k: float, band: float, dt: float, sigma: int
) -> None:
    share = bandwidth_share(k, sigma, dt, band)
    assert delivery_steps(k, share * band, dt) == sigma


def test_broadcasts_over_followers_and_candidates() -> None:
    k = np.array([1000.0, 2000.0])[:, None]
    sigma = np.array([1, 2, 4])[None, :]
    np.testing.assert_allclose(
        bandwidth_share(k, sigma, 0.5, 1000.0), [[2.0, 1.0, 0.5], [4.0, 2.0, 1.0]]
    )
