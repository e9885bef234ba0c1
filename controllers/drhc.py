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
from collections.abc import Mapping
from typing import Any, ClassVar

import numpy as np

from controllers.cost import LeaderTerm, aligned_references, coupling_pattern, stack_theta
from controllers.problem import DRHCProblem, Solution
from controllers.problem_cache import shared_build
from controllers.qp import CondensedQP
from controllers.settings import DRHCSettings
from controllers.terminal import shared_terminal_penalty
from drhc_env.controller import ControllerError, settings_from
from drhc_env.spec import AgentSpec


class DRHCController:
    """One vehicle's DRHC controller (build once per coupling pattern, solve every step).

    Args:
        **settings: Fields of :class:`~controllers.settings.DRHCSettings` (unknown keys raise).

    On a solver failure it never crashes: it applies the previous plan shifted by one step with
    the terminal controller appended (the feasible candidate of Theorem 6.1, eq. 6.8a) and counts
    the failure in :attr:`solver_failures`.

    Attributes:
        solver_failures: Failed solves since the last reset (each replaced by the fallback).
        solves: Problems solved since the last reset.
        constrained_solves: Solves whose unconstrained optimum was infeasible.
        build_seconds: Wall time spent getting problems since the last reset, inside
            :meth:`act` the first time a coupling pattern is seen (a clone of the process's
            shared problem, or its first build: :mod:`controllers.problem_cache`).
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
        self._stepper = model.make_stepper(spec.dt)
        self._zero_u = zero_u
        # by (coupling pattern, rows of x^c)
        self._problems: dict[tuple[tuple[LeaderTerm, ...], int], DRHCProblem] = {}
        self._prev: Solution | None = None
        self.solver_failures = self.solves = self.constrained_solves = 0
        self.build_seconds = 0.0

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Solve P_D^i(t_k) for this observation; return u and the plan to broadcast."""
        spec = self._spec
        if spec is None:
            raise RuntimeError(f"{self.name}: call reset(spec) before act()")
        st = self.settings
        x0 = np.asarray(obs["state"], dtype=float)
        # x^c over the horizon: (N + 1, n) when the trajectory is known, else (n,) held.
        plan_known = st.use_target_plan and "target_plan" in obs
        xc = np.asarray(obs["target_plan"] if plan_known else obs["target"], dtype=float)
        faulty = self.faulty_leaders(obs)
        if faulty is not None:  # eq. 4.2: d = 1 for leaders outside V_F^i (delay-free mode)
            obs = {**obs, "leader_ages": np.where(faulty, obs["leader_ages"], 1.0)}
        pattern = coupling_pattern(obs, st.tail, spec.horizon_steps, st.max_tail)
        samples = spec.horizon_steps + 1 if xc.ndim == 2 else 1
        problem = self._problems.get((pattern, samples))
        if problem is None:
            t0 = time.perf_counter()
            problem = self._problems[pattern, samples] = self._build(pattern, samples)
            self.build_seconds += time.perf_counter() - t0
        refs = aligned_references(obs, pattern, st.tail, spec.horizon_steps, self._free_step)
        slots = [t.slot for t in pattern]
        theta = stack_theta(
            x0,
            xc,
            refs,
            obs["leader_offsets"][slots],
            obs["leader_targets"][slots],
            obs["leader_plans"][slots, -1],
        )
        self.solves += 1
        sol = self._solve(problem, theta, x0)
        self.constrained_solves += int(sol.constrained)
        forced = st.fail_every > 0 and self.solves % st.fail_every == 0
        if forced or not sol.success or not np.all(np.isfinite(sol.u)):
            self.solver_failures += 1
            sol = self._fallback(x0, xc)
        self._prev = sol
        u0 = np.clip(sol.u[0], spec.model.u_min, spec.model.u_max)
        return {"u": u0, "plan": sol.x}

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

    # -- internals ----------------------------------------------------------------------------
    def _solve(self, problem: DRHCProblem, theta: np.ndarray, x0: np.ndarray) -> Solution:
        """One solve of ``problem`` (a hook: ``tube_drhc`` narrows the input box, eq. 5.31f)."""
        return problem.solve(theta, x0)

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
        if self._backend == "qp":
            from drhc_env.models import LTIModel

            model = spec.model
            assert isinstance(model, LTIModel)
            return shared_build(
                CondensedQP, spec, model, self.P, pattern, self.settings.speed_sides, target_samples
            )
        from controllers.nlp import NonlinearProblem

        return shared_build(
            NonlinearProblem, spec, spec.model, self.P, pattern, self.settings, target_samples
        )

    def _fallback(self, x0: np.ndarray, xc: np.ndarray) -> Solution:
        """Eq. 6.8a: the previous inputs shifted by one step, the terminal law appended."""
        spec = self._spec
        assert spec is not None
        model, nh = spec.model, spec.horizon_steps
        shifted = self._prev.u[1:] if self._prev is not None else np.empty((0, model.m))
        u = np.empty((nh, model.m))
        x = np.empty((nh + 1, model.n))
        x[0] = x0
        for h in range(nh):
            # The shifted inputs, then the terminal law on the state they lead to.
            target = xc[h] if xc.ndim == 2 else xc
            u[h] = shifted[h] if h < len(shifted) else self.K @ (x[h] - target)
            u[h] = np.clip(u[h], model.u_min, model.u_max)
            x[h + 1] = self._stepper(x[h], u[h])
        return Solution(u, x, False, False)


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
