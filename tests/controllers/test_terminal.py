"""Terminal ingredients: the Lyapunov penalty of Lemma 2.1 (eq. 2.6) and Lemma 6.1 (eq. 6.10)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.terminal import lqr_gain, lyapunov_terminal_penalty, shared_terminal_penalty
from drhc_env.models import DampedDoubleIntegrator

Q = np.eye(4)
R = np.eye(2)
S = np.diag([2.0, 1.0, 2.0, 1.0])  # eq. 4.8
THESIS_P = np.diag([0.72, 0.5, 0.72, 0.5])  # eq. 4.8, "calculated from the Lyapunov equation"


@pytest.fixture(scope="module")
def ab() -> tuple[np.ndarray, np.ndarray]:
    model = DampedDoubleIntegrator()
    return model.A.copy(), model.B.copy()


def _lyapunov_residual(a, b, p, k, alpha, q_tilde):
    a_tilde = a + b @ k + alpha * np.eye(len(a))
    return a_tilde.T @ p + p @ a_tilde + q_tilde


def test_lemma_2_1_solves_lyapunov_equation(ab):
    a, b = ab
    p, k, alpha = lyapunov_terminal_penalty(a, b, Q, R)
    q_tilde = Q + k.T @ R @ k
    lam_max = np.max(np.linalg.eigvals(a + b @ k).real)
    assert lam_max < 0  # LQR gain stabilizes
    assert 0 < alpha < -lam_max
    np.testing.assert_allclose(_lyapunov_residual(a, b, p, k, alpha, q_tilde), 0.0, atol=1e-9)
    np.testing.assert_allclose(p, p.T, atol=0)
    assert np.linalg.eigvalsh(p).min() > 0
    # The default gain is the LQR gain of (Q, R).
    np.testing.assert_allclose(k, lqr_gain(a, b, Q, R), atol=1e-12)


@pytest.mark.parametrize("n_neighbours", [1, 2, 4])
def test_lemma_6_1_adds_coupling(ab, n_neighbours):
    a, b = ab
    p, k, alpha = lyapunov_terminal_penalty(a, b, Q, R, S, n_neighbours)
    q_tilde = Q + k.T @ R @ k + n_neighbours * S
    np.testing.assert_allclose(_lyapunov_residual(a, b, p, k, alpha, q_tilde), 0.0, atol=1e-9)
    assert np.linalg.eigvalsh(p).min() > 0
    # More coupling terms -> a larger penalty (Q̃ grows, the Lyapunov map is monotone).
    p0, _, _ = lyapunov_terminal_penalty(a, b, Q, R)
    assert np.linalg.eigvalsh(p - p0).min() > 0


def test_explicit_decay_and_gain_are_used(ab):
    a, b = ab
    k = lqr_gain(a, b, Q, R)
    p, k_out, alpha = lyapunov_terminal_penalty(a, b, Q, R, S, 2, decay=0.2, gain=k)
    assert alpha == 0.2
    np.testing.assert_allclose(k_out, k)
    q_tilde = Q + k.T @ R @ k + 2 * S
    np.testing.assert_allclose(_lyapunov_residual(a, b, p, k, 0.2, q_tilde), 0.0, atol=1e-9)


@pytest.mark.parametrize("decay", [0.0, -0.1, 1.0, 1.5, 10.0])
def test_decay_outside_interval_raises(ab, decay):
    # λ(A + B K_LQR) = −1 (double), so the admissible interval is (0, 1).
    a, b = ab
    with pytest.raises(ValueError, match="decay"):
        lyapunov_terminal_penalty(a, b, Q, R, decay=decay)


@pytest.mark.parametrize(
    "gain",
    [
        np.zeros((2, 4)),  # A itself: eigenvalue 0 (the positions are integrators)
        np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]]),  # positive position feedback
    ],
)
def test_non_stabilizing_gain_raises(ab, gain):
    a, b = ab
    with pytest.raises(ValueError, match="stabiliz"):
        lyapunov_terminal_penalty(a, b, Q, R, gain=gain)


def test_report_thesis_p_versus_lyapunov_p(ab):
    """Report the P of Lemma 6.1 for formation_lti_3 next to the thesis's diagonal P (eq. 4.8).

    Penalties of eq. 4.8: Q = I, R = I, S = diag(2, 1, 2, 1), 2 neighbours (as asked; note that
    the controllers count N_l + N_f = 4 on the undirected triangle, each neighbour being both).
    """
    a, b = ab
    p, k, alpha = lyapunov_terminal_penalty(a, b, Q, R, S, 2)
    p_plain, _, _ = lyapunov_terminal_penalty(a, b, Q, R)
    with np.printoptions(precision=4, suppress=True):
        print(f"\nLQR K =\n{k}\ndecay a = {alpha:.6f}")
        print(f"Lemma 2.1 P (no coupling) =\n{p_plain}")
        print(f"Lemma 6.1 P (S, 2 neighbours) =\n{p}")
        print(f"thesis P (eq. 4.8) =\n{THESIS_P}")

    # The computed P is not diagonal: position and velocity are coupled in each axis block.
    assert abs(p[0, 1]) > 1.0 and abs(p[2, 3]) > 1.0
    # Values for this model (exact up to round-off): each axis block is [[32, 19], [19, 14]].
    np.testing.assert_allclose(p[:2, :2], [[32.0, 19.0], [19.0, 14.0]], atol=1e-6)
    np.testing.assert_allclose(p[2:, 2:], p[:2, :2], atol=1e-9)
    np.testing.assert_allclose(p[:2, 2:], 0.0, atol=1e-9)
    assert not np.allclose(p, THESIS_P, atol=0.1)

    # Does the thesis's diagonal P satisfy the Lyapunov inequality Ã′P + PÃ + Q̃ ⪯ 0 (the
    # decrease condition 2.7 / 6.11) for the LQR K?  Computed fact: no, for any a in [0, 1) and
    # with or without the coupling term.  Reason: the first row of A + B K is (0, 1, 0, 0) for
    # every K (ẋ₁ = x₂ does not depend on u), so for any *diagonal* P the (1, 1) entry of
    # Ã′P + PÃ + Q̃ is 2 a p₁₁ + Q̃₁₁ ≥ Q₁₁ = 1 > 0 — a diagonal P can never satisfy (2.6)/(2.7)
    # for this model, whatever its values (DESIGN §5: "check, don't assume").
    for n_nb in (0, 2):
        q_tilde = Q + k.T @ R @ k + n_nb * S
        for a_decay in (0.0, alpha, 0.99):
            m = _lyapunov_residual(a, b, THESIS_P, k, a_decay, q_tilde)
            eig = np.linalg.eigvalsh(0.5 * (m + m.T))
            print(f"thesis P, {n_nb} neighbours, a = {a_decay:.3f}: eig(Ã′P+PÃ+Q̃) = {eig}")
            assert eig.max() > 0  # the inequality fails
            assert m[0, 0] == pytest.approx(2 * a_decay * THESIS_P[0, 0] + q_tilde[0, 0])
            assert m[0, 0] >= 1.0


def test_shared_penalty_is_solved_once_and_read_only(ab):
    a, b = ab
    p, k, alpha = shared_terminal_penalty(a, b, Q, R, S, 2)
    want = lyapunov_terminal_penalty(a, b, Q, R, S, 2)
    np.testing.assert_array_equal(p, want[0])
    np.testing.assert_array_equal(k, want[1])
    assert alpha == want[2]
    again = shared_terminal_penalty(a.copy(), b.copy(), Q.copy(), R.copy(), S.copy(), 2)
    assert again[0] is p  # the same inputs: no second solve
    assert not p.flags.writeable and not k.flags.writeable
    other = shared_terminal_penalty(a, b, Q, R, S, 3)  # more neighbours: a larger P (Lemma 6.1)
    assert np.all(np.linalg.eigvalsh(other[0] - p) > 0)


def test_shared_penalty_repeats_the_error_of_an_unstabilizable_model(ab):
    a, _ = ab
    b = np.zeros((4, 2))  # no input reaches the states: no stabilizing gain
    for _ in range(2):  # the remembered failure raises again
        with pytest.raises((ValueError, np.linalg.LinAlgError)):
            shared_terminal_penalty(a, b, Q, R)
