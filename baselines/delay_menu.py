"""The learned allocator's actions: Pareto-minimal integer delay vectors (Problem 7.1's domain).

Delays are integers, d_ij = ⌈K/(s_ij B δ)⌉ (eqs. 7.37–7.40), so a continuous share is a poor
action: the equal split of bandwidth_3 gives d = 4 on both links only at exactly s = (½, ½),
and any deviation costs one follower a step (a Gaussian policy never outputs it exactly; a
softmax-of-Box-action allocator trained for 60 k agent-steps had a cooperation cost of ≈ 20
against 0.55 for the equal split on bandwidth_3, seeds 100–103, with one ego or with parameter
sharing alike). The
action is therefore an index into the menu of delay vectors σ = (σ_1 … σ_F) that satisfy the
budget Σ_j K/(δ σ_j) ≤ B (eq. 7.37 with τ_ij = δ σ_j, the constraint of Problem 7.1) and that
no other feasible vector improves for one follower without hurting another. For bandwidth_3
(K = 1000 B, B = 500 B/s, δ = 1 s, F = 2): {(3, 6), (4, 4), (6, 3)}.

Shares of a menu entry: s_j ∝ K/(δ σ_j B), scaled to sum 1 over the existing followers (the
leftover can only shorten delays, d_j ≤ σ_j).
"""

from __future__ import annotations

import itertools

import numpy as np

from drhc_env.network.bandwidth import bandwidth_share


def delay_menu(
    n_slots: int, packet_bytes: float, bandwidth: float, dt: float, max_delay: int
) -> np.ndarray:
    """The Pareto-minimal feasible delay vectors (M, n_slots), in lexicographic order.

    Args:
        n_slots: F, the number of follower slots.
        packet_bytes: K, bytes per plan.
        bandwidth: B, bytes/s.
        dt: δ, s.
        max_delay: Largest delay considered (steps).

    Raises:
        ValueError: when not even σ = max_delay on every link fits the budget.
    """
    levels = np.arange(1, max_delay + 1)
    feasible = [
        s
        for s in itertools.product(levels, repeat=n_slots)
        if bandwidth_share(packet_bytes, s, dt, bandwidth).sum() <= 1 + 1e-9  # eq. 7.37
    ]
    if not feasible:
        raise ValueError(
            f"no delay vector up to max_delay={max_delay} fits the budget: K={packet_bytes} B,"
            f" B={bandwidth} B/s, δ={dt} s, {n_slots} followers"
        )
    arr = np.array(feasible)
    minimal = [s for s in arr if not np.any(np.all(arr <= s, axis=1) & np.any(arr < s, axis=1))]
    return np.array(sorted(map(tuple, minimal)), dtype=int)


def menu_shares(
    sigma: np.ndarray, n_followers: int, packet_bytes: float, bandwidth: float, dt: float
) -> np.ndarray:
    """Shares (F,) for the delay vector ``sigma``: ∝ K/(δ σ_j B) over the first followers, sum 1.

    Padding slots (index ≥ ``n_followers``) get 0.
    """
    s = np.zeros(len(sigma))
    if n_followers == 0:
        return s
    s[:n_followers] = bandwidth_share(packet_bytes, sigma[:n_followers], dt, bandwidth)
    return np.asarray(s / s.sum())
