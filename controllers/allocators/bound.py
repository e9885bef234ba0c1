"""The mismatch cost bound of thesis §7.1.1 (Lemmas 7.1–7.3, Theorem 7.1) for an LTI follower.

A follower j solves its (approximately non-delayed) problem P^j(t_k) whose optimality conditions
are the Hamiltonian system ż = Ā z + Σ_i y^i (eqs. 7.6–7.8) with z = [x; q] and

    Ā = [[A, −½ B R⁻¹ B′], [−2(Q + N_l^j S), −A′]],       y^i = [0; 2 S x^{i,i}].

A mismatch ε̄ (constant over one step, Remark 7.1) between leader i's current and delayed plan
perturbs y^i by Δȳ = [0; 2 S ε̄]. Over [t_k, t_{k+1}] it shifts z by M Δȳ with
M = ∫₀^δ e^{sĀ} ds = Ā⁻¹(e^{δĀ} − I) (eqs. 7.16 / 7.28–7.29), and that error then propagates
through the following problems as Δz(t) = e^{(t − t_k − δ)Ā} M Δȳ (eq. 7.26), for
t ∈ [t_{k+σ}, t_{k+σ} + T] when the follower receives the next plan σ steps later
(eqs. 7.14 / 7.41). The input error follows from the costate, Δu = −½ R⁻¹ B′ Δq (eq. 7.5;
7.15 / 7.42). Lemma 7.3 / Theorem 7.1 bound the extra cost by (eqs. 7.35, 7.36, 7.43)

    ΔJ^{j,i}(σ) ≤ ∫ (‖Δx‖²_{Q + N_l^j S} + ‖Δu‖²_R) dt + ‖Δx(end)‖²_P  =  ε̄′ W(σ) ε̄,

a quadratic form in ε̄ whose matrix W(σ) depends only on σ. :class:`MismatchBound` precomputes
W(σ) for every candidate delay once (matrix exponentials and the Van Loan Gramian), so an
allocation step costs a few n×n products.

Deviation from the printed text, on purpose: eqs. 7.12–7.14 and 7.31 split e^{τĀ} into the
exponentials of its blocks (e^{τA}, e^{−½τBR⁻¹B′}, …). That identity does not hold for a block
matrix whose off-diagonal blocks are non-zero; here Δx and Δq are the exact upper and lower
halves of e^{τĀ} M Δȳ, which is what eqs. 7.26–7.30 derive before the split.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm


def hamiltonian_matrix(
    a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, s: np.ndarray, n_leaders: int
) -> np.ndarray:
    """Ā of eq. 7.8 for a follower with ``n_leaders`` leaders (N_l^j), size (2n, 2n)."""
    n = a.shape[0]
    out = np.empty((2 * n, 2 * n))
    out[:n, :n] = a
    out[:n, n:] = -0.5 * b @ np.linalg.solve(r, b.T)
    out[n:, :n] = -2.0 * (q + n_leaders * s)
    out[n:, n:] = -a.T
    return out


def step_integral(abar: np.ndarray, dt: float) -> np.ndarray:
    """M = ∫₀^δ e^{sĀ} ds = Ā⁻¹(e^{δĀ} − I) (eq. 7.16), without inverting Ā.

    Uses e^{δ [[Ā, I], [0, 0]]} = [[e^{δĀ}, M], [0, I]], valid for singular Ā too.
    """
    k = abar.shape[0]
    aug = np.zeros((2 * k, 2 * k))
    aug[:k, :k] = abar
    aug[:k, k:] = np.eye(k)
    out: np.ndarray = expm(dt * aug)[:k, k:]
    return out


def exp_gramian(abar: np.ndarray, weight: np.ndarray, horizon: float) -> np.ndarray:
    """G = ∫₀^T e^{sĀ′} W e^{sĀ} ds by Van Loan's block exponential (T = ``horizon`` in s)."""
    k = abar.shape[0]
    blk = np.zeros((2 * k, 2 * k))
    blk[:k, :k] = -abar.T
    blk[:k, k:] = weight
    blk[k:, k:] = abar
    e = expm(horizon * blk)
    phi22 = e[k:, k:]  # e^{TĀ}
    out: np.ndarray = phi22.T @ e[:k, k:]
    sym: np.ndarray = 0.5 * (out + out.T)
    return sym


