"""Held-out evaluation of learned and model-based policies on identical seeded episodes.

Controllers run through :func:`drhc_env.rollout`. Allocators run through
:func:`allocation_rollout`: the DRHC controllers fly the fleet and each vehicle's allocator puts
``allocate(obs, plan)`` into ``actions[a]["alloc"]`` — the loop of the allocator protocol, kept
here until ``drhc_env.rollout(..., allocators=...)`` is available on every branch.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np
from scipy import stats

from drhc_env.controller import ALLOCATOR_GROUP, ControllerError, registered
from drhc_env.env import FleetParallelEnv
from drhc_env.metrics import episode_metrics
from drhc_env.runner import make_policies
from drhc_env.spec import AgentSpec


class RandomController:
    """Uniform random inputs in U, broadcasting the hold-u plan (the "random policy" floor)."""

    name = "random"

    def __init__(self) -> None:
        self.solver_failures = 0

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Seed the generator (one per vehicle)."""
        self._spec = spec
        self._rng = np.random.default_rng(seed)
        self._stepper = spec.model.make_stepper(spec.dt)

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A uniform input and the plan that holds it."""
        spec = self._spec
        u = self._rng.uniform(spec.model.u_min, spec.model.u_max)
        plan = np.empty((spec.horizon_steps + 1, spec.model.n))
        plan[0] = obs["state"]
        for h in range(spec.horizon_steps):
            plan[h + 1] = self._stepper(plan[h], u)
        return {"u": u, "plan": plan}


class RandomAllocator:
    """Shares drawn uniformly on the simplex of the existing followers (Dirichlet(1))."""

    name = "random"

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Seed the generator (one per vehicle)."""
        self._n = len(spec.followers)
        self._f = max(spec.max_followers, 1)
        self._rng = np.random.default_rng(seed)

    def allocate(self, obs: Mapping[str, np.ndarray], plan: np.ndarray) -> np.ndarray:
        """Random shares summing to 1 over the existing followers."""
        out = np.zeros(self._f)
        if self._n:
            out[: self._n] = self._rng.dirichlet(np.ones(self._n))
        return out


def make_allocator_for(name: str, spec: AgentSpec, seed: int) -> Any | None:
    """``random``, ``equal`` or a name registered under ``drhc_env.allocators``.

    ``equal`` is the registered plug-in when there is one, else ``None``: no ``alloc`` in the
    action, so the network keeps its equal split (eq. 7.40).
    """
    eps = registered(ALLOCATOR_GROUP)
    if name == "random":
        alloc: Any = RandomAllocator()
    elif name in eps:
        alloc = eps[name].load()()
    elif name == "equal":
        return None
    else:
        raise ControllerError(
            f"unknown allocator {name!r}; registered allocators: {sorted(eps)}, or 'random'"
        )
    alloc.reset(spec, seed)
    return alloc


def allocation_rollout(
    scenario: str,
    controller: Any,
    allocator: str | Callable[[AgentSpec, int], Any] | None,
    seed: int,
    controller_settings: Mapping[str, Any] | None = None,
    **overrides: Any,
) -> dict[str, Any]:
    """One episode with an allocator on every vehicle; the DESIGN §4 metrics plus ``return``.

    Args:
        scenario: Scenario name or path.
        controller: Registered controller name, or a factory ``agent -> controller``.
        allocator: A name (see :func:`make_allocator_for`), a factory ``(spec, seed) -> alloc``
            or ``None`` (no ``alloc`` in the actions: the network's equal split).
        seed: Episode seed (controllers and allocators of vehicle i get ``seed + i``).
        controller_settings: Settings of a named controller.
        **overrides: Scenario overrides.

    ``return`` is the fleet's summed reward (minus the summed stage costs, eq. 2.32).
    """
    env = FleetParallelEnv(scenario, **overrides)
    obs, _ = env.reset(seed=seed)
    ctrls = make_policies(env, controller, seed, **(controller_settings or {}))
    allocs: dict[str, Any] = {}
    for i, a in enumerate(env.possible_agents):
        spec = env.agent_spec(a)
        if allocator is None:
            allocs[a] = None
        elif isinstance(allocator, str):
            allocs[a] = make_allocator_for(allocator, spec, seed + i)
        else:
            allocs[a] = allocator(spec, seed + i)
    total = 0.0
    while env.agents:
        actions = {}
        for a in env.agents:
            act = dict(ctrls[a].act(obs[a]))
            alloc = allocs[a]
            if alloc is not None:
                act["alloc"] = alloc.allocate(obs[a], act["plan"])
            actions[a] = act
        obs, rewards, *_ = env.step(actions)
        total += float(sum(rewards.values()))
    assert env.log is not None
    out = episode_metrics(env.log)
    out["return"] = total
    out["alloc_projected"] = env.network_stats()["alloc_projected"]
    return out


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float]:
    """Mean and the half-width of its Student-t confidence interval (NaN for one value)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return float("nan"), float("nan")
    mean = float(v.mean())
    if v.size < 2:
        return mean, float("nan")
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / math.sqrt(v.size))
    return mean, half
