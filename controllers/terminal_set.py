"""The terminal set of Lemma 2.1 / Lemma 6.1 and the polytope the QPs impose in its place.

Definition 2.1 takes the terminal set as a sublevel set of the terminal cost; around the own
target x^c (the DRHC problems track x^c, and the terminal law is u = K(x − x^c), eq. 6.8a):

    Ω = {x : (x − x^c)′P(x − x^c) ≤ α}                                   (2.10c, 2.34c, 4.5e)

* P is the terminal penalty of Lemma 2.1 / Lemma 6.1 (eqs. 2.6 / 6.10): Ã′P + PÃ = −Q̃ with
  Ã = A + BK + aI, Q̃ = Q + K′RK + (N_l + N_f) S, K the LQR gain of (A, B, Q, R) and a at the
  middle of (0, −λ_max(A + BK)) (:func:`controllers.terminal.shared_terminal_penalty`, the
  P the controllers already use as their Lyapunov penalty).
* α is the largest level of Chen & Allgöwer [10] (the proof the lemmas cite): Ω must lie in the
  region where the terminal controller is admissible, K Ω ⊂ U and Ω ⊂ X (here the planar speed
  bound ‖v‖ ≤ v_max), and, for a nonlinear model, the linearization error φ(x) = f(x, Kx) −
  (A + BK)x must satisfy x′Pφ(x) ≤ a x′Px on Ω. For an LTI model φ ≡ 0, so α has the closed
  form of :func:`drhc_env.chapter6.terminal.terminal_set_level`: each linear constraint c′e ≤ b
  (b > 0) holds on Ω iff α ≤ b² / c′P⁻¹c. On Ω eq. 2.7 / 6.11 holds for u = K(x − x^c), and
  Ω is positively invariant under it (for a target at rest; a moving target moves Ω along).

The ellipsoid is not a linear constraint. The condensed QPs impose a polytope *inside* it,
Π = {x : C(x − x^c) ≤ d} ⊂ Ω, so every feasible QP answer has x(t_k + T) ∈ Ω (the
constraint is tightened, never relaxed). With P = LL′ (Cholesky) and y = L′(x − x^c)/√α,
Ω is the unit ball ‖y‖ ≤ 1; Π is {y : F y ≤ r} with unit rows F and r such that its farthest
vertex lies on the sphere:

* ``"box"``: the 2n faces ±e_i; its vertices have ‖y‖ = r√n, so r = 1/√n;
* ``"octagon"``: the box and the 2n(n − 1) faces (±e_i ± e_j)/√2, an octagon in every
  coordinate plane; its farthest vertices have ‖y‖² = r² max(n/2, 1 + (n − 1)(√2 − 1)²);
* ``"ternary"`` (the default): every direction with entries in {−1, 0, 1}, normalized
  (3ⁿ − 1 faces: 80 for n = 4), r from its vertices (enumerated once, by qhull).

For n = 4 (the LTI vehicles) Π covers 20.3 % (box), 38.1 % (octagon) and 69.2 % (ternary) of
Ω's volume.

Hence C = F L′ and d = r√α. :func:`volume_ratio` gives vol Π / vol Ω (the same in y).
The NLP back-end imposes the ellipsoid itself (a quadratic constraint).

The second line of eq. 4.5e puts each estimated tail's last state, x^{j,i}(t_k + T), in its
leader's terminal set X_f^j. Vehicle i knows x^{c,j} (its observation's ``leader_targets``, the
same target the tail cost 4.3c tracks) but not j's own P^j and α^j: Lemma 6.1's P depends on j's
neighbour count N_l + N_f through Q̃, and an :class:`~drhc_env.spec.AgentSpec` holds only i's.
As the tail cost already does with P (:func:`~controllers.cost.cost_blocks`: "the fleet is
homogeneous"), X_f^j is taken as i's own Ω centred on x^{c,j}. It equals j's set when j has as
many neighbours as i (every vehicle of a complete or ring graph); otherwise it is i's estimate
of it, as the tail itself is.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal, NamedTuple

import numpy as np

from drhc_env.chapter6.terminal import terminal_set_level
from drhc_env.models import VehicleModel

Shape = Literal["box", "octagon", "ternary"]

TERMINAL_TOL = 1e-6
"""Relative tolerance of a plan's terminal state in Ω: (x − x^c)′P(x − x^c) ≤ α (1 + tol)."""


