"""Solver benchmarks of DESIGN §7, run by ``drhc-bench perf`` (entry point ``drhc_env.benchmarks``).

Every figure is the steady cost: each episode runs once untimed first (problems are built once
per process, :mod:`controllers.problem_cache`), then again timed. Per-act figures are the median,
p95, mean and max over the episode (the tail counts: a few constrained solves can be most of the
controller time), with the share of constrained solves and their own mean.

* ``delayed_drhc`` on formation_lti_3 (N = 30, two neighbours) at d = 10 and d = 1;
* hovercraft_6 at d = 5 with the default real-time Gauss–Newton iterations (``rti``) and with
  the full SQP (``sqpmethod``) on the same seed: latency of both, and how far the closed-loop
  metrics of ``rti`` are from the full SQP's (the target: within 1 %);
* per-vehicle act time for lattice fleets of 3–48 vehicles;
* the constrained box QPs of a tube_lti_6 episode (eq. 5.31f), replayed through the controllers'
  DAQP path (:mod:`controllers.qp_replay`);
* the wall time of a 40 s formation_lti_3 episode;
* anchors in the same run: the LTI problem as a prebuilt ``Opti`` + IPOPT, and the hovercraft
  problem through IPOPT (prebuilt ``nlpsol``), for the speed-up ratios.

Wall-clock figures come from one run on a shared machine: compare ratios, not absolutes.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

import drhc_env
from drhc_env.runner import make_policies

TARGETS = {
    "lti_act_us_median": 25.0,
    "lti_d10_act_ms_mean": 0.2,
    "lti_d10_act_ms_p95": 0.5,
    "lti_ipopt_ratio_on_mean": 150.0,
    "hovercraft_act_ms_median": 3.0,
    "hovercraft_act_ms_mean": 5.0,
    "hovercraft_ipopt_ratio": 40.0,
    "hovercraft_metrics_rel_diff": 0.01,
    "lattice_act_ms_mean": 0.3,
    "lattice_flatness": 1.5,
    "box_qp_us_median": 15.0,
    "episode_40s_s": 2.0,
}


def _stats(ms: np.ndarray) -> dict[str, float]:
    ms = ms[np.isfinite(ms)]
    return {
        "median_ms": float(np.median(ms)),
        "p95_ms": float(np.percentile(ms, 95)),
        "mean_ms": float(ms.mean()),
        "max_ms": float(ms.max()),
        "n": int(ms.size),
    }


def timed_episode(
    scenario: str, controller: str = "delayed_drhc", settings: dict[str, Any] | None = None,
    **overrides: Any,
) -> dict[str, Any]:  # fmt: skip
    """One untimed then one timed episode; per-act times, constrained share, metrics.

    Returns:
        ``_stats`` of every act (ms, wall clock), ``cpu_median_ms`` and ``cpu_mean_ms`` (the
        acting thread's CPU time, which a loaded machine inflates less), ``constrained_share``,
        ``constrained_mean_ms`` and ``unconstrained_mean_ms``, ``episode_wall_s``,
        ``solver_failures``, the episode's ``metrics``, and ``per_act_ms`` (the raw times, for
        callers that aggregate them).
    """
    env = drhc_env.parallel_env(scenario, **overrides)
    drhc_env.rollout(env, controller, seed=0, **(settings or {}))  # builds every problem
    obs, _ = env.reset(seed=0)
    ctrls = make_policies(env, controller, 0, **(settings or {}))
    times: list[float] = []
    cpu: list[float] = []
    flags: list[bool] = []
    clock, cpu_clock = time.perf_counter, time.thread_time
    t0 = clock()
    while env.agents:
        actions = {}
        for a in env.agents:
            c = ctrls[a]
            before = c.constrained_solves
            start, cpu_start = clock(), cpu_clock()
            actions[a] = c.act(obs[a])
            times.append(clock() - start)
            cpu.append(cpu_clock() - cpu_start)
            flags.append(c.constrained_solves > before)
        obs, *_ = env.step(actions)
    wall = clock() - t0
    ms = np.asarray(times) * 1e3
    cpu_ms = np.asarray(cpu) * 1e3
    hit = np.asarray(flags)
    assert env.log is not None
    return {
        **_stats(ms),
        # the acting thread's CPU time: without the time the OS gave other processes (on a
        # loaded machine a preempted act shows a ~4 ms time slice in the wall clock)
        "cpu_median_ms": float(np.median(cpu_ms)),
        "cpu_mean_ms": float(cpu_ms.mean()),
        "constrained_share": float(hit.mean()),
        "constrained_mean_ms": float(ms[hit].mean()) if hit.any() else None,
        "unconstrained_mean_ms": float(ms[~hit].mean()) if (~hit).any() else None,
        "episode_wall_s": wall,
        "solver_failures": int(sum(c.solver_failures for c in ctrls.values())),
        "metrics": drhc_env.episode_metrics(env.log),
        "per_act_ms": ms,
    }


def _public(res: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in res.items() if k not in ("metrics", "per_act_ms")}


def _opti_anchor(delay: int, steps: int) -> dict[str, Any]:
    """The formation_lti_3 problem of vehicle 1 solved by the QP and by Opti+IPOPT, same data."""
    from controllers.cost import aligned_references, coupling_pattern, stack_theta
    from controllers.drhc import DelayedDRHC
    from controllers.opti_reference import OptiReference

    env = drhc_env.parallel_env("formation_lti_3", delay=delay)
    obs, _ = env.reset(seed=0)
    ctrls = {a: drhc_env.make_controller("delayed_drhc", env.agent_spec(a)) for a in env.agents}
    samples: list[dict[str, np.ndarray]] = []
    for _ in range(delay + 2 + steps):
        samples.append(obs["vehicle_1"])
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    samples = [o for o in samples if o["leader_mask"].all()][:steps]
    ctrl = ctrls["vehicle_1"]
    assert isinstance(ctrl, DelayedDRHC)
    spec = env.agent_spec("vehicle_1")
    first = samples[0]
    pattern = coupling_pattern(first["leader_mask"], first["leader_ages"], "estimate",
                               spec.horizon_steps, 64)  # fmt: skip
    opti = OptiReference(spec, spec.model, ctrl.P, pattern)  # type: ignore[arg-type]
    qp = ctrl.problem_for(pattern, 1)
    qp_ms, opti_ms, gaps = [], [], []
    for o in samples:
        refs = aligned_references(o["leader_plans"], pattern, "estimate", spec.horizon_steps,
                                  ctrl._free_step)  # fmt: skip
        slots = [t.slot for t in pattern]
        data = (o["state"], o["target"], refs, o["leader_offsets"][slots],
                o["leader_targets"][slots], o["leader_plans"][slots, -1])  # fmt: skip
        t0 = time.perf_counter()
        sol = qp.solve(stack_theta(*data), o["state"])
        qp_ms.append((time.perf_counter() - t0) * 1e3)
        t0 = time.perf_counter()
        u_ipopt, ok = opti.solve(*data)
        opti_ms.append((time.perf_counter() - t0) * 1e3)
        if ok:
            gaps.append(float(np.abs(u_ipopt - sol.u).max()))
    return {
        "qp_median_ms": float(np.median(qp_ms)),
        "opti_ipopt_median_ms": float(np.median(opti_ms)),
        # Non-zero only where the speed bound binds: the QP uses an inscribed polygon.
        "max_input_difference": max(gaps) if gaps else None,
        "n": len(qp_ms),
    }


def _hovercraft(duration: float, ipopt_steps: int) -> dict[str, Any]:
    """hovercraft_6 at d = 5: ``rti`` and the full SQP on the same seed, IPOPT on its problems."""
    out: dict[str, Any] = {}
    runs = {}
    for solver in ("rti", "sqpmethod"):
        runs[solver] = timed_episode(
            "hovercraft_6", "delayed_drhc", {"nlp_solver": solver}, delay=5, duration=duration
        )
        out[solver] = _public(runs[solver])
    keys = ("formation_error_mean", "cooperation_cost_mean", "tracking_error_mean",
            "control_effort")  # fmt: skip
    ours, full = runs["rti"]["metrics"], runs["sqpmethod"]["metrics"]
    out["metrics_rti"] = {k: ours[k] for k in keys}
    out["metrics_full_sqp"] = {k: full[k] for k in keys}
    out["metrics_max_rel_diff"] = max(abs(ours[k] - full[k]) / abs(full[k]) for k in keys)
    out["ipopt_anchor"] = _hovercraft_ipopt(ipopt_steps)
    return out


def _hovercraft_ipopt(steps: int) -> dict[str, Any]:
    """One hovercraft vehicle's problems of a closed loop, solved again by a prebuilt IPOPT."""
    from controllers.nlp import NonlinearProblem
    from controllers.settings import DRHCSettings

    env = drhc_env.parallel_env("hovercraft_6", delay=5)
    obs, _ = env.reset(seed=0)
    ctrls = make_policies(env, "delayed_drhc", 0)
    recorded: list[tuple[Any, np.ndarray, np.ndarray]] = []
    agent = "vehicle_2"
    ctrl = ctrls[agent]
    inner = ctrl._solve

    def record(problem: Any, theta: np.ndarray, x0: np.ndarray, changes: Any) -> Any:
        recorded.append((problem, theta.copy(), x0.copy()))
        return inner(problem, theta, x0, changes)

    ctrl._solve = record
    for _ in range(steps + 8):
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    recorded = [r for r in recorded if r[0].pattern][-steps:]
    problem = recorded[0][0]
    spec = env.agent_spec(agent)
    ipopt = NonlinearProblem(spec, spec.model, ctrl.P, problem.pattern,
                             DRHCSettings(nlp_solver="ipopt"), problem.target_samples)  # fmt: skip
    times = []
    for prob, theta, x0 in recorded:
        if prob.pattern != problem.pattern:
            continue
        t0 = time.perf_counter()
        ipopt.solve(theta, x0)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"ipopt_median_ms": float(np.median(times)), "n": len(times)}


