"""Allocation cost for ``drhc-bench perf`` (entry point ``drhc_env.benchmarks``: ``allocation``).

Per-step wall time of closed-loop ``delayed_drhc`` episodes on bandwidth_3 without an allocator
(the env's equal split) and with ``mismatch`` (Alg. 7.1), interleaved, medians over repeats, and
their ratio against the issue's target (≤ 1.10). Measured on the scenario as shipped (no
asymmetry: Alg. 7.1 computes everything and returns the equal split, so both runs solve the same
QPs) and with 0–2 steps of channel jitter (delays and hence the QPs differ between the runs).
Also the per-call medians of ``act`` and ``allocate``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import drhc_env

TARGET_RATIO = 1.10


def _episode(overrides: dict[str, Any], allocator: str | None) -> tuple[float, Any]:
    env = drhc_env.parallel_env("bandwidth_3", **overrides)
    t0 = time.perf_counter()
    res = drhc_env.rollout(env, "delayed_drhc", seed=0, allocators=allocator)
    return (time.perf_counter() - t0) / max(res.metrics["steps"], 1) * 1e3, res


def _compare(overrides: dict[str, Any], repeats: int) -> dict[str, Any]:
    per_step: dict[str, list[float]] = {"none": [], "mismatch": []}
    act_ms: list[float] = []
    alloc_ms: list[float] = []
    _episode(overrides, "mismatch")  # warm-up: imports, first QP builds
    for _ in range(repeats):
        for name in ("none", "mismatch"):
            ms, res = _episode(overrides, None if name == "none" else name)
            per_step[name].append(ms)
            if name == "mismatch":
                act_ms.append(float(np.nanmedian(res.solve_ms)))
                alloc_ms.append(float(np.nanmedian(res.alloc_ms)))
    none, mism = float(np.median(per_step["none"])), float(np.median(per_step["mismatch"]))
    return {
        "step_ms_without_allocator": none,
        "step_ms_with_mismatch": mism,
        "ratio": mism / none,
        "act_ms_median": float(np.median(act_ms)),
        "allocate_ms_median": float(np.median(alloc_ms)),
        "repeats": repeats,
    }


def allocation_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the allocation benchmark; ``quick`` shortens episodes (for tests)."""
    say = progress or (lambda s: None)
    base: dict[str, Any] = {"duration": 10.0} if quick else {}
    repeats = 2 if quick else 7
    say("delayed_drhc on bandwidth_3 with and without the mismatch allocator")
    shipped = _compare(base, repeats)
    say("the same with 0-2 steps of channel jitter")
    jitter = _compare({**base, "jitter_steps": 2}, repeats)
    return {
        "bandwidth_3": shipped,
        "bandwidth_3_jitter2": jitter,
        "target_ratio": TARGET_RATIO,
        "met": {"bandwidth_3": shipped["ratio"] <= TARGET_RATIO},
    }
