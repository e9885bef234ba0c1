"""``rhc``: the quasi-infinite RHC of Algorithm 2.1 on flat outputs (thesis §2.1, §2.1.1).

Problem 2.1 for one vehicle, with the cost of eqs. 2.19–2.20 (tracking: 2.24–2.25),

    min ∫_{t_k}^{t_k+T} ‖x − x_cmd‖²_Q + ‖u‖²_R dt + ‖x(t_k+T) − x_cmd‖²_P

subject to the dynamics, −15 ≤ u ≤ 15 (2.22), |φ| ≤ 90° (2.21) and x(t_k) = x_actual, solved by
SQP as §2.1.1.3 does. The terminal penalty P solves the Lyapunov equation of Lemma 2.1 for the
model linearized at the origin (K the LQR gain of (Q, R)). Remark 2.3: the terminal controller
is used offline only; no terminal set is imposed (the thesis's simulation does not state one).

**Flat outputs** (§2.1.1.2, eqs. 2.15–2.18): z₁ = x₁ and z₂ = x₃ = φ are piecewise cubic
polynomials over the N sampling intervals of the horizon (the thesis's "polynomials of order
three" with "break points"); their value, first and second derivative are continuous at the
break points, and the initial condition fixes z and ż at t_k (the four equality constraints of
§2.1.1.3). The states and the input follow from the outputs without integration (2.18):

    x₁ = z₁,  x₂ = ż₁ / c,  x₃ = z₂,  x₄ = ż₂,  u = I_w [z̈₂ + C_l(z₁) q + f_c sgn(ż₂)]

A single-input system has a one-dimensional flat output, so two free outputs over-parametrize
it: the remaining dynamic equation, ẋ₂ = −c x₁ − ε_d x₂ + 2 x₄, is an equality constraint on
(z₁, z₂) at every break point (collocation). Bounds on u and φ are checked at the break points
("These inequality constraints will be checked in all break points").

Works for models that provide the flat map (``input_for``), i.e. :class:`DeltaWingRoll`.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from controllers.shooting import SQP_OPTIONS
from controllers.terminal import shared_terminal_penalty
from drhc_env.controller import ControllerError, settings_from
from drhc_env.models.backend import casadi_ops
from drhc_env.spec import AgentSpec

SQP: dict[str, Any] = {
    **SQP_OPTIONS,
    "qpsol_options": {**SQP_OPTIONS["qpsol_options"], "max_iter": 200},
    "max_iter": 30,
}
"""The DRHC back-end's silent ``sqpmethod`` options (:data:`controllers.shooting.SQP_OPTIONS`) with
this controller's own iteration limits: 30 SQP and 200 QP iterations."""


_BUILT: dict[tuple[Any, ...], tuple[Any, ...]] = {}
"""Built problems by everything the build reads: one build per process, shared by episodes
(CasADi ``Function`` s are immutable; each controller keeps its own warm start)."""


@dataclass(frozen=True)
class RHCSettings:
    """Settings of ``rhc``.

    Attributes:
        phi_max_deg: Bank-angle bound |φ| ≤ φ_max in degrees (eq. 2.21).
        solver: ``"sqpmethod"`` (SQP, as §2.1.1.3) or ``"ipopt"``.
        quadrature: Samples per interval of the running cost (Simpson's rule: 3).
    """

    phi_max_deg: float = 90.0
    solver: str = "sqpmethod"
    quadrature: int = 3

    def __post_init__(self) -> None:
        if not 0 < self.phi_max_deg <= 180:
            raise ValueError(f"phi_max_deg must be in (0, 180], got {self.phi_max_deg}")
        if self.solver not in ("sqpmethod", "ipopt"):
            raise ValueError(f"solver must be 'sqpmethod' or 'ipopt', got {self.solver!r}")
        if self.quadrature not in (2, 3):
            raise ValueError(
                f"quadrature must be 2 (trapezoid) or 3 (Simpson), got {self.quadrature}"
            )