def unit_faces(n: int, shape: Shape = "ternary") -> tuple[np.ndarray, float]:
    """(F, r): the unit face normals of the polytope {y : F y ≤ r} inscribed in the unit ball.

    Args:
        n: Dimension (≥ 1).
        shape: ``"box"`` (2n faces), ``"octagon"`` (2n² faces) or ``"ternary"`` (3ⁿ − 1
            faces; n ≤ 5).

    Returns:
        F (faces, n) with unit rows and r such that every vertex has ‖y‖ ≤ 1 (the farthest = 1).
        Read-only arrays, computed once per (n, shape).
    """
    return _unit_faces(int(n), str(shape))


@lru_cache(maxsize=32)
def _unit_faces(n: int, shape: str) -> tuple[np.ndarray, float]:
    most = {"box": 1, "octagon": 2, "ternary": n}.get(shape)
    if most is None:
        raise ValueError(f"terminal_polytope must be 'box', 'octagon' or 'ternary', got {shape!r}")
    if shape == "ternary" and n > 5:  # its vertex enumeration takes minutes from n = 6
        raise ValueError(
            f"terminal_polytope 'ternary' has 3^n - 1 faces: use 'octagon' or 'box' for n = {n} > 5"
        )
    rows = []
    for k in range(1, min(most, n) + 1):
        for idx in itertools.combinations(range(n), k):
            for signs in itertools.product((1.0, -1.0), repeat=k):
                row = np.zeros(n)
                row[list(idx)] = np.asarray(signs) / math.sqrt(k)
                rows.append(row)
    faces = np.array(rows)
    if most == 1 or n == 1:
        r = 1.0 / math.sqrt(n)  # the box's vertices: ‖y‖ = r√n
    elif most == 2:
        # |y_i| ≤ r, |y_i| + |y_j| ≤ r√2: with a the largest |y_i| the others are
        # ≤ min(a, r√2 − a) (the two largest form the binding pair); ‖y‖² is convex in a, so
        # its maximum is at a = r/√2 (all equal: n r²/2) or a = r (the rest r(√2 − 1)).
        r = 1.0 / math.sqrt(max(n / 2.0, 1.0 + (n - 1) * (math.sqrt(2.0) - 1.0) ** 2))
    else:  # the farthest vertex of {F y ≤ 1}, enumerated (qhull)
        r = 1.0 / float(np.linalg.norm(_vertices(faces, 1.0), axis=1).max())
    faces.setflags(write=False)
    return faces, r


def _vertices(faces: np.ndarray, r: float) -> np.ndarray:
    """The vertices of {y : F y ≤ r} (bounded, the origin inside)."""
    from scipy.spatial import HalfspaceIntersection

    halfspaces = np.hstack([faces, -np.full((len(faces), 1), r)])
    out: np.ndarray = HalfspaceIntersection(halfspaces, np.zeros(faces.shape[1])).intersections
    return out


@lru_cache(maxsize=32)
def volume_ratio(n: int, shape: Shape = "ternary") -> float:
    """The volume ratio vol Π / vol Ω of the inner polytope (exact: qhull on its vertices).

    Linear maps keep volume ratios, so it depends on n and the shape only (the box:
    (2/√n)ⁿ / V_n, V_n the unit ball's volume).
    """
    ball = math.pi ** (n / 2) / math.gamma(n / 2 + 1)
    faces, r = unit_faces(n, shape)
    if shape == "box" or n == 1:
        return float((2.0 * r) ** n / ball)
    from scipy.spatial import ConvexHull

    return float(ConvexHull(_vertices(faces, r)).volume / ball)


