"""A primal-dual active-set solver for small dense box-constrained QPs (exact, NumPy only).

min ½ z′Hz + c′z  s.t.  l ≤ z ≤ u, with H symmetric positive definite. The active sets are
updated from the multipliers μ = Hz + c (Hintermüller, Ito & Kunisch, SIAM J. Optim. 13, 2003):
A_l = {i : μ_i + (l_i − z_i) > 0}, A_u = {i : μ_i + (u_i − z_i) < 0}; the free variables solve
H_FF z_F = −(c_F + H_FA z_A). It stops when the sets repeat, and the result is accepted only if
it satisfies the KKT conditions (bounds, μ_F = 0, μ ≥ 0 on lower, μ ≤ 0 on upper bounds) to a
tolerance — so an accepted answer is the optimum; otherwise ``None`` (the caller falls back to
DAQP).

:class:`BoxQP` is the form the condensed QPs use for the tube controllers' per-step input box
(eq. 5.31f), one H solved every step: from H⁻¹ and the unconstrained minimizer z* = −H⁻¹c each
iteration solves only an |A|×|A| system in the active set, and it starts from the previous
solve's active sets, which settles most steps in one iteration. On tube_lti_6's problems (62–92
variables) a solve takes ~25 µs; a CasADi conic call costs milliseconds of overhead.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dposv

BoxSets = tuple[np.ndarray, np.ndarray]
"""The active sets (at lower bound, at upper bound) of a box-QP solution, as boolean masks."""


def solve_box_qp(
    h: np.ndarray,
    c: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    start: np.ndarray,
    max_iter: int = 30,
    tol: float = 1e-8,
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
    """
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


class BoxQP:
    """min ½ z′Hz + c′z s.t. l ≤ z ≤ u for one fixed H, solved from the unconstrained z* = −H⁻¹c.

    For active sets A (at lower or upper bound), z = z* + (H⁻¹)_{:,A} ν with
    (H⁻¹)_AA ν = b_A − z*_A, so the gradient Hz + c = e_A ν: ν are the bound multipliers and
    the gradient on the free variables vanishes. The sets are updated from (z, ν) until they
    repeat, which is exactly the KKT sign and bound conditions. What rounding leaves of the
    free gradient, (H H⁻¹ − I)_{F,A} ν, is bounded by ``inverse_error`` · Σ|ν|; when that bound
    does not certify the answer, the free gradient H(z − z*) is computed and checked.

    It keeps nothing between solves (it can serve several problems with the same H); the caller
    keeps the active sets each solve returns and starts the next one from them.

    Args:
        h: H (n×n), symmetric positive definite.
    """

    def __init__(self, h: np.ndarray) -> None:
        self.h = h
        self.hinv = np.linalg.inv(h)
        self.scale = float(np.abs(h).max(initial=0.0))
        self.inverse_error = float(np.abs(h @ self.hinv - np.eye(len(h))).max(initial=0.0))

    def solve(
        self,
        z_star: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        sets: BoxSets | None = None,
        max_iter: int = 30,
        tol: float = 1e-8,
    ) -> tuple[np.ndarray, BoxSets] | None:
        """The minimizer and its active sets, or ``None`` if no certified optimum was reached.

        Args:
            z_star: The unconstrained minimizer −H⁻¹c (n,); the answer is optimal for this c.
            lower: Lower bounds (n,).
            upper: Upper bounds (n,), lower ≤ upper.
            sets: Active sets to start from (the previous step's, returned by the last solve);
                a start that does not settle is retried from the bounds z* violates.
            max_iter: Active-set updates before giving up (per start).
            tol: Tolerance on the free gradient, scaled by max|H| (1 + max|z*|).
        """
        found = None
        if sets is not None:
            found = self._iterate(z_star, lower, upper, sets, max_iter)
        if found is None:
            found = self._iterate(z_star, lower, upper, (z_star < lower, z_star > upper), max_iter)
        if found is None:
            return None
        z, act, nu, final = found
        t = tol * (1.0 + self.scale * (1.0 + float(np.abs(z_star).max(initial=0.0))))
        if self.inverse_error * float(np.abs(nu).sum()) > t:
            grad = self.h @ (z - z_star)
            grad[act] = 0.0
            if float(np.abs(grad).max(initial=0.0)) > t:
                return None
        return z, final

    def _iterate(
        self,
        z_star: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        sets: BoxSets,
        max_iter: int,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, BoxSets] | None:
        """The primal-dual active-set iteration from ``sets``: (z, A, ν, sets) or ``None``."""
        at_l, at_u = sets
        n = len(z_star)
        for _ in range(max_iter):
            act = (at_l | at_u).nonzero()[0]
            z = z_star.copy()
            mu = np.zeros(n)
            nu = mu[:0]  # the multipliers of the active bounds (none yet)
            if len(act):
                target = np.where(at_l[act], lower[act], upper[act])
                rows = self.hinv[act]  # H⁻¹ is symmetric: its rows A are its columns A
                # (H⁻¹)_AA is positive definite (a principal block of one): Cholesky through
                # LAPACK directly, ~5x less call overhead than np.linalg.solve at these sizes.
                _, nu, info = dposv(rows[:, act], target - z_star[act])
                if info != 0:
                    return None
                z += nu @ rows
                z[act] = target
                mu[act] = nu
            new_l = mu + (lower - z) > 0
            new_u = (mu + (upper - z) < 0) & ~new_l
            if new_l.tobytes() == at_l.tobytes() and new_u.tobytes() == at_u.tobytes():
                return z, act, nu, (at_l, at_u)
            at_l, at_u = new_l, new_u
        return None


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
