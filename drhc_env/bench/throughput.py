"""Raw ``env.step`` throughput against MPE2's ``simple_spread`` (DESIGN §7).

Every environment steps with one fixed random action per agent (sampled once from its seeded
action space), resetting when an episode ends; the rate counts agent-steps per second.
Repetitions alternate our env and MPE2 so that both see the same machine load, and the ratio is
taken between medians measured in the same run.
"""

from __future__ import annotations

import statistics
import time
import warnings
from collections.abc import Callable
from typing import Any


def agent_steps_per_second(env: Any, seconds: float) -> float:
    """Step a PettingZoo ParallelEnv for ``seconds`` of wall time; return agent-steps/s."""
    env.reset(seed=0)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(i)
    acts = {a: env.action_space(a).sample() for a in env.agents}
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if not env.agents:
            env.reset()
            acts = {a: env.action_space(a).sample() for a in env.agents}
        env.step({a: acts[a] for a in env.agents})
        n += len(acts)
    return n / (time.perf_counter() - t0)


def mpe2_simple_spread(n_agents: int = 6) -> Any | None:
    """MPE2's ``simple_spread`` with continuous actions, or ``None`` if mpe2 is not installed."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            from mpe2 import simple_spread_v3
    except ImportError:
        return None
    return simple_spread_v3.parallel_env(N=n_agents, max_cycles=10**9, continuous_actions=True)


def throughput_benchmark(
    scenarios: dict[str, Callable[[], Any]],
    seconds: float = 1.5,
    repeats: int = 3,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Measure every scenario and MPE2 ``simple_spread`` (6 agents), interleaved ``repeats`` times.

    Args:
        scenarios: Label → factory of a fresh environment.
        seconds: Wall time per measurement.
        repeats: Measurements per environment; medians are reported.
        progress: Called with a label before each measurement.

    Returns:
        ``{"env": {label: median agent-steps/s}, "mpe2_simple_spread_6": median or None,
        "samples": {...}}``.
    """
    samples: dict[str, list[float]] = {k: [] for k in scenarios}
    mpe: list[float] = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for _ in range(repeats):
            ref = mpe2_simple_spread(6)
            if ref is not None:
                if progress:
                    progress("mpe2 simple_spread (6 agents)")
                mpe.append(agent_steps_per_second(ref, seconds))
            for label, make in scenarios.items():
                if progress:
                    progress(label)
                samples[label].append(agent_steps_per_second(make(), seconds))
    return {
        "env": {k: statistics.median(v) for k, v in samples.items()},
        "mpe2_simple_spread_6": statistics.median(mpe) if mpe else None,
        "samples": {**samples, "mpe2_simple_spread_6": mpe},
    }
