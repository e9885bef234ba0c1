"""Dense QPs through DAQP's own workspace (the ``daqp`` wheel, extra ``mpc``).

    min ½ z′Hz + f′z   s.t.   lb ≤ z ≤ ub,   A z ≤ upper

DAQP (Arnström, Bemporad & Axehill, IEEE TAC 67(8), 2022) is a dual active-set solver for dense
problems of this size. A :class:`DaqpQP` is set up once per problem (H and A fixed: H is
factored and M = A R⁻¹ formed once) and every solve updates only f and the bounds. The working
set a solve starts from is given explicitly (``sense``, DAQP's constraint flags): the caller
keeps the active set of its last answer and passes it back, so

* a receding-horizon solve usually starts from the optimal active set and ends in 1–2 steps;
* the answer is a function of (f, bounds, start) alone, not of what the workspace solved before:
  one workspace serves every clone of a problem, and a pickled controller (which keeps its
  active sets, not the workspace) continues bit for bit;
* a bound pair with lb = ub, which DAQP turns into an equality for that solve, does not stay one.

The workspace is not pickled (a C object); it is set up again on the first solve after
unpickling. A failure (infeasible bounds, cycling, iteration limit) never raises: ``solve``
returns ``ok=False``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from controllers.condensing import SpeedBound

if TYPE_CHECKING:
    from controllers.terminal_set import TerminalRows

ACTIVE = 1
"""DAQP's flag of a constraint in the working set (at its upper bound)."""
LOWER = 2
"""With :data:`ACTIVE`: at its lower bound."""
UNBOUNDED = 1e30
"""DAQP's infinity (a bound at or beyond it is absent)."""
_FLAGS = np.array([0, ACTIVE, ACTIVE | LOWER], dtype=np.intc)  # by sign(λ), −1 wrapping


class QPAnswer(NamedTuple):
    """One solve's result.

    Attributes:
        z: The minimizer (NaN on failure).
        ok: Whether DAQP reported an optimum.
        sense: The active set of the answer as DAQP flags (the start of the next solve), or
            ``None`` on failure (start cold).
        multipliers: λ with Hz + f + [I; A]′λ = 0 (> 0 at upper, < 0 at lower bounds).
    """

    z: np.ndarray
    ok: bool
    sense: np.ndarray | None
    multipliers: np.ndarray


def require_daqp() -> Any:
    """The ``daqp`` module, or an ImportError that says how to install it."""
    try:
        import daqp
    except ImportError as e:  # pragma: no cover - the mpc extra installs it
        raise ImportError(
            "the constrained QPs of the LTI controllers need the 'daqp' package:"
            " pip install 'drhc-env[mpc]'"
        ) from e
    return daqp


class DaqpQP:
    """One dense QP structure (H, and A or none), solved many times with new f and bounds.

    Args:
        h: H (nz × nz), symmetric positive definite.
        a: General constraint rows A (rows × nz), upper-bounded only, or ``None``.
        iter_limit: DAQP's iteration limit (a solve that needs more fails).
    """

    def __init__(self, h: np.ndarray, a: np.ndarray | None = None, iter_limit: int = 1000) -> None:
        require_daqp()
        self.h = np.ascontiguousarray(h, dtype=float)
        self.nz = len(self.h)
        self.a = np.ascontiguousarray(
            np.zeros((0, self.nz)) if a is None else np.asarray(a, dtype=float)
        )
        self.rows = len(self.a)
        self.iter_limit = int(iter_limit)
        self._model: Any = None
        m = self.nz + self.rows
        self._upper = np.full(m, UNBOUNDED)
        self._lower = np.full(m, -UNBOUNDED)
        self.cold = np.zeros(m, dtype=np.intc)

    def _setup(self) -> Any:
        daqp = require_daqp()
        model = daqp.Model()
        model.settings = {"iter_limit": self.iter_limit}
        flag, _ = model.setup(
            self.h, np.zeros(self.nz), self.a, self._upper, self._lower, self.cold.copy()
        )
        if flag < 0:  # H not positive definite: every solve fails
            return None
        return model

    def solve(
        self,
        f: np.ndarray,
        lb: np.ndarray,
        ub: np.ndarray,
        upper: np.ndarray | None = None,
        sense: np.ndarray | None = None,
        h: np.ndarray | None = None,
    ) -> QPAnswer:
        """Minimize for this f and these bounds, starting from the working set ``sense``.

        Args:
            f: Linear term (nz,).
            lb: Lower bounds on z (nz,).
            ub: Upper bounds on z (nz,).
            upper: Right-hand sides of A z ≤ upper (rows,), if the problem has rows.
            sense: Start: a previous answer's :attr:`QPAnswer.sense`, or ``None`` (cold).
            h: A new H for this and later solves (factored again), or ``None``: as set up.
        """
        nz = self.nz
        model = self._model
        if model is None:
            model = self._model = self._setup()
            if model is None:
                return QPAnswer(np.full(nz, np.nan), False, None, np.zeros(nz + self.rows))
        if self.rows:
            bu, bl = self._upper, self._lower
            bu[:nz] = ub
            bl[:nz] = lb
            bu[nz:] = upper
        else:  # the caller's arrays, read during this call only
            bu, bl = ub, lb
        start = self.cold if sense is None else sense
        if h is not None:
            self.h = np.ascontiguousarray(h, dtype=float)
        flag = model.update(H=None if h is None else self.h, f=f, bupper=bu, blower=bl, sense=start)
        if flag < 0 and sense is not None:  # a start DAQP cannot activate: from scratch
            flag = model.update(sense=self.cold)
        if flag < 0:
            return QPAnswer(np.full(nz, np.nan), False, None, np.zeros(nz + self.rows))
        z, _, exitflag, info = model.solve()
        if exitflag <= 0:
            return QPAnswer(np.full(nz, np.nan), False, None, np.zeros(nz + self.rows))
        lam = info["lam"]
        # the answer's active set as DAQP flags: upper → ACTIVE, lower → ACTIVE | LOWER
        active = _FLAGS.take(np.sign(lam).astype(np.intp), mode="wrap")
        return QPAnswer(z, True, active, lam)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_model"] = None  # set up again on the next solve
        return state


