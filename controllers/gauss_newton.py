"""Gauss–Newton iterations for the nonlinear DRHC problem, from the shifted previous plan.

The cost of eq. 4.3 is a sum of squares of residuals that are *linear* in the chains' states
and inputs (:mod:`controllers.cost`); the nonlinearity is the dynamics x_{h+1} = F_δ(x_h, u_h).
With the states eliminated by simulation (single shooting) the problem is

    min_z ‖R(z)‖²,   R(z) = S_x X(z) + S_z z + S_θ θ,   z ∈ box,

z = every chain's inputs, X(z) = every chain's simulated states. A Gauss–Newton step solves the
box QP with H = 2 JᵀJ, g = 2 JᵀR, J = S_x ∂X/∂z + S_z; ∂X/∂z follows from the stage Jacobians
A_h = ∂F/∂x, B_h = ∂F/∂u along the trajectory (x_{h+1}' = A_h x_h' + B_h u_h'). This is the
real-time iteration of acados and of Diehl, Bock & Schlöder (SIAM J. Control Optim. 43, 2005),
started from the previous solution shifted by one step (eq. 6.8a's shifted plan), with a
convergence check: the iterations stop when the cost they would still gain — the decrease the
Gauss–Newton model predicts for the next step, times q/(1 − q) for the observed contraction q
of those predictions (the iteration converges linearly) — is at most ``tol`` (1e-7) of the
cost; that last step is taken without another evaluation. On hovercraft_6 at d = 5 this is 2–4
steps a sample, the answer's cost within 2e-7 of the full SQP's optimum on the same problem
(``tests/controllers/test_gauss_newton.py``) and the closed loop's metrics within 0.1 % of the
full SQP's (``drhc-bench perf --only solvers`` states the comparison). If the steps shrink too
slowly to reach 1e-5 (relative) within ``max_iter`` steps at the rate of the last two, or no
fraction of a step decreases the cost, the caller falls back to the full SQP from the last
iterate; it also takes every cold start (no plan to shift: from zero inputs Gauss–Newton can
stop in another local minimum). Which iterate the SQP starts from decides the local minimum
where residuals are large: with this rule (the one before the convergence check changed)
tube_hovercraft_6's metrics stay within 0.1 % of what they were; a rule on the predicted
decrease instead moved its formation error from 60 to 200 (the full SQP alone: 76).

Per step: one call per chain of F_δ with its sensitivities (CasADi, compiled to C at first use
where a compiler exists, :mod:`controllers.compiled_dynamics`), R and J as gathers of the few
entries each weighted residual reads (``_RowSparse``), and the step as one Cholesky solve
of the n_z × n_z system when its answer lies in the box (the box QP's optimum then), else
DAQP (:class:`~controllers.daqp_qp.DaqpQP`) warm-started from the last active set.
Only models without a planar speed bound qualify (the hovercraft): the bound would be a
nonlinear constraint, which the full SQP keeps.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from controllers.condensing import sqrtm_psd
from controllers.daqp_qp import DaqpQP

if TYPE_CHECKING:
    from controllers.nlp import NonlinearProblem


_BACKTRACKS = 4
"""Step halvings tried before a step that does not lower the cost ends the iteration."""
_Q_MAX = 0.99
"""Largest contraction of the predicted decrease from one step to the next that is used."""
_STEP_TOL = 1e-5
"""Steps no larger than this (relative to 1 + max |z|) would end the iterations: when the last
steps shrink too slowly to get there within ``max_iter``, the full SQP takes over."""


class GaussNewton:
    """The Gauss–Newton iteration of one :class:`~controllers.nlp.NonlinearProblem`.

    Args:
        problem: The problem (its chains, cost blocks, bounds and CasADi functions).
        max_iter: Gauss–Newton steps per solve before giving up (the caller's fallback).
        tol: Converged when the cost the iterations would still gain, estimated from the
            model's predicted decrease and its contraction, is at most ``tol`` × the cost.

    Attributes:
        iterations: Steps taken by the last solve.
        converged: Whether the last solve converged.
        last_iterate: The last solve's final iterate (the full SQP's start when it did not).
    """

    def __init__(
        self,
        problem: NonlinearProblem,
        max_iter: int = 15,
        tol: float = 1e-7,
    ) -> None:
        self.max_iter, self.tol = int(max_iter), float(tol)
        n, m = problem.n, problem.m
        self.n, self.m = n, m
        self._chains = list(problem._chains)
        self._starts = list(problem._starts)
        zc = np.cumsum([0, *[L * m for L in self._chains]])
        xc = np.cumsum([0, *[L * n for L in self._chains]])
        self._z_slices = [slice(zc[c], zc[c + 1]) for c in range(len(self._chains))]
        self._x_slices = [slice(xc[c], xc[c + 1]) for c in range(len(self._chains))]
        self.nz = int(zc[-1])
        self.lbz = np.tile(problem.model.u_min, self.nz // m)
        self.ubz = np.tile(problem.model.u_max, self.nz // m)
        s_x, s_z, s_t = _residual_maps(problem, self.nz, int(xc[-1]))
        self.nx = nx = int(xc[-1])
        # R = S [X; z; θ] and J = S_x D + S_z, D = ∂X/∂z (block diagonal by chain): a weighted
        # residual reads a few entries (two or three with diagonal weights), so both products
        # are gathers of those entries (:class:`_RowSparse`)
        self._s = _RowSparse(np.hstack([s_x, s_z, s_t]))
        self._s_x = _RowSparse(s_x)
        self._s_z = s_z
        self._point = np.zeros(nx + self.nz + problem.ntheta)  # [X; z; θ]
        self._d = np.zeros((nx, self.nz))  # D, its off-chain blocks stay zero
        self._qp: DaqpQP | None = None  # one workspace: H changes every step (shared by clones)
        self._z: np.ndarray | None = None  # the warm start (the last solution, shifted)
        self._sense: np.ndarray | None = None
        self.iterations = 0
        self.converged = False
        self.last_iterate = np.zeros(self.nz)

    @property
    def warm(self) -> bool:
        """Whether a shifted previous solution is there to start from (else: the full SQP)."""
        return self._z is not None

    def reset(self) -> None:
        """Forget the warm start."""
        self._z = None
        self._sense = None

    def solve(
        self,
        problem: NonlinearProblem,
        theta: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray | None:
        """The inputs of every chain (nz,) at the NLP's optimum, or ``None`` if not converged.

        Args:
            problem: The problem (for its CasADi functions, built by the caller).
            theta: θ of the step.
            bounds: (lb, ub) of z for this solve (U, narrowed by an own box), or ``None``.
        """
        lb, ub = (self.lbz, self.ubz) if bounds is None else bounds
        z = self.start(bounds)
        point = self._evaluate(problem, z, theta)
        self.converged = False
        sense = self._sense
        qp = self._qp
        last_pred = math.inf
        sizes: list[float] = []
        limit = self.max_iter
        for it in range(1, limit + 1):
            self.iterations = it
            jac, res, cost = point
            h = 2.0 * (jac.T @ jac)
            g = 2.0 * (jac.T @ res)
            lo, hi = lb - z, ub - z
            step = _newton_step(h, g, lo, hi)
            if step is not None:  # the box QP's optimum: its unconstrained minimizer is in the box
                sense = None
            else:  # a bound binds: DAQP, warm-started from the last active set
                if qp is None:
                    qp = self._qp = DaqpQP(h)
                    ans = qp.solve(g, lo, hi, sense=sense)
                else:
                    ans = qp.solve(g, lo, hi, sense=sense, h=h)
                if not ans.ok:
                    break
                sense = ans.sense
                step = ans.z
            # the decrease the Gauss–Newton model predicts for this step, and what is left after
            # it at the observed contraction q of the predictions (linear convergence: q/(1 − q))
            pred = max(-float(g @ step + 0.5 * (step @ h @ step)), 0.0)
            q = min(pred / last_pred, _Q_MAX) if math.isfinite(last_pred) and last_pred > 0 else 0.5
            left = pred * q / (1.0 - q)
            target = self.tol * cost + 1e-300
            if left <= target:  # converged: the last step is taken without another evaluation
                z = z + step
                self.converged = True
                break
            for _ in range(_BACKTRACKS):  # the full step, or a fraction that lowers the cost
                trial = z + step
                point_trial = self._evaluate(problem, trial, theta)
                if np.isfinite(point_trial[2]) and point_trial[2] <= cost * (1 + 1e-12) + 1e-12:
                    break
                step = 0.5 * step
            else:
                break  # no descent: the full SQP takes over
            z, point = trial, point_trial
            # linear convergence at the mean rate of the last two steps: in time, or not?
            size = float(np.abs(step).max())
            if it >= 5:
                rate = (size / sizes[-2]) ** 0.5
                step_tol = _STEP_TOL * (1.0 + float(np.abs(z).max()))
                if rate >= 1.0 or size * rate ** (limit - it) > step_tol:
                    break
            sizes.append(size)
            last_pred = pred
        self.last_iterate = z
        if not self.converged:
            return None
        self._sense = sense
        self._z = self._shift(z)
        return z

    def fresh(self) -> GaussNewton:
        """A copy sharing the residual maps, without a warm start (for a problem's clone)."""
        twin = object.__new__(GaussNewton)
        twin.__dict__.update(self.__dict__)
        twin.reset()
        return twin

    def start(self, bounds: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        """The inputs the next solve starts from: the last solution shifted (zero at first)."""
        lb, ub = (self.lbz, self.ubz) if bounds is None else bounds
        return np.zeros(self.nz) if self._z is None else np.clip(self._z, lb, ub)

    def warm_from(self, z: np.ndarray | None) -> None:
        """Start the next solve from another solver's answer ``z``, shifted (``None``: failed).

        After a failure the controller applies its previous plan shifted (eq. 6.8a), so the
        next start is the current one shifted once more.
        """
        if z is not None:
            self._z = self._shift(z)
        elif self._z is not None:
            self._z = self._shift(self._z)
        self._sense = None

    def _shift(self, z: np.ndarray) -> np.ndarray:
        """Each chain's inputs advanced one step (the last one repeated)."""
        m = self.m
        out = z.copy()
        for sl in self._z_slices:
            chain = z[sl]
            if len(chain) > m:
                out[sl][:-m] = chain[m:]
        return out

    def _evaluate(
        self, problem: NonlinearProblem, z: np.ndarray, theta: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """(J, R, ‖R‖²) at z: one call per chain gives its states and their sensitivities."""
        n, nx, nz = self.n, self.nx, self.nz
        point, d = self._point, self._d
        for c, length in enumerate(self._chains):
            if not length:
                continue
            zs, xs = self._z_slices[c], self._x_slices[c]
            chain = problem._chain_jacobians(length)
            chain(theta[self._starts[c] : self._starts[c] + n], z[zs])
            point[xs] = chain.states
            d[xs, zs] = chain.sensitivity()
        point[nx : nx + nz] = z
        point[nx + nz :] = theta
        res = self._s.times_vector(point)
        jac = self._s_x.times_matrix(d)
        jac += self._s_z
        return jac, res, float(res @ res)


class _RowSparse:
    """A matrix with few non-zeros per row, as (column, value) pairs per row (padded with zeros).

    Args:
        dense: The matrix (rows × columns).
    """

    def __init__(self, dense: np.ndarray) -> None:
        rows = len(dense)
        width = max(1, int((dense != 0).sum(axis=1).max(initial=0)))
        self.cols = np.zeros((rows, width), dtype=np.intp)
        self.vals = np.zeros((rows, width))
        for r in range(rows):
            nz = np.flatnonzero(dense[r])
            self.cols[r, : len(nz)] = nz
            self.vals[r, : len(nz)] = dense[r, nz]

    def times_vector(self, x: np.ndarray) -> np.ndarray:
        """The product with a vector ``x``."""
        out: np.ndarray = np.einsum("rk,rk->r", self.vals, x[self.cols])
        return out

    def times_matrix(self, x: np.ndarray) -> np.ndarray:
        """The product with a matrix ``x`` (columns × k)."""
        out: np.ndarray = np.einsum("rk,rkj->rj", self.vals, x[self.cols])
        return out


def _newton_step(h: np.ndarray, g: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray | None:
    """The minimizer −H⁻¹g of ½ s′Hs + g′s when it lies in [lo, hi] (then the box QP's optimum).

    ``None`` when a bound would be violated or H is not numerically positive definite (DAQP
    decides).
    """
    _, solved, info = _dposv(h, -g)  # Cholesky (LAPACK dposv): H = 2J′J is positive definite
    if info != 0:
        return None
    step: np.ndarray = solved
    if not ((step >= lo) & (step <= hi)).all():  # NaN compares False: not in the box
        return None
    return step


def _residual_maps(
    problem: NonlinearProblem, nz: int, nx: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(S_x, S_z, S_θ) of the weighted residuals R = S_x X + S_z z + S_θ θ.

    Read off the problem's own symbolic residuals (:meth:`NonlinearProblem._residual`, linear
    in states, inputs and θ), each block weighted by W^½, so the cost is written once.
    """
    import casadi as ca

    n, m = problem.n, problem.m
    zs = ca.SX.sym("z", nz)
    xs = ca.SX.sym("x", nx)
    th = ca.SX.sym("theta", problem.ntheta)
    us_list: list[list[Any]] = []
    xs_list: list[list[Any]] = []
    zo = xo = 0
    for c, length in enumerate(problem._chains):
        start = problem._starts[c]
        us_list.append([zs[zo + h * m : zo + (h + 1) * m] for h in range(length)])
        xs_list.append(
            [th[start : start + n]] + [xs[xo + h * n : xo + (h + 1) * n] for h in range(length)]
        )
        zo += length * m
        xo += length * n
    rows = []
    roots: dict[int, np.ndarray] = {}
    for blk in problem._blocks:
        w = roots.get(id(blk.weight))
        if w is None:
            w = roots[id(blk.weight)] = sqrtm_psd(blk.weight)
        rows.append(ca.mtimes(ca.DM(w), problem._residual(blk, us_list, xs_list, th)))
    r = ca.vertcat(*rows)
    maps = ca.Function("maps", [], [ca.jacobian(r, xs), ca.jacobian(r, zs), ca.jacobian(r, th)])
    s_x, s_z, s_t = (np.asarray(ca.densify(d)) for d in maps.call([]))
    return s_x, s_z, s_t
