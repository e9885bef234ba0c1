"""The decentralized receding horizon controllers of the thesis and their classic variants.

All of them solve the same problem (:mod:`controllers.cost`) and differ only in how they treat
their leaders' plans (:class:`~controllers.settings.DRHCSettings`):

=====================  =======================================================================
``drhc``               Alg. 2.2: the newest plan is used as if it were one step old
``delayed_drhc``       Alg. 4.1: plans aligned by their age, tails estimated (eqs. 4.3–4.5)
``zero_input_tail``    plans aligned, tail propagated with u = 0 ("without tail cost", §4.2.1)
``hold_last``          leaders assumed to stay at their last broadcast state (refs [121–123])
``noncooperative``     no coupling (S = 0): the floor of the cooperation objective
=====================  =======================================================================
"""

from __future__ import annotations

import time
from collections.abc import Mapping, Sequence
from typing import Any, ClassVar, NamedTuple

import numpy as np

from controllers.cost import LeaderTerm, ThetaBuilder, coupling_pattern
from controllers.fallback import shifted_plan
from controllers.problem import DRHCProblem, OwnBox, Solution
from controllers.problem_cache import shared_build
from controllers.qp import CondensedQP
from controllers.settings import DRHCSettings
from controllers.terminal import shared_terminal_penalty
from controllers.terminal_set import TerminalSet, terminal_set
from drhc_env.controller import ControllerError, settings_from
from drhc_env.spec import AgentSpec


class StepChanges(NamedTuple):
    """What a DRHC variant changes in one step's problem, passed explicitly to the solve.

    ``None`` keeps the observation's data (or, for ``own_box``, the problem as built).

    Attributes:
        ages: Leader ages (steps, by slot) the plans are aligned with: eq. 4.2 takes leaders
            outside V_F^i as delay-free (d = 1).
        offsets: Desired offsets r^{ij} by slot (tube-enlarged, eqs. 5.28–5.29; Alg. 5.4's 5.35).
        mask: Leader slots that enter the cost (Alg. 5.4: the conflicting neighbours).
        own_box: Bounds on the first own inputs (:data:`~controllers.problem.OwnBox`, eq. 5.31f).
        separation: Alg. 5.4's separating half-planes (5.33) as rows (samples h, state
            normals, right-hand sides), solved by ``collision_avoidance``'s ``_solve``.
    """

    ages: np.ndarray | None = None
    offsets: np.ndarray | None = None
    mask: np.ndarray | None = None
    own_box: OwnBox | None = None
    separation: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


NO_CHANGES = StepChanges()

_clip: Any = (np._core if hasattr(np, "_core") else np.core).umath.clip
"""NumPy's clip ufunc: minimum(maximum(u, lo), hi) in one call (``np.clip`` wraps it in Python)."""

_MAX_STEP_KEYS = 1024
"""Observed (mask, ages) combinations remembered per controller before the memo is cleared."""


