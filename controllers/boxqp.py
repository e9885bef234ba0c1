"""A primal-dual active-set solver for small dense box-constrained QPs (exact, NumPy only).

min ½ z′Hz + c′z  s.t.  l ≤ z ≤ u, with H symmetric positive definite. The active sets are
updated from the multipliers μ = Hz + c (Hintermüller, Ito & Kunisch, SIAM J. Optim. 13, 2003):
A_l = {i : μ_i + (l_i − z_i) > 0}, A_u = {i : μ_i + (u_i − z_i) < 0}; the free variables solve
H_FF z_F = −(c_F + H_FA z_A). It stops when the sets repeat, and the result is accepted only if
it satisfies the KKT conditions (bounds, μ_F = 0, μ ≥ 0 on lower, μ ≤ 0 on upper bounds) to a
tolerance — so an accepted answer is the optimum; otherwise ``None`` (the caller falls back to
DAQP). It is used for the tube controllers' per-step input box (eq. 5.31f), where a CasADi conic
call costs milliseconds of overhead and this costs a few small linear solves.
"""

from __future__ import annotations

import numpy as np


def solve_box_qp(
    h: np.ndarray,
    c: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    start: np.ndarray,
    max_iter: int = 30,
    tol: float = 1e-8,
    hinv: np.ndarray | None = None,
) -> np.ndarray | None:
    """The minimizer, or ``None`` if the active-set iteration did not reach a KKT point.

    Args:
        h: H (n×n), symmetric positive definite.
        c: Linear term c (n,).
        lower: Lower bounds l (n,).
        upper: Upper bounds u (n,), l ≤ u.
        start: A start point (e.g. the unconstrained minimizer, n,).
        max_iter: Active-set updates before giving up.
        tol: KKT tolerance (scaled by the problem's magnitude).
        hinv: H⁻¹, if known (then ``start`` must be the unconstrained minimizer −H⁻¹c): each
            iteration solves only an |A|×|A| system, z = z* + H⁻¹_{:,A} ν with
            (H⁻¹)_AA ν = b_A − z*_A, ν the bound multipliers.
    """
    if hinv is not None:
        return _solve_dual(h, c, lower, upper, start, hinv, max_iter, tol)
    z = np.clip(start, lower, upper)
    mu = np.zeros_like(z)
    prev: tuple[bytes, bytes] | None = None
    for _ in range(max_iter):
        at_l = mu + (lower - z) > 0
        at_u = (mu + (upper - z) < 0) & ~at_l
        key = (at_l.tobytes(), at_u.tobytes())
        if key == prev:  # the sets repeat: z and μ are already those of this active set
            break
        prev = key
        fixed = at_l | at_u
        free = ~fixed
        z = np.where(at_l, lower, np.where(at_u, upper, z))
        if free.any():
            rhs = -(c[free] + h[np.ix_(free, fixed)] @ z[fixed])
            try:
                z[free] = np.linalg.solve(h[np.ix_(free, free)], rhs)
            except np.linalg.LinAlgError:
                return None
        mu = h @ z + c
        mu[free] = 0.0
    return z if _is_kkt_point(h, c, lower, upper, z, at_l, at_u, tol) else None


def _solve_dual(
    h: np.ndarray,
    c: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    z_star: np.ndarray,
    hinv: np.ndarray,
    max_iter: int,
    tol: float,
) -> np.ndarray | None:
    """The same active-set iteration through H⁻¹ (small systems in the active set only)."""
    z = z_star.copy()
    mu = np.zeros_like(z)
    prev: tuple[bytes, bytes] | None = None
    at_l = at_u = np.zeros(len(z), dtype=bool)
    for _ in range(max_iter):
        at_l = mu + (lower - z) > 0
        at_u = (mu + (upper - z) < 0) & ~at_l
        key = (at_l.tobytes(), at_u.tobytes())
        if key == prev:  # the sets repeat: z and μ are already those of this active set
            break
        prev = key
        act = np.flatnonzero(at_l | at_u)
        z = z_star.copy()
        mu = np.zeros_like(z)
        if len(act):
            target = np.where(at_l[act], lower[act], upper[act])
            try:
                nu = np.linalg.solve(hinv[np.ix_(act, act)], target - z_star[act])
            except np.linalg.LinAlgError:
                return None
            z += hinv[:, act] @ nu
            z[act] = target
            mu[act] = nu
    return z if _is_kkt_point(h, c, lower, upper, z, at_l, at_u, tol) else None


def _is_kkt_point(
    h: np.ndarray,
    c: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    z: np.ndarray,
    at_l: np.ndarray,
    at_u: np.ndarray,
    tol: float,
) -> bool:
    """Whether z is the minimizer: the KKT conditions hold to ``tol`` (scaled by the problem).

    Bounds hold, the gradient vanishes on the free variables and has the sign of a bound
    multiplier on the active ones.
    """
    t = tol * (1.0 + float(np.abs(c).max(initial=0.0)) + float(np.abs(h).max(initial=0.0)))
    grad = h @ z + c
    free = ~(at_l | at_u)
    return bool(
        np.all(z >= lower - t)
        and np.all(z <= upper + t)
        and np.all(np.abs(grad[free]) <= t)
        and np.all(grad[at_l] >= -t)
        and np.all(grad[at_u] <= t)
    )