def _lattice(sizes: list[int], duration: float) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for n in sizes:
        env_leaders = drhc_env.parallel_env("lattice_lti", vehicles=n).graph.max_leaders
        res = timed_episode("lattice_lti", "delayed_drhc", None, vehicles=n, duration=duration)
        out[str(n)] = {**_public(res), "max_leaders": env_leaders}
    means = [v["mean_ms"] for v in out.values()]
    out["flatness_of_means"] = max(means) / min(means)
    return out


def _box_qps() -> dict[str, Any]:
    """tube_lti_6's constrained solves (eq. 5.31f's box) replayed through the controllers' DAQP."""
    from controllers.daqp_qp import CondensedSolves
    from controllers.qp_replay import record_constrained, sequences

    records = record_constrained("tube_lti_6", "tube_drhc", 0)
    times = []
    for _ in range(3):
        for seq in sequences(records):
            qp = seq[0].problem
            solves = CondensedSolves(qp._h, qp.speed)
            for r in seq:
                vel = qp.speed.offset(r.theta) if qp.speed.bounded else None
                f = r.gradient()
                t0 = time.perf_counter()
                solves.solve(f, (r.lbz, r.ubz), r.theta, vel, r.own_box)
                times.append(time.perf_counter() - t0)
    us = np.asarray(times) * 1e6
    return {"solves": len(records), "median_us": float(np.median(us)),
            "mean_us": float(us.mean()), "p95_us": float(np.percentile(us, 95))}  # fmt: skip


