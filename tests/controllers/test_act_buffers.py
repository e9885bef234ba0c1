"""The act path's reused buffers (issue 14): answers are copies, views survive pickling.

``CondensedQP.solve`` writes its two products into per-problem buffers and ``ThetaBuilder.fill``
writes the observation into views of one data vector; neither may leak into what a caller
keeps (an earlier :class:`~controllers.problem.Solution`, a pickled copy). ``tube_drhc`` reads
the fault flags once per step: its eq. 4.2 ages are ``delay_free_ages``'s.
"""

from __future__ import annotations

import pickle

import numpy as np

import drhc_env
from controllers.cost import ThetaBuilder, coupling_pattern
from controllers.drhc import NO_CHANGES, DRHCController
from controllers.qp import CondensedQP
from controllers.tube_drhc import TubeDRHC


def _vehicle(scenario: str = "formation_lti_3", steps: int = 120, **kw: object) -> tuple:
    env = drhc_env.parallel_env(scenario, **kw)
    obs, _ = env.reset(seed=0)
    ctrls = {a: drhc_env.make_controller("delayed_drhc", env.agent_spec(a)) for a in env.agents}
    seen = []
    for _ in range(steps):
        seen.append(obs["vehicle_1"])
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    ctrl = ctrls["vehicle_1"]
    assert isinstance(ctrl, DRHCController)
    return ctrl, seen


def test_a_solution_is_not_overwritten_by_the_next_solve() -> None:
    ctrl, seen = _vehicle()
    first = ctrl._prepare(seen[-2], NO_CHANGES)
    qp = first.problem
    assert isinstance(qp, CondensedQP)
    sol = qp.solve(first.theta.copy(), first.x0)
    assert not sol.constrained
    u, x = sol.u.copy(), sol.x.copy()
    second = ctrl._prepare(seen[-1], NO_CHANGES)
    again = qp.solve(second.theta.copy(), second.x0)
    assert not np.array_equal(again.u, u)  # another answer went through the same buffers
    np.testing.assert_array_equal(sol.u, u)
    np.testing.assert_array_equal(sol.x, x)
    assert not np.shares_memory(sol.u, again.u) and not np.shares_memory(sol.x, again.x)


def test_a_pickled_problem_and_theta_builder_answer_bit_for_bit() -> None:
    ctrl, seen = _vehicle()
    o = seen[-1]
    spec = ctrl._spec
    assert spec is not None
    pattern = coupling_pattern(
        o["leader_mask"], o["leader_ages"], "estimate", spec.horizon_steps, 64
    )
    builder = ThetaBuilder(pattern, "estimate", spec.horizon_steps, spec.model.n, 1)
    args = (o["state"], o["target"], o["leader_plans"], o["leader_offsets"], o["leader_targets"])
    theta = builder.fill(*args, ctrl._free_step).copy()
    twin = pickle.loads(pickle.dumps(builder))
    np.testing.assert_array_equal(twin.fill(*args, ctrl._free_step), theta)
    qp = ctrl.problem_for(pattern, 1)
    assert isinstance(qp, CondensedQP)
    want = qp.solve(theta, o["state"])
    copy = pickle.loads(pickle.dumps(qp))
    got = copy.solve(theta, o["state"])
    np.testing.assert_array_equal(got.u, want.u)
    np.testing.assert_array_equal(got.x, want.x)
    # the copy's buffers are its own: solving with it leaves the original's answer alone
    assert not np.shares_memory(copy._w, qp._w) and np.shares_memory(copy._w_u, copy._w)


def test_tube_view_ages_are_eq_4_2_with_a_fault_source() -> None:
    env = drhc_env.parallel_env("tube_lti_6")
    obs, _ = env.reset(seed=0)
    ctrls = {a: drhc_env.make_controller("tube_drhc", env.agent_spec(a)) for a in env.agents}
    faulty_steps = 0
    for _ in range(80):  # into the fault (vehicle 2 fails at 5 s)
        for a, c in ctrls.items():
            assert isinstance(c, TubeDRHC)
            view = c.tube_view(obs[a])
            want = c.delay_free_ages(obs[a])
            if want is None:
                assert view.ages is None
            else:
                np.testing.assert_array_equal(view.ages, want)
                faulty_steps += bool((want != obs[a]["leader_ages"]).any())
        obs, *_ = env.step({a: ctrls[a].act(obs[a]) for a in env.agents})
    ctrl = next(iter(ctrls.values()))
    assert isinstance(ctrl, TubeDRHC)
    # with the oracle as fault source, faulty leader slots keep their ages, the rest d = 1
    oracle = TubeDRHC(oracle_diagnosis=True)
    oracle.reset(env.agent_spec("vehicle_3"))
    o = dict(obs["vehicle_3"])
    o["fault_flags"] = np.array([0.0, 1.0, 0.0])[: len(o["fault_flags"])]
    view = oracle.tube_view(o)
    assert view.ages is not None
    expect = np.where(o["fault_flags"][1:] > 0.5, o["leader_ages"], 1.0)
    np.testing.assert_array_equal(view.ages, expect)
    assert not view.ages.flags.writeable
