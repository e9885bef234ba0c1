"""Reading the fleet's actions: shapes, finiteness and errors that name the agent."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

_total = np.add.reduce  # called with axis=None: the sum of all elements, without .sum()'s wrapper

Parsed = tuple[np.ndarray, np.ndarray | None, np.ndarray, list[int]]
"""(u (N_v, m), plans (N_v, N+1, n) or None, requested shares (rows, F), their vehicle rows)."""


class ActionReader:
    """Validates ``{agent: action}`` for :class:`~drhc_env.env.FleetParallelEnv`.

    A plan action is ``{"u": (m,), "plan": (N+1, n), "alloc": (F,) optional}``; a ``"u"``-mode
    action is the input alone. NaN/inf in u or plan, or wrong shapes, raise ``ValueError`` naming
    the agent, the field and the expected shape (NaN/inf shares are projected by the env).
    Nothing is returned until the whole fleet's actions are valid.

    Args:
        agents: All agent names, in vehicle order.
        m: Inputs per vehicle.
        plan_shape: (N + 1, n).
        max_followers: F, the length of ``alloc``.
        plan_actions: Whether actions carry a plan (``action_mode="plan"``).
    """

    def __init__(
        self,
        agents: Sequence[str],
        m: int,
        plan_shape: tuple[int, int],
        max_followers: int,
        plan_actions: bool,
    ) -> None:
        self.agents = list(agents)
        self.index = {a: i for i, a in enumerate(self.agents)}
        self.m, self.plan_shape, self.fmax = m, plan_shape, max_followers
        self.plan_actions = plan_actions
        self.u_shape = (len(self.agents), m)
        self.plans_shape = (len(self.agents), *plan_shape)
        self.no_alloc = np.zeros((0, max_followers))

    def read(
        self,
        live: list[str],
        actions: Mapping[str, Any],
        u_prev: np.ndarray,
        plans_prev: np.ndarray,
    ) -> Parsed:
        """Parse the actions of the ``live`` agents.

        The previous inputs and plans fill in for agents that are not live.
        """
        try:
            acts = [actions[a] for a in live]
        except KeyError:
            missing = [a for a in live if a not in actions]
            raise ValueError(
                f"actions missing for agent(s) {missing}; every live agent must act"
            ) from None
        parsed = self._stacked(acts) if len(live) == len(self.agents) else None
        if parsed is None:
            parsed = self._one_by_one(live, acts, u_prev, plans_prev)
        self._check_finite(parsed[0], parsed[1])
        return parsed

    def _stacked(self, acts: list[Any]) -> Parsed | None:
        """Fast path: the whole fleet's actions stack into arrays of the right shapes (or None)."""
        try:
            if not self.plan_actions:
                u = np.array(acts, dtype=float)
                return (u, None, self.no_alloc, []) if u.shape == self.u_shape else None
            u = np.array([act["u"] for act in acts], dtype=float)
            plans = np.array([act["plan"] for act in acts], dtype=float)
            allocs = [act.get("alloc") for act in acts]
            if u.shape != self.u_shape or plans.shape != self.plans_shape:
                return None
            rows = [i for i, al in enumerate(allocs) if al is not None]
            if not rows:
                return u, plans, self.no_alloc, rows
            alloc = np.array([allocs[i] for i in rows], dtype=float)
            if alloc.shape != (len(rows), self.fmax):
                return None
            return u, plans, alloc, rows
        except (KeyError, TypeError, ValueError, AttributeError, IndexError):
            return None

    def _one_by_one(
        self, live: list[str], acts: list[Any], u_prev: np.ndarray, plans_prev: np.ndarray
    ) -> Parsed:
        """Slow path: validate each agent's action separately, for a precise error."""
        m = self.m
        u = u_prev.copy()
        plans = plans_prev.copy() if self.plan_actions else None
        alloc_list: list[np.ndarray] = []
        rows: list[int] = []
        for a, act in zip(live, acts, strict=True):
            i = self.index[a]
            if plans is None:
                u[i] = shaped(a, "u", act, (m,))
                continue
            if not isinstance(act, Mapping) or "u" not in act or "plan" not in act:
                keys = f" with keys {sorted(act)}" if isinstance(act, Mapping) else ""
                raise ValueError(
                    f"action of {a} must be a dict with keys 'u' ({m},) and 'plan'"
                    f" {self.plan_shape} (and optionally 'alloc' ({self.fmax},));"
                    f" got {type(act).__name__}{keys}"
                )
            u[i] = shaped(a, "u", act["u"], (m,))
            plans[i] = shaped(a, "plan", act["plan"], self.plan_shape)
            if act.get("alloc") is not None:
                alloc_list.append(shaped(a, "alloc", act["alloc"], (self.fmax,)))
                rows.append(i)
        alloc = np.array(alloc_list) if alloc_list else self.no_alloc
        return u, plans, alloc, rows

    def _check_finite(self, u: np.ndarray, plans: np.ndarray | None) -> None:
        """One finiteness check of u and plans; name the culprit only when it fails.

        Non-finite shares are not an error: the env projects them (eq. 7.40 split) and counts it.
        """
        total = _total(u, None)
        if plans is not None:
            total += _total(plans, None)
        if math.isfinite(total):  # non-finite if any term is (or if the sum overflows)
            return
        for field, arr in (("u", u), ("plan", plans)):
            if arr is None or arr.size == 0:
                continue
            bad = np.flatnonzero(~np.isfinite(arr.reshape(len(arr), -1)).all(axis=1))
            if bad.size:
                agent = self.agents[int(bad[0])]
                raise ValueError(
                    f"action '{field}' of {agent}: contains NaN or inf: {arr[bad[0]].tolist()}"
                )


def shaped(agent: str, field: str, value: Any, shape: tuple[int, ...]) -> np.ndarray:
    """``value`` as a float array of ``shape``, or a ValueError naming agent and field."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            f"action '{field}' of {agent}: expected numbers of shape {shape}, got {value!r}"
        ) from None
    if arr.shape != shape:
        raise ValueError(f"action '{field}' of {agent}: expected shape {shape}, got {arr.shape}")
    return arr
