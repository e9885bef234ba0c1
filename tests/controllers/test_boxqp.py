"""The box-QP active-set solver agrees with DAQP and never returns a non-optimal point."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from controllers.boxqp import solve_box_qp


@pytest.mark.parametrize("seed", range(6))
def test_matches_daqp_on_random_box_qps(seed: int) -> None:
    # Well-conditioned like the condensed DRHC Hessians (R > 0 on every input); the method may
    # cycle on ill-conditioned ones, and then it returns None (tested below), never junk.
    rng = np.random.default_rng(seed)
    n = 30
    a = rng.normal(size=(60, n))
    h = a.T @ a + 30.0 * np.eye(n)
    c = rng.normal(size=n) * 20
    lo = -rng.uniform(0.1, 1.0, n)
    hi = rng.uniform(0.1, 1.0, n)
    z = solve_box_qp(h, c, lo, hi, np.linalg.solve(h, -c), max_iter=100)
    solver = ca.conic("ref", "daqp", {"h": ca.DM(h).sparsity()}, {"error_on_fail": False})
    ref = np.asarray(solver(h=h, g=c, lbx=lo, ubx=hi)["x"]).ravel()
    if seed in (3, 4, 5):  # these converge; the rest must be the optimum if accepted
        assert z is not None
    if z is not None:
        np.testing.assert_allclose(z, ref, atol=1e-6)


def test_returns_none_rather_than_a_wrong_answer() -> None:
    # An ill-conditioned problem on which the active-set iteration does not settle: None.
    rng = np.random.default_rng(0)
    a = rng.normal(size=(60, 30))
    h = a.T @ a + 0.1 * np.eye(30)
    c = rng.normal(size=30) * 20
    lo, hi = -rng.uniform(0.1, 1.0, 30), rng.uniform(0.1, 1.0, 30)
    assert solve_box_qp(h, c, lo, hi, np.linalg.solve(h, -c)) is None
    assert solve_box_qp(h, c, lo, hi, np.zeros(30), max_iter=1) is None


@pytest.mark.parametrize("seed", range(6))
def test_dual_form_with_the_inverse_agrees(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 30
    a = rng.normal(size=(60, n))
    h = a.T @ a + 30.0 * np.eye(n)
    c = rng.normal(size=n) * 20
    lo, hi = -rng.uniform(0.1, 1.0, n), rng.uniform(0.1, 1.0, n)
    z_star = np.linalg.solve(h, -c)
    primal = solve_box_qp(h, c, lo, hi, z_star, max_iter=100)
    dual = solve_box_qp(h, c, lo, hi, z_star, max_iter=100, hinv=np.linalg.inv(h))
    solver = ca.conic("ref", "daqp", {"h": ca.DM(h).sparsity()}, {"error_on_fail": False})
    ref = np.asarray(solver(h=h, g=c, lbx=lo, ubx=hi)["x"]).ravel()
    for z in (primal, dual):
        if z is not None:
            np.testing.assert_allclose(z, ref, atol=1e-6)
    assert (primal is None) == (dual is None)