class FlatRHC:
    """Alg. 2.1 with the flat-output formulation of §2.1.1.2 (one vehicle, no neighbours).

    Args:
        **settings: Fields of :class:`RHCSettings`.

    Attributes:
        solver_failures: Solves that failed (each replaced by the shifted previous plan).
        solves: Problems solved since the last reset.
    """

    name: ClassVar[str] = "rhc"
    _solver: Any
    _decode: Any
    _lbg: np.ndarray
    _ubg: np.ndarray
    _n_coef: int

    def __init__(self, **settings: Any) -> None:
        self.settings = settings_from(RHCSettings, settings, self.name)
        self.solver_failures = 0
        self.solves = 0
        self._spec: AgentSpec | None = None

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Build the NLP once for the vehicle ``spec`` describes."""
        model = spec.model
        if not callable(getattr(model, "input_for", None)) or model.n != 4 or model.m != 1:
            raise ControllerError(
                f"rhc: model {model.name!r} has no flat-output map (input_for); the flat RHC of"
                " §2.1.1 is written for the delta-wing roll model"
            )
        if spec.leaders:
            raise ControllerError(
                f"rhc: {spec.agent} has leaders {list(spec.leaders)}; Alg. 2.1 is single-vehicle"
                " RHC (use a DRHC controller for fleets)"
            )
        self._spec = spec
        a, b = model.linearize(np.zeros(4), np.zeros(1))
        self.P, self.K, _ = shared_terminal_penalty(a, b, spec.Q, spec.R)
        key = (
            spec.model.name,
            tuple(sorted(spec.model.params.items())),  # type: ignore[attr-defined]
            spec.model.u_min.tobytes(),
            spec.model.u_max.tobytes(),
            spec.horizon_steps,
            spec.dt,
            spec.Q.tobytes(),
            spec.R.tobytes(),
            np.asarray(self.P).tobytes(),
            self.settings,
        )
        built = _BUILT.get(key)
        if built is None:
            self._build(spec)
            _BUILT[key] = (self._solver, self._decode, self._lbg, self._ubg, self._n_coef)
        else:
            self._solver, self._decode, self._lbg, self._ubg, self._n_coef = built
        self._warm: np.ndarray | None = None
        self._prev_u: np.ndarray | None = None
        self.solver_failures = self.solves = 0

    def _build(self, spec: AgentSpec) -> None:
        import casadi as ca

        model = spec.model
        ops = casadi_ops()
        n_int, dt = spec.horizon_steps, spec.dt
        c = float(model.params["c"])  # type: ignore[attr-defined]
        eps = float(model.params["eps_d"])  # type: ignore[attr-defined]
        coef = ca.MX.sym("coef", 8 * n_int)  # per interval: z₁ (4 coefficients), then z₂
        theta = ca.MX.sym("theta", 4 + 4 * (n_int + 1))  # x0, then x_cmd at the break points
        x0 = theta[:4]
        xcmd = ca.reshape(theta[4:], 4, n_int + 1)

        def poly(k: int, j: int, tau: float) -> tuple[Any, Any, Any]:
            a0, a1, a2, a3 = (coef[8 * k + 4 * j + i] for i in range(4))
            return (
                a0 + a1 * tau + a2 * tau**2 + a3 * tau**3,
                a1 + 2 * a2 * tau + 3 * a3 * tau**2,
                2 * a2 + 6 * a3 * tau,
            )

        def at(k: int, tau: float) -> tuple[Any, Any]:
            z1, dz1, ddz1 = poly(k, 0, tau)
            z2, dz2, ddz2 = poly(k, 1, tau)
            x = ca.vertcat(z1, dz1 / c, z2, dz2)
            u = model.input_for(z1, dz1, dz2, ddz2, ops)  # type: ignore[attr-defined]
            dyn = ddz1 / c - (-c * z1 - eps * dz1 / c + 2.0 * dz2)  # ẋ₂ equation, eq. 2.12
            return ca.vertcat(x, u, dyn), ddz1

        eq, ineq_u, ineq_phi = [], [], []
        cost = 0
        q, r, p = (ca.DM(m) for m in (spec.Q, spec.R, self.P))
        taus = np.linspace(0.0, dt, self.settings.quadrature)
        weights = (
            np.array([1.0, 1.0]) / 2 if len(taus) == 2 else np.array([1.0, 4.0, 1.0]) / 6
        ) * dt
        for k in range(n_int):
            for tau, w in zip(taus, weights, strict=True):
                val, _ = at(k, float(tau))
                ref = xcmd[:, k] + (xcmd[:, k + 1] - xcmd[:, k]) * (float(tau) / dt)
                e = val[:4] - ref
                cost += w * (ca.mtimes([e.T, q, e]) + ca.mtimes([val[4].T, r, val[4]]))
            val, _ = at(k, 0.0)
            ineq_u.append(val[4])
            ineq_phi.append(val[2])
            eq.append(val[5])
            if k + 1 < n_int:  # C0, C1, C2 continuity of both outputs at the break point
                for j in range(2):
                    end, start = poly(k, j, dt), poly(k + 1, j, 0.0)
                    eq += [end[i] - start[i] for i in range(3)]
        last, _ = at(n_int - 1, dt)
        ineq_u.append(last[4])
        ineq_phi.append(last[2])
        eq.append(last[5])
        e_t = last[:4] - xcmd[:, n_int]
        cost += ca.mtimes([e_t.T, p, e_t])
        first, _ = at(0, 0.0)
        eq += [first[0] - x0[0], first[1] - x0[1], first[2] - x0[2], first[3] - x0[3]]
        n_eq = len(eq)
        g = ca.vertcat(*eq, *ineq_u, *ineq_phi)
        phi_max = np.radians(self.settings.phi_max_deg)
        n_b = len(ineq_u)
        self._lbg = np.concatenate(
            [np.zeros(n_eq), np.full(n_b, model.u_min[0]), np.full(n_b, -phi_max)]
        )
        self._ubg = np.concatenate(
            [np.zeros(n_eq), np.full(n_b, model.u_max[0]), np.full(n_b, phi_max)]
        )
        nlp = {"x": coef, "p": theta, "f": cost, "g": g}
        ipopt: dict[str, Any] = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes"}
        opts = SQP if self.settings.solver == "sqpmethod" else ipopt
        self._solver = ca.nlpsol("flat_rhc", self.settings.solver, nlp, opts)
        states = [at(k, 0.0)[0][:5] for k in range(n_int)] + [last[:5]]
        self._decode = ca.Function("decode", [coef], [ca.horzcat(*states).T])
        self._n_coef = 8 * n_int

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Solve P(t_k) (Problem 2.1) for the measured state; return u and the state plan."""
        spec = self._spec
        if spec is None:
            raise RuntimeError("rhc: call reset(spec) before act()")
        nh = spec.horizon_steps
        x0 = np.asarray(obs["state"], dtype=float)
        if "target_plan" in obs:
            xc = np.asarray(obs["target_plan"], dtype=float)
        else:
            xc = np.repeat(np.asarray(obs["target"], dtype=float)[None], nh + 1, axis=0)
        theta = np.concatenate([x0, xc.reshape(-1)])
        guess = self._warm if self._warm is not None else self._rest_guess(x0)
        self.solves += 1
        sol = self._solver(x0=guess, p=theta, lbg=self._lbg, ubg=self._ubg)
        ok = bool(self._solver.stats().get("success", False))
        coef = np.asarray(sol["x"]).ravel()
        traj = np.asarray(self._decode(coef))
        if not ok or not np.all(np.isfinite(traj)):
            self.solver_failures += 1
            return self._fallback(x0)
        self._warm = self._shift(coef)
        u = np.clip(traj[:, 4], spec.model.u_min[0], spec.model.u_max[0])
        self._prev_u = u
        return {"u": u[:1].copy(), "plan": traj[:, :4].copy()}

    def counters(self) -> dict[str, float]:
        """Per-episode counters reported by the runner."""
        return {"solves": float(self.solves)}

    # -- internals ----------------------------------------------------------------------------
    def _rest_guess(self, x0: np.ndarray) -> np.ndarray:
        """Constant outputs at the initial values (with the initial slopes in interval 0)."""
        nh = self._n_coef // 8
        c = float(self._spec.model.params["c"])  # type: ignore[union-attr]
        guess = np.zeros((nh, 2, 4))
        guess[:, 0, 0], guess[:, 1, 0] = x0[0], x0[2]
        guess[0, 0, 1], guess[0, 1, 1] = c * x0[1], x0[3]
        return guess.reshape(-1)

    def _shift(self, coef: np.ndarray) -> np.ndarray:
        """Warm start: the intervals moved one step earlier, the last one repeated."""
        blocks = coef.reshape(-1, 8)
        return np.concatenate([blocks[1:], blocks[-1:]]).reshape(-1)

    def _fallback(self, x0: np.ndarray) -> dict[str, np.ndarray]:
        """Eq. 6.8a for one vehicle: the previous inputs shifted, the terminal law appended."""
        spec = self._spec
        assert spec is not None
        model, nh = spec.model, spec.horizon_steps
        stepper = model.make_stepper(spec.dt)
        prev = self._prev_u[1:-1] if self._prev_u is not None else np.empty(0)
        x = np.empty((nh + 1, 4))
        x[0] = x0
        u0 = 0.0
        for h in range(nh):
            u = prev[h] if h < len(prev) else float(self.K @ x[h])
            u = float(np.clip(u, model.u_min[0], model.u_max[0]))
            u0 = u if h == 0 else u0
            x[h + 1] = stepper(x[h], np.array([u]))
        self._warm = None
        self._prev_u = None
        return {"u": np.array([u0]), "plan": x}
