"""The second line of eq. 4.5e: each estimated tail's end x^{j,i}(t_k + T) lies in X_f^j."""

from __future__ import annotations

import numpy as np
import pytest

from controllers import nlp
from controllers.cost import LeaderTerm, aligned_references, stack_theta
from controllers.qp import CondensedQP
from controllers.settings import DRHCSettings
from drhc_env import make_controller, parallel_env

D = 10  # the delayed leader's age: its tail has 10 samples
PATTERN = (LeaderTerm(0, D, D), LeaderTerm(1, 1, 1))


@pytest.fixture(scope="module")
def setup():
    env = parallel_env("formation_lti_3", duration=40.0)
    obs, _ = env.reset(seed=1)
    spec = env.agent_spec("vehicle_2")
    ctrl = make_controller("delayed_drhc", spec, 0, terminal_set=True)
    return spec, ctrl, obs["vehicle_2"]


def _theta(spec, o, leader_shift: float) -> tuple[np.ndarray, np.ndarray]:
    """θ with the own state on its target and leader 0's whole plan ``leader_shift`` m off in x."""
    n_h = spec.horizon_steps
    targets = o["leader_targets"]
    plans = np.repeat(targets[:, None, :], n_h + 1, axis=1)
    plans[0, :, 0] += leader_shift
    refs = aligned_references(plans, PATTERN, "estimate", n_h, lambda y: y)
    x0 = o["target"].copy()
    return stack_theta(x0, o["target"], refs, o["leader_offsets"], targets, plans[:, -1]), x0


def _tail_end(spec, y0: np.ndarray, inputs: np.ndarray) -> np.ndarray:
    step = spec.model.make_stepper(spec.dt)
    y = np.asarray(y0, dtype=float)
    for v in inputs:
        y = step(y, v)
    return y


def test_rows_are_the_own_and_the_tails_ends_by_hand(setup):
    spec, ctrl, o = setup
    ts, model = ctrl.terminal_set, spec.model
    qp = CondensedQP(spec, model, ctrl.P, PATTERN, 16, 1, ts, True)
    own_only = CondensedQP(spec, model, ctrl.P, PATTERN, 16, 1, ts, False)
    faces = len(ts.rows)
    assert len(qp.terminal.rhs) == 3 * faces and len(own_only.terminal.rhs) == faces
    rng = np.random.default_rng(0)
    m, n_h = model.m, spec.horizon_steps
    z = rng.uniform(-10, 10, qp.nz)
    theta, _ = _theta(spec, o, 0.0)
    theta = theta + rng.normal(0, 3, len(theta))  # any θ: the rows are affine in (z, θ)
    lay = qp._theta_layout
    x_n = _tail_end(spec, theta[:4], z[: n_h * m].reshape(n_h, m))
    tail0 = _tail_end(spec, theta[lay.y0 : lay.y0 + 4], z[n_h * m : (n_h + D) * m].reshape(D, m))
    tail1 = _tail_end(spec, theta[lay.y0 + 4 : lay.y0 + 8], z[(n_h + D) * m :].reshape(1, m))
    errors = [
        x_n - theta[lay.xc : lay.xc + 4],
        tail0 - theta[lay.leader_xc : lay.leader_xc + 4],
        tail1 - theta[lay.leader_xc + 4 : lay.leader_xc + 8],
    ]
    lhs = qp.terminal.a_z @ z + qp.terminal.a_theta @ theta  # C(x_end − x^c) per block
    np.testing.assert_allclose(lhs, np.concatenate([e @ ts.rows.T for e in errors]), atol=1e-9)
    np.testing.assert_allclose(own_only.terminal.a_z, qp.terminal.a_z[:faces])


