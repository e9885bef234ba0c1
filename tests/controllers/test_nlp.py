"""The multiple-shooting NLP of nonlinear vehicles (controllers/nlp.py; eqs. 2.32, 4.3–4.5)."""

from __future__ import annotations

import dataclasses
import pickle

import numpy as np
import pytest
from scipy.optimize import minimize

from controllers import nlp, shooting
from controllers.cost import LeaderTerm, aligned_references, coupling_pattern, stack_theta
from controllers.drhc import DRHCController
from controllers.qp import CondensedQP
from controllers.settings import DRHCSettings
from drhc_env import make_controller, parallel_env, rollout
from drhc_env.models import DampedDoubleIntegrator, Hovercraft


class _Recorder:
    """Wraps a DRHC controller; records each action and the planned inputs behind it."""

    def __init__(self, inner):
        self.inner = inner
        self.solver_failures = 0
        self.actions, self.planned_u = [], []

    def reset(self, spec, seed=None):
        self.inner.reset(spec, seed)

    def act(self, obs):
        out = self.inner.act(obs)
        self.solver_failures = self.inner.solver_failures
        self.actions.append({k: np.array(v) for k, v in out.items()})
        self.planned_u.append(self.inner._prev.u.copy())
        return out


@pytest.fixture(scope="module")
def hover_run():
    env = parallel_env("hovercraft_6", delay=5, duration=4.0)
    rec = {
        a: _Recorder(make_controller("delayed_drhc", env.agent_spec(a), i))
        for i, a in enumerate(env.possible_agents)
    }
    res = rollout(env, rec, seed=0)
    return env, rec, res


def test_hovercraft_delay_5_rollout_completes_without_failures(hover_run):
    env, rec, res = hover_run
    assert res.metrics["steps"] == env.max_steps == 20
    assert res.solver_failures == 0
    assert not res.metrics["diverged"]
    # Executed inputs lie in U = [-10, 10]² N.
    assert np.all(res.inputs >= -10.0) and np.all(res.inputs <= 10.0)
    # Plans arrived with age 5 and the tail of every leader was estimated (eqs. 4.3c, 4.5).
    assert res.metrics["message_age_mean"] == pytest.approx(5.0)
    for r in rec.values():
        assert ((LeaderTerm(0, 5, 5),), 1) in r.inner._problems
        assert all(isinstance(p, nlp.NonlinearProblem) for p in r.inner._problems.values())
    # The bounds were reached (the thrust saturates while the fleet accelerates).
    assert np.any(np.abs(res.inputs) >= 10.0 - 1e-9)


def test_broadcast_plans_follow_the_env_dynamics(hover_run):
    env, rec, _ = hover_run
    log, step = env.log, env.model.make_stepper(env.dt)
    for v, a in enumerate(env.possible_agents):
        for k in range(log.steps):
            plan, u = log.plans[k, v], rec[a].planned_u[k]
            np.testing.assert_array_equal(plan[0], log.states[k, v])
            assert np.all(u >= -10.0) and np.all(u <= 10.0)
            # Simulating the env's own stepper from plan[0] with the planned inputs gives the plan.
            x = plan[0]
            for h in range(env.horizon_steps):
                x = step(x, u[h])
                np.testing.assert_allclose(x, plan[h + 1], rtol=0, atol=1e-9)
            # The applied input is the plan's first one, so the next true state is plan[1].
            np.testing.assert_allclose(log.inputs[k, v], u[0], rtol=0, atol=1e-12)
            np.testing.assert_allclose(log.states[k + 1, v], plan[1], rtol=0, atol=1e-9)


def _direct_rhc(spec, p, x0, xc, stepper):
    """Single-vehicle RHC (eq. 2.32 without coupling), single shooting, solved by L-BFGS-B.

    Independent of CasADi: the env's NumPy stepper, central-difference gradients (batched).
    """
    nh, m, dt = spec.horizon_steps, spec.model.m, spec.dt
    q, r = dt * spec.Q, dt * spec.R

    def cost_batch(us):  # us (B, N, m)
        x = np.broadcast_to(x0, (len(us), len(x0))).copy()
        j = np.zeros(len(us))
        for h in range(nh):
            j += np.einsum("bi,ij,bj->b", us[:, h], r, us[:, h])
            x = stepper(x, us[:, h])
            e = x - xc
            j += np.einsum("bi,ij,bj->b", e, q, e)
        e = x - xc
        return j + np.einsum("bi,ij,bj->b", e, p, e)

    eps = 1e-6
    dim = nh * m
    pert = np.vstack([np.zeros(dim), eps * np.eye(dim), -eps * np.eye(dim)])

    def fun(z):
        vals = cost_batch((z + pert).reshape(-1, nh, m))
        return vals[0], (vals[1 : dim + 1] - vals[dim + 1 :]) / (2 * eps)

    bounds = list(zip(np.tile(spec.model.u_min, nh), np.tile(spec.model.u_max, nh), strict=True))
    res = minimize(fun, np.zeros(dim), jac=True, method="L-BFGS-B", bounds=bounds,
                   options={"maxiter": 2000, "ftol": 1e-15, "gtol": 1e-10})  # fmt: skip
    u = res.x.reshape(nh, m)
    return u, float(cost_batch(u[None])[0]), cost_batch


