"""The centralized oracle: one receding horizon problem over the whole fleet, with true states.

At every step t_k it minimizes the sum of the vehicles' delay-free costs (eq. 2.32) over the
inputs of *all* vehicles at once, starting from the true current states::

    J(t_k) = Σ_i [ Σ_h δ(‖x^i_h − x^{c,i}‖²_Q + ‖u^i_{h−1}‖²_R) + ‖x^i_N − x^{c,i}‖²_P
                   + Σ_{j ∈ leaders(i)} Σ_h δ ‖x^i_h − x^j_h − r^{ij}‖²_S ]

subject to every vehicle's dynamics and input set U (and ‖v‖ ≤ v_max when the model has one).
The coupling uses the *decision* trajectories of both vehicles (no plan, no delay), so this is
what DRHC approximates; the per-vehicle terms are the :func:`~controllers.cost.cost_blocks` of
each vehicle with every leader aligned at age 0 (``LeaderTerm(slot, delay=0, tail=0)``), the
``couple_ref`` block pairing x^i_h with the leader's own decision state x^j_h.

LTI fleets are solved as one dense condensed QP (states eliminated with the exact ZOH
discretization; the unconstrained optimum K θ is used whenever it is feasible, DAQP otherwise —
the structure of :class:`~controllers.qp.CondensedQP`); nonlinear fleets as one multiple-shooting
NLP (:class:`~controllers.shooting.ShootingNLP`, the simulator's RK4 discretization).

This is the only controller that reads ``env.state()``: the runner hands it the env through
``bind_env(env)``. Every vehicle has its own :class:`Centralized` instance; they share one fleet
problem per env, solved once per env step (cached on ``(id(env), env.k)`` and the true state) and
each instance returns its vehicle's input and plan. On a solver failure every vehicle applies the
previous fleet plan shifted by one step with its terminal law appended (eq. 6.8a) and counts it in
``solver_failures``.
"""

from __future__ import annotations

import weakref
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, Literal

import numpy as np

from controllers.condensing import LiftedDynamics, SpeedBound, WeightRoots, condense
from controllers.cost import CostBlock, LeaderTerm, cost_blocks
from controllers.daqp_qp import CondensedSolves
from controllers.fallback import shifted_plan
from controllers.qp import satisfies_bounds
from controllers.shooting import ShootingNLP
from drhc_env.controller import ControllerError, settings_from
from drhc_env.models import LTIModel, VehicleModel
from drhc_env.spec import AgentSpec


@dataclass(frozen=True)
class CentralizedSettings:
    """How the centralized oracle solves the fleet problem (validated like DRHCSettings).

    Attributes:
        terminal: ``"scenario"`` uses the scenario's P (the Lyapunov P of Lemma 6.1 if it gives
            none); ``"lyapunov"`` always uses the P of Lemma 6.1.
        solver: ``"auto"`` (QP for LTI models, NLP otherwise), ``"qp"``, ``"nlp"``.
        nlp_solver: CasADi NLP plug-in for the NLP: ``"sqpmethod"`` or ``"ipopt"``.
        speed_sides: Sides of the polygon inscribed in ‖v‖ ≤ v_max in the QP.
        fail_every: Testing hook — declare every n-th fleet solve failed (0: never).
    """

    terminal: Literal["scenario", "lyapunov"] = "scenario"
    solver: Literal["auto", "qp", "nlp"] = "auto"
    nlp_solver: Literal["sqpmethod", "ipopt"] = "sqpmethod"
    speed_sides: int = 16
    fail_every: int = 0

    def __post_init__(self) -> None:
        if self.speed_sides < 3:
            raise ValueError(f"speed_sides must be >= 3, got {self.speed_sides}")
        if self.fail_every < 0:
            raise ValueError(f"fail_every must be >= 0, got {self.fail_every}")


@dataclass
class FleetSolution:
    """A solved (or failed) fleet problem.

    Attributes:
        u: Inputs (N_v, N, m).
        x: Predicted states (N_v, N + 1, n); x[:, 0] are the current true states.
        success: Whether the solver reported success.
        constrained: Whether a constraint was active (QP: the constrained solver was needed).
    """

    u: np.ndarray
    x: np.ndarray
    success: bool
    constrained: bool


