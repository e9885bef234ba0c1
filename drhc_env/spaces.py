"""Observation and action spaces of :class:`~drhc_env.env.FleetParallelEnv`."""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from drhc_env.spec import AgentSpec


def observation_space(
    spec: AgentSpec,
    max_age: float,
    max_delay: float,
    knows_trajectory: bool,
    diagnosis: bool = False,
) -> spaces.Dict:
    """Per-agent observation (all float64; ages and delays in steps, time in s).

    Keys:
        ``state`` (n,); ``target`` x^{c,i} now (n,); ``target_plan`` the target over the
        horizon (N+1, n), only when its future is known (``targets.knowledge = "trajectory"``);
        ``leader_plans`` newest plan held from each leader (L, N+1, n); ``leader_ages`` their
        age d (L,); ``leader_offsets`` r^{ij} (L, n); ``leader_targets`` each leader's target
        x^{c,j} now (L, n), known a priori and needed for its own cost on the tail (eq. 4.3c);
        ``leader_mask`` 1 where a plan is held (L,); ``follower_delays`` current delay of each
        outgoing link (F,); ``ack_ages`` age of the newest acknowledged packet per follower, −1
        before the first (F,); ``fault_flags`` ground-truth device faults touching [own device,
        leader links…] (1 + L,); ``time`` t_k (1,).

    With a diagnoser (scenario ``[diagnosis] mode``, Ch. 3) three more keys hold the vehicle's
    *own* belief, from the signals it received itself: ``diagnosed_faults`` (1 + L,) [my device
    is faulty, leader j ∈ V_F^i …] (V_F^i of §4.1: the leaders whose Healthy signal is late —
    all of them when the own device is faulty); ``diagnosed_since`` (1 + L,) the time t in s
    since which each flag has been set, −1 where it is not; ``diagnosed_device`` (2,) [my TX is
    faulty, my RX is faulty] (equal for the single-device diagnosers). ``fault_flags`` stays
    the ground truth, for oracle controllers.
    """
    n, h = spec.model.n, spec.horizon_steps + 1
    lmax, fmax = max(spec.max_leaders, 1), max(spec.max_followers, 1)
    inf = np.inf

    def box(low: float, high: float, shape: tuple[int, ...]) -> spaces.Box:
        return spaces.Box(low, high, shape, dtype=np.float64)

    items: dict[str, spaces.Space[Any]] = {
        "state": box(-inf, inf, (n,)),
        "target": box(-inf, inf, (n,)),
        "leader_plans": box(-inf, inf, (lmax, h, n)),
        "leader_ages": box(0, max_age, (lmax,)),
        "leader_offsets": box(-inf, inf, (lmax, n)),
        "leader_targets": box(-inf, inf, (lmax, n)),
        "leader_mask": box(0, 1, (lmax,)),
        "follower_delays": box(0, max_delay, (fmax,)),
        "ack_ages": box(-1, max_age, (fmax,)),
        "fault_flags": box(0, 1, (1 + lmax,)),
        "time": box(0, inf, (1,)),
    }
    if knows_trajectory:
        items["target_plan"] = box(-inf, inf, (h, n))
    if diagnosis:
        items["diagnosed_faults"] = box(0, 1, (1 + lmax,))
        items["diagnosed_since"] = box(-1, inf, (1 + lmax,))
        items["diagnosed_device"] = box(0, 1, (2,))
    return spaces.Dict(items)


def action_space(spec: AgentSpec, plan_actions: bool) -> spaces.Space[object]:
    """Per-agent action.

    With ``plan_actions``: a Dict of ``u`` (m,) in U, ``plan`` (N+1, n) the predicted trajectory to
    broadcast, and ``alloc`` (F,) the bandwidth shares among followers. Otherwise the Box of ``u``.
    """
    model = spec.model
    u = spaces.Box(model.u_min, model.u_max, dtype=np.float64)
    if not plan_actions:
        return u
    h, n = spec.horizon_steps + 1, model.n
    return spaces.Dict(
        {
            "u": u,
            "plan": spaces.Box(-np.inf, np.inf, (h, n), dtype=np.float64),
            "alloc": spaces.Box(0.0, 1.0, (max(spec.max_followers, 1),), dtype=np.float64),
        }
    )


def project_shares(
    shares: np.ndarray, fallback: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Map each row of requested bandwidth shares into {s ≥ 0, Σ s ≤ 1} (so Σ_j B_ij ≤ B, 7.37).

    Negative entries (−inf included) become 0; a row that then sums to more than 1 is scaled
    down to sum 1 (radial projection: the requested proportions are kept). A row with a NaN or
    +inf entry has no proportions to keep: it is replaced by its ``fallback`` row (the env
    passes the equal split of eq. 7.40; default 0). Feasible rows pass unchanged.

    Args:
        shares: Array (..., F) of requested shares.
        fallback: Feasible rows (same shape as ``shares``) for non-finite rows, or ``None``.

    Returns:
        The feasible shares and, per row, whether anything was changed.
    """
    s = np.maximum(shares, 0.0)  # (NaN stays NaN)
    total = np.add.reduce(s, axis=-1)  # (plain ufunc reductions: no .sum() wrapper overhead)
    over = ~(total <= 1.0)  # also the rows with NaN or +inf
    changed = over | (np.minimum.reduce(shares, axis=-1) < 0.0)
    if over.any():
        bad = ~np.isfinite(total)
        if bad.any():
            repl = np.zeros_like(s) if fallback is None else np.asarray(fallback, dtype=float)
            s = np.where(bad[..., None], repl, s)
            total = np.where(bad, 1.0, total)
        s = s / np.maximum(total, 1.0)[..., None]
    return s, changed
