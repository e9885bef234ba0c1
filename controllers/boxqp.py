"""A primal-dual active-set solver for small dense box-constrained QPs (exact, NumPy only).

min ½ z′Hz + c′z  s.t.  l ≤ z ≤ u, with H symmetric positive definite. The active sets are
updated from the bound multipliers ν (Hintermüller, Ito & Kunisch, SIAM J. Optim. 13, 2003)
until they are the KKT point's, and an answer is accepted only when its free gradient is
certified to a tolerance — so an accepted answer is the optimum; otherwise ``None`` (the caller
falls back to DAQP).

:class:`BoxQP` is the form the condensed QPs use for the tube controllers' per-step input box
(eq. 5.31f), one H solved every step: from H⁻¹ and the unconstrained minimizer z* = −H⁻¹c each
iteration solves only an |A|×|A| system in the active set, and it starts from the previous
solve's active set, which settles most steps in one iteration. A set keeps the inverse of its
(H⁻¹)_AA block, so a step whose set did not change (291 of tube_lti_6's 372 box solves) costs
two small matrix-vector products and the KKT test, no factorization. On tube_lti_6's problems
(62–92 variables) the median solve inside an episode takes ~17 µs (the mean, with the steps
whose set changes, ~35 µs); a CasADi conic call costs milliseconds of overhead.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dposv


@dataclass(eq=False)
class ActiveSet:
    """The bounds active at a box-QP solution, with what a solve on them needs (one H⁻¹).

    Built by :meth:`BoxQP.active_set`; :meth:`BoxQP.solve` returns the set of its answer, and a
    caller that solves a similar problem next (a receding horizon) passes it back as the start,
    so an unchanged set costs no factorization.

    Attributes:
        at_lower: Variables at their lower bound (n,), boolean.
        at_upper: Variables at their upper bound (n,), boolean, disjoint from ``at_lower``.
        index: The active variables A (sorted).
        sign: +1 on A at a lower bound, −1 at an upper one: the KKT sign of each multiplier.
        rows: (H⁻¹)_{A,:}, read-only.
        inverse: ((H⁻¹)_AA)⁻¹ from its Cholesky factor, read-only.
        hinv: The H⁻¹ the set was built for (a set is only used with the same one).
        error: max|(H⁻¹)_AA · inverse − I| (rounding of ``inverse``), computed when the set is
            first the answer's (sets passed through on the way there never need it).
    """

    at_lower: np.ndarray
    at_upper: np.ndarray
    index: np.ndarray
    sign: np.ndarray
    rows: np.ndarray
    inverse: np.ndarray
    hinv: np.ndarray
    error: float | None = None


class BoxQP:
    """min ½ z′Hz + c′z s.t. l ≤ z ≤ u for one fixed H, solved from the unconstrained z* = −H⁻¹c.

    For active sets A (at lower or upper bound), z = z* + (H⁻¹)_{:,A} ν with
    (H⁻¹)_AA ν = b_A − z*_A, so the gradient Hz + c = e_A ν: ν are the bound multipliers and
    the gradient on the free variables vanishes. A set is the optimum's exactly when ν has the
    KKT sign on it (ν > 0 at lower, ν < 0 at upper bounds) and the free variables are within
    their bounds; otherwise the sets are updated from (z, ν). What rounding leaves of the free
    gradient, (H H⁻¹ − I)_{F,A} ν − H_{F,A} r (r: the residual of the solve for ν), is bounded
    by ``inverse_error`` · Σ|ν| + max|H| · ``ActiveSet.error`` · Σ|b_A − z*_A|; when that bound
    does not certify the answer, the free gradient H(z − z*) is computed and checked.

    It keeps nothing between solves (it can serve several problems with the same H); the caller
    keeps the :class:`ActiveSet` each solve returns and starts the next one from it.

    Args:
        h: H (n×n), symmetric positive definite.
    """

    def __init__(self, h: np.ndarray) -> None:
        self.h = h
        self.hinv = np.linalg.inv(h)
        self.scale = float(np.abs(h).max(initial=0.0))
        self.inverse_error = float(np.abs(h @ self.hinv - np.eye(len(h))).max(initial=0.0))

    def active_set(self, at_lower: np.ndarray, at_upper: np.ndarray) -> ActiveSet | None:
        """The :class:`ActiveSet` of these masks, or ``None`` if (H⁻¹)_AA is not PD numerically.

        Args:
            at_lower: Variables at their lower bound (n,), boolean.
            at_upper: Variables at their upper bound (n,), boolean; where both are set, the
                lower bound is taken.
        """
        at_lower = np.asarray(at_lower, dtype=bool)
        at_upper = np.asarray(at_upper, dtype=bool) & ~at_lower
        index = (at_lower | at_upper).nonzero()[0]
        rows = self.hinv[index]
        block = rows[:, index]
        # (H⁻¹)_AA is positive definite (a principal block of one): its inverse through its
        # Cholesky factor (LAPACK posv), once per set.
        inverse, info = np.zeros((0, 0)), 0
        if len(index):
            _, inverse, info = dposv(block, np.eye(len(index)))
        if info != 0:
            return None
        sign = np.where(at_upper[index], -1.0, 1.0)
        rows.setflags(write=False)  # the factor is reused by later solves
        inverse.setflags(write=False)
        return ActiveSet(at_lower, at_upper, index, sign, rows, inverse, self.hinv)

    def solve(
        self,
        z_star: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        sets: ActiveSet | None = None,
        max_iter: int = 30,
        tol: float = 1e-8,
    ) -> tuple[np.ndarray, ActiveSet] | None:
        """The minimizer and its active set, or ``None`` if no certified optimum was reached.

        Args:
            z_star: The unconstrained minimizer −H⁻¹c (n,); the answer is optimal for this c.
            lower: Lower bounds (n,).
            upper: Upper bounds (n,), lower ≤ upper.
            sets: The active set to start from (the last solve's); a start that does not
                settle is retried from the bounds z* violates.
            max_iter: Active-set updates before giving up (per start).
            tol: Tolerance on the free gradient, scaled by max|H| (1 + max|z*|).
        """
        found = None
        if sets is not None:
            found = self._iterate(z_star, lower, upper, sets, max_iter)
        if found is None:
            cold = self.active_set(z_star < lower, z_star > upper)
            found = None if cold is None else self._iterate(z_star, lower, upper, cold, max_iter)
        if found is None:
            return None
        z, nu_sum, b_sum, final = found
        assert final.error is not None  # set by _iterate on the answer's set
        bound = self.inverse_error * nu_sum + self.scale * final.error * b_sum
        t = tol * (1.0 + self.scale)
        if not bound <= t:  # the cheap threshold failed: the full one, then the gradient
            t = tol * (1.0 + self.scale * (1.0 + float(np.abs(z_star).max(initial=0.0))))
            if not bound <= t:
                grad = self.h @ (z - z_star)
                grad[final.index] = 0.0
                if not float(np.abs(grad).max(initial=0.0)) <= t:
                    return None
        return z, final

    def _iterate(
        self,
        z_star: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        start: ActiveSet,
        max_iter: int,
    ) -> tuple[np.ndarray, float, float, ActiveSet] | None:
        """The active-set iteration from ``start``: (z, Σ|ν|, Σ|b_A − z*_A|, set) or ``None``."""
        s: ActiveSet | None = start
        for _ in range(max_iter):
            if s is not None and s.hinv is not self.hinv:  # built for another H
                s = self.active_set(s.at_lower, s.at_upper)
            if s is None:
                return None
            target = np.where(s.at_upper, upper, lower)[s.index]
            b = target - z_star[s.index]
            nu = s.inverse @ b
            z = z_star + nu @ s.rows
            z[s.index] = target
            signed = s.sign * nu  # > 0 where the multiplier has its KKT sign
            if signed.min(initial=np.inf) > 0 and not ((z < lower) | (z > upper)).any():
                if s.error is None:
                    k = len(s.index)
                    residual = s.rows[:, s.index] @ s.inverse - np.eye(k)
                    s.error = float(np.abs(residual).max(initial=0.0))
                return z, float(signed.sum()), float(np.abs(b).sum()), s
            mu = np.zeros(len(z))
            mu[s.index] = nu
            at_l = mu + (lower - z) > 0
            s = self.active_set(at_l, mu + (upper - z) < 0)
        return None