@dataclass(frozen=True)
class FleetLayout:
    """Who couples with whom, and each vehicle's cost blocks.

    Attributes:
        n_vehicles: N_v.
        arcs: (i, j) per coupling term: vehicle i follows j (i's leader slot order).
        offsets: r^{ij} (len(arcs), n) of each arc.
        blocks: Per vehicle, its cost blocks; a ``couple_ref`` block's ``row`` is the leader
            slot of vehicle i, i.e. arc ``arc_start[i] + row``.
        arc_start: Index of vehicle i's first arc.
    """

    n_vehicles: int
    arcs: tuple[tuple[int, int], ...]
    offsets: np.ndarray
    blocks: tuple[tuple[CostBlock, ...], ...]
    arc_start: tuple[int, ...]

    @classmethod
    def from_specs(cls, specs: list[AgentSpec], ps: list[np.ndarray]) -> FleetLayout:
        """Build the layout from every vehicle's spec and terminal penalty."""
        index = {s.agent: s.index for s in specs}
        arcs: list[tuple[int, int]] = []
        offsets: list[np.ndarray] = []
        blocks, starts = [], []
        for spec, p in zip(specs, ps, strict=True):
            starts.append(len(arcs))
            for slot, leader in enumerate(spec.leaders):
                arcs.append((spec.index, index[leader]))
                offsets.append(np.asarray(spec.leader_offsets[slot], dtype=float))
            pattern = tuple(LeaderTerm(slot, 0, 0) for slot in range(len(spec.leaders)))
            blocks.append(tuple(cost_blocks(spec, p, pattern)))
        n = specs[0].model.n
        off = np.array(offsets).reshape(len(arcs), n)
        return cls(len(specs), tuple(arcs), off, tuple(blocks), tuple(starts))

    def theta(self, x0: np.ndarray, xc: np.ndarray) -> np.ndarray:
        """θ = [x0 (N_v·n), x^c (N_v·n), r^{ij} (arcs·n)]."""
        return np.concatenate([np.ravel(x0), np.ravel(xc), self.offsets.ravel()])


