"""The multiple-shooting NLP of a vehicle chain and its solver plug-ins (the NLP back-end's base).

:class:`ShootingNLP` holds what every nonlinear DRHC problem shares: the chains of inputs and
states interleaved in time (a banded KKT matrix), the dynamics defects through F_δ — the
simulator's own discretization, :data:`RK4_SUBSTEPS` RK4 substeps of ``f_casadi`` per δ
(:func:`discrete_dynamics`) — the input box and the planar speed bound, warm starts shifted by
one step, and CasADi's ``sqpmethod`` (:data:`SQP_OPTIONS`, rescued by IPOPT, :data:`SQP_RESCUE`)
or ``ipopt`` (:data:`IPOPT_OPTIONS`). Its subclasses give the cost and any extra rows:
:class:`~controllers.nlp.NonlinearProblem` (one vehicle, eqs. 2.32 / 4.3–4.5) and
:class:`~controllers.centralized.FleetNLP` (the whole fleet).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from drhc_env.models import VehicleModel
from drhc_env.models.integrate import rk4_step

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
