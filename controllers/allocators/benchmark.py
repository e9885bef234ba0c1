"""Allocation cost for ``drhc-bench perf`` (entry point ``drhc_env.benchmarks``: ``allocation``).

The closed loop of ``delayed_drhc`` on bandwidth_3 (every vehicle's ``act``, then its
``allocate`` when an allocator is used, then ``env.step``), timed per step without an allocator
(the env's equal split) and with ``mismatch`` (Alg. 7.1). Controllers and allocators are built
once and the episodes repeated, interleaved, so the figures are the steady per-step cost, not the
one-off set-up (registry scans, QP builds, the bound's matrix exponentials). Both process CPU
time (robust on a shared machine) and wall time are reported, as medians over the repeats, with
the ratio against the issue's target (≤ 1.10). Two channels: the scenario as shipped (no
asymmetry: Alg. 7.1 computes everything and returns the equal split, so both loops solve the same
QPs) and with 0–2 steps of jitter (the delays, hence the QPs, differ between the loops).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import drhc_env

TARGET_RATIO = 1.10


class _Loop:
    """One env with its controllers (and allocators), stepped through whole episodes."""

    def __init__(self, overrides: dict[str, Any], allocator: str | None) -> None:
        self.env = env = drhc_env.parallel_env("bandwidth_3", **overrides)
        self.specs = {a: env.agent_spec(a) for a in env.possible_agents}
        self.ctrls = {a: drhc_env.make_controller("delayed_drhc", s) for a, s in self.specs.items()}
        self.allocs = (
            {a: drhc_env.make_allocator(allocator, s) for a, s in self.specs.items()}
            if allocator
            else {}
        )

    def actions(self, obs: dict[str, Any], allocs: dict[str, Any]) -> dict[str, Any]:
        """One step's actions: each controller's, with its allocator's shares (Alg. 7.1) if any."""
        acts = {}
        for a in self.env.agents:
            act = self.ctrls[a].act(obs[a])
            if allocs:
                act["alloc"] = allocs[a].allocate(obs[a], act["plan"])
            acts[a] = act
        return acts

    def episode(self) -> tuple[float, float]:
        """(CPU ms, wall ms) per step of one episode."""
        env = self.env
        obs, _ = env.reset(seed=0)
        for a, al in self.allocs.items():
            al.reset(self.specs[a], 0)
        # The controllers are not reset on purpose: reset() drops their built QPs, and this times
        # the steady loop. For these LTI controllers the kept _prev only seeds the fallback.
        cpu, wall = time.process_time(), time.perf_counter()
        steps = 0
        while env.agents:
            obs, *_ = env.step(self.actions(obs, self.allocs))
            steps += 1
        cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
        return cpu / steps * 1e3, wall / steps * 1e3


def _compare(overrides: dict[str, Any], repeats: int) -> dict[str, Any]:
    loops = {"none": _Loop(overrides, None), "mismatch": _Loop(overrides, "mismatch")}
    for loop in loops.values():
        loop.episode()  # warm-up: the QPs of every coupling pattern are built
    cpu: dict[str, list[float]] = {k: [] for k in loops}
    wall: dict[str, list[float]] = {k: [] for k in loops}
    for _ in range(repeats):
        for name, loop in loops.items():
            c, w = loop.episode()
            cpu[name].append(c)
            wall[name].append(w)
    n_vehicles = loops["none"].env.n_vehicles
    med = {k: (float(np.median(cpu[k])), float(np.median(wall[k]))) for k in loops}
    return {
        "step_cpu_ms_without_allocator": med["none"][0],
        "step_cpu_ms_with_mismatch": med["mismatch"][0],
        "ratio_cpu": med["mismatch"][0] / med["none"][0],
        "step_wall_ms_without_allocator": med["none"][1],
        "step_wall_ms_with_mismatch": med["mismatch"][1],
        "ratio_wall": med["mismatch"][1] / med["none"][1],
        # what one vehicle's allocation adds to a step, env bookkeeping of the shares included
        "added_cpu_ms_per_vehicle": (med["mismatch"][0] - med["none"][0]) / n_vehicles,
        "repeats": repeats,
    }


def allocation_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the allocation benchmark; ``quick`` shortens episodes (for tests)."""
    say = progress or (lambda s: None)
    base: dict[str, Any] = {"duration": 10.0} if quick else {}
    repeats = 2 if quick else 15
    say("delayed_drhc on bandwidth_3 with and without the mismatch allocator")
    shipped = _compare(base, repeats)
    say("the same with 0-2 steps of channel jitter")
    jitter = _compare({**base, "jitter_steps": 2}, repeats)
    return {
        "bandwidth_3": shipped,
        "bandwidth_3_jitter2": jitter,
        "target_ratio": TARGET_RATIO,
        "met": {
            "bandwidth_3": shipped["ratio_cpu"] <= TARGET_RATIO,
            "bandwidth_3_jitter2": jitter["ratio_cpu"] <= TARGET_RATIO,
        },
    }