def test_without_leader_terms_nlp_equals_direct_single_vehicle_rhc():
    env = parallel_env("hovercraft_6", delay=5, duration=4.0)
    obs, _ = env.reset(seed=0)
    for _ in range(3):  # move away from rest, so the optimum is not at a bound corner
        obs, *_ = env.step({a: {"u": np.array([6.0, 4.0]), "plan": np.zeros((11, 6))}
                            for a in env.agents})  # fmt: skip
    agent = "vehicle_4"
    spec = env.agent_spec(agent)
    ctrl = make_controller("noncooperative", spec, 0)  # tail = "none": no leader term
    act = ctrl.act(obs[agent])
    assert ((), 1) in ctrl._problems and len(ctrl._problems) == 1
    u_nlp = ctrl._prev.u
    u_ref, j_ref, cost_batch = _direct_rhc(
        spec, ctrl.P, obs[agent]["state"], obs[agent]["target"], env.model.make_stepper(env.dt)
    )
    j_nlp = float(cost_batch(u_nlp[None])[0])
    assert j_nlp <= j_ref + 1e-7 * abs(j_ref)
    assert j_nlp == pytest.approx(j_ref, rel=1e-6)
    np.testing.assert_allclose(u_nlp, u_ref, atol=2e-3)
    np.testing.assert_allclose(act["u"], u_nlp[0])


def _delayed_obs(scenario, delay, steps, agent, **kw):
    env = parallel_env(scenario, delay=delay, duration=5.0, **kw)
    ctrls = {a: make_controller("delayed_drhc", env.agent_spec(a), i)
             for i, a in enumerate(env.possible_agents)}  # fmt: skip
    obs, _ = env.reset(seed=0)
    for _ in range(steps):
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    return env, obs[agent]


def _theta_parts(problem_spec, obs, tail="estimate", max_tail=64):
    ctrl = DRHCController(tail=tail)
    ctrl.reset(problem_spec)
    pattern = coupling_pattern(
        obs["leader_mask"], obs["leader_ages"], tail, problem_spec.horizon_steps, max_tail
    )
    refs = aligned_references(
        obs["leader_plans"], pattern, tail, problem_spec.horizon_steps, ctrl._free_step
    )
    slots = [t.slot for t in pattern]
    parts = (obs["state"], obs["target"], refs, obs["leader_offsets"][slots],
             obs["leader_targets"][slots], obs["leader_plans"][slots, -1])  # fmt: skip
    return ctrl, pattern, parts


def test_nlp_cost_equals_the_condensed_qp_on_an_lti_model():
    """Same cost blocks, two back-ends: the NLP (RK4) reproduces the exact-ZOH QP (tails incl.)."""
    env, obs = _delayed_obs("formation_lti_3", delay=3, steps=8, agent="vehicle_2")
    spec = env.agent_spec("vehicle_2")
    free = DampedDoubleIntegrator(u_min=[-10, -10], u_max=[10, 10], speed_max=float("inf"))
    spec = dataclasses.replace(spec, model=free)  # no speed bound: polygon vs circle aside
    ctrl, pattern, parts = _theta_parts(spec, obs)
    assert [t.tail for t in pattern] == [3, 3]
    qp = CondensedQP(spec, free, ctrl.P, pattern)
    prob = nlp.NonlinearProblem(spec, free, ctrl.P, pattern, DRHCSettings())
    theta = stack_theta(*parts)  # one θ layout: both back-ends read the same vector
    a, b = qp.solve(theta, parts[0]), prob.solve(theta, parts[0])
    assert a.success and b.success
    np.testing.assert_allclose(b.u, a.u, atol=1e-6)
    np.testing.assert_allclose(b.x, a.x, atol=1e-6)