class CondensedSolves:
    """The constrained solves of one condensed problem: its DAQP workspaces and active sets.

    Two workspaces per problem, set up on first use and shared by every :meth:`clone`: the
    input box alone, and the box with the speed polygon as general constraints (only when the
    problem has a speed bound). A clone keeps its own active set for each (the warm starts).
    A terminal set's rows (eq. 2.34c / 4.5e, its inner polytope) are general rows of both,
    after the polygon's in the full one.

    Args:
        h: The condensed Hessian H.
        speed: The problem's :class:`~controllers.condensing.SpeedBound`.
        terminal: The terminal rows (:class:`~controllers.terminal_set.TerminalRows`), or
            ``None``.
    """

    def __init__(
        self, h: np.ndarray, speed: SpeedBound, terminal: TerminalRows | None = None
    ) -> None:
        self.h, self.speed, self.terminal = h, speed, terminal
        self._shared: dict[str, DaqpQP | None] = {"box": None, "full": None}
        self.box_sense: np.ndarray | None = None
        self.full_sense: np.ndarray | None = None
        self.last_stage = ""

    def clone(self) -> CondensedSolves:
        """A copy sharing the workspaces, without warm starts."""
        twin = object.__new__(CondensedSolves)
        twin.__dict__.update(self.__dict__)
        twin.box_sense = twin.full_sense = None
        return twin

    def _workspace(self, kind: str) -> DaqpQP:
        qp = self._shared[kind]
        if qp is None:
            rows = self.speed.c_z if kind == "full" else None
            if self.terminal is not None:
                rows = self.terminal.a_z if rows is None else np.vstack([rows, self.terminal.a_z])
            qp = self._shared[kind] = DaqpQP(self.h, rows)
        return qp

    def solve(
        self,
        f: np.ndarray,
        bounds: tuple[np.ndarray, np.ndarray],
        theta: np.ndarray,
        vel_theta: np.ndarray | None,
        box_first: bool,
    ) -> QPAnswer:
        """Minimize ½z′Hz + f′z over the box ``bounds`` and, if bounded, the speed polygon.

        Args:
            f: G θ.
            bounds: (lb, ub) of z for this solve.
            theta: θ (the polygon's right-hand sides depend on it).
            vel_theta: The speed bound's offset V_θ θ, or ``None`` without a speed bound.
            box_first: Solve the box alone first and keep its answer when it meets the true
                ‖v‖ ≤ v_max (a per-step input box, eq. 5.31f, is usually what binds).

        Returns:
            The answer (never raises); :attr:`last_stage` says which problem gave it:
            ``"box"`` (its multipliers are the box's, then the terminal rows') or ``"full"``
            (box, then polygon rows, then terminal rows).
        """
        lb, ub = bounds
        ends = None if self.terminal is None else self.terminal.upper(theta)
        if box_first or not self.speed.bounded:
            ans = self._workspace("box").solve(f, lb, ub, ends, sense=self.box_sense)
            self.box_sense = ans.sense
            self.last_stage = "box"
            if not self.speed.bounded or (
                ans.ok and vel_theta is not None and self.speed.within(ans.z, vel_theta)
            ):
                return ans
        upper = self.speed.polygon_upper(theta)
        if ends is not None:
            upper = np.concatenate([upper, ends])
        ans = self._workspace("full").solve(f, lb, ub, upper, sense=self.full_sense)
        self.full_sense = ans.sense
        self.last_stage = "full"
        return ans