W_LIMIT = 1e250
"""Largest entry of a stored W(σ): beyond it ε̄′Wε̄ could overflow (see :func:`_clamped`)."""


def _clamped(w: np.ndarray, exp2: int) -> np.ndarray:
    """2^exp2 · w, scaled down to a largest entry of :data:`W_LIMIT` if it would be larger.

    Delays whose bound exceeds ~1e250 per unit mismatch are never worth choosing over shorter
    ones unless the mismatch is exactly zero; clamping keeps them finite and in order of size up
    to the limit (ties then go to the shorter delays, see Problem 7.1).
    """
    peak = float(np.max(np.abs(w)))
    if peak == 0.0:
        return w
    log2_peak = exp2 + np.log2(peak)
    if log2_peak > np.log2(W_LIMIT):
        out: np.ndarray = w / peak * W_LIMIT
        return out
    scaled: np.ndarray = np.ldexp(w, exp2)
    return scaled


@dataclass(frozen=True)
class FollowerModel:
    """What vehicle i assumes about one follower j (fleets are homogeneous, DESIGN §3).

    Attributes:
        a: State matrix A (n×n) of eq. 7.1 (the linearization at the origin for nonlinear models).
        b: Input matrix B (n×m).
        q: Tracking penalty Q (n×n).
        r: Input penalty R (m×m).
        s: Coupling penalty S (n×n).
        p: Terminal penalty P (n×n).
        n_leaders: N_l^j, the number of leaders of the follower.
        dt: Sampling time δ in s.
        horizon: Prediction horizon T in s.
    """

    a: np.ndarray
    b: np.ndarray
    q: np.ndarray
    r: np.ndarray
    s: np.ndarray
    p: np.ndarray
    n_leaders: int
    dt: float
    horizon: float


class MismatchBound:
    """The cost bound ε̄′ W(σ) ε̄ of Theorem 7.1 for one follower, precomputed per delay σ.

    Args:
        follower: The follower's model and penalties.
        delays: Candidate delays σ in steps (integers ≥ 1) for which W(σ) is precomputed.
    """

    def __init__(self, follower: FollowerModel, delays: range) -> None:
        f = follower
        n = f.a.shape[0]
        self.follower = f
        self.n = n
        self.abar = hamiltonian_matrix(f.a, f.b, f.q, f.r, f.s, f.n_leaders)
        self.m_step = step_integral(self.abar, f.dt)  # M of eq. 7.16
        y = np.zeros((2 * n, n))
        y[n:] = 2.0 * f.s  # Δȳ = [0; 2S] ε̄ (eq. 7.30)
        self.g0 = self.m_step @ y  # Δz(t_{k+1}) = g0 ε̄ (Lemma 7.1 over one step)
        # Weight on z = [Δx; Δq]: ‖Δx‖²_{Q+N_l S} + ‖Δu‖²_R with Δu = −½R⁻¹B′Δq.
        rinv_bt = np.linalg.solve(f.r, f.b.T)
        self.u_of_q = -0.5 * rinv_bt  # Δu = u_of_q Δq (eq. 7.5)
        wz = np.zeros((2 * n, 2 * n))
        wz[:n, :n] = f.q + f.n_leaders * f.s
        wz[n:, n:] = self.u_of_q.T @ f.r @ self.u_of_q
        pz = np.zeros((2 * n, 2 * n))
        pz[:n, :n] = f.p
        e_t = expm(f.horizon * self.abar)
        # Everything from t_{k+σ} to t_{k+σ} + T, as seen from τ = (σ − 1)δ (eq. 7.43).
        window = exp_gramian(self.abar, wz, f.horizon) + e_t.T @ pz @ e_t
        self.delays = delays
        mats = []
        e_step = expm(f.dt * self.abar)
        lead = self.g0.copy()  # Δz(t_{k+σ}) = e^{(σ − 1)δĀ} g0 ε̄, kept as 2^scale · lead
        scale, at = 0, 1
        for sigma in delays:
            if sigma < 1:
                raise ValueError(f"delays must be >= 1 step, got {sigma}")
            while at < sigma:
                lead = e_step @ lead
                at += 1
                exp2 = int(np.frexp(np.max(np.abs(lead)) or 1.0)[1])
                lead, scale = np.ldexp(lead, -exp2), scale + exp2
            w = lead.T @ window @ lead
            mats.append(_clamped(0.5 * (w + w.T), 2 * scale))
        self.matrices = np.array(mats).reshape(len(delays), n, n)
        """W(σ) per candidate delay, (len(delays), n, n)."""

    def costs(self, eps: np.ndarray) -> np.ndarray:
        """The bound ε̄′ W(σ) ε̄ (eq. 7.36) for every candidate σ, shape (len(delays),)."""
        out: np.ndarray = np.einsum("i,sij,j->s", eps, self.matrices, eps)
        return out

    def first_step_error(self, eps: np.ndarray, tau: float) -> np.ndarray:
        """Δx_{t_k}(t_k + τ) of Lemma 7.1 (eq. 7.3) for τ in [0, T]: top of ∫₀^τ e^{sĀ} ds Δȳ."""
        n = self.n
        dy = np.concatenate([np.zeros(n), 2.0 * self.follower.s @ eps])
        out: np.ndarray = (step_integral(self.abar, tau) @ dy)[:n]
        return out

    def propagated_error(self, eps: np.ndarray, sigma: int, t: float) -> tuple[np.ndarray, ...]:
        """(Δx, Δu) of eqs. 7.14–7.15 at time t − t_k = ``t`` in s, t ∈ [σδ, σδ + T]."""
        z = expm((t - self.follower.dt) * self.abar) @ self.g0 @ eps
        n = self.n
        return z[:n], self.u_of_q @ z[n:]


