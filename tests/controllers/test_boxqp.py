"""The box-QP active-set solver agrees with DAQP and never returns a non-optimal point."""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controllers.boxqp import BoxQP


def _random_box_qp(seed: int, n: int = 30) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(60, n))
    h = a.T @ a + 30.0 * np.eye(n)
    c = rng.normal(size=n) * 20
    lo, hi = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
    return h, c, lo, hi


def _daqp(h: np.ndarray, c: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    solver = ca.conic("ref", "daqp", {"h": ca.DM(h).sparsity()}, {"error_on_fail": False})
    return np.asarray(solver(h=h, g=c, lbx=lo, ubx=hi)["x"]).ravel()


@pytest.mark.parametrize("seed", range(6))
def test_matches_daqp_on_random_box_qps(seed: int) -> None:
    # Well-conditioned like the condensed DRHC Hessians (R > 0 on every input); the iteration
    # may cycle on some (seeds 0-2), and then it says so (None), never returns junk.
    h, c, lo, hi = _random_box_qp(seed)
    found = BoxQP(h).solve(np.linalg.solve(h, -c), lo, hi, max_iter=100)
    assert (found is None) == (seed < 3)
    if found is not None:
        np.testing.assert_allclose(found[0], _daqp(h, c, lo, hi), atol=1e-6)


def test_returns_none_rather_than_a_wrong_answer() -> None:
    # An ill-conditioned problem on which the active-set iteration does not settle: None.
    rng = np.random.default_rng(0)
    a = rng.normal(size=(60, 30))
    h = a.T @ a + 0.1 * np.eye(30)
    c = rng.normal(size=30) * 20
    lo, hi = -rng.uniform(0.1, 1.0, 30), rng.uniform(0.1, 1.0, 30)
    qp = BoxQP(h)
    z_star = np.linalg.solve(h, -c)
    assert qp.solve(z_star, lo, hi) is None
    assert qp.solve(z_star, lo, hi, max_iter=1) is None


def test_warm_starts_from_the_last_active_sets() -> None:
    # Consecutive, slightly different problems (as in a receding horizon): the second solve
    # starts from the first one's active sets and still returns the optimum.
    h, c, lo, hi = _random_box_qp(3)
    qp = BoxQP(h)
    found = qp.solve(np.linalg.solve(h, -c), lo, hi)
    assert found is not None
    first, sets = found
    np.testing.assert_array_equal(sets.at_lower, np.isclose(first, lo) & (first < 0))
    np.testing.assert_array_equal(sets.at_upper, np.isclose(first, hi) & (first > 0))
    c2 = c + np.random.default_rng(9).normal(size=len(c))
    found2 = qp.solve(np.linalg.solve(h, -c2), lo, hi, sets=sets)
    assert found2 is not None
    np.testing.assert_allclose(found2[0], _daqp(h, c2, lo, hi), atol=1e-6)
    # A stale start from an unrelated problem is recovered from (cold restart), not trusted.
    stale = qp.active_set(np.ones(len(c), dtype=bool), np.zeros(len(c), dtype=bool))
    again = qp.solve(np.linalg.solve(h, -c2), lo, hi, sets=stale)
    assert again is not None
    np.testing.assert_allclose(again[0], found2[0], atol=1e-9)


def test_checks_the_gradient_when_the_inverse_is_inexact() -> None:
    # With a perturbed inverse the rounding bound cannot certify the answer, so the free
    # gradient is computed: the wrong z it leads to is refused.
    h, c, lo, hi = _random_box_qp(4)
    qp = BoxQP(h)
    noise = np.random.default_rng(0).normal(size=h.shape) * 1e-3 * np.abs(qp.hinv).max()
    qp.hinv = qp.hinv + noise + noise.T
    qp.inverse_error = float(np.abs(h @ qp.hinv - np.eye(len(h))).max())
    assert qp.solve(np.linalg.solve(h, -c), lo, hi) is None


def test_an_active_set_built_for_another_hessian_is_rebuilt() -> None:
    # Sets carry the factor of their H⁻¹ block; a set from another problem keeps only its masks.
    h1, c, lo, hi = _random_box_qp(3)
    h2 = _random_box_qp(4)[0]
    found = BoxQP(h1).solve(np.linalg.solve(h1, -c), lo, hi)
    assert found is not None
    qp2 = BoxQP(h2)
    again = qp2.solve(np.linalg.solve(h2, -c), lo, hi, sets=found[1])
    assert again is not None and again[1].hinv is qp2.hinv
    np.testing.assert_allclose(again[0], _daqp(h2, c, lo, hi), atol=1e-6)


def test_an_inexact_active_set_factor_is_not_trusted() -> None:
    # A set whose ((H⁻¹)_AA)⁻¹ is off by 1e-3 (its error stated honestly) gives a wrong ν: the
    # certificate then counts that error and the wrong z is refused, never returned.
    h, c, lo, hi = _random_box_qp(3)
    qp = BoxQP(h)
    z_star = np.linalg.solve(h, -c)
    found = qp.solve(z_star, lo, hi)
    assert found is not None
    good = found[1]
    block = qp.hinv[np.ix_(good.index, good.index)]
    inverse = good.inverse * (1.0 + 1e-3)
    error = float(np.abs(block @ inverse - np.eye(len(good.index))).max())
    bad = dataclasses.replace(good, inverse=inverse, error=error)
    assert qp.solve(z_star, lo, hi, sets=bad) is None


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_warm_started_sequences_match_the_reference_at_every_step(seed: int) -> None:
    # A receding-horizon-like sequence: c drifts, the bounds move, and each solve starts from
    # the previous set (its cached factor included). Every accepted answer is DAQP's optimum.
    rng = np.random.default_rng(seed)
    n = 20
    a = rng.normal(size=(40, n))
    h = a.T @ a + 60.0 * np.eye(n)  # conditioned like the DRHC Hessians (R > 0 on every input)
    qp = BoxQP(h)
    c = rng.normal(size=n) * 15
    lo, hi = -rng.uniform(0.2, 1.0, n), rng.uniform(0.2, 1.0, n)
    sets = None
    accepted = 0
    for _ in range(8):
        c = c + rng.normal(size=n) * 3
        shift = rng.normal(size=n) * 0.1
        lo_k, hi_k = lo + shift, hi + shift
        found = qp.solve(np.linalg.solve(h, -c), lo_k, hi_k, sets=sets)
        if found is None:  # allowed (the caller falls back to DAQP), never a wrong answer
            sets = None
            continue
        z, sets = found
        np.testing.assert_allclose(z, _daqp(h, c, lo_k, hi_k), atol=1e-6)
        assert np.all(z >= lo_k) and np.all(z <= hi_k)
        accepted += 1
    assert accepted >= 6  # on such H the iteration settles (300 seeds: 7 or 8 of 8)
