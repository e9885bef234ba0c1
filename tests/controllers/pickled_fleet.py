"""A helper for the tests that pickle a fleet mid-episode and compare it with the original."""

from __future__ import annotations

import pickle
from typing import Any

import numpy as np


def assert_pickled_fleet_continues(env: Any, ctrls: dict[str, Any], obs: dict, steps: int) -> None:
    """Pickle the env and ``ctrls`` now; both copies act bit for bit alike for ``steps`` steps."""
    clones = pickle.loads(pickle.dumps(ctrls))
    env_clone = pickle.loads(pickle.dumps(env))
    obs_clone = {a: {k: v.copy() for k, v in o.items()} for a, o in obs.items()}
    for _ in range(steps):
        acts = {a: ctrls[a].act(obs[a]) for a in env.agents}
        acts_clone = {a: clones[a].act(obs_clone[a]) for a in env_clone.agents}
        for a in env.agents:
            np.testing.assert_array_equal(acts[a]["u"], acts_clone[a]["u"])
            np.testing.assert_array_equal(acts[a]["plan"], acts_clone[a]["plan"])
        obs, *_ = env.step(acts)
        obs_clone, *_ = env_clone.step(acts_clone)
    np.testing.assert_array_equal(env.state(), env_clone.state())
    for a, c in ctrls.items():
        assert clones[a].counters() == c.counters()