def test_a_leader_plan_ending_outside_its_set_is_brought_in_by_the_tail(setup):
    # Leader 0's plan ends 8 m from its target (the level of Ω there is 5× α): the own-only
    # problem's tail ends outside X_f^j, the full eq. 4.5e's inside the polytope, on a face.
    spec, ctrl, o = setup
    ts, m, n_h = ctrl.terminal_set, spec.model.m, spec.horizon_steps
    theta, x0 = _theta(spec, o, 8.0)
    y0 = o["leader_targets"][0] + np.array([8.0, 0, 0, 0])
    levels, plans = {}, {}
    for tails in (True, False):
        qp = CondensedQP(spec, spec.model, ctrl.P, PATTERN, 16, 1, ts, tails)
        answers = []
        solve = qp.constrained.solve

        def recording(*args, _solve=solve, _answers=answers, **kwargs):
            ans = _solve(*args, **kwargs)
            _answers.append(ans.z.copy())
            return ans

        qp.constrained.solve = recording
        sol = qp.solve(theta, x0)
        assert sol.success and sol.constrained and answers
        inputs = answers[-1][n_h * m : (n_h + D) * m].reshape(D, m)
        e = _tail_end(spec, y0, inputs) - o["leader_targets"][0]
        levels[tails] = ts.level(e) / ts.alpha
        plans[tails] = sol.x
        if tails:
            assert ts.in_polytope(e, tol=1e-7)
            assert (e @ ts.rows.T >= ts.rhs * (1 - 1e-6)).any()  # a face is active
        assert ts.contains(sol.x[-1] - o["target"], tol=1e-7)  # the own line holds either way
    assert levels[False] > 2.0 and levels[True] <= 1.0
    assert not np.allclose(plans[True], plans[False])  # the tails' rows change the own plan


def test_nlp_imposes_the_tails_ends_exactly(setup):
    spec, ctrl, o = setup
    ts = ctrl.terminal_set
    theta, x0 = _theta(spec, o, 8.0)
    settings = DRHCSettings(solver="nlp", terminal_set=True)
    prob = nlp.NonlinearProblem(spec, spec.model, ctrl.P, PATTERN, settings, 1, ts, True)
    own_only = nlp.NonlinearProblem(spec, spec.model, ctrl.P, PATTERN, settings, 1, ts, False)
    assert prob.ng == own_only.ng + 2  # one ellipsoid row per estimated tail
    w, w_own = prob._solve_w(theta, None), own_only._solve_w(theta, None)
    assert w is not None and w_own is not None
    assert prob.tails_level(w, theta) <= 1 + nlp.NLP_TERMINAL_TOL
    assert prob.tails_level(w_own, theta) > 2.0  # the same measure on the own-only answer
    assert own_only.tails_level(w_own, theta) == 0.0  # it has no tail rows
    sol = prob.solve(theta, x0)
    assert sol.success and ts.contains(sol.x[-1] - o["target"], tol=nlp.NLP_TERMINAL_TOL)


@pytest.mark.parametrize("delay", [1, 10])
def test_closed_loop_stays_recursively_feasible_with_the_tails(delay):
    # Theorem 6.1 with both lines of eq. 4.5e: the fallbacks are the first steps only (the far
    # start), and the fleet settles within 1 cm of where the own-only constraint leaves it.
    ends = {}
    for tails in (True, False):
        env = parallel_env("formation_lti_3", duration=20.0, delay=delay)
        obs, _ = env.reset(seed=0)
        ctrls = {
            a: make_controller(
                "delayed_drhc", env.agent_spec(a), 0, terminal_set=True, terminal_tails=tails
            )
            for a in env.possible_agents
        }
        failed: dict[str, list[int]] = {a: [] for a in ctrls}
        k = 0
        while env.agents:
            acts = {}
            for a in env.agents:
                before = ctrls[a].solver_failures
                acts[a] = ctrls[a].act(obs[a])
                if ctrls[a].solver_failures > before:
                    failed[a].append(k)
            obs, *_ = env.step(acts)
            k += 1
        for steps in failed.values():
            assert steps == list(range(len(steps))) and len(steps) < 20
        ends[tails] = np.array([obs[a]["state"] - obs[a]["target"] for a in ctrls])
        if tails:
            assert sum(map(len, failed.values())) > 0  # the start is infeasible
    np.testing.assert_allclose(ends[True], ends[False], atol=0.01)
