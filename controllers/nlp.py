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

import math
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from controllers.cost import CostBlock, LeaderTerm, cost_blocks, theta_layout
from controllers.problem import OwnBox, Solution, own_box_bounds
from controllers.terminal_set import TerminalSet
from drhc_env.models import VehicleModel
from drhc_env.models.integrate import rk4_step
from drhc_env.spec import AgentSpec

if TYPE_CHECKING:
    from controllers.compiled_dynamics import BufferedRollout, ChainEvaluator
    from controllers.gauss_newton import GaussNewton

RK4_SUBSTEPS = 4
"""RK4 substeps per δ: the default of the simulator's :class:`~drhc_env.models.base.Stepper`."""

SQP_OPTIONS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {
        "error_on_fail": False,
        "print_iter": False,
        "print_header": False,
        "print_info": False,
        "max_iter": 100,  # a QP model that needs more is a hard step: fail fast, rescue
    },
    "hessian_approximation": "exact",  # no convexification: it costs quadratic convergence
    "max_iter": 20,
    "tol_pr": 1e-6,
    "tol_du": 1e-6,
    "print_time": False,
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "error_on_fail": False,
}
"""``sqpmethod`` options: silent; a failure is reported through ``stats()``, never raised."""

IPOPT_OPTIONS: dict[str, Any] = {
    "ipopt.print_level": 0,
    "ipopt.sb": "yes",
    "ipopt.tol": 1e-6,
    "ipopt.warm_start_init_point": "yes",
    "ipopt.mu_init": 1e-3,
    "ipopt.max_iter": 100,
    "print_time": False,
    "error_on_fail": False,
}
"""IPOPT options: silent, warm-started from the shifted solution."""

NLP_TERMINAL_TOL = 1e-5
"""Relative excess of a plan's terminal level over α a successful NLP solve may show: the SQP
meets its rows to 1e-6 and the plan is its inputs simulated again through F_δ."""

SQP_RESCUE = True
"""With ``nlp_solver="sqpmethod"`` (or the SQP fallback of ``"rti"``), retry a failed SQP step with
IPOPT before reporting failure."""


def discrete_dynamics(model: VehicleModel, dt: float, substeps: int = RK4_SUBSTEPS) -> Any:
    """F_δ as a CasADi ``Function`` (x, u) ↦ x⁺: ``substeps`` RK4 steps of ``model.f_casadi``.

    Args:
        model: The vehicle model (eq. 2.1, e.g. the hovercraft of eq. 4.12).
        dt: Sampling time δ in s.
        substeps: RK4 substeps per δ (the simulator uses 4).
    """
    import casadi as ca

    x = ca.SX.sym("x", model.n)
    u = ca.SX.sym("u", model.m)
    h = float(dt) / substeps
    xn = x
    for _ in range(substeps):
        xn = rk4_step(model.f_casadi, xn, u, h)
    return ca.Function("F_delta", [x, u], [xn], ["x", "u"], ["xn"])


def planar_velocity_casadi(model: VehicleModel, x: Any) -> Any:
    """The inertial planar velocity (m/s) of the symbolic state ``x``: position rows of f(x, 0)."""
    import casadi as ca

    f = model.f_casadi(x, ca.DM.zeros(model.m))
    i, j = model.position_index
    return ca.vertcat(f[i], f[j])


def check_planar_velocity(model: VehicleModel, seed: int = 0) -> None:
    """Raise ``ValueError`` if :func:`planar_velocity_casadi` disagrees with the model's own."""
    import casadi as ca

    x = ca.SX.sym("x", model.n)
    fun = ca.Function("v", [x], [planar_velocity_casadi(model, x)])
    rng = np.random.default_rng(seed)
    for _ in range(3):
        xs = rng.normal(size=model.n)
        got = np.asarray(fun(xs)).ravel()
        want = np.asarray(model.planar_velocity(xs)).ravel()
        if not np.allclose(got, want, atol=1e-9):
            raise ValueError(
                f"{model.name}: the planar velocity is not the position rows of f(x, 0), so the"
                " NLP cannot express the speed bound"
            )


NLP_SOLVERS = ("rti", "sqpmethod", "ipopt")
"""``nlp_solver`` values: Gauss–Newton iterations with the full SQP as fallback, the full SQP
(exact Hessian), IPOPT."""


