"""Reachable-set tubes of LTI vehicles (thesis §5.2.1: Lemma 5.1, Theorem 5.1, Lemma 5.2).

For ẋ = Ax + Bu (5.4) and inputs of energy ∫u′u dt ≤ β (5.5), the reachable set from x_0 lies in
the ellipsoid (x − x_0)′M(x − x_0) ≤ β (5.6). Applied to the deviation Δx between a neighbour's
delayed plan and what it really does (5.10–5.12), with the input deviation of a vehicle whose
plans change by at most μ per step (5.16), β(d) = d³ δ μ′μ (5.17), and the tube radius along each
position axis p is the ellipsoid's half-width (5.9, 5.15).

Conventions used here:

* M is the *shape* matrix of the ellipsoid, in the model's own state ordering (e.g.
  ``[x, vx, y, vy]`` for :class:`~drhc_env.models.DampedDoubleIntegrator`, ``[x, y, vx, vy]``
  for :class:`~drhc_env.models.StabilizedDoubleIntegrator`); the position axes are the model's
  ``position_index``.
* The half-width of {Δx : Δx′MΔx ≤ β} along axis p is √(β (M⁻¹)_pp). For a diagonal M this is
  the thesis's √(β/m_pp) (5.9); for a full M (a finite-horizon Gramian with coupled axes) it is
  the correct, larger value (√(β/m_pp) would under-estimate it).
* μ is a per-input-component bound (5.2: |·| is component-wise), so μ′μ = Σ_c μ_c²; a scalar μ
  means the same bound on every input.
* The tube is the axis-aligned box |ξ(t) − ξ_plan(t)| < α (5.3, 5.8) around the delayed plan.

Methods (:func:`lti_tube`):

* ``"lmi"``: the diagonal M of the LMI (5.7) solved by an SDP solver (CVXPY + Clarabel),
  maximizing log det M (the smallest such ellipsoid). Needs a Hurwitz A: for a marginally
  stable model (an integrator) the LMI has no M > 0 — its reachable set grows without bound.
* ``"gramian"``: M = W⁻¹ with W the controllability Gramian — the infinite-horizon one
  (AW + WA′ + BB′ = 0) for a stable A, or, with ``horizon`` set, the finite-horizon
  W(T) = ∫_0^T e^{As}BB′e^{A′s} ds, which exists for any controllable pair and bounds the
  reachable set at every t ≤ T (W(t) ≤ W(T)).
* ``"auto"``: ``"lmi"`` for a Hurwitz A, else the finite-horizon Gramian over ``horizon``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla

from controllers.tubes.errors import TubeError, check_delay, check_mu

LMI_EPS = 1e-9
"""Strictness margin of M > 0 in the LMI (5.7)."""


def beta_delay(d: int, mu: float | np.ndarray, dt: float) -> float:
    """β(d) = d³ δ μ′μ (eq. 5.17): the input-deviation energy after d steps of delay.

    Args:
        d: Delay in steps (≥ 0).
        mu: Manoeuvrability μ (5.16), per input component (scalar or (m,)); in input units.
        dt: Sampling time δ in s.

    Returns:
        β in (input unit)²·s.
    """
    d = check_delay(d)
    if not (np.isfinite(dt) and dt > 0):
        raise TubeError(f"sampling time dt must be finite and > 0 s, got {dt!r}")
    mu_arr = np.atleast_1d(np.asarray(mu, dtype=float))
    mu_arr = check_mu(mu_arr, mu_arr.size)
    return float(d**3 * dt * mu_arr @ mu_arr)


def _is_hurwitz(a: np.ndarray, tol: float = 1e-9) -> bool:
    return bool(np.all(np.linalg.eigvals(a).real < -tol))


def controllability_gramian(a: np.ndarray, b: np.ndarray, horizon: float | None = None) -> Any:
    """The controllability Gramian W of (A, B).

    Args:
        a: A (n×n).
        b: B (n×m).
        horizon: T in s for W(T) = ∫_0^T e^{As}BB′e^{A′s} ds (Van Loan's block exponential);
            ``None`` for the infinite-horizon W (AW + WA′ + BB′ = 0, needs a Hurwitz A).

    Raises:
        TubeError: for ``horizon=None`` with a non-Hurwitz A, a bad horizon, or an
            uncontrollable pair (singular W).
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n = a.shape[0]
    bb = b @ b.T
    if horizon is None:
        if not _is_hurwitz(a):
            raise TubeError(
                "the infinite-horizon controllability Gramian needs a stable A; eigenvalues of"
                f" A are {np.round(np.linalg.eigvals(a), 6).tolist()} (give a finite horizon)"
            )
        w = sla.solve_continuous_lyapunov(a, -bb)
    else:
        if not (np.isfinite(horizon) and horizon > 0):
            raise TubeError(f"Gramian horizon must be finite and > 0 s, got {horizon!r}")
        blk = np.zeros((2 * n, 2 * n))
        blk[:n, :n] = -a
        blk[:n, n:] = bb
        blk[n:, n:] = a.T
        e = sla.expm(blk * float(horizon))
        w = e[n:, n:].T @ e[:n, n:]
    w = 0.5 * (w + w.T)
    if np.linalg.eigvalsh(w).min() <= 1e-12 * max(1.0, float(np.abs(w).max())):
        raise TubeError("(A, B) is not controllable: the Gramian is singular, no tube ellipsoid")
    return w


def lmi_diagonal_shape(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The diagonal M > 0 of the LMI (5.7) with the largest log det M (CVXPY + Clarabel).

    [[A′M + MA, MB], [B′M, −I]] ⪯ 0 is, by the Schur complement, A′M + MA + MBB′M ⪯ 0: then
    d/dt(x′Mx) ≤ u′u, so x′Mx ≤ ∫u′u ≤ β from x(t_0) = 0 (Lemma 5.1).

    Raises:
        TubeError: when the LMI is infeasible (no M > 0: A not Hurwitz) or the solver fails.
    """
    import importlib

    cp: Any = importlib.import_module("cvxpy")  # (its stubs are partial)
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    n, m = b.shape
    if not _is_hurwitz(a):
        raise TubeError(
            "LMI (5.7) is infeasible: it has no M > 0 unless A is stable, and A has eigenvalues"
            f" {np.round(np.linalg.eigvals(a), 6).tolist()} (the reachable set grows without"
            " bound; use method='gramian' with a finite horizon)"
        )
    mv = cp.Variable(n)
    mm = cp.diag(mv)
    lmi = cp.bmat([[a.T @ mm + mm @ a, mm @ b], [b.T @ mm, -np.eye(m)]])
    cons = [0.5 * (lmi + lmi.T) << 0, mv >= LMI_EPS]
    prob = cp.Problem(cp.Maximize(cp.sum(cp.log(mv))), cons)
    try:
        prob.solve(solver=cp.CLARABEL)
    except cp.error.SolverError as e:
        raise TubeError(f"LMI (5.7): the SDP solver failed: {e}") from None
    if prob.status not in ("optimal", "optimal_inaccurate") or mv.value is None:
        raise TubeError(f"LMI (5.7) has no diagonal solution M > 0 (solver status {prob.status})")
    return np.diag(np.asarray(mv.value, dtype=float))


@dataclass(frozen=True)
class EllipsoidTube:
    """The tube of an LTI vehicle: the ellipsoid shape M and the per-axis radius rule (5.9).

    Attributes:
        shape: M (n×n), symmetric positive definite.
        position_index: State indices of the position axes ξ.
        method: ``"lmi"`` or ``"gramian"``.
        horizon: Gramian horizon T in s (``None``: infinite horizon or LMI).
        unit_radius: √((M⁻¹)_pp) per position axis: the radius for β = 1 (in m per √β).
    """

    shape: np.ndarray
    position_index: tuple[int, ...]
    method: str
    horizon: float | None
    unit_radius: np.ndarray

    def radius(self, beta: float) -> np.ndarray:
        """α = √β · unit radius (5.9), per position axis, in m."""
        if not (np.isfinite(beta) and beta >= 0):
            raise TubeError(f"beta must be finite and >= 0, got {beta!r}")
        out: np.ndarray = np.sqrt(beta) * self.unit_radius
        return out

    def delay_radius(self, d: int, mu: float | np.ndarray, dt: float) -> np.ndarray:
        """α(d) = √(d³ δ μ′μ) · unit radius (Alg. 5.1), per position axis, in m."""
        return self.radius(beta_delay(d, mu, dt))

    def diagonal(self) -> np.ndarray:
        """diag(M) (the thesis reports M this way)."""
        out: np.ndarray = np.diag(self.shape).copy()
        return out


def lti_tube(
    a: np.ndarray,
    b: np.ndarray,
    position_index: tuple[int, ...],
    method: str = "auto",
    horizon: float | None = None,
) -> EllipsoidTube:
    """The tube ellipsoid of (A, B) by ``method`` (see the module docstring).

    Args:
        a: A (n×n).
        b: B (n×m).
        position_index: Indices of the position axes in the state.
        method: ``"auto"``, ``"lmi"`` or ``"gramian"``.
        horizon: Finite Gramian horizon T in s (``"gramian"``; ``"auto"`` for a non-Hurwitz A).

    Raises:
        TubeError: for an unknown method, an infeasible LMI, a non-Hurwitz A without a horizon.
    """
    a = np.asarray(a, dtype=float)
    b = np.asarray(b, dtype=float)
    if method not in ("auto", "lmi", "gramian"):
        raise TubeError(f"tube method must be 'auto', 'lmi' or 'gramian', got {method!r}")
    if method == "auto":
        if _is_hurwitz(a):
            method, horizon = "lmi", None
        elif horizon is None:
            raise TubeError(
                "A is not stable, so the LMI (5.7) is infeasible; the finite-horizon Gramian"
                " needs a horizon (s)"
            )
        else:
            method = "gramian"
    if method == "lmi":
        shape = lmi_diagonal_shape(a, b)
        cov = np.diag(1.0 / np.diag(shape))
    else:
        cov = controllability_gramian(a, b, horizon)
        shape = np.linalg.inv(cov)
        shape = 0.5 * (shape + shape.T)
    idx = tuple(int(i) for i in position_index)
    unit = np.sqrt(np.diag(cov)[list(idx)])
    return EllipsoidTube(shape, idx, method, horizon, unit)
