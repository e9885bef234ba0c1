"""The DRHC problem of a nonlinear vehicle as a multiple-shooting NLP (eqs. 2.32 / 4.3–4.5).

The same problem as :class:`~controllers.qp.CondensedQP`, for models such as the hovercraft of
eq. 4.12, with the same interface (``theta``, ``solve``) and the same cost (the
:class:`~controllers.cost.CostBlock` list of :func:`~controllers.cost.cost_blocks`).

Decision variables (eq. 4.4), interleaved in time so the KKT matrix is banded:

* own inputs U = (u_0 … u_{N−1}) and states X = (x_1 … x_N); x_0 is the measured state, taken from
  θ (eq. 2.34a: the plan starts at the current state);
* for each leader term whose tail is estimated (``tail > 0``): the tail inputs V = (v_0 … v_{d−1})
  and states Y = (y_1 … y_d); y_0 is the last sample of the leader's delayed plan, taken from θ
  (eq. 4.5c).

Constraints: the dynamics x_{h+1} = F_δ(x_h, u_h) and y_{s+1} = F_δ(y_s, v_s) (eqs. 2.34b,
4.5b, 4.5d), where F_δ is the simulator's own discretization — 4 RK4 substeps of ``f_casadi`` per
δ (:meth:`~drhc_env.models.VehicleModel.make_stepper`) — so a plan is exactly what the env will do
with those inputs; the input box U^i on U and V (eq. 2.34c); the planar speed bound
‖v‖ ≤ v_max on every predicted sample, only when the model has a finite one.

Every residual of the cost is linear in the decision variables, so the cost is a convex quadratic
with a constant Hessian; the nonlinearity sits only in the dynamics constraints.

The solver (CasADi ``nlpsol``: ``sqpmethod`` with the ``qrqp`` active-set QP, or IPOPT) is built
once per coupling pattern and warm-started from the previous solution shifted by one step
(primal and dual). A failed solve never raises: it returns ``Solution(success=False)`` and
:class:`~controllers.drhc.DRHCController` applies the shifted fallback (eq. 6.8a).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.cost import CostBlock, LeaderTerm, cost_blocks
from controllers.qp import Solution
from drhc_env.models import VehicleModel
from drhc_env.models.integrate import rk4_step
from drhc_env.spec import AgentSpec

RK4_SUBSTEPS = 4
"""RK4 substeps per δ; the simulator's :class:`~drhc_env.models.base.Stepper` default."""

SQP_OPTIONS: dict[str, Any] = {
    "qpsol": "qrqp",
    "qpsol_options": {
        "error_on_fail": False,
        "print_iter": False,
        "print_header": False,
        "print_info": False,
    },
    "hessian_approximation": "exact",
    "convexify_strategy": "regularize",
    "max_iter": 20,
    "tol_pr": 1e-6,
    "tol_du": 1e-6,
    "print_time": False,
    "print_header": False,
    "print_iteration": False,
    "print_status": False,
    "error_on_fail": False,
}
"""``sqpmethod`` options (silent; a failure is reported through ``stats()``, never raised)."""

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
"""IPOPT options (silent, warm-started)."""


def discrete_dynamics(model: VehicleModel, dt: float, substeps: int = RK4_SUBSTEPS) -> Any:
    """F_δ as a CasADi ``Function`` (x, u) ↦ x⁺: ``substeps`` RK4 steps of ``model.f_casadi``.

    Args:
        model: The vehicle model (eq. 2.1 / 4.12).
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
    """The inertial planar velocity of state ``x`` (symbolic): the position rows of f(x, 0).

    Checked against :meth:`~drhc_env.models.VehicleModel.planar_velocity` by the caller.
    """
    import casadi as ca

    f = model.f_casadi(x, ca.DM.zeros(model.m))
    i, j = model.position_index
    return ca.vertcat(f[i], f[j])


def check_planar_velocity(model: VehicleModel, rng_seed: int = 0) -> None:
    """Raise ``ValueError`` if the symbolic planar velocity disagrees with the model's own."""
    import casadi as ca

    x = ca.SX.sym("x", model.n)
    fun = ca.Function("v", [x], [planar_velocity_casadi(model, x)])
    rng = np.random.default_rng(rng_seed)
    for _ in range(3):
        xs = rng.normal(size=model.n)
        got = np.asarray(fun(xs)).ravel()
        want = np.asarray(model.planar_velocity(xs)).ravel()
        if not np.allclose(got, want, atol=1e-9):
            raise ValueError(
                f"{model.name}: planar velocity is not the position rows of f(x, 0); the NLP"
                " speed bound needs a symbolic planar velocity"
            )


