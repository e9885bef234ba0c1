"""Terminal ingredients of the quasi-infinite horizon: the gain K and the penalty P.

Lemma 2.1 (Chen & Allgöwer [10]): with the terminal controller u = K x and
Ã = A + B K + a I, 0 < a < −λ_max(A + B K), the terminal penalty P solves the Lyapunov equation
Ã′P + PÃ = −Q̃ with Q̃ = Q + K′RK. Lemma 6.1 adds the coupling of the N_l + N_f neighbours:
Q̃ = Q + K′RK + (N_l + N_f) S.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy.linalg import solve_continuous_are, solve_continuous_lyapunov


def lqr_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray) -> np.ndarray:
    """Continuous-time LQR gain K (u = K x, so A + B K is Hurwitz) for the penalties (Q, R)."""
    x = solve_continuous_are(a, b, q, r)
    k: np.ndarray = -np.linalg.solve(r, b.T @ x)
    return k


def lyapunov_terminal_penalty(
    a: np.ndarray,
    b: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    s: np.ndarray | None = None,
    n_neighbours: int = 0,
    decay: float | None = None,
    gain: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Terminal penalty P of Lemma 2.1 / Lemma 6.1.

    Args:
        a: Linearized A (n×n).
        b: Linearized B (n×m).
        q: Tracking penalty Q.
        r: Input penalty R.
        s: Coupling penalty S (Lemma 6.1), or ``None`` for Lemma 2.1.
        n_neighbours: N_l + N_f, the number of coupling terms S enters Q̃ with.
        decay: The constant a of Lemma 2.1; default: half of −λ_max(A + B K).
        gain: Terminal gain K; default: the LQR gain for (Q, R).

    Returns:
        (P, K, a): P symmetric positive definite, the terminal gain and the decay used.

    Raises:
        ValueError: if A + B K is not Hurwitz or a is outside (0, −λ_max(A + B K)).
    """
    k = lqr_gain(a, b, q, r) if gain is None else np.asarray(gain, dtype=float)
    acl = a + b @ k
    lam = float(np.max(np.linalg.eigvals(acl).real))
    if lam >= 0:
        raise ValueError(f"terminal controller does not stabilize: max Re λ(A+BK) = {lam:.3g} >= 0")
    alpha = -lam / 2 if decay is None else float(decay)
    if not 0 < alpha < -lam:
        raise ValueError(f"decay a must be in (0, {-lam:.4g}) (Lemma 2.1), got {alpha}")
    q_tilde = q + k.T @ r @ k
    if s is not None and n_neighbours:
        q_tilde = q_tilde + n_neighbours * s
    a_tilde = acl + alpha * np.eye(len(a))
    p = solve_continuous_lyapunov(a_tilde.T, -q_tilde)
    p = 0.5 * (p + p.T)
    return p, k, alpha


_PENALTIES: dict[tuple[Any, ...], tuple[np.ndarray, np.ndarray, float] | Exception] = {}
_MAX_PENALTIES = 256


def shared_terminal_penalty(
    a: np.ndarray,
    b: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    s: np.ndarray | None = None,
    n_neighbours: int = 0,
) -> tuple[np.ndarray, np.ndarray, float]:
    """:func:`lyapunov_terminal_penalty` with its default decay and gain, solved once per input.

    Every controller reset needs it and every episode resets its controllers; a CARE and a
    Lyapunov equation cost ~3 ms. P and K come back read-only; a model that cannot be stabilized
    raises the same error every time.
    """
    arrays = [np.asarray(x, dtype=float) for x in (a, b, q, r, *(() if s is None else (s,)))]
    key = (*((x.shape, x.tobytes()) for x in arrays), s is None, int(n_neighbours))
    hit = _PENALTIES.get(key)
    if hit is None:
        try:
            p, k, alpha = lyapunov_terminal_penalty(a, b, q, r, s, n_neighbours)
            p.setflags(write=False)
            k.setflags(write=False)
            hit = (p, k, alpha)
        except (ValueError, np.linalg.LinAlgError) as e:
            hit = e
        if len(_PENALTIES) >= _MAX_PENALTIES:
            _PENALTIES.clear()
        _PENALTIES[key] = hit
    if isinstance(hit, Exception):
        raise type(hit)(*hit.args)
    return hit