def test_ipopt_and_sqpmethod_find_the_same_solution():
    env, obs = _delayed_obs("hovercraft_6", delay=5, steps=7, agent="vehicle_3")
    spec = env.agent_spec("vehicle_3")
    ctrl, pattern, parts = _theta_parts(spec, obs)
    assert pattern == (LeaderTerm(0, 5, 5),)
    sols = {}
    for name in ("sqpmethod", "ipopt"):
        prob = nlp.NonlinearProblem(
            spec, spec.model, ctrl.P, pattern, DRHCSettings(nlp_solver=name)
        )
        sols[name] = prob.solve(stack_theta(*parts), parts[0])
        assert sols[name].success, prob.last_stats
        assert prob.rescues == 0
    np.testing.assert_allclose(sols["ipopt"].u, sols["sqpmethod"].u, atol=1e-4)


def test_speed_bound_is_imposed_when_finite():
    env = parallel_env("hovercraft_6", duration=4.0)
    obs, _ = env.reset(seed=0)
    vmax = 0.5
    model = Hovercraft(speed_max=vmax)
    spec = dataclasses.replace(env.agent_spec("vehicle_1"), model=model)
    prob = nlp.NonlinearProblem(spec, model, spec.P, (), DRHCSettings())
    empty = np.zeros((0, model.n))
    o = obs["vehicle_1"]
    theta = stack_theta(o["state"], o["target"], np.zeros((0, 11, 6)), empty, empty, empty)
    sol = prob.solve(theta, o["state"])
    assert sol.success
    speed = np.linalg.norm(model.planar_velocity(sol.x), axis=-1)
    assert speed.max() <= vmax + 1e-6
    assert speed.max() >= vmax - 1e-3  # the bound is active (the target is ~10 m away)


def test_failed_solve_returns_unsuccessful_solution_or_is_rescued(monkeypatch):
    env = parallel_env("hovercraft_6", duration=4.0)
    obs, _ = env.reset(seed=0)
    spec = env.agent_spec("vehicle_1")
    o = obs["vehicle_1"]
    empty = np.zeros((0, 6))
    monkeypatch.setitem(shooting.SQP_OPTIONS, "max_iter", 1)  # SQP cannot converge in one step
    for rescue in (False, True):
        monkeypatch.setattr(shooting, "SQP_RESCUE", rescue)
        prob = nlp.NonlinearProblem(spec, spec.model, spec.P, (), DRHCSettings())
        th = stack_theta(o["state"], o["target"], np.zeros((0, 11, 6)), empty, empty, empty)
        sol = prob.solve(th, o["state"])  # never raises
        if rescue:
            assert sol.success and prob.rescues == 1
            assert np.all(np.isfinite(sol.u))
        else:
            assert not sol.success and prob.rescues == 0
            assert np.all(np.isnan(sol.u))
            assert prob.last_stats["return_status"] == "Maximum_Iterations_Exceeded"


def test_forced_failures_fall_back_and_the_episode_completes():
    env = parallel_env("hovercraft_6", delay=5, duration=3.0)
    res = rollout(env, "delayed_drhc", seed=0, fail_every=3)
    steps = res.metrics["steps"]
    assert steps == env.max_steps == 15
    assert res.solver_failures == env.n_vehicles * (steps // 3)
    assert not res.metrics["diverged"] and np.isfinite(res.states).all()
    assert np.all(np.abs(res.inputs) <= 10.0)


def test_pickled_controller_mid_episode_continues_identically():
    env = parallel_env("hovercraft_6", delay=5, duration=4.0)
    ctrls = {a: make_controller("delayed_drhc", env.agent_spec(a), i)
             for i, a in enumerate(env.possible_agents)}  # fmt: skip
    obs, _ = env.reset(seed=0)
    for _ in range(7):  # past k = 5: the tails are estimated
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    watched = ("vehicle_1", "vehicle_3")
    blob = pickle.dumps({a: ctrls[a] for a in watched})
    assert len(blob) < 1_000_000  # the compiled solvers are not pickled
    clones = pickle.loads(blob)
    assert all(p._solver is None for c in clones.values() for p in c._problems.values())
    for _ in range(4):
        acts = {a: ctrls[a].act(obs[a]) for a in env.agents}
        for a in watched:
            twin = clones[a].act({k: v.copy() for k, v in obs[a].items()})
            np.testing.assert_array_equal(twin["u"], acts[a]["u"])
            np.testing.assert_array_equal(twin["plan"], acts[a]["plan"])
        obs, *_ = env.step(acts)
    assert all(c.solver_failures == 0 for c in clones.values())