def solver_options(name: str) -> dict[str, Any]:
    """The ``nlpsol`` options used for plug-in ``name`` (``"sqpmethod"`` or ``"ipopt"``)."""
    if name == "sqpmethod":
        return {**SQP_OPTIONS, "qpsol_options": dict(SQP_OPTIONS["qpsol_options"])}
    if name == "ipopt":
        return dict(IPOPT_OPTIONS)
    raise ValueError(f"unknown nlp_solver {name!r}; use 'sqpmethod' or 'ipopt'")


class NonlinearProblem:
    """The NLP of one vehicle for one coupling pattern (built once, solved every step).

    Args:
        spec: The vehicle's a-priori knowledge (N, δ, Q, R, S).
        model: Its model (also the leaders' model: the fleet is homogeneous).
        p: Terminal penalty P (also the tails' terminal penalty, eq. 4.3c).
        pattern: Leader terms (slots, delays, tail lengths).
        settings: Controller settings; ``nlp_solver`` picks the plug-in (any object with that
            attribute, e.g. :class:`~controllers.settings.DRHCSettings`).

    The ``nlpsol`` Function is not pickled: it is rebuilt from (spec, P, pattern) on the first
    solve after unpickling, which gives the same iterates (the warm start is pickled).
    """

    def __init__(
        self,
        spec: AgentSpec,
        model: VehicleModel,
        p: np.ndarray,
        pattern: tuple[LeaderTerm, ...],
        settings: Any,
    ) -> None:
        n, m, nh = model.n, model.m, spec.horizon_steps
        self.spec, self.model, self.p = spec, model, np.asarray(p, dtype=float)
        self.n, self.m, self.nh, self.pattern = n, m, nh, pattern
        self.solver_name = str(getattr(settings, "nlp_solver", "sqpmethod"))
        solver_options(self.solver_name)  # validates the name
        rows = len(pattern)
        self.tails = tails = [t.tail for t in pattern]
        # θ = [x0, xc, refs (rows, nh+1, n), offsets, leader targets, y0] as in CondensedQP.
        th_ref = 2 * n
        th_off = th_ref + rows * (nh + 1) * n
        th_lxc = th_off + rows * n
        th_y0 = th_lxc + rows * n
        self.ntheta = th_y0 + rows * n
        self._theta_layout = (th_ref, th_off, th_lxc, th_y0)

        # w = [u_0, x_1, u_1, x_2, …, x_N | v_0, y_1, …, y_d (each tail)]
        chains = [nh, *tails]
        starts = np.cumsum([0, *[c * (m + n) for c in chains]])
        self.nw = int(starts[-1])
        self._iu, self._ix = [], []  # per chain: (len, m) and (len, n) index arrays
        for c, s0 in zip(chains, starts[:-1], strict=True):
            base = s0 + (m + n) * np.arange(c)[:, None]
            self._iu.append(base + np.arange(m))
            self._ix.append(base + m + np.arange(n))
        # g = [dynamics defects of each chain (len·n) | speed bounds (one per state sample)]
        gstarts = np.cumsum([0, *[c * n for c in chains]])
        self._ig = [gs + np.arange(c * n).reshape(c, n) for c, gs in zip(chains, gstarts, strict=False)]
        self.speed_bounded = math.isfinite(model.speed_max)
        self._nspeed = int(sum(chains)) if self.speed_bounded else 0
        self.ng = int(gstarts[-1]) + self._nspeed
        self._isp = []
        if self.speed_bounded:
            sp0 = int(gstarts[-1])
            ofs = np.cumsum([0, *chains])
            self._isp = [sp0 + ofs[c] + np.arange(chains[c]) for c in range(len(chains))]

        # Bounds.
        self.lbw = np.full(self.nw, -np.inf)
        self.ubw = np.full(self.nw, np.inf)
        for iu in self._iu:
            self.lbw[iu] = model.u_min
            self.ubw[iu] = model.u_max
        self.lbg = np.zeros(self.ng)
        self.ubg = np.zeros(self.ng)
        if self.speed_bounded:
            self.lbg[self.ng - self._nspeed :] = -np.inf
            self.ubg[self.ng - self._nspeed :] = model.speed_max**2

        # Shift maps (warm start): sample h of the new guess = sample h + 1 of the old one.
        self._shift_w = np.arange(self.nw)
        self._shift_g = np.arange(self.ng)
        for c in range(len(chains)):
            nxt = np.minimum(np.arange(chains[c]) + 1, chains[c] - 1)
            self._shift_w[self._iu[c]] = self._iu[c][nxt]
            self._shift_w[self._ix[c]] = self._ix[c][nxt]
            self._shift_g[self._ig[c]] = self._ig[c][nxt]
            if self.speed_bounded:
                self._shift_g[self._isp[c]] = self._isp[c][nxt]
        self._blocks = cost_blocks(spec, self.p, pattern)
        self._solver: Any = None
        self._step: Any = None
        self._rollout: Any = None
        self._warm: dict[str, np.ndarray] | None = None
        self.last_stats: dict[str, Any] = {}
        self._build()

    # -- construction ---------------------------------------------------------------------
    def _build(self) -> None:
        """Build F_δ, the plan rollout and the ``nlpsol`` Function (once per pattern)."""
        import casadi as ca

        n, m, nh = self.n, self.m, self.nh
        model = self.model
        step = discrete_dynamics(model, self.spec.dt)
        w = ca.SX.sym("w", self.nw)
        th = ca.SX.sym("theta", self.ntheta)
        th_ref, th_off, th_lxc, th_y0 = self._theta_layout
        x0, xc = th[0:n], th[n : 2 * n]

        def chain(c: int, start: Any) -> tuple[list[Any], list[Any]]:
            us = [w[self._iu[c][h]] for h in range(len(self._iu[c]))]
            xs = [start] + [w[self._ix[c][h]] for h in range(len(self._ix[c]))]
            return us, xs

        u_own, x_own = chain(0, x0)
        tails_u, tails_x = [], []
        for row in range(len(self.pattern)):
            y0 = th[th_y0 + row * n : th_y0 + (row + 1) * n]
            if self.tails[row]:
                v, y = chain(1 + row, y0)
            else:
                v, y = [], [y0]
            tails_u.append(v)
            tails_x.append(y)

        def ref(row: int, h: int) -> Any:
            lo = th_ref + (row * (nh + 1) + h) * n
            return th[lo : lo + n]

        def off(row: int) -> Any:
            return th[th_off + row * n : th_off + (row + 1) * n]

        def lxc(row: int) -> Any:
            return th[th_lxc + row * n : th_lxc + (row + 1) * n]

        cost = 0
        for blk in self._blocks:
            r = self._residual(blk, u_own, x_own, tails_u, tails_x, xc, ref, off, lxc)
            cost += ca.bilin(ca.DM(blk.weight), r, r)

        g = []
        chains_u, chains_x = [u_own, *tails_u], [x_own, *tails_x]
        for us, xs in zip(chains_u, chains_x, strict=True):
            for h, uh in enumerate(us):
                g.append(xs[h + 1] - step(xs[h], uh))
        if self.speed_bounded:
            check_planar_velocity(model)
            for xs in chains_x:
                for xh in xs[1:]:
                    v = planar_velocity_casadi(model, xh)
                    g.append(ca.dot(v, v))
        nlp = {"x": w, "p": th, "f": cost, "g": ca.vertcat(*g)}
        self._solver = ca.nlpsol("drhc_nlp", self.solver_name, nlp, solver_options(self.solver_name))
        # Own plan from (x0, U): the same F_δ, so the broadcast plan is dynamically exact.
        xs_sym = ca.SX.sym("x0", n)
        us_sym = ca.SX.sym("U", m, nh)
        traj = [xs_sym]
        for h in range(nh):
            traj.append(step(traj[-1], us_sym[:, h]))
        self._rollout = ca.Function("plan", [xs_sym, us_sym], [ca.horzcat(*traj)])
        self._step = step

    @staticmethod
    def _residual(
        blk: CostBlock,
        u_own: list[Any],
        x_own: list[Any],
        tails_u: list[list[Any]],
        tails_x: list[list[Any]],
        xc: Any,
        ref: Any,
        off: Any,
        lxc: Any,
    ) -> Any:
        """The symbolic residual of one cost block (see :class:`~controllers.cost.CostBlock`)."""
        row, i = blk.row, blk.index
        if blk.kind == "own_x":
            return x_own[i] - xc
        if blk.kind == "own_u":
            return u_own[i]
        if blk.kind == "couple_ref":
            return x_own[i] - ref(row, i) - off(row)
        if blk.kind == "couple_tail":
            return x_own[i] - tails_x[row][blk.tail_index] - off(row)
        if blk.kind == "tail_x":
            return tails_x[row][i] - lxc(row)
        if blk.kind == "tail_u":
            return tails_u[row][i]
        raise ValueError(f"unknown cost block {blk.kind!r}")  # pragma: no cover

    # -- interface shared with CondensedQP ------------------------------------------------
    def theta(
        self,
        x0: np.ndarray,
        xc: np.ndarray,
        refs: np.ndarray,
        offsets: np.ndarray,
        leader_xc: np.ndarray,
        y0: np.ndarray,
    ) -> np.ndarray:
        """Stack the per-step data into θ (unused reference samples, NaN, become 0)."""
        return np.concatenate(
            [x0, xc, np.nan_to_num(refs, nan=0.0).ravel(), offsets.ravel(), leader_xc.ravel(),
             y0.ravel()]
        )  # fmt: skip

    def solve(self, theta: np.ndarray, x0: np.ndarray) -> Solution:
        """Solve for θ, warm-started from the previous solution shifted by one step.

        Returns:
            The own inputs (N, m) and the plan (N + 1, n) simulated from ``x0`` with them through
            F_δ; ``success`` is the solver's verdict (never raises); ``constrained`` tells
            whether an input (or speed) bound is active.
        """
        if self._solver is None:
            self._build()
        args: dict[str, Any] = {
            "p": theta,
            "lbx": self.lbw,
            "ubx": self.ubw,
            "lbg": self.lbg,
            "ubg": self.ubg,
        }
        if self._warm is not None:
            args.update(self._warm)
        else:
            args["x0"] = self._cold_start(theta)
        try:
            sol = self._solver(**args)
            stats = self._solver.stats()
        except RuntimeError as e:  # a plug-in that raises despite error_on_fail=False
            self._warm = None
            self.last_stats = {"success": False, "return_status": str(e)}
            return self._failed(x0)
        self.last_stats = {
            k: stats.get(k) for k in ("success", "return_status", "iter_count") if k in stats
        }
        w = np.asarray(sol["x"]).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(w)))
        if not ok:
            self._warm = None
            return self._failed(x0)
        u = w[self._iu[0]]
        u = np.clip(u, self.model.u_min, self.model.u_max)
        x = np.asarray(self._rollout(x0, u.T)).T
        self._warm = self._shifted(w, np.asarray(sol["lam_x"]).ravel(), np.asarray(sol["lam_g"]).ravel())
        tol = 1e-6 * np.maximum(1.0, np.abs(self.ubw[self._iu[0]]))
        constrained = bool(
            np.any(u <= self.model.u_min + tol) or np.any(u >= self.model.u_max - tol)
        )
        return Solution(u, x, True, constrained)

    # -- internals ----------------------------------------------------------------------------
    def _failed(self, x0: np.ndarray) -> Solution:
        nan_u = np.full((self.nh, self.m), np.nan)
        x = np.full((self.nh + 1, self.n), np.nan)
        x[0] = x0
        return Solution(nan_u, x, False, False)

    def _cold_start(self, theta: np.ndarray) -> np.ndarray:
        """Zero inputs, states propagated from x_0 (and each tail from y_0) through F_δ."""
        n = self.n
        th_y0 = self._theta_layout[3]
        w = np.zeros(self.nw)
        starts = [theta[:n]] + [
            theta[th_y0 + r * n : th_y0 + (r + 1) * n] for r in range(len(self.pattern))
        ]
        zero = np.zeros(self.m)
        for c, x in enumerate(starts):
            for h in range(len(self._ix[c])):
                x = np.asarray(self._step(x, zero)).ravel()
                w[self._ix[c][h]] = x
        return w

    def _shifted(self, w: np.ndarray, lam_w: np.ndarray, lam_g: np.ndarray) -> dict[str, np.ndarray]:
        """Primal and dual warm start: every chain advanced by one step (last state re-stepped)."""
        w0 = w[self._shift_w]
        for iu, ix in zip(self._iu, self._ix, strict=True):
            if len(ix) == 0:
                continue
            w0[ix[-1]] = np.asarray(self._step(w[ix[-1]], w[iu[-1]])).ravel()
        return {"x0": w0, "lam_x0": lam_w[self._shift_w], "lam_g0": lam_g[self._shift_g]}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_solver", "_step", "_rollout"):
            state[key] = None  # rebuilt on the first solve after unpickling
        return state
