"""The vector env's broadcast plans in u-mode: rebuilt from (x, u) on read, the single env's."""

from __future__ import annotations

import numpy as np

import drhc_env


def test_u_mode_broadcast_plans_are_each_fleets_single_env_plans() -> None:
    fleets, scenario = 3, "formation_lti_6"
    venv = drhc_env.vector_env(scenario, num_fleets=fleets, max_cycles=20)
    envs = [drhc_env.parallel_env(scenario, action_mode="u", max_cycles=20) for _ in range(fleets)]
    venv.reset(seed=5)
    for b, env in enumerate(envs):
        env.reset(seed=5 + b)
    agents = envs[0].possible_agents
    rng = np.random.default_rng(0)
    for k in range(6):
        u = rng.uniform(0.0, 3.0, size=(fleets, len(agents), venv.model.m))
        obs, *_ = venv.step(u)
        for b, env in enumerate(envs):
            single, *_ = env.step({a: u[b, i] for i, a in enumerate(agents)})
            assert (
                obs["leader_plans"][b].tobytes()
                == np.stack([single[a]["leader_plans"] for a in agents]).tobytes()
            )
        if k % 2:  # read on some steps only: what is read is always the last step's plans
            plans = venv.broadcast_plans
            assert plans.shape == (fleets, len(agents), *venv.plan_shape)
            assert not plans.flags.writeable
            for b, env in enumerate(envs):
                assert plans[b].tobytes() == np.ascontiguousarray(env.broadcast_plans).tobytes()
            assert venv.broadcast_plans.tobytes() == plans.tobytes()  # the same on a second read
