"""Online overhead of ``tube_drhc`` over ``delayed_drhc`` (issue target: < 20 %).

Run by ``drhc-bench perf`` (entry point ``drhc_env.benchmarks: tubes``).

Both controllers run the same tube_lti_6 episode (vehicle 2 fails at 5 s, d = 8), interleaved and
repeated; the figures are medians. The tube radii cost nothing online (Gramian/LMI once per
process); the overhead is the manoeuvrability box (5.31f) making some QPs constrained.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import drhc_env

TARGET_OVERHEAD = 0.20


def _episode(scenario: str, controller: str, duration: float | None) -> tuple[float, np.ndarray]:
    kw: dict[str, Any] = {} if duration is None else {"duration": duration}
    env = drhc_env.parallel_env(scenario, **kw)
    t0 = time.perf_counter()
    res = drhc_env.rollout(env, controller, seed=0)
    return time.perf_counter() - t0, res.solve_ms[2:]


def tube_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Median episode wall time and solve time of tube_drhc vs delayed_drhc, and the overhead."""
    duration = 8.0 if quick else None
    repeats = 1 if quick else 3
    _episode("tube_lti_6", "tube_drhc", 1.0)  # build the tube once (not part of the timing)
    walls: dict[str, list[float]] = {"delayed_drhc": [], "tube_drhc": []}
    solves: dict[str, list[np.ndarray]] = {"delayed_drhc": [], "tube_drhc": []}
    for _ in range(repeats):
        for name in walls:
            if progress is not None:
                progress(f"tubes: {name}")
            wall, ms = _episode("tube_lti_6", name, duration)
            walls[name].append(wall)
            solves[name].append(ms[np.isfinite(ms)])
    out: dict[str, Any] = {"scenario": "tube_lti_6", "repeats": repeats}
    for name in walls:
        ms = np.concatenate(solves[name])
        out[name] = {
            "episode_wall_s": float(np.median(walls[name])),
            "solve_ms_mean": float(ms.mean()),
            "solve_ms_median": float(np.median(ms)),
            "solve_ms_p95": float(np.percentile(ms, 95)),
        }
    base, tube = out["delayed_drhc"], out["tube_drhc"]
    overhead = tube["solve_ms_mean"] / base["solve_ms_mean"] - 1.0
    out["overhead_solve_time"] = overhead
    out["overhead_episode_wall"] = tube["episode_wall_s"] / base["episode_wall_s"] - 1.0
    out["target_overhead"] = TARGET_OVERHEAD
    out["target_met"] = bool(out["overhead_episode_wall"] <= TARGET_OVERHEAD)
    return out