def printed_bound_matrices(follower: FollowerModel, delays: range, nodes: int = 97) -> np.ndarray:
    """W(σ) from eqs. 7.14–7.15 exactly as printed (block-wise exponentials), by quadrature.

    Δx(τ) = (e^{τA} M₂ + e^{−½τBR⁻¹B′} M₄) 2S ε̄ and
    Δu(τ) = −R⁻¹B′ (e^{−2τ(Q + N_l S)} M₂ + e^{−τA′} M₄) S ε̄ with τ = t − t_k − δ over
    [(σ − 1)δ, (σ − 1)δ + T]; the integral of eq. 7.43 by Simpson's rule on ``nodes`` points
    (odd). Offered for comparison with the thesis's own evaluation (see the module docstring).
    """
    f = follower
    n = f.a.shape[0]
    abar = hamiltonian_matrix(f.a, f.b, f.q, f.r, f.s, f.n_leaders)
    m = step_integral(abar, f.dt)
    m2, m4 = m[:n, n:], m[n:, n:]
    rinv_bt = np.linalg.solve(f.r, f.b.T)
    gens = (f.a, -0.5 * f.b @ rinv_bt, -2.0 * (f.q + f.n_leaders * f.s), -f.a.T)
    wx = f.q + f.n_leaders * f.s
    if nodes % 2 == 0:
        nodes += 1
    s_grid = np.linspace(0.0, f.horizon, nodes)
    simpson = np.ones(nodes)
    simpson[1:-1:2], simpson[2:-1:2] = 4.0, 2.0
    simpson *= (s_grid[1] - s_grid[0]) / 3.0
    window = [np.array([expm(s * g) for s in s_grid]) for g in gens]  # e^{sX}, s ∈ [0, T]
    out = []
    for sigma in delays:
        lead = [expm((sigma - 1) * f.dt * g) for g in gens]
        ea, eb, ec, ed = (w @ e for w, e in zip(window, lead, strict=True))  # e^{(a+s)X}
        gx = (ea @ m2 + eb @ m4) @ (2.0 * f.s)  # (nodes, n, n)
        gu = -rinv_bt @ (ec @ m2 + ed @ m4) @ f.s  # (nodes, m, n)
        integrand = np.einsum("kia,ij,kjb->kab", gx, wx, gx) + np.einsum(
            "kia,ij,kjb->kab", gu, f.r, gu
        )
        w = np.tensordot(simpson, integrand, axes=1) + gx[-1].T @ f.p @ gx[-1]
        out.append(0.5 * (w + w.T))
    return np.array(out).reshape(len(delays), n, n)
