"""The cost bound of Lemmas 7.1–7.3 / Theorem 7.1 against hand-derived values and quadrature."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad_vec, solve_ivp
from scipy.linalg import expm

from controllers.allocators.bound import (
    FollowerModel,
    MismatchBound,
    exp_gramian,
    hamiltonian_matrix,
    printed_bound_matrices,
    step_integral,
)

A = np.array([[0, 1, 0, 0], [0, -1, 0, 0], [0, 0, 0, 1], [0, 0, 0, -1.0]])  # eq. 7.44
B = np.array([[0, 0], [1, 0], [0, 0], [0, 1.0]])
Q, R = np.eye(4), np.diag([1.0, 2.0])
S = np.diag([2.0, 1.0, 2.0, 1.0])
P = np.diag([0.72, 0.5, 0.72, 0.5])


def follower(dt: float = 0.5, horizon: float = 2.0, leaders: int = 2) -> FollowerModel:
    return FollowerModel(A, B, Q, R, S, P, leaders, dt, horizon)


def test_hamiltonian_matrix_blocks_by_hand():
    abar = hamiltonian_matrix(A, B, Q, R, S, 2)
    np.testing.assert_array_equal(abar[:4, :4], A)
    # −½ B R⁻¹ B′: only the velocity rows/columns, −½·1 and −½·½
    np.testing.assert_allclose(abar[:4, 4:], np.diag([0, -0.5, 0, -0.25]))
    np.testing.assert_allclose(abar[4:, :4], -2 * (np.eye(4) + 2 * S))  # −2(Q + N_l S)
    np.testing.assert_array_equal(abar[4:, 4:], -A.T)
    # a Hamiltonian matrix: its spectrum is symmetric about the imaginary axis
    ev = np.sort_complex(np.linalg.eigvals(abar))
    np.testing.assert_allclose(np.sort_complex(-ev), ev, atol=1e-9)


def test_step_integral_is_the_printed_m():
    abar = hamiltonian_matrix(A, B, Q, R, S, 2)
    assert abs(np.linalg.det(abar)) > 1e-9
    want = np.linalg.solve(abar, expm(0.3 * abar) - np.eye(8))  # eq. 7.16
    np.testing.assert_allclose(step_integral(abar, 0.3), want, rtol=1e-10, atol=1e-12)
    # also for a singular matrix (A itself has zero eigenvalues): ∫₀^δ e^{sA} ds by quadrature
    ref, _ = quad_vec(lambda s: expm(s * A), 0.0, 0.7)
    np.testing.assert_allclose(step_integral(A, 0.7), ref, rtol=1e-9, atol=1e-12)


def test_gramian_against_quadrature():
    abar = hamiltonian_matrix(A, B, Q, R, S, 1)
    w = np.diag(np.arange(1.0, 9.0))
    ref, _ = quad_vec(lambda s: expm(s * abar).T @ w @ expm(s * abar), 0.0, 1.5, epsrel=1e-10)
    np.testing.assert_allclose(exp_gramian(abar, w, 1.5), ref, rtol=1e-8)


def test_lemma_7_1_first_step_error_is_the_integral_of_eq_7_3():
    bound = MismatchBound(follower(), range(1, 3))
    eps = np.array([0.3, -0.1, 0.2, 0.4])
    dy = np.concatenate([np.zeros(4), 2 * S @ eps])
    for tau in (0.1, 0.5, 1.7):
        ref, _ = quad_vec(lambda s, tau=tau: expm((tau - s) * bound.abar) @ dy, 0.0, tau)
        np.testing.assert_allclose(bound.first_step_error(eps, tau), ref[:4], rtol=1e-9, atol=1e-14)


def test_lemma_7_2_propagation_solves_the_hamiltonian_system():
    """Δz(t) of eq. 7.26 is the free Hamiltonian flow from Δz(t_{k+1}) = M Δȳ."""
    f = follower(dt=0.5)
    bound = MismatchBound(f, range(1, 5))
    eps = np.array([1.0, 0.5, -0.5, 0.2])
    z1 = bound.g0 @ eps
    sigma = 3
    t_end = sigma * f.dt + f.horizon
    sol = solve_ivp(lambda t, z: bound.abar @ z, (f.dt, t_end), z1, rtol=1e-11, atol=1e-13,
                    dense_output=True)  # fmt: skip
    for t in (sigma * f.dt, sigma * f.dt + 0.7, t_end):
        dx, du = bound.propagated_error(eps, sigma, t)
        z = sol.sol(t)
        np.testing.assert_allclose(dx, z[:4], rtol=1e-7, atol=1e-10)
        np.testing.assert_allclose(du, -0.5 * np.linalg.solve(R, B.T) @ z[4:], rtol=1e-7)


@pytest.mark.parametrize("sigma", [1, 2, 4])
def test_theorem_7_1_bound_matrix_against_quadrature(sigma):
    f = follower(dt=0.5, horizon=2.0)
    bound = MismatchBound(f, range(1, 5))
    eps = np.array([0.2, -0.3, 0.1, 0.5])
    wx = Q + 2 * S

    def integrand(t):
        dx, du = bound.propagated_error(eps, sigma, t)
        return np.array([dx @ wx @ dx + du @ R @ du])

    a = sigma * f.dt
    integral, _ = quad_vec(integrand, a, a + f.horizon, epsrel=1e-10)
    dx_end, _ = bound.propagated_error(eps, sigma, a + f.horizon)
    want = integral[0] + dx_end @ P @ dx_end  # eq. 7.43 for one follower
    assert bound.costs(eps)[sigma - 1] == pytest.approx(want, rel=1e-7)


def test_bound_grows_with_the_delay_and_scales_quadratically():
    bound = MismatchBound(follower(dt=1.0, horizon=8.0), range(1, 12))
    eps = np.array([0.0, 1.0, 0.5, 0.0])
    c = bound.costs(eps)
    assert np.all(np.diff(c) > 0)  # a later update costs more (Fig. 7.6's trend)
    np.testing.assert_allclose(bound.costs(3 * eps), 9 * c, rtol=1e-12)
    assert bound.costs(np.zeros(4)).tolist() == [0.0] * 11


def test_printed_variant_against_quadrature_of_eqs_7_14_7_15():
    f = follower(dt=0.5, horizon=2.0)
    n = 4
    abar = hamiltonian_matrix(A, B, Q, R, S, 2)
    m = step_integral(abar, f.dt)
    m2, m4 = m[:n, n:], m[n:, n:]
    eps = np.array([0.2, -0.3, 0.1, 0.5])
    sigma = 2

    def dx(tau):
        return (expm(tau * A) @ m2 + expm(-0.5 * tau * B @ np.linalg.solve(R, B.T)) @ m4) @ (
            2 * S @ eps
        )

    def du(tau):
        inner = expm(-2 * tau * (Q + 2 * S)) @ m2 + expm(-tau * A.T) @ m4
        return -np.linalg.solve(R, B.T) @ inner @ S @ eps

    a = (sigma - 1) * f.dt
    integral, _ = quad_vec(
        lambda t: np.array([dx(t) @ (Q + 2 * S) @ dx(t) + du(t) @ R @ du(t)]), a, a + f.horizon
    )
    want = integral[0] + dx(a + f.horizon) @ P @ dx(a + f.horizon)
    w = printed_bound_matrices(f, range(1, 4), nodes=201)
    assert eps @ w[sigma - 1] @ eps == pytest.approx(want, rel=1e-6)