class DRHCController:
    """One vehicle's DRHC controller (build once per coupling pattern, solve every step).

    Args:
        **settings: Fields of :class:`~controllers.settings.DRHCSettings` (unknown keys raise).

    One step (:meth:`act`): the variant decides its :class:`StepChanges` (here: eq. 4.2's
    delay-free leaders), then :meth:`plan` finds the coupling pattern of the leaders' ages, its
    problem (:meth:`problem_for`) and θ, solves (:meth:`_solve`), and on a failure applies the
    feasible candidate of Theorem 6.1 (:meth:`candidate`, eq. 6.8a): the previous plan shifted
    by one step with the terminal controller appended. It never crashes on a solver failure and
    counts each fallback in :attr:`solver_failures`.

    Attributes:
        solver_failures: Failed solves since the last reset (each replaced by the fallback).
        solves: Problems solved since the last reset.
        constrained_solves: Solves whose unconstrained optimum was infeasible.
        build_seconds: Wall time spent getting problems since the last reset, inside
            :meth:`act` the first time a coupling pattern is seen (a clone of the process's
            shared problem, or its first build: :mod:`controllers.problem_cache`).
        last_changes: The :class:`StepChanges` of the last step (a record; nothing reads it).
    """

    name: ClassVar[str] = "delayed_drhc"
    default_tail: ClassVar[str] = "estimate"

    def __init__(self, **settings: Any) -> None:
        self.settings = settings_from(
            DRHCSettings, {"tail": self.default_tail, **settings}, self.name
        )
        self.solver_failures = 0
        self.solves = 0
        self.constrained_solves = 0
        self.build_seconds = 0.0
        self.last_changes = NO_CHANGES
        self._spec: AgentSpec | None = None

    # -- protocol -------------------------------------------------------------------------
    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Prepare the problems of the vehicle ``spec`` describes (P, K, back-end)."""
        model = spec.model
        st = self.settings
        want_qp = st.solver == "qp" or (st.solver == "auto" and model.is_lti)
        if want_qp and not model.is_lti:
            raise ControllerError(
                f"{self.name}: solver='qp' needs an LTI model; {model.name!r} is nonlinear"
                " (use solver='nlp' or 'auto')"
            )
        self._backend = "qp" if want_qp else "nlp"
        self._spec = spec
        zero_x, zero_u = np.zeros(model.n), np.zeros(model.m)
        a, b = model.linearize(zero_x, zero_u)
        neighbours = len(spec.leaders) + len(spec.followers)
        try:
            p_lyap, k_gain, _ = shared_terminal_penalty(a, b, spec.Q, spec.R, spec.S, neighbours)
        except (ValueError, np.linalg.LinAlgError):
            # Not stabilizable at the origin (e.g. the hovercraft cannot push sideways at rest):
            # no Lyapunov P; the scenario must give one, and the terminal law is u = 0.
            p_lyap, k_gain = None, np.zeros((model.m, model.n))
        if st.terminal == "scenario" and spec.P is not None:
            self.P = spec.P
        elif p_lyap is not None:
            self.P = p_lyap
        else:
            raise ControllerError(
                f"{self.name}: model {model.name!r} is not stabilizable at the origin, so the"
                " Lyapunov terminal penalty does not exist; give costs.P in the scenario"
            )
        self.K = k_gain
        self.terminal_set = self._terminal_set(p_lyap) if st.terminal_set else None
        self._stepper = model.make_stepper(spec.dt)
        self._zero_u = zero_u
        # by (coupling pattern, rows of x^c): the problem and its θ
        self._problems: dict[tuple[tuple[LeaderTerm, ...], int], DRHCProblem] = {}
        self._thetas: dict[tuple[tuple[LeaderTerm, ...], int], ThetaBuilder] = {}
        # by the observed (x^c rows, mask, ages): the pattern, its problem and θ (a memo)
        self._steps: dict[tuple[int, bytes, bytes], _Step] = {}
        self._prev: Solution | None = None
        self._use_target_plan = st.use_target_plan
        self.solver_failures = self.solves = self.constrained_solves = 0
        self.build_seconds = 0.0
        self.last_changes = NO_CHANGES

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Solve P_D^i(t_k) for this observation; return u and the plan to broadcast."""
        ages = self.delay_free_ages(obs)
        changes = NO_CHANGES if ages is None else StepChanges(ages=ages)
        prep = self._prepare(obs, changes)  # what plan() does, one call less
        return self._finish(prep, self._solve(prep.problem, prep.theta, prep.x0, changes))

    def act_batch(
        self,
        controllers: Sequence[DRHCController],
        observations: Sequence[Mapping[str, np.ndarray]],
    ) -> list[dict[str, np.ndarray]]:
        """``[c.act(o) for c, o in zip(controllers, observations)]``, the easy solves batched.

        The controllers (one per vehicle, e.g. a fleet's) keep their own state, warm starts and
        counters; vehicles whose problems share a coupling pattern get their unconstrained
        optima from two matrix products for all of them (:meth:`CondensedQP.unconstrained_batch`),
        and only the rest — constrained, near a bound, or of another kind (NLP, tube and
        collision-avoidance variants) — are solved one by one, exactly as :meth:`act` does.
        Results equal :meth:`act`'s to rounding (≤ 1e-12).
        """
        out: list[dict[str, np.ndarray] | None] = [None] * len(controllers)
        groups: dict[int, list[tuple[int, _Prepared]]] = {}
        for i, (c, obs) in enumerate(zip(controllers, observations, strict=True)):
            if not c._batchable():
                out[i] = c.act(obs)
                continue
            ages = c.delay_free_ages(obs)
            prep = c._prepare(obs, NO_CHANGES if ages is None else StepChanges(ages=ages))
            if isinstance(prep.problem, CondensedQP):
                groups.setdefault(id(prep.problem._fast), []).append((i, prep))
            else:
                out[i] = c._finish(prep, c._solve(prep.problem, prep.theta, prep.x0, prep.changes))
        for members in groups.values():
            first = members[0][1].problem
            assert isinstance(first, CondensedQP)
            thetas = np.stack([prep.theta for _, prep in members])
            ok, w, y = first.unconstrained_batch(thetas)
            for j, (i, prep) in enumerate(members):
                problem = prep.problem
                assert isinstance(problem, CondensedQP)
                if ok[j]:
                    sol = problem.unconstrained_solution(w[j], y[j])
                else:  # the vehicle's own problem (its warm start), as act() solves it
                    box = prep.changes.own_box
                    sol = problem.solve(prep.theta, prep.x0, box, None if box else (w[j], y[j]))
                out[i] = controllers[i]._finish(prep, sol)
        return [o for o in out if o is not None]

    def plan(self, obs: Mapping[str, np.ndarray], changes: StepChanges) -> dict[str, np.ndarray]:
        """Solve this step's problem with the variant's ``changes``; u and the plan to send."""
        prep = self._prepare(obs, changes)
        return self._finish(prep, self._solve(prep.problem, prep.theta, prep.x0, changes))

    def _prepare(self, obs: Mapping[str, np.ndarray], changes: StepChanges) -> _Prepared:
        """This step's problem, its θ (a copy) and the data the fallback needs."""
        spec = self._spec
        if spec is None:
            raise RuntimeError(f"{self.name}: call reset(spec) before act()")
        self.last_changes = changes
        x0 = np.asarray(obs["state"], dtype=float)
        # x^c over the horizon: (N + 1, n) when the trajectory is known, else (n,) held.
        plan_known = self._use_target_plan and "target_plan" in obs
        xc = np.asarray(obs["target_plan"] if plan_known else obs["target"], dtype=float)
        mask = obs["leader_mask"] if changes.mask is None else changes.mask
        ages = obs["leader_ages"] if changes.ages is None else changes.ages
        samples = spec.horizon_steps + 1 if xc.ndim == 2 else 1
        step = self._steps.get((samples, mask.tobytes(), ages.tobytes()))
        if step is None:
            step = self._step_for(mask, ages, samples)
        offsets = obs["leader_offsets"] if changes.offsets is None else changes.offsets
        theta = step.theta.fill(
            x0, xc, obs["leader_plans"], offsets, obs["leader_targets"], self._free_step
        )
        return _Prepared(step.problem, theta, x0, xc, changes)

    def _finish(self, prep: _Prepared, sol: Solution) -> dict[str, np.ndarray]:
        """Count the solve, fall back on a failure (eq. 6.8a); u and the plan to send."""
        spec = self._spec
        assert spec is not None
        self.solves += 1
        self.constrained_solves += sol.constrained
        fail_every = self.settings.fail_every
        forced = fail_every > 0 and self.solves % fail_every == 0
        if forced or not sol.success:  # a success is finite (DRHCProblem.solve)
            self.solver_failures += 1
            sol = self.candidate(prep.x0, prep.xc)
        self._prev = sol
        model = spec.model
        return {"u": _clip(sol.u[0], model.u_min, model.u_max), "plan": sol.x}

    def _batchable(self) -> bool:
        """Whether this controller's steps are :meth:`act`'s (no variant of act/plan/_solve)."""
        cls = type(self)
        if any(name in vars(self) for name in ("act", "plan", "_solve")):
            return False  # replaced on the instance (e.g. controllers.qp_replay records solves)
        return self._backend == "qp" and (
            cls.act is DRHCController.act
            and cls.plan is DRHCController.plan
            and cls._solve is DRHCController._solve
        )

    def delay_free_ages(self, obs: Mapping[str, np.ndarray]) -> np.ndarray | None:
        """Eq. 4.2: the leader ages with d = 1 outside V_F^i; ``None`` without a fault source."""
        faulty = self.faulty_leaders(obs)
        return None if faulty is None else np.where(faulty, obs["leader_ages"], 1.0)

    def fault_source(self, obs: Mapping[str, np.ndarray]) -> np.ndarray | None:
        """Faulty-or-not of [own device, leader slots] the controller switches on, or ``None``.

        The vehicle's own diagnosis (``diagnosed_faults``, Ch. 3); the ground truth
        (``fault_flags``) with ``oracle_diagnosis``; ``None`` without a diagnoser.
        """
        if self.settings.oracle_diagnosis:
            return np.asarray(obs["fault_flags"])
        flags = obs.get("diagnosed_faults")
        return None if flags is None else np.asarray(flags)

    def faulty_leaders(self, obs: Mapping[str, np.ndarray]) -> np.ndarray | None:
        """V_F^i over the leader slots (§4.1), or ``None`` when nothing tells which are faulty."""
        flags = self.fault_source(obs)
        return None if flags is None else flags[1:] > 0.5

    def counters(self) -> dict[str, float]:
        """Per-episode counters reported by the runner."""
        return {"solves": self.solves, "constrained_solves": self.constrained_solves}

    def candidate(self, x0: np.ndarray, xc: np.ndarray) -> Solution:
        """The feasible candidate of Theorem 6.1 (eq. 6.8a) from the previous plan.

        Args:
            x0: Current state (n,).
            xc: Own target (n,) held, or its trajectory (N + 1, n).

        Returns:
            The previous inputs shifted by one step, the terminal law u = K(x − x^c) appended,
            and the plan they give (``success=False``: it is not a solver's answer).
        """
        spec = self._spec
        assert spec is not None
        model, nh = spec.model, spec.horizon_steps
        targets = xc if xc.ndim == 2 else np.broadcast_to(xc, (nh + 1, model.n))
        prev_u = None if self._prev is None else self._prev.u
        u, x = shifted_plan(prev_u, x0, targets, self.K, self._stepper, model.u_min, model.u_max)
        return Solution(u, x, False, False)

    def problem_for(self, pattern: tuple[LeaderTerm, ...], target_samples: int) -> DRHCProblem:
        """This vehicle's problem for ``pattern`` (got the first time it is needed)."""
        problem = self._problems.get((pattern, target_samples))
        if problem is None:
            t0 = time.perf_counter()
            problem = self._problems[pattern, target_samples] = self._build(pattern, target_samples)
            self.build_seconds += time.perf_counter() - t0
        return problem

    # -- internals ----------------------------------------------------------------------------
    def _terminal_set(self, p_lyap: np.ndarray | None) -> TerminalSet:
        """Ω of Lemma 2.1 / 6.1 for ``terminal_set=true`` (eq. 2.34c / 4.5e), or a clear error.

        P is Lemma 6.1's (eq. 6.10) even when the cost uses the scenario's P: the invariance of
        eq. 6.11 is proved for that P and the gain K.
        """
        spec = self._spec
        assert spec is not None
        if p_lyap is None:
            raise ControllerError(
                f"{self.name}: terminal_set=true needs the terminal controller of Lemma 6.1, but"
                f" the linearization of {spec.model.name!r} at the origin is not stabilizable"
                " (Assumption 6.1 fails), so no terminal set exists"
            )
        try:
            return terminal_set(spec.model, self.K, p_lyap, self.settings.terminal_polytope)
        except ValueError as e:
            raise ControllerError(f"{self.name}: {e}") from e

    def _step_for(self, mask: np.ndarray, ages: np.ndarray, samples: int) -> _Step:
        """The pattern, problem and θ of these leader slots and ages (remembered by value)."""
        key = (samples, mask.tobytes(), ages.tobytes())
        step = self._steps.get(key)
        if step is None:
            st, spec = self.settings, self._spec
            assert spec is not None
            pattern = coupling_pattern(mask, ages, st.tail, spec.horizon_steps, st.max_tail)
            builder = self._thetas.get((pattern, samples))
            if builder is None:
                builder = self._thetas[pattern, samples] = ThetaBuilder(
                    pattern, st.tail, spec.horizon_steps, spec.model.n, samples
                )
            if len(self._steps) >= _MAX_STEP_KEYS:
                self._steps.clear()
            step = self._steps[key] = _Step(pattern, self.problem_for(pattern, samples), builder)
        return step

    def _solve(
        self, problem: DRHCProblem, theta: np.ndarray, x0: np.ndarray, changes: StepChanges
    ) -> Solution:
        """One solve of ``problem`` with this step's own box (``tube_drhc``: eq. 5.31f)."""
        return problem.solve(theta, x0, own_box=changes.own_box)

    def _free_step(self, y: np.ndarray) -> np.ndarray:
        out: np.ndarray = self._stepper(y, self._zero_u)
        return out

    def _build(self, pattern: tuple[LeaderTerm, ...], target_samples: int = 1) -> DRHCProblem:
        """This vehicle's problem for ``pattern``: a clone of the process's shared one.

        :mod:`controllers.problem_cache` builds each distinct problem once per process (the
        key is everything the build reads); the clone has its own warm starts.
        """
        spec = self._spec
        assert spec is not None
        ts = self.terminal_set  # eq. 2.34c / 4.5e (with the tails' ends: its second line)
        ends = () if ts is None else (ts, self.settings.terminal_tails)
        if self._backend == "qp":
            from drhc_env.models import LTIModel

            model = spec.model
            assert isinstance(model, LTIModel)
            sides = self.settings.speed_sides
            return shared_build(
                CondensedQP, spec, model, self.P, pattern, sides, target_samples, *ends
            )
        from controllers.nlp import NonlinearProblem

        st, model = self.settings, spec.model
        return shared_build(
            NonlinearProblem, spec, model, self.P, pattern, st, target_samples, *ends
        )


