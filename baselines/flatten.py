"""Flat feature vectors from the env's Dict observation, for learned policies.

Two encodings of the same :func:`drhc_env.spaces.observation_space` observation:

``raw``
    Every key concatenated in sorted-key order (``state``, ``target``, ``leader_plans`` …), as
    float32. Faithful but large (290 numbers for formation_lti_3) and tied to absolute positions.
``relative``
    The terms of the vehicle's own stage cost (eq. 2.32), expressed relative to its own state:
    the tracking error x^i − x^{c,i}, and for every leader slot l the coupling error
    x^i − x̂^l − r^{il} with x̂^l the leader's delayed plan read at the current time (its sample
    at index d, the message age: a plan sent at t_{k−d} starts at t_{k−d}) and the slot mask.
    Translation invariant and small (n + L (n + 1) numbers); this is what the shipped
    controller uses, since PPO learns it in minutes where ``raw`` does not. The age itself is
    left out: it is used to align the plan, and at a fixed training delay it is a constant that
    ``VecNormalize`` would blow up at any other delay (measured: with it, a policy trained at
    d = 10 lost the formation at d = 1, 5 and 20; without it, it flies them nearly alike).
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from gymnasium import spaces

ENCODINGS = ("relative", "raw")


def check_encoding(encoding: str) -> str:
    """Return ``encoding`` if known, else raise a ``ValueError`` naming the choices."""
    if encoding not in ENCODINGS:
        raise ValueError(f"observation encoding must be one of {ENCODINGS}, got {encoding!r}")
    return encoding


def flat_size(obs_space: spaces.Dict, encoding: str) -> int:
    """Length of the flat vector of ``obs_space`` under ``encoding``."""
    check_encoding(encoding)
    shapes: dict[str, tuple[int, ...]] = {
        k: tuple(s.shape or ()) for k, s in obs_space.spaces.items()
    }
    if encoding == "raw":
        return sum(int(np.prod(shape)) for shape in shapes.values())
    n, lmax = shapes["state"][0], shapes["leader_mask"][0]
    return n + lmax * (n + 1)


def flat_space(obs_space: spaces.Dict, encoding: str) -> spaces.Box:
    """The float32 Box of the flat vectors (unbounded: ``VecNormalize`` scales them)."""
    size = flat_size(obs_space, encoding)
    return spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)


def flatten(obs: Mapping[str, np.ndarray], encoding: str, horizon_steps: int) -> np.ndarray:
    """The flat float32 vector of one agent's observation.

    Args:
        obs: One agent's observation (the env's Dict).
        encoding: ``"relative"`` or ``"raw"`` (see the module docstring).
        horizon_steps: N, the plan length minus one (ages index the plan up to N).
    """
    if encoding == "raw":
        return np.concatenate([np.ravel(obs[k]) for k in sorted(obs)]).astype(np.float32)
    check_encoding(encoding)
    x = np.asarray(obs["state"], dtype=float)
    plans = np.asarray(obs["leader_plans"], dtype=float)
    mask = np.asarray(obs["leader_mask"], dtype=float)
    ages = np.asarray(obs["leader_ages"], dtype=float)
    index = np.clip(ages.astype(int), 0, min(plans.shape[1] - 1, horizon_steps))
    leader_now = plans[np.arange(len(index)), index]  # x̂^l(t_k) from the plan of t_{k−d}
    coupling = (x - leader_now - obs["leader_offsets"]) * mask[:, None]
    per_leader = np.concatenate([coupling, mask[:, None]], axis=1)
    return np.concatenate([x - obs["target"], per_leader.ravel()]).astype(np.float32)