def solver_benchmark(
    quick: bool = False, progress: Callable[[str], None] | None = None
) -> dict[str, Any]:
    """Run the solver benchmarks; ``quick`` shortens episodes (for tests)."""
    say = progress or (lambda s: None)
    say("delayed_drhc on formation_lti_3 (d = 10, d = 1)")
    short: dict[str, Any] = {"duration": 4.0} if quick else {}
    lti = timed_episode("formation_lti_3", "delayed_drhc", None, delay=10, **short)
    lti1 = timed_episode("formation_lti_3", "delayed_drhc", None, delay=1, **short)
    say("hovercraft_6 (d = 5): rti and the full SQP")
    hov = _hovercraft(2.0 if quick else 10.0, 3 if quick else 10)
    say("Opti + IPOPT anchor")
    anchor = _opti_anchor(10, 5 if quick else 40)
    say("lattice fleets")
    lattice = _lattice([3, 12] if quick else [3, 12, 24, 48], 1.0 if quick else 3.0)
    say("tube_lti_6 box QPs")
    box = _box_qps()
    ipopt_ratio = anchor["opti_ipopt_median_ms"] / lti["mean_ms"]
    hov_ratio = hov["ipopt_anchor"]["ipopt_median_ms"] / hov["rti"]["median_ms"]
    lat_means = [v["mean_ms"] for k, v in lattice.items() if isinstance(v, dict)]
    return {
        "lti_formation_lti_3_d10": _public(lti),
        "lti_formation_lti_3_d1": _public(lti1),
        "hovercraft_6_d5": hov,
        "episode_40s_formation_lti_3_s": None if quick else lti["episode_wall_s"],
        "opti_ipopt_anchor": {**anchor, "ratio_on_lti_d10_mean": ipopt_ratio},
        "hovercraft_ipopt_ratio_on_median": hov_ratio,
        "lattice_per_vehicle": lattice,
        "tube_lti_6_box_qp": box,
        "targets": TARGETS,
        "met": {
            "lti_act_us_median": lti1["median_ms"] * 1e3 <= TARGETS["lti_act_us_median"],
            "lti_d10_act_us_median": lti["median_ms"] * 1e3 <= TARGETS["lti_act_us_median"],
            "lti_d10_act_ms_mean": lti["mean_ms"] <= TARGETS["lti_d10_act_ms_mean"],
            "lti_d10_act_ms_p95": lti["p95_ms"] <= TARGETS["lti_d10_act_ms_p95"],
            "lti_ipopt_ratio_on_mean": ipopt_ratio >= TARGETS["lti_ipopt_ratio_on_mean"],
            "hovercraft_act_ms_median": hov["rti"]["median_ms"]
            <= TARGETS["hovercraft_act_ms_median"],
            "hovercraft_act_ms_mean": hov["rti"]["mean_ms"] <= TARGETS["hovercraft_act_ms_mean"],
            "hovercraft_ipopt_ratio": hov_ratio >= TARGETS["hovercraft_ipopt_ratio"],
            "hovercraft_metrics_within_1pct": hov["metrics_max_rel_diff"]
            <= TARGETS["hovercraft_metrics_rel_diff"],
            "lattice_act_ms_mean": max(lat_means) <= TARGETS["lattice_act_ms_mean"],
            "lattice_flatness": lattice["flatness_of_means"] <= TARGETS["lattice_flatness"],
            "box_qp_us_median": box["median_us"] <= TARGETS["box_qp_us_median"],
            "episode_40s_s": None if quick else lti["episode_wall_s"] <= TARGETS["episode_40s_s"],
        },
    }
