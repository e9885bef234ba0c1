"""Bad bandwidth shares (issue 6): negative, non-finite or over-budget shares are projected onto
{s ≥ 0, Σ s ≤ 1}, counted in ``alloc_projected`` and never reach the network as they are."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

import drhc_env
from drhc_env.spaces import project_shares


def _actions(env: Any, alloc: dict[str, Any]) -> dict[str, Any]:
    acts = {}
    for a in env.agents:
        x = env.X[env.possible_agents.index(a)]
        acts[a] = {"u": np.zeros(2), "plan": np.tile(x, (env.horizon_steps + 1, 1))}
        if a in alloc:
            acts[a]["alloc"] = np.asarray(alloc[a], dtype=float)
    return acts


@pytest.mark.parametrize(
    "bad",
    [
        [np.nan, 0.5],
        [0.5, np.inf],
        [np.nan, np.nan],
        [np.inf, np.inf],
        [np.nan, -np.inf],
    ],
)
def test_non_finite_row_becomes_the_equal_split_and_is_counted(bad: list[float]) -> None:
    env = drhc_env.parallel_env("bandwidth_3")
    env.reset(seed=0)
    for k in range(1, 4):
        env.step(_actions(env, {"vehicle_2": bad, "vehicle_1": [0.6, 0.4]}))  # never raises
        shares = env.network.shares
        assert np.all(np.isfinite(shares))
        assert np.all(shares >= 0) and np.all(shares.sum(axis=1) <= 1 + 1e-12)
        np.testing.assert_array_equal(shares[1], [0.5, 0.5])  # eq. 7.40
        np.testing.assert_array_equal(shares[0], [0.6, 0.4])  # feasible rows untouched
        assert env.network_stats()["alloc_projected"] == k
        # vehicle 2's plans travel with the equal split's delay, ⌈2K/(Bδ)⌉ = 4 steps
        assert env.network.delay[env.network.sender == 1].tolist() == [4, 4]


@pytest.mark.parametrize("negative", [-0.3, -np.inf])
def test_negative_shares_are_clipped_before_the_network_sees_them(negative: float) -> None:
    env = drhc_env.parallel_env("bandwidth_3")
    env.reset(seed=0)
    env.step(_actions(env, {a: [negative, 0.6] for a in env.possible_agents}))
    np.testing.assert_array_equal(env.network.shares, np.tile([0.0, 0.6], (3, 1)))
    assert env.network_stats()["alloc_projected"] == 3
    # the zero share means no bandwidth: those messages are overdue, never delivered
    assert (env.network.delay[env.network.follower_slot == 0] > 16).all()


def test_project_shares_fallback_rows() -> None:
    raw = np.array([[np.nan, 0.2], [0.2, 0.3], [2.0, 2.0]])
    fallback = np.full((3, 2), 0.5)
    s, changed = project_shares(raw, fallback)
    np.testing.assert_array_equal(s, [[0.5, 0.5], [0.2, 0.3], [0.5, 0.5]])
    assert changed.tolist() == [True, False, True]
    s0, _ = project_shares(raw)  # no fallback: a non-finite row gets nothing
    np.testing.assert_array_equal(s0[0], [0.0, 0.0])