class _Prepared(NamedTuple):
    """One step's problem, its θ, the own state and target, and the variant's changes."""

    problem: DRHCProblem
    theta: np.ndarray
    x0: np.ndarray
    xc: np.ndarray
    changes: StepChanges


class _Step(NamedTuple):
    """What one observed (mask, ages) maps to: its pattern, problem and θ builder."""

    pattern: tuple[LeaderTerm, ...]
    problem: DRHCProblem
    theta: ThetaBuilder


class DelayedDRHC(DRHCController):
    """Alg. 4.1: delayed plans aligned by age, the missing tail estimated (eqs. 4.3–4.5)."""

    name = "delayed_drhc"
    default_tail = "estimate"


class DRHC(DRHCController):
    """Alg. 2.2: delay-free DRHC, using the newest plan as if it were current (one step old)."""

    name = "drhc"
    default_tail = "as_current"


class ZeroInputTail(DRHCController):
    """Delayed plans aligned by age; their tail propagated with zero input (no tail cost)."""

    name = "zero_input_tail"
    default_tail = "zero_input"


class HoldLast(DRHCController):
    """Leaders assumed to stay at the last state they broadcast (refs [121–123])."""

    name = "hold_last"
    default_tail = "hold_last"


class NonCooperative(DRHCController):
    """No coupling with the leaders (S = 0): each vehicle only tracks its target."""

    name = "noncooperative"
    default_tail = "none"
