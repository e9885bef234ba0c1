"""Training throughput of the learned plug-ins, for `drhc-bench perf` (`drhc_env.benchmarks`).

For each training setup: agent-steps/s of the training envs alone (random actions, through the
parameter-sharing adapter) and of a short PPO ``learn`` on them (rollouts + updates, one torch
thread). The allocator's env steps include the ``delayed_drhc`` solves of every vehicle.
Wall-clock medians of one run on a shared machine: compare ratios, not absolutes.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from baselines.training import (
    AllocatorTrainConfig,
    ControllerTrainConfig,
    allocation_env,
    controller_env,
    train_allocator,
    train_controller,
)


def _env_rate(make: Callable[[], Any], copies: int, steps: int) -> float:
    from baselines.adapters import ParallelVecEnv

    venv = ParallelVecEnv(make, copies)
    venv.seed(0)
    venv.reset()
    rng = np.random.default_rng(0)
    space: Any = venv.action_space
    t0 = time.perf_counter()
    for _ in range(steps):
        if hasattr(space, "n"):
            acts = rng.integers(space.n, size=venv.num_envs)
        else:
            acts = rng.uniform(-1, 1, (venv.num_envs, *space.shape)).astype(np.float32)
        venv.step(acts)
    return steps * venv.num_envs / (time.perf_counter() - t0)


def training_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Agent-steps/s of the training envs and of PPO training; ``quick`` for tests."""
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return {"skipped": "stable-baselines3 is not installed (extra 'rl')"}
    say = progress or (lambda s: None)
    out: dict[str, Any] = {}
    with tempfile.TemporaryDirectory() as tmp:
        common: dict[str, Any] = {"tensorboard_log": None, "progress_bar": False}
        say("PPO controller training (formation_lti_3, d = 10)")
        small: dict[str, Any] = {"n_steps": 32, "batch_size": 32, "n_copies": 1} if quick else {}
        ccfg = ControllerTrainConfig(
            total_timesteps=300 if quick else 60_000,
            out=str(Path(tmp) / "c.zip"),
            **common,
            **small,
        )
        c = train_controller(ccfg)
        out["controller_formation_lti_3"] = {
            "env_agent_steps_per_s": _env_rate(
                lambda: controller_env(ccfg), ccfg.n_copies, 20 if quick else 500
            ),
            "ppo_agent_steps_per_s": c.agent_steps_per_s,
            "ppo_agent_steps": c.agent_steps,
        }
        say("PPO allocator training (bandwidth_3, delayed_drhc)")
        acfg = AllocatorTrainConfig(
            total_timesteps=100 if quick else 6_000,
            out=str(Path(tmp) / "a.zip"),
            max_cycles=10 if quick else None,
            **common,
            **small,
        )
        a = train_allocator(acfg)
        out["allocator_bandwidth_3"] = {
            "env_agent_steps_per_s": _env_rate(
                lambda: allocation_env(acfg), acfg.n_copies, 5 if quick else 200
            ),
            "ppo_agent_steps_per_s": a.agent_steps_per_s,
            "ppo_agent_steps": a.agent_steps,
        }
    return out
