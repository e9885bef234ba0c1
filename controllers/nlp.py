"""The DRHC problem of a nonlinear vehicle as a multiple-shooting NLP (eqs. 2.32 / 4.3–4.5).

The same problem as :class:`~controllers.qp.CondensedQP`, for models such as the hovercraft of
eq. 4.12, with the same interface (``theta``, ``solve``) and the same cost: the
:class:`~controllers.cost.CostBlock` list of :func:`~controllers.cost.cost_blocks`.

Decision variables (eq. 4.4), interleaved in time so that the KKT matrix is banded:

* own inputs U = (u_0 … u_{N−1}) and states X = (x_1 … x_N); x_0 is the measured state, read from
  θ (eq. 2.34a: the plan starts at the current state);
* for each leader term whose tail is estimated (``tail = d > 0``): the tail inputs
  V = (v_0 … v_{d−1}) and states Y = (y_1 … y_d); y_0 is the last sample of the leader's delayed
  plan, read from θ (eq. 4.5c).

Constraints: the dynamics x_{h+1} = F_δ(x_h, u_h) and y_{s+1} = F_δ(y_s, v_s) (eqs. 2.34b, 4.5b,
4.5d), where F_δ is the simulator's own discretization — 4 RK4 substeps of ``f_casadi`` per δ
(:meth:`~drhc_env.models.VehicleModel.make_stepper`) — so a plan is exactly what the env does with
those inputs; the input box U^i on U and V (eq. 2.34c, Assumption 2.2: the leaders share U); the
planar speed bound ‖v‖ ≤ v_max at every predicted sample, only when the model has a finite one.

With a terminal set (``terminal_set=true``, eqs. 2.34c / 4.5e) the own chain's last state meets
the ellipsoid of Lemma 2.1 / 6.1 exactly, (x_N − x^c_N)′(P/α)(x_N − x^c_N) ≤ 1, one more
constraint row (:mod:`controllers.terminal_set`), and so does the last state of each estimated
tail about its leader's target (the second line of eq. 4.5e; ``terminal_tails``). The
Gauss–Newton iterations keep only the box, so their answer is kept when it meets these rows and
the full SQP decides otherwise.

Every residual of the cost is linear in the decision variables (own_x: x_h − x^c; own_u: u_h;
couple_ref: x_h − x̂^j_h − r^{ij}; couple_tail: x_h − y_s − r^{ij}; tail_x: y_s − x^{c,j};
tail_u: v_s), so the cost is a convex quadratic; the nonlinearity sits in the dynamics only.

Solvers (CasADi ``nlpsol``, built once per coupling pattern, warm-started from the previous
solution shifted by one step, primal and dual):

* ``"sqpmethod"`` (default): SQP with the exact Hessian of the Lagrangian and the ``qrqp``
  active-set QP solver; converges quadratically, in 3–4 iterations per step when warm. The exact
  Hessian is indefinite (the dynamics' curvature), which on hard steps (delays of 10+ steps,
  faults) can make the SQP wander; such a step is retried with IPOPT (:data:`SQP_RESCUE`).
* ``"ipopt"``: interior point with inertia correction (robust, about 1.8× slower here).

A failed solve never raises: it returns ``Solution(success=False)`` and
:class:`~controllers.drhc.DRHCController` applies the shifted fallback (eq. 6.8a).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.cost import CostBlock, LeaderTerm, cost_blocks, theta_layout
from controllers.problem import OwnBox, Solution, own_box_bounds
from controllers.shooting import ShootingNLP
from controllers.terminal_set import TerminalSet
from drhc_env.models import VehicleModel
from drhc_env.spec import AgentSpec

NLP_TERMINAL_TOL = 1e-5
"""Relative excess of a plan's terminal level over α a successful NLP solve may show: the SQP
meets its rows to 1e-6 and the plan is its inputs simulated again through F_δ."""


class NonlinearProblem(ShootingNLP):
    """The NLP P_D^i(t_k) of one vehicle for one coupling pattern (built once, solved each step).

    Chain 0 is the vehicle itself (length N, start x_0); chain 1 + row is the estimated tail of
    leader term ``row`` (length d, start y_0, eq. 4.5c; length 0 when the tail is not estimated).

    Args:
        spec: The vehicle's a-priori knowledge (N, δ, Q, R, S).
        model: Its model (also the leaders' model: the fleet is homogeneous).
        p: Terminal penalty P (also the tails' terminal penalty, eq. 4.3c).
        pattern: Leader terms (slots, delays d, tail lengths).
        settings: Controller settings; its ``nlp_solver`` picks the plug-in (e.g. a
            :class:`~controllers.settings.DRHCSettings`).
        target_samples: 1 (the target held over the horizon) or N + 1 (its trajectory).
        terminal: The terminal set Ω of x_N (eq. 2.34c / 4.5e), imposed exactly; ``None``: no
            terminal constraint (the default).
        terminal_tails: With ``terminal``, also put each estimated tail's last state in its
            leader's X_f^j (the second line of eq. 4.5e; :mod:`controllers.terminal_set`).

    Attributes:
        n, m, nh: State, input and horizon sizes.
        ntheta: Length of θ.
        terminal: The terminal set, or ``None``.

    Pickling drops the compiled CasADi Functions (an ``nlpsol`` does pickle, but at ~13 MB per
    pattern); they are rebuilt from (spec, P, pattern) on the first solve after unpickling. The
    warm start is kept, so an unpickled problem continues with identical iterates.
    """

    def __init__(
        self,
        spec: AgentSpec,
        model: VehicleModel,
        p: np.ndarray,
        pattern: tuple[LeaderTerm, ...],
        settings: Any,
        target_samples: int = 1,
        terminal: TerminalSet | None = None,
        terminal_tails: bool = True,
    ) -> None:
        n, nh, rows = model.n, spec.horizon_steps, len(pattern)
        # θ = [x0, xc (target_samples, n), refs (rows, nh+1, n), offsets, leader targets, y0]
        lay = theta_layout(n, rows, nh, target_samples)
        self.target_samples = target_samples
        super().__init__(
            model,
            spec.dt,
            [nh, *[t.tail for t in pattern]],
            [0, *[lay.y0 + r * n for r in range(rows)]],
            lay.size,
            str(getattr(settings, "nlp_solver", "sqpmethod")),
        )
        self.spec, self.p = spec, np.asarray(p, dtype=float)
        self.nh, self.pattern = nh, pattern
        self._theta_layout = lay
        self._blocks = cost_blocks(spec, self.p, pattern)
        self.terminal = terminal
        self._xc_n = n + (nh * n if target_samples > 1 else 0)
        # (chain, θ offset of its centre) of each terminal row (x − x^c)′(P/α)(x − x^c) ≤ 1:
        # the own x_N (2.34c / 4.5e), then each estimated tail's end (4.5e's second line)
        self._terminal_rows: list[tuple[int, int]] = []
        if terminal is not None:
            self._terminal_rows.append((0, self._xc_n))
            if terminal_tails:
                self._terminal_rows += [
                    (1 + row, lay.leader_xc + row * n) for row, t in enumerate(pattern) if t.tail
                ]
            k = len(self._terminal_rows)
            self.lbg = np.append(self.lbg, np.full(k, -np.inf))
            self.ubg = np.append(self.ubg, np.ones(k))
            self._shift_g = np.append(self._shift_g, self.ng + np.arange(k))
            self.ng += k
        self._build()
        if self.solver_name == "rti" and not self.speed_bounded:
            from controllers.gauss_newton import GaussNewton

            self._gn = GaussNewton(self)

    def _cost(self, us: list[list[Any]], xs: list[list[Any]], th: Any) -> Any:
        """J_D^i (eq. 4.3): Σ over the cost blocks of residualᵀ W residual."""
        import casadi as ca

        cost = 0
        for blk in self._blocks:
            r = self._residual(blk, us, xs, th)
            cost += ca.bilin(ca.DM(blk.weight), r, r)
        return cost

    def _extra_constraints(self, xs: list[list[Any]], th: Any) -> list[Any]:
        """Eq. 2.34c / 4.5e: the terminal levels of x_N and the tails' ends, scaled by 1/α (≤ 1)."""
        ts = self.terminal
        if ts is None:
            return []
        import casadi as ca

        scaled = ca.DM(ts.p / ts.alpha)
        out = []
        for chain, centre in self._terminal_rows:
            e = xs[chain][-1] - th[centre : centre + self.n]
            out.append(ca.bilin(scaled, e, e))
        return out

    def terminal_level(self, x: np.ndarray, theta: np.ndarray) -> float:
        """(x_N − x^c_N)′P(x_N − x^c_N) / α of the plan ``x`` (0 without a terminal set)."""
        ts = self.terminal
        if ts is None:
            return 0.0
        e = x[-1] - theta[self._xc_n : self._xc_n + self.n]
        return float(ts.level(e)) / ts.alpha

    def tails_level(self, w: np.ndarray, theta: np.ndarray) -> float:
        """The largest (y_d − x^{c,j})′P(y_d − x^{c,j}) / α of the tails' ends in ``w`` (4.5e).

        0 without a terminal set, with ``terminal_tails=False`` or without estimated tails.
        """
        ts = self.terminal
        if ts is None or len(self._terminal_rows) < 2:
            return 0.0
        n = self.n
        ends = np.array([w[self._ix[c][-1]] for c, _ in self._terminal_rows[1:]])
        centres = np.array([theta[o : o + n] for _, o in self._terminal_rows[1:]])
        return float(ts.level(ends - centres).max()) / ts.alpha

    def _residual(self, blk: CostBlock, us: list[list[Any]], xs: list[list[Any]], th: Any) -> Any:
        """The symbolic residual of one cost block (see :class:`~controllers.cost.CostBlock`)."""
        n, nh = self.n, self.nh
        lay = self._theta_layout
        th_ref, th_off, th_lxc = lay.ref, lay.offsets, lay.leader_xc
        row, i = blk.row, blk.index
        if blk.kind == "own_x":
            j = i if self.target_samples > 1 else 0
            return xs[0][i] - th[n + j * n : n + (j + 1) * n]
        if blk.kind == "own_u":
            return us[0][i]
        offset = th[th_off + row * n : th_off + (row + 1) * n]
        if blk.kind == "couple_ref":
            lo = th_ref + (row * (nh + 1) + i) * n
            return xs[0][i] - th[lo : lo + n] - offset
        if blk.kind == "couple_tail":
            return xs[0][i] - xs[1 + row][blk.tail_index] - offset
        if blk.kind == "tail_x":
            return xs[1 + row][i] - th[th_lxc + row * n : th_lxc + (row + 1) * n]
        if blk.kind == "tail_u":
            return us[1 + row][i]
        raise ValueError(f"unknown cost block {blk.kind!r}")  # pragma: no cover

    # -- interface shared with CondensedQP ------------------------------------------------
    def solve(self, theta: np.ndarray, x0: np.ndarray, own_box: OwnBox | None = None) -> Solution:
        """:meth:`controllers.problem.DRHCProblem.solve`, warm-started and shifted by one step.

        The plan is the inputs simulated through F_δ (exactly what the env does with them);
        ``constrained``: an input bound is active.
        """
        bounds = None
        if own_box is not None:
            lbw, ubw = self.lbw.copy(), self.ubw.copy()
            lower, upper = own_box_bounds(own_box, self.nh, self.m)
            iu = self._iu[0][: len(lower)]  # the first h own inputs (OwnBox)
            lbw[iu] = np.maximum(lbw[iu], lower)
            ubw[iu] = np.minimum(ubw[iu], upper)
            bounds = (lbw, ubw)
        gn = self._gn
        if gn is not None and gn.warm:  # "rti": Gauss–Newton from the shifted plan, else SQP
            if self._solver is None:
                self._build()
            zb = None if bounds is None else (bounds[0][self._z_index], bounds[1][self._z_index])
            z: np.ndarray | None = gn.solve(self, theta, zb)
            self.last_stats = {"gauss_newton_iterations": gn.iterations, "converged": z is not None}
            if z is not None:
                w = np.zeros(self.nw)
                w[self._z_index] = z
                sol = self._solution(w, x0, theta)
                if self.terminal is None or (
                    sol.success
                    and self.terminal_level(sol.x, theta) <= 1
                    and self.tails_level(w, theta) <= 1 + NLP_TERMINAL_TOL
                ):
                    self.gauss_newton_solves += 1
                    return sol
                # x_N or a tail's end outside Ω: the full SQP (which keeps the rows) decides
            # the SQP starts where Gauss–Newton stopped (primal only: GN keeps no multipliers)
            self._warm = {
                "x0": self._cold_start(theta, gn.last_iterate),
                "lam_x0": np.zeros(self.nw),
                "lam_g0": np.zeros(self.ng),
            }
        found = self._solve_w(theta, bounds)
        if gn is not None:
            gn.warm_from(found[self._z_index] if found is not None else None)
        if found is None:
            x = np.full((self.nh + 1, self.n), np.nan)
            x[0] = x0
            return Solution(np.full((self.nh, self.m), np.nan), x, False, False)
        return self._solution(found, x0, theta)

    def _solution(self, w: np.ndarray, x0: np.ndarray, theta: np.ndarray) -> Solution:
        """The own inputs of ``w`` simulated from x0 (a failure if the plan is not finite).

        With a terminal set, also a failure if the simulated x_N is outside Ω by more than
        :data:`NLP_TERMINAL_TOL` (relative: the NLP's own states meet it to its tolerance).
        """
        u = self._chain_inputs(w, 0)
        x = self._simulate(x0, u)
        if not np.isfinite(x).all():  # the plan of finite inputs left the floats: a failure
            return Solution(np.full((self.nh, self.m), np.nan), x, False, False)
        level = self.terminal_level(x, theta)
        if level > 1.0 + NLP_TERMINAL_TOL:
            return Solution(np.full((self.nh, self.m), np.nan), x, False, True)
        on_set = self.terminal is not None and level >= 1.0 - 1e-6
        return Solution(u, x, True, self._active(u) or on_set)