def solver_options(name: str) -> dict[str, Any]:
    """A copy of the ``nlpsol`` options of ``name`` (``"rti"`` falls back to ``"sqpmethod"``)."""
    if name in ("sqpmethod", "rti"):
        return {**SQP_OPTIONS, "qpsol_options": dict(SQP_OPTIONS["qpsol_options"])}
    if name == "ipopt":
        return dict(IPOPT_OPTIONS)
    raise ValueError(f"unknown nlp_solver {name!r}; use one of {', '.join(NLP_SOLVERS)}")


class ShootingNLP:
    """Multiple shooting over independent chains of one model, with a cost given by a subclass.

    A chain c of length L_c has inputs (u_0 … u_{L−1}) and states (x_1 … x_L) as decision
    variables and its start x_0 read from θ at ``starts[c]``; its dynamics are
    x_{h+1} = F_δ(x_h, u_h), its inputs lie in U, its planar speed ‖v‖ ≤ v_max (when finite).
    Subclasses define the cost with :meth:`_cost`. This base owns the layout, the bounds, the
    ``nlpsol`` (built once, rebuilt lazily after unpickling), the shifted primal-dual warm start
    and the IPOPT rescue of a failed SQP step.

    Args:
        model: The vehicle model.
        dt: Sampling time δ in s.
        chains: Length of each chain (0 allowed: a chain that is only its start).
        starts: Offset in θ of each chain's start state.
        ntheta: Length of θ.
        solver_name: ``"sqpmethod"`` or ``"ipopt"``.

    Attributes:
        nw, ng: Numbers of decision variables and constraints.
        rescues: SQP steps retried with IPOPT.
        last_stats: ``success``, ``return_status`` and ``iter_count`` of the last solver call.
    """

    def __init__(
        self,
        model: VehicleModel,
        dt: float,
        chains: list[int],
        starts: list[int],
        ntheta: int,
        solver_name: str,
    ) -> None:
        n, m = model.n, model.m
        self.model, self.dt, self.n, self.m = model, float(dt), n, m
        self.ntheta = int(ntheta)
        self.solver_name = str(solver_name)
        solver_options(self.solver_name)  # validates the name
        self._chains, self._starts = list(chains), list(starts)
        # w = [u_0, x_1, u_1, x_2, … (chain 0) | … (chain 1) | …], interleaved in time.
        w0 = np.cumsum([0, *[L * (m + n) for L in chains]])
        self.nw = int(w0[-1])
        self._iu = [w0[c] + (m + n) * np.arange(L)[:, None] + np.arange(m) for c, L in
                    enumerate(chains)]  # fmt: skip
        self._ix = [iu[:, :1] + m + np.arange(n) for iu in self._iu]
        # g = [dynamics defects of each chain (L·n) | ‖v‖² of each state sample (if bounded)]
        g0 = np.cumsum([0, *[L * n for L in chains]])
        self._ig = [g0[c] + np.arange(L * n).reshape(L, n) for c, L in enumerate(chains)]
        self.speed_bounded = math.isfinite(model.speed_max)
        n_def = int(g0[-1])
        s0 = np.cumsum([0, *chains])
        self._isp = [n_def + s0[c] + np.arange(L) for c, L in enumerate(chains)]
        self.ng = n_def + (int(s0[-1]) if self.speed_bounded else 0)

        self.lbw = np.full(self.nw, -np.inf)
        self.ubw = np.full(self.nw, np.inf)
        for iu in self._iu:
            self.lbw[iu] = model.u_min
            self.ubw[iu] = model.u_max
        self.lbg = np.zeros(self.ng)
        self.ubg = np.zeros(self.ng)
        self.lbg[n_def:] = -np.inf
        self.ubg[n_def:] = model.speed_max**2

        # Warm start: sample h of the new guess is sample h + 1 of the last solution.
        self._shift_w = np.arange(self.nw)
        self._shift_g = np.arange(self.ng)
        for c, L in enumerate(chains):
            nxt = np.minimum(np.arange(L) + 1, L - 1)
            self._shift_w[self._iu[c]] = self._iu[c][nxt]
            self._shift_w[self._ix[c]] = self._ix[c][nxt]
            self._shift_g[self._ig[c]] = self._ig[c][nxt]
            if self.speed_bounded:
                self._shift_g[self._isp[c]] = self._isp[c][nxt]
        self._warm: dict[str, np.ndarray] | None = None
        self.rescues = 0
        self.last_stats: dict[str, Any] = {}
        self._solver: Any = None
        self._rescue: Any = None
        self._step: Any = None
        self._sim: dict[int, Any] = {}
        self._dsim: dict[int, Any] = {}
        self._rollouts: dict[int, BufferedRollout] = {}  # _sim[L] through NumPy buffers
        self._gn: GaussNewton | None = None  # "rti" (subclasses that define residuals)
        self.gauss_newton_solves = 0
        # z (every chain's inputs) within w
        self._z_index = np.concatenate([iu.ravel() for iu in self._iu] or [np.zeros(0, int)])

    # -- to be provided by subclasses -------------------------------------------------------
    def _cost(self, us: list[list[Any]], xs: list[list[Any]], th: Any) -> Any:
        """The symbolic cost from each chain's inputs ``us[c][h]`` and states ``xs[c][h]``.

        ``xs[c][0]`` is the chain's start (from θ); ``th`` is the symbolic θ.
        """
        raise NotImplementedError

    def _extra_constraints(self, xs: list[list[Any]], th: Any) -> list[Any]:
        """Constraint rows after the speed bounds (their bounds: the subclass's ``lbg``/``ubg``)."""
        return []

    # -- construction ---------------------------------------------------------------------
    def _build(self) -> None:
        """Compile F_δ, the chain rollouts and the ``nlpsol`` of the chosen plug-in."""
        self._step = discrete_dynamics(self.model, self.dt)
        self._sim = {L: self._step.mapaccum(f"sim{L}", L) for L in set(self._chains) if L}
        self._dsim = {}
        self._rollouts = {}
        self._solver = self._make_nlpsol("sqpmethod" if self.solver_name == "rti" else
                                         self.solver_name)  # fmt: skip
        self._rescue = None

    def _chain_jacobians(self, length: int) -> ChainEvaluator:
        """The evaluator of one chain's states and stage Jacobians (shared by clones).

        F_δ compiled to C when a compiler is available (:mod:`controllers.compiled_dynamics`).
        """
        fun = self._dsim.get(length)
        if fun is None:
            from controllers.compiled_dynamics import ChainEvaluator

            width = self.m * max(self._chains)  # the longest chain's inputs
            fun = self._dsim[length] = ChainEvaluator(self.model, self.dt, length, width)
        return fun

    def _make_nlpsol(self, name: str) -> Any:
        """Formulate the NLP and compile it for plug-in ``name``.

        The CasADi symbols live only inside this call (symbols do not pickle).
        """
        import casadi as ca

        n = self.n
        w = ca.SX.sym("w", self.nw)
        th = ca.SX.sym("theta", self.ntheta)
        us = [[w[iu.tolist()] for iu in self._iu[c]] for c in range(len(self._chains))]
        xs = [[th[s : s + n]] + [w[ix.tolist()] for ix in self._ix[c]]
              for c, s in enumerate(self._starts)]  # fmt: skip
        g = [xs[c][h + 1] - self._step(xs[c][h], us[c][h])
             for c in range(len(self._chains)) for h in range(len(us[c]))]  # fmt: skip
        if self.speed_bounded:
            check_planar_velocity(self.model)
            for chain in xs:
                for xh in chain[1:]:
                    v = planar_velocity_casadi(self.model, xh)
                    g.append(ca.dot(v, v))
        g.extend(self._extra_constraints(xs, th))
        nlp = {"x": w, "p": th, "f": self._cost(us, xs, th), "g": ca.vertcat(*g)}
        return ca.nlpsol(f"drhc_{name}", name, nlp, solver_options(name))

    # -- solving --------------------------------------------------------------------------
    def _solve_w(
        self, theta: np.ndarray, bounds: tuple[np.ndarray, np.ndarray] | None = None
    ) -> np.ndarray | None:
        """Solve for θ from the shifted warm start; the decision vector, or ``None`` on failure.

        ``bounds`` replaces (``lbw``, ``ubw``) for this solve. A failed SQP step is retried with
        IPOPT from the same start (:data:`SQP_RESCUE`).
        """
        if self._solver is None:
            self._build()
        lbw, ubw = (self.lbw, self.ubw) if bounds is None else bounds
        args: dict[str, Any] = {
            "p": theta,
            "lbx": lbw,
            "ubx": ubw,
            "lbg": self.lbg,
            "ubg": self.ubg,
        }
        if self._warm is not None:
            args.update(self._warm)
        else:
            args["x0"] = self._cold_start(theta)
        w, lam_w, lam_g, ok = self._call(self._solver, args)
        if not ok and self.solver_name in ("sqpmethod", "rti") and SQP_RESCUE:
            if self._rescue is None:
                self._rescue = self._make_nlpsol("ipopt")
            self.rescues += 1
            w, lam_w, lam_g, ok = self._call(self._rescue, args)
        if not ok:
            # The controller applies the previous plan shifted (eq. 6.8a), so the next guess is
            # the previous guess shifted once more (a cold start after a failure tends to fail).
            warm = self._warm
            if warm is not None:
                warm = self._shifted(warm["x0"], warm["lam_x0"], warm["lam_g0"])
            self._warm = warm
            return None
        self._warm = self._shifted(w, lam_w, lam_g)
        return w

    def _chain_inputs(self, w: np.ndarray, c: int) -> np.ndarray:
        """Inputs (L, m) of chain ``c``, clipped to U (removes solver round-off)."""
        out: np.ndarray = np.clip(w[self._iu[c]], self.model.u_min, self.model.u_max)
        return out

    def _simulate(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """States (L + 1, n) from ``x0`` under inputs ``u`` (L, m) through F_δ.

        The interpreted rollout ``_sim[L]`` through :meth:`casadi.Function.buffer` on NumPy
        arrays (the same evaluation as a call, without converting to and from ``DM``).
        """
        length = len(u)
        hit = self._rollouts.get(length)
        if hit is None:
            from controllers.compiled_dynamics import BufferedRollout

            if self._solver is None:
                self._build()
            hit = self._rollouts[length] = BufferedRollout(self._sim[length], self.n, self.m,
                                                            length)  # fmt: skip
        return hit(x0, u)

    def _active(self, u: np.ndarray) -> bool:
        """Whether any input sits on a bound of U."""
        span = self.model.u_max - self.model.u_min
        tol = 1e-6 * np.maximum(span, 1.0)
        return bool(np.any(u <= self.model.u_min + tol) or np.any(u >= self.model.u_max - tol))

    def _call(
        self, solver: Any, args: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """One ``nlpsol`` call: (w, λ_w, λ_g, success); a failure is reported, never raised."""
        try:
            sol = solver(**args)
            stats = solver.stats()
        except RuntimeError as e:  # a plug-in that raises despite error_on_fail=False
            self.last_stats = {"success": False, "return_status": str(e)}
            empty = np.zeros(0)
            return empty, empty, empty, False
        self.last_stats = {
            k: stats[k] for k in ("success", "return_status", "iter_count") if k in stats
        }
        w = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        return w, np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel(), ok

    def _cold_start(self, theta: np.ndarray, inputs: np.ndarray | None = None) -> np.ndarray:
        """Each chain's inputs (zero, or ``inputs`` in z order) and its states through F_δ."""
        w = np.zeros(self.nw)
        if inputs is not None:
            w[self._z_index] = inputs
        for c, (L, s) in enumerate(zip(self._chains, self._starts, strict=True)):
            if L:
                start = theta[s : s + self.n]
                w[self._ix[c]] = np.asarray(self._sim[L](start, w[self._iu[c]].T)).T
        return w

    def _shifted(
        self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray
    ) -> dict[str, np.ndarray]:
        """Primal-dual warm start: each chain advanced one step, its last state re-stepped."""
        w0 = w[self._shift_w]
        for iu, ix in zip(self._iu, self._ix, strict=True):
            if len(ix):
                w0[ix[-1]] = np.asarray(self._step(w[ix[-1]], w[iu[-1]])).ravel()
        return {"x0": w0, "lam_x0": lam_w[self._shift_w], "lam_g0": lam_g[self._shift_g]}

    def reset_warm_start(self) -> None:
        """Forget the warm start (the next solve starts cold)."""
        self._warm = None
        if self._gn is not None:
            self._gn.reset()

    def clone(self) -> Self:
        """A copy sharing the built NLP and its CasADi functions (:mod:`controllers.problem_cache`).

        The copy has its own warm start and counters.
        """
        twin = object.__new__(type(self))  # not copy.copy: that drops solvers (pickle state)
        twin.__dict__.update(self.__dict__)
        twin._warm = None
        twin.rescues = twin.gauss_newton_solves = 0
        twin.last_stats = {}
        if self._gn is not None:
            twin._gn = self._gn.fresh()
        return twin

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state.update(
            _solver=None, _rescue=None, _step=None, _sim={}, _dsim={}, _rollouts={}
        )  # on first solve
        return state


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
