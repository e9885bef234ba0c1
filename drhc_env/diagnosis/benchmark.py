"""``drhc-bench perf`` section ``diagnosis``: what the Ch. 3 layer costs per env step.

Raw ``env.step`` agent-steps/s (zero inputs, so that episodes run their full length instead of
diverging and measuring resets; medians of interleaved repeats) with the diagnoser off and on,
on crossing_6 (fixed delays: the beliefs settle) and tube_lti_6 (a device fault from 5 s: the
signal queues run every step), and the Monte Carlo rate of the reliability estimate.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np

import drhc_env
from drhc_env.diagnosis.reliability import simulate_misjudged

CASES: dict[str, dict[str, Any]] = {
    "crossing_6 off": {"scenario": "crossing_6"},
    "crossing_6 undirected": {"scenario": "crossing_6", "diagnosis__mode": "undirected"},
    "crossing_6 txrx": {"scenario": "crossing_6", "diagnosis__mode": "txrx"},
    "tube_lti_6 off": {"scenario": "tube_lti_6", "diagnosis__mode": "off"},
    "tube_lti_6 undirected": {"scenario": "tube_lti_6"},
    "tube_lti_6 txrx": {"scenario": "tube_lti_6", "diagnosis__mode": "txrx",
                        "graph__kind": "undirected"},
}  # fmt: skip


def zero_input_rate(env: Any, seconds: float) -> float:
    """Agent-steps/s of ``env`` (``action_mode="u"``) stepped with u = 0 for ``seconds``."""
    env.reset(seed=0)
    zero = np.zeros(env.model.m)
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        if not env.agents:
            env.reset()
        env.step(dict.fromkeys(env.agents, zero))
        n += env.n_vehicles
    return n / (time.perf_counter() - t0)


def diagnosis_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Env throughput with the diagnoser off/on, and Monte Carlo trials per second."""
    say = progress or (lambda s: None)
    seconds, repeats = (0.2, 1) if quick else (1.0, 3)
    samples: dict[str, list[float]] = {k: [] for k in CASES}
    for _ in range(repeats):
        for label, case in CASES.items():
            say(f"diagnosis: {label}")
            kw = dict(case)
            env = drhc_env.parallel_env(kw.pop("scenario"), action_mode="u", **kw)
            samples[label].append(zero_input_rate(env, seconds))
    rates = {k: statistics.median(v) for k, v in samples.items()}
    overhead = {
        f"{s} {mode}": rates[f"{s} off"] / rates[f"{s} {mode}"] - 1.0
        for s in ("crossing_6", "tube_lti_6")
        for mode in ("undirected", "txrx")
    }
    say("diagnosis: Monte Carlo reliability")
    trials = 200_000 if quick else 2_000_000
    t0 = time.perf_counter()
    simulate_misjudged("txrx", 0.1, 2, 2, trials, np.random.default_rng(0))
    return {
        "env_agent_steps_per_s": rates,
        "overhead_vs_off": overhead,
        "monte_carlo_trials_per_s": trials / (time.perf_counter() - t0),
    }