@dataclass(frozen=True, eq=False)
class TerminalSet:
    """Ω = {x : (x − x^c)′P(x − x^c) ≤ α} and its inner polytope C(x − x^c) ≤ d.

    Build it with :func:`terminal_set` (α as Lemma 2.1 / 6.1 define it) or directly with any
    P > 0 and α > 0 (e.g. a test's hand-made set).

    Attributes:
        p: P (n, n), symmetric positive definite.
        alpha: α > 0.
        shape: The inner polytope's shape (see the module docstring).
        rows: C (faces, n).
        rhs: d (faces,).
        alpha_inputs: The level K Ω ⊂ U allows (``inf`` when not computed).
        alpha_speed: The level Ω ⊂ {‖v‖ ≤ v_max} allows (``inf`` without a bound).
    """

    p: np.ndarray
    alpha: float
    shape: Shape = "ternary"
    alpha_inputs: float = math.inf
    alpha_speed: float = math.inf
    rows: np.ndarray = field(init=False, repr=False)
    rhs: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.p, dtype=float)
        if p.ndim != 2 or p.shape[0] != p.shape[1]:
            raise ValueError(f"terminal set: P must be square, got shape {p.shape}")
        p = 0.5 * (p + p.T)
        if not (math.isfinite(self.alpha) and self.alpha > 0):
            raise ValueError(f"terminal set: alpha must be finite and > 0, got {self.alpha}")
        chol = np.linalg.cholesky(p)  # LinAlgError when P is not positive definite
        faces, r = unit_faces(len(p), self.shape)
        p.setflags(write=False)
        rows = faces @ chol.T  # F L′
        rhs = np.full(len(faces), r * math.sqrt(self.alpha))
        rows.setflags(write=False)
        rhs.setflags(write=False)
        object.__setattr__(self, "p", p)
        object.__setattr__(self, "rows", rows)
        object.__setattr__(self, "rhs", rhs)

    @property
    def n(self) -> int:
        """State dimension."""
        return len(self.p)

    def level(self, e: np.ndarray) -> np.ndarray:
        """(x − x^c)′P(x − x^c) of the errors ``e`` (..., n)."""
        e = np.asarray(e, dtype=float)
        out: np.ndarray = np.einsum("...i,ij,...j->...", e, self.p, e)
        return out

    def contains(self, e: np.ndarray, tol: float = TERMINAL_TOL) -> bool:
        """Whether every error ``e`` (..., n) lies in Ω (up to the relative ``tol``)."""
        return bool(np.all(self.level(e) <= self.alpha * (1.0 + tol)))

    def in_polytope(self, e: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether every error ``e`` (..., n) meets C e ≤ d (up to ``tol`` times d)."""
        v = np.asarray(e, dtype=float) @ self.rows.T
        return bool(np.all(v <= self.rhs * (1.0 + tol)))

    def volume_ratio(self) -> float:
        """The volume ratio vol Π / vol Ω (:func:`volume_ratio`)."""
        return volume_ratio(self.n, self.shape)

    def __reduce__(self) -> tuple[object, tuple[object, ...]]:
        # the problem cache keys on the pickled arguments; rows/rhs follow from these
        return (
            TerminalSet,
            (np.asarray(self.p), self.alpha, self.shape, self.alpha_inputs, self.alpha_speed),
        )


def terminal_set(
    model: VehicleModel, gain: np.ndarray, p: np.ndarray, shape: Shape = "ternary"
) -> TerminalSet:
    """Ω of Lemma 2.1 / 6.1 for an LTI ``model``: P as given, α the largest admissible level.

    Args:
        model: The vehicle model (U, and its speed bound as X).
        gain: The terminal gain K (m, n) of u = K(x − x^c).
        p: Lemma 6.1's P (eq. 6.10).
        shape: The QP's inner polytope.

    Raises:
        ValueError: if the model is nonlinear (Chen & Allgöwer's bound on the linearization
            error is not computed here), α = 0 (0 on the boundary of U: no ellipsoid of
            positive size maps into U under K) or α = ∞ (nothing bounds U or X).
    """
    if not model.is_lti:
        raise ValueError(
            f"terminal_set: model {model.name!r} is nonlinear; its level α needs Chen &"
            " Allgöwer's bound on the linearization error, which is not implemented"
        )
    lv = terminal_set_level(model, np.asarray(gain, dtype=float), np.asarray(p, dtype=float))
    if not math.isfinite(lv["rho"]):
        raise ValueError(
            f"terminal_set: {model.name!r} has neither input nor speed bounds, so Ω is the"
            " whole state space (α = inf): there is no terminal constraint to impose"
        )
    if not lv["rho"] > 0:
        raise ValueError(
            f"terminal_set: no terminal set of positive size for {model.name!r}: α ="
            f" {lv['rho']} (α from U: {lv['rho_inputs']}, from the speed bound:"
            f" {lv['rho_speed']}); the target must lie inside U's interior under u = K e"
        )
    return TerminalSet(p, lv["rho"], shape, lv["rho_inputs"], lv["rho_speed"])


@dataclass(frozen=True, eq=False)
class TerminalRows:
    """Π as general rows of a condensed QP: ``a_z`` z ≤ :meth:`upper` (θ) (eq. 2.34c / 4.5e).

    With x_N = Φ_N x_0 + Γ_N U and x^c_N read from θ, C(x_N − x^c_N) ≤ d is
    C Γ_N U ≤ d − C Φ_N x_0 + C x^c_N, linear in z (only its own inputs U) and θ. Each
    estimated tail's end (the second line of eq. 4.5e) adds C(y_d − x^{c,j}) ≤ d with
    y_d = A^d y_0 + Γ_d V (:class:`TailEnd`).

    Attributes:
        a_z: C Γ_N padded to z (faces, nz), then the tails' C Γ_d on their V.
        a_theta: The map of θ (faces, nθ): C Φ_N on x_0, −C on x^c_N; for a tail C A^d on
            y_0 and −C on x^{c,j}.
        rhs: d (faces,), repeated per tail (the own x_N's rows first).
    """

    a_z: np.ndarray
    a_theta: np.ndarray
    rhs: np.ndarray

    def upper(self, theta: np.ndarray) -> np.ndarray:
        """Right-hand sides d − a_θ θ of this step."""
        out: np.ndarray = self.rhs - self.a_theta @ theta
        return out

    def met(self, z: np.ndarray, theta: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether z meets every row (up to ``tol`` absolute)."""
        return bool(np.all(self.a_z @ z <= self.upper(theta) + tol))


class TailEnd(NamedTuple):
    """Where an estimated tail's last state y_d = A^d y_0 + Γ_d V sits in a condensed QP.

    Attributes:
        z_start: Offset of the tail's inputs V (d·m entries) in z.
        gamma: Γ_d (n, d·m), V's effect on y_d.
        power: A^d (n, n), y_0's.
        y0_col: Offset of y_0 (the leader plan's last sample, eq. 4.5c) in θ.
        xc_col: Offset of the leader's target x^{c,j} in θ.
    """

    z_start: int
    gamma: np.ndarray
    power: np.ndarray
    y0_col: int
    xc_col: int


def condensed_rows(
    ts: TerminalSet,
    gamma_n: np.ndarray,
    phi_n: np.ndarray,
    nz: int,
    ntheta: int,
    xc_col: int,
    tails: tuple[TailEnd, ...] = (),
) -> TerminalRows:
    """:class:`TerminalRows` of ``ts`` for a condensed QP (x_0 at θ[0:n], U first in z).

    Args:
        ts: The terminal set.
        gamma_n: Γ_N (n, N·m), the own inputs' effect on x_N.
        phi_n: Φ_N (n, n).
        nz: Length of z.
        ntheta: Length of θ.
        xc_col: Offset in θ of the target x^c at sample N (or of the held target).
        tails: The estimated tails whose ends meet X_f^j too (the second line of eq. 4.5e,
            with X_f^j = ``ts`` centred on x^{c,j}; see the module docstring).
    """
    n, nu = gamma_n.shape
    c = np.asarray(ts.rows)
    faces = len(c)
    a_z = np.zeros(((1 + len(tails)) * faces, nz))
    a_theta = np.zeros((len(a_z), ntheta))
    a_z[:faces, :nu] = c @ gamma_n
    a_theta[:faces, :n] = c @ phi_n
    a_theta[:faces, xc_col : xc_col + n] -= c
    for k, tail in enumerate(tails, start=1):
        rows = slice(k * faces, (k + 1) * faces)
        width = tail.gamma.shape[1]
        a_z[rows, tail.z_start : tail.z_start + width] = c @ tail.gamma
        a_theta[rows, tail.y0_col : tail.y0_col + n] = c @ tail.power
        a_theta[rows, tail.xc_col : tail.xc_col + n] -= c
    rhs = np.tile(np.asarray(ts.rhs), 1 + len(tails))
    return TerminalRows(a_z, a_theta, rhs)
