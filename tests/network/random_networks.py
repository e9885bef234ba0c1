"""Random interaction graphs and bandwidth shares for the network property tests."""

from __future__ import annotations

import numpy as np

from drhc_env.spaces import project_shares


def random_arcs(rng: np.random.Generator, nv: int) -> np.ndarray:
    pairs = [(f, li) for f in range(nv) for li in range(nv) if f != li]
    keep = rng.random(len(pairs)) < 0.6
    if not keep.any():
        keep[rng.integers(len(pairs))] = True
    arcs = np.array([p for p, k in zip(pairs, keep, strict=True) if k], dtype=np.int64)
    return arcs[rng.permutation(len(arcs))]  # the network must not rely on the order


def follower_slots(arcs: np.ndarray, nv: int) -> tuple[np.ndarray, np.ndarray]:
    """Per link: its slot among the sender's followers sorted by id; per vehicle: N_f."""
    slot = np.zeros(len(arcs), dtype=np.intp)
    n_f = np.zeros(nv, dtype=np.intp)
    for v in range(nv):
        links = [li for li in range(len(arcs)) if arcs[li, 1] == v]
        links.sort(key=lambda li: arcs[li, 0])
        for i, li in enumerate(links):
            slot[li] = i
        n_f[v] = len(links)
    return slot, n_f


def random_shares(rng: np.random.Generator, n_f: np.ndarray) -> np.ndarray:
    """Requested shares (with negatives and over-budget rows) projected as the env does."""
    f = max(int(n_f.max()), 1)
    raw = rng.uniform(-0.3, 1.2, (len(n_f), f)) * rng.choice([0.3, 1.0, 3.0], (len(n_f), 1))
    raw *= np.arange(f)[None, :] < n_f[:, None]  # padding slots are no followers
    shares, _ = project_shares(raw)
    return shares