class FleetQP:
    """The fleet problem of LTI vehicles as one dense condensed QP over z = [U^1; …; U^{N_v}].

    Args:
        model: The (common) LTI model.
        dt: δ in s.
        horizon: N.
        layout: Arcs, offsets and cost blocks.
        speed_sides: Sides of the polygon inscribed in ‖v‖ ≤ v_max.
    """

    def __init__(
        self, model: LTIModel, dt: float, horizon: int, layout: FleetLayout, speed_sides: int = 16
    ) -> None:
        stepper = model.make_stepper(dt)
        n, m, nh, nv = model.n, model.m, horizon, layout.n_vehicles
        self.model, self.n, self.m, self.nh, self.nv = model, n, m, nh, nv
        self.layout = layout
        nu = nh * m
        self.nz = nz = nv * nu
        self.ntheta = nth = 2 * nv * n + len(layout.arcs) * n
        lifted = LiftedDynamics(stepper.ad, stepper.bd, nh)
        powers = lifted.powers
        self._phi = lifted.phi(nh)  # (nh+1, n, n)
        self._gamma = gam = lifted.gammas(nh)  # (nh+1, n, nh·m)

        def x0_cols(i: int) -> slice:
            return slice(i * n, (i + 1) * n)

        def xc_cols(i: int) -> slice:
            return slice((nv + i) * n, (nv + i + 1) * n)

        def off_cols(a: int) -> slice:
            return slice((2 * nv + a) * n, (2 * nv + a + 1) * n)

        roots = WeightRoots()
        a_rows, b_rows = [], []
        for i, blocks in enumerate(layout.blocks):
            zi = slice(i * nu, (i + 1) * nu)
            for blk in blocks:
                h = blk.index
                if blk.kind == "own_u":
                    a = np.zeros((m, nz))
                    a[:, i * nu + h * m : i * nu + (h + 1) * m] = np.eye(m)
                    b = np.zeros((m, nth))
                else:  # own_x or couple_ref: residual = A z − B θ
                    a = np.zeros((n, nz))
                    b = np.zeros((n, nth))
                    a[:, zi] = gam[h]
                    b[:, x0_cols(i)] = -powers[h]
                    if blk.kind == "own_x":
                        b[:, xc_cols(i)] = np.eye(n)
                    elif blk.kind == "couple_ref":
                        arc = layout.arc_start[i] + blk.row
                        j = layout.arcs[arc][1]
                        a[:, j * nu : (j + 1) * nu] -= gam[h]
                        b[:, x0_cols(j)] += powers[h]
                        b[:, off_cols(arc)] = np.eye(n)
                    else:  # pragma: no cover - only own and couple_ref blocks at delay 0
                        raise ValueError(f"unexpected cost block {blk.kind!r}")
                w = roots(blk.weight)
                a_rows.append(w @ a)
                b_rows.append(w @ b)
        self._k, self._h, self._g = condense(a_rows, b_rows)  # z* = Kθ; ∇ = Hz + Gθ

        self.lbz = np.tile(model.u_min, nz // m)
        self.ubz = np.tile(model.u_max, nz // m)
        cv = np.stack([model.planar_velocity(e) for e in np.eye(n)], axis=1)  # (2, n)
        vel_z, vel_t = [], []
        for i in range(nv):
            for h in range(1, nh + 1):
                vz = np.zeros((2, nz))
                vz[:, i * nu : (i + 1) * nu] = cv @ gam[h]
                vt = np.zeros((2, nth))
                vt[:, x0_cols(i)] = cv @ powers[h]
                vel_z.append(vz)
                vel_t.append(vt)
        self.speed = SpeedBound(np.vstack(vel_z), np.vstack(vel_t), model.speed_max, speed_sides)
        self.constrained = CondensedSolves(self._h, self.speed)

    def feasible(self, z: np.ndarray, theta: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether z satisfies the input boxes and the true speed bound ‖v‖ ≤ v_max."""
        return satisfies_bounds(self, z, theta, tol)

    def solve(self, theta: np.ndarray, x0: np.ndarray) -> FleetSolution:
        """Solve for θ; the unconstrained optimum is used whenever it is feasible.

        Args:
            theta: From :meth:`FleetLayout.theta`.
            x0: True states (N_v, n).
        """
        z = self._k @ theta
        constrained = not self.feasible(z, theta)
        success = True
        if constrained:
            vel_theta = self.speed.offset(theta) if self.speed.bounded else None
            bounds = (self.lbz, self.ubz)
            z, success, *_ = self.constrained.solve(
                self._g @ theta, bounds, theta, vel_theta, False
            )
        u = z.reshape(self.nv, self.nh, self.m)
        x = np.einsum("hij,vj->vhi", self._phi, x0) + np.einsum(
            "hij,vj->vhi", self._gamma, z.reshape(self.nv, -1)
        )
        return FleetSolution(u, x, success, constrained)

    def reset_warm_start(self) -> None:
        """Forget the active-set warm start."""
        self.constrained = self.constrained.clone()


class FleetNLP(ShootingNLP):
    """The fleet problem of nonlinear vehicles as one multiple-shooting NLP.

    Chain i is vehicle i (length N, start x^i_0 from θ); the cost is the sum of every vehicle's
    cost blocks, a ``couple_ref`` block pairing x^i_h with the leader's decision state x^j_h.

    Args:
        model: The (common) model.
        dt: δ in s.
        horizon: N.
        layout: Arcs, offsets and cost blocks.
        solver_name: ``"sqpmethod"`` or ``"ipopt"``.
    """

    def __init__(
        self, model: VehicleModel, dt: float, horizon: int, layout: FleetLayout, solver_name: str
    ) -> None:
        n, nv = model.n, layout.n_vehicles
        super().__init__(
            model,
            dt,
            [horizon] * nv,
            [i * n for i in range(nv)],
            2 * nv * n + len(layout.arcs) * n,
            solver_name,
        )
        self.nh, self.nv, self.layout = horizon, nv, layout
        self._build()

    def _cost(self, us: list[list[Any]], xs: list[list[Any]], th: Any) -> Any:
        """Σ_i J^i (eq. 2.32) with the leaders' decision trajectories."""
        import casadi as ca

        n, nv, lay = self.n, self.nv, self.layout
        cost = 0
        for i, blocks in enumerate(lay.blocks):
            xc = th[(nv + i) * n : (nv + i + 1) * n]
            for blk in blocks:
                h = blk.index
                if blk.kind == "own_x":
                    r = xs[i][h] - xc
                elif blk.kind == "own_u":
                    r = us[i][h]
                elif blk.kind == "couple_ref":
                    arc = lay.arc_start[i] + blk.row
                    j = lay.arcs[arc][1]
                    lo = (2 * nv + arc) * n
                    r = xs[i][h] - xs[j][h] - th[lo : lo + n]
                else:  # pragma: no cover - only own and couple_ref blocks at delay 0
                    raise ValueError(f"unexpected cost block {blk.kind!r}")
                cost += ca.bilin(ca.DM(blk.weight), r, r)
        return cost

    def solve(self, theta: np.ndarray, x0: np.ndarray) -> FleetSolution:
        """Solve for θ (warm-started from the shifted previous solution); never raises.

        Args:
            theta: From :meth:`FleetLayout.theta`.
            x0: True states (N_v, n).
        """
        w = self._solve_w(theta)
        if w is None:
            nan_u = np.full((self.nv, self.nh, self.m), np.nan)
            x = np.full((self.nv, self.nh + 1, self.n), np.nan)
            x[:, 0] = x0
            return FleetSolution(nan_u, x, False, False)
        u = np.array([self._chain_inputs(w, i) for i in range(self.nv)])
        x = np.array([self._simulate(x0[i], u[i]) for i in range(self.nv)])
        return FleetSolution(u, x, True, self._active(u))


def terminal_ingredients(spec: AgentSpec, terminal: str) -> tuple[np.ndarray, np.ndarray]:
    """(P, K) of a vehicle exactly as :class:`~controllers.drhc.DRHCController` computes them."""
    from controllers.drhc import DRHCController

    probe = DRHCController(terminal=terminal, solver="auto")
    probe.reset(spec)
    return np.asarray(probe.P, dtype=float), np.asarray(probe.K, dtype=float)


class _Fleet:
    """The fleet problem of one env, shared by the :class:`Centralized` instances of its vehicles.

    Args:
        env: The env (held weakly).
        settings: Solver settings.
    """

    def __init__(self, env: Any, settings: CentralizedSettings) -> None:
        self._env_ref = weakref.ref(env)
        self.settings = settings
        specs = [env.agent_spec(a) for a in env.possible_agents]
        model = specs[0].model
        st = settings
        want_qp = st.solver == "qp" or (st.solver == "auto" and model.is_lti)
        if want_qp and not isinstance(model, LTIModel):
            raise ControllerError(
                f"centralized: solver='qp' needs an LTI model; {model.name!r} is nonlinear"
                " (use solver='nlp' or 'auto')"
            )
        ingredients = [terminal_ingredients(s, st.terminal) for s in specs]
        self.k_gains = np.array([k for _, k in ingredients])  # (N_v, m, n)
        self.layout = FleetLayout.from_specs(specs, [p for p, _ in ingredients])
        self.model, self.nh = model, specs[0].horizon_steps
        self.stepper = model.make_stepper(specs[0].dt)
        self.problem: FleetQP | FleetNLP
        if want_qp:
            assert isinstance(model, LTIModel)
            self.problem = FleetQP(model, specs[0].dt, self.nh, self.layout, st.speed_sides)
        else:
            self.problem = FleetNLP(model, specs[0].dt, self.nh, self.layout, st.nlp_solver)
        self.solves = 0
        self.invalidate()

    def bound_to(self, env: Any) -> bool:
        """Whether this fleet problem belongs to ``env`` (still alive)."""
        return self._env_ref is not None and self._env_ref() is env

    @property
    def detached(self) -> bool:
        """Whether this fleet problem was unpickled and belongs to no env yet."""
        return self._env_ref is None

    def attach(self, env: Any) -> None:
        """Continue this (unpickled) fleet problem, its warm start and plan included, on ``env``."""
        self._env_ref = weakref.ref(env)
        key = (id(env), self.settings)
        _FLEETS[key] = self
        weakref.finalize(env, _FLEETS.pop, key, None)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_env_ref"] = None  # the env is not part of the problem: attach() re-binds it
        return state

    def invalidate(self) -> None:
        """Forget the cached step, the previous plan and the warm start (a new episode)."""
        self._key: tuple[int, bytes] | None = None
        self._sol: FleetSolution | None = None
        self._prev: FleetSolution | None = None
        self.problem.reset_warm_start()

    def solution(self, env: Any) -> tuple[FleetSolution, bool]:
        """The fleet solution of the env's current step; solved on the first call of the step.

        Returns:
            (solution, whether this call solved it).
        """
        x0 = np.asarray(env.state(), dtype=float).reshape(self.layout.n_vehicles, -1)
        key = (int(env.k), x0.tobytes())
        if key == self._key and self._sol is not None:
            return self._sol, False
        xc = env.target_at(env.k)  # the oracle reads the true targets
        sol = self.problem.solve(self.layout.theta(x0, xc), x0)
        self.solves += 1
        fe = self.settings.fail_every
        forced = fe > 0 and self.solves % fe == 0
        if forced or not sol.success or not np.all(np.isfinite(sol.u)):
            sol = self._fallback(x0, xc)
        self._prev = self._sol = sol
        self._key = key
        return sol, True

    def _fallback(self, x0: np.ndarray, xc: np.ndarray) -> FleetSolution:
        """Eq. 6.8a for every vehicle: previous inputs shifted, the terminal law appended."""
        model = self.model
        targets = np.broadcast_to(xc, (self.nh + 1, *xc.shape))
        prev_u = None if self._prev is None else self._prev.u
        u, x = shifted_plan(
            prev_u, x0, targets, self.k_gains, self.stepper, model.u_min, model.u_max
        )
        return FleetSolution(u, x, False, False)


_FLEETS: dict[tuple[int, CentralizedSettings], _Fleet] = {}
"""Fleet problems by (id(env), settings); an entry is dropped when its env is collected."""


def _fleet_for(env: Any, settings: CentralizedSettings) -> _Fleet:
    key = (id(env), settings)
    fleet = _FLEETS.get(key)
    if fleet is None or not fleet.bound_to(env):
        fleet = _FLEETS[key] = _Fleet(env, settings)
        weakref.finalize(env, _FLEETS.pop, key, None)
    return fleet


class Centralized:
    """The centralized oracle of one vehicle (registry name ``centralized``).

    Args:
        **settings: Fields of :class:`CentralizedSettings` (unknown keys raise).

    Attributes:
        solver_failures: Steps at which this vehicle applied the shifted fallback (eq. 6.8a)
            because the fleet solve failed (a failed fleet solve counts once per vehicle).
        solves: Fleet solves this instance triggered (the fleet is solved once per step, by the
            first vehicle that acts).
        constrained_solves: Of those, the ones with an active constraint.
    """

    name: ClassVar[str] = "centralized"

    def __init__(self, **settings: Any) -> None:
        self.settings = settings_from(CentralizedSettings, settings, self.name)
        self.solver_failures = 0
        self.solves = 0
        self.constrained_solves = 0
        self._spec: AgentSpec | None = None
        self._env: Any = None
        self._fleet: _Fleet | None = None

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Start an episode for the vehicle of ``spec``; :meth:`bind_env` must follow.

        Raises:
            ControllerError: ``solver="qp"`` on a nonlinear model.
        """
        if self.settings.solver == "qp" and not spec.model.is_lti:
            raise ControllerError(
                f"{self.name}: solver='qp' needs an LTI model; {spec.model.name!r} is nonlinear"
                " (use solver='nlp' or 'auto')"
            )
        self._spec = spec
        self._env = None
        self._fleet = None
        self.solver_failures = self.solves = self.constrained_solves = 0

    def bind_env(self, env: Any) -> None:
        """Receive the env (the oracle reads its true states and targets).

        Called by :func:`drhc_env.rollout` after ``env.reset`` and the controllers' reset.
        Binding starts a new episode of the shared fleet problem (cache and warm start cleared),
        except right after unpickling mid-episode: then the pickled fleet problem continues on
        ``env`` (bind the env the controllers were pickled with, or its copy).
        """
        spec = self._spec
        if spec is None:
            raise RuntimeError(f"{self.name}: call reset(spec) before bind_env(env)")
        if spec.agent not in env.possible_agents:
            raise ControllerError(
                f"{self.name}: vehicle {spec.agent!r} is not in this env ({env.possible_agents})"
            )
        self._env = env
        fleet = self._fleet  # reset() clears it: set here only when unpickled mid-episode
        if fleet is not None and (fleet.detached or fleet.bound_to(env)):
            if fleet.detached:  # the first vehicle of the copy re-attaches the shared problem
                fleet.attach(env)
            return
        self._fleet = _fleet_for(env, self.settings)
        self._fleet.invalidate()

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """This vehicle's part of the fleet solution of the current step.

        Returns:
            ``{"u": (m,), "plan": (N + 1, n)}``.
        """
        spec, fleet, env = self._spec, self._fleet, self._env
        if spec is None or fleet is None or env is None:
            raise RuntimeError(
                f"{self.name}: the oracle needs reset(spec) and then bind_env(env) before act()"
                " (drhc_env.rollout does both; re-bind after unpickling)"
            )
        sol, solved = fleet.solution(env)
        if solved:
            self.solves += 1
            self.constrained_solves += int(sol.constrained)
        if not sol.success:
            self.solver_failures += 1
        i = spec.index
        u0 = np.clip(sol.u[i, 0], spec.model.u_min, spec.model.u_max)
        return {"u": u0, "plan": sol.x[i].copy()}

    def counters(self) -> dict[str, float]:
        """Per-episode counters reported by the runner (summed over vehicles: fleet solves)."""
        return {"solves": self.solves, "constrained_solves": self.constrained_solves}

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        # The env is not part of the controller (re-bind it after unpickling); the shared fleet
        # problem is, with its warm start and previous plan, so a copy continues bit for bit.
        state["_env"] = None
        return state
