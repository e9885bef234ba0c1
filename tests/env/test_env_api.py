"""PettingZoo API conformance of every registered scenario, spaces, state and agent specs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pettingzoo
import pytest
from pettingzoo.test import api_test, parallel_api_test
from pettingzoo.utils import parallel_to_aec

import drhc_env
from drhc_env.env import FleetParallelEnv

REGISTERED = sorted(k for k in pettingzoo.parallel_registry if k.startswith("drhc/"))
SCENARIOS = drhc_env.list_scenarios()


def _v(i: int) -> str:
    return f"vehicle_{i}"


def test_nine_scenarios_registered() -> None:
    assert len(REGISTERED) == 9
    assert sorted(drhc_env.env_id(s) for s in SCENARIOS) == REGISTERED


@pytest.mark.parametrize("env_id", REGISTERED)
def test_parallel_api(env_id: str) -> None:
    env = pettingzoo.make("parallel", env_id)
    assert isinstance(env, FleetParallelEnv)
    parallel_api_test(env, num_cycles=60)


# Dict observation/action spaces are by design; api_test only suggests Box/Discrete.
@pytest.mark.filterwarnings("ignore:Observation is not a NumPy array")
@pytest.mark.filterwarnings("ignore:Observation space for each agent probably")
@pytest.mark.filterwarnings("ignore:Action space for each agent probably")
@pytest.mark.parametrize("env_id", REGISTERED)
def test_aec_api(env_id: str) -> None:
    api_test(parallel_to_aec(pettingzoo.make("parallel", env_id)), num_cycles=60)


@pytest.mark.parametrize("env_id", REGISTERED)
def test_random_rollout_observations_in_space(env_id: str) -> None:
    env = pettingzoo.make("parallel", env_id)
    for i, a in enumerate(env.possible_agents):
        env.action_space(a).seed(100 + i)
    obs, infos = env.reset(seed=0)
    assert set(obs) == set(infos) == set(env.possible_agents)
    n_state = env.model.n
    for _ in range(60):
        if not env.agents:
            obs, infos = env.reset()
        for a in env.agents:
            space = env.observation_space(a)
            assert set(obs[a]) == set(space.spaces)
            for key, value in obs[a].items():
                assert isinstance(value, np.ndarray), (a, key)
                assert value.dtype == np.float64, (a, key)
            assert space.contains(obs[a]), (a, {k: v for k, v in obs[a].items()})
            assert obs[a]["state"].shape == (n_state,)
        live = list(env.agents)
        actions = {a: env.action_space(a).sample() for a in live}
        obs, rewards, terms, truncs, infos = env.step(actions)
        for d in (obs, rewards, terms, truncs, infos):
            assert set(d) == set(live)
        for a in live:
            assert isinstance(rewards[a], float)
            assert isinstance(terms[a], bool)
            assert isinstance(truncs[a], bool)
        assert set(env.agents) == {a for a in live if not (terms[a] or truncs[a])}
    env.close()


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_space_identity(scenario: str) -> None:
    for mode in ("plan", "u"):
        env = FleetParallelEnv(scenario, action_mode=mode)
        for a in env.possible_agents:
            assert env.observation_space(a) is env.observation_space(a)
            assert env.action_space(a) is env.action_space(a)
        env.reset(seed=0)
        for a in env.possible_agents:
            # Still the same objects after a reset.
            assert env.observation_space(a) is env.observation_space(a)
            assert env.action_space(a) is env.action_space(a)


def test_metadata() -> None:
    md = FleetParallelEnv.metadata
    for key in ("name", "render_modes", "render_fps", "is_parallelizable"):
        assert key in md
    assert isinstance(md["name"], str) and md["name"]
    assert isinstance(md["render_modes"], list)
    assert "rgb_array" in md["render_modes"]
    assert md["render_fps"] > 0
    assert md["is_parallelizable"] is True
    env = drhc_env.parallel_env("formation_lti_3")
    assert env.render_mode is None
    assert env.metadata["name"] == md["name"]


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_parallel_env_constructor_and_state(scenario: str) -> None:
    env = drhc_env.parallel_env(scenario)
    assert isinstance(env, FleetParallelEnv)
    nv, n = env.n_vehicles, env.model.n
    assert env.possible_agents == [_v(i + 1) for i in range(nv)]
    assert env.agents == []
    obs, _ = env.reset(seed=1)
    assert env.agents == env.possible_agents
    state = env.state()
    assert state.shape == (nv * n,)
    assert state.dtype == np.float64
    np.testing.assert_array_equal(
        state, np.concatenate([obs[a]["state"] for a in env.possible_agents])
    )
    # state() is a copy: mutating it does not touch the env.
    state[:] = 1e9
    assert not np.array_equal(env.state(), state)
    env.step({a: env.action_space(a).sample() for a in env.agents})
    assert env.state().shape == (nv * n,)


# (scenario, leaders as 1-based lists per vehicle, followers as 1-based lists per vehicle)
GRAPHS = {
    # Directed, eq. 4.10: (i, j) = i follows j.
    # Edges (1,2),(2,1),(3,1),(4,2),(5,4),(6,3).
    "hovercraft_6": (
        [[2], [1], [1], [2], [4], [3]],
        [[2, 3], [1, 4], [6], [5], [], []],
    ),
    "tube_hovercraft_6": (
        [[2], [1], [1], [2], [4], [3]],
        [[2, 3], [1, 4], [6], [5], [], []],
    ),
    # Directed {(1,2),(1,3),(2,3),(2,4),(3,6),(4,5),(5,6)}.
    "tube_lti_6": (
        [[2, 3], [3, 4], [6], [5], [6], []],
        [[], [1], [1, 2], [2], [4], [3, 5]],
    ),
    # Undirected triangle: every vehicle has the two others as leaders and followers.
    "formation_lti_3": ([[2, 3], [1, 3], [1, 2]], [[2, 3], [1, 3], [1, 2]]),
    "bandwidth_3": ([[2, 3], [1, 3], [1, 2]], [[2, 3], [1, 3], [1, 2]]),
    # Undirected {(1,2),(2,3),(2,4),(4,5),(6,3)}.
    "formation_lti_6": (
        [[2], [1, 3, 4], [2, 6], [2, 5], [4], [3]],
        [[2], [1, 3, 4], [2, 6], [2, 5], [4], [3]],
    ),
    # Neighbours are all others.
    "crossing_3": ([[2, 3], [1, 3], [1, 2]], [[2, 3], [1, 3], [1, 2]]),
    "crossing_6": (
        [[j for j in range(1, 7) if j != i] for i in range(1, 7)],
        [[j for j in range(1, 7) if j != i] for i in range(1, 7)],
    ),
}


@pytest.mark.parametrize("scenario", sorted(GRAPHS))
def test_agent_spec_graph(scenario: str) -> None:
    leaders, followers = GRAPHS[scenario]
    env = drhc_env.parallel_env(scenario)
    assert env.n_vehicles == len(leaders)
    for i, a in enumerate(env.possible_agents):
        spec = env.agent_spec(a)
        assert spec.agent == a
        assert spec.index == i
        assert spec.n_vehicles == env.n_vehicles
        assert set(spec.leaders) == {_v(j) for j in leaders[i]}, a
        assert len(spec.leaders) == len(leaders[i])
        assert set(spec.followers) == {_v(j) for j in followers[i]}, a
        assert len(spec.followers) == len(followers[i])
        assert a not in spec.leaders
        assert spec.max_leaders == max(len(x) for x in leaders)
        assert spec.max_followers == max(len(x) for x in followers)
    # Leaders and followers are consistent with each other.
    for a in env.possible_agents:
        for lead in env.agent_spec(a).leaders:
            assert a in env.agent_spec(lead).followers


def test_hovercraft_vehicle_3_follows_vehicle_1() -> None:
    env = drhc_env.parallel_env("hovercraft_6")
    assert env.agent_spec("vehicle_3").leaders == ("vehicle_1",)
    assert env.agent_spec("vehicle_5").followers == ()
    assert env.agent_spec("vehicle_1").leaders == ("vehicle_2",)


def test_formation_lti_3_two_leaders_each() -> None:
    env = drhc_env.parallel_env("formation_lti_3")
    for a in env.possible_agents:
        spec = env.agent_spec(a)
        assert len(spec.leaders) == 2
        assert spec.leader_offsets.shape == (2, env.model.n)


@pytest.mark.parametrize("scenario", SCENARIOS)
def test_agent_spec_leader_offsets(scenario: str) -> None:
    env = drhc_env.parallel_env(scenario)
    slots = np.asarray(env.config.formation.slots, dtype=float)
    pos = list(env.model.position_index)
    other = [c for c in range(env.model.n) if c not in pos]
    obs, _ = env.reset(seed=0)
    for i, a in enumerate(env.possible_agents):
        spec = env.agent_spec(a)
        assert spec.leader_offsets.shape == (len(spec.leaders), env.model.n)
        for s, lead in enumerate(spec.leaders):
            j = env.possible_agents.index(lead)
            np.testing.assert_allclose(
                spec.leader_offsets[s][pos], slots[i] - slots[j], rtol=0, atol=1e-12
            )
            np.testing.assert_array_equal(spec.leader_offsets[s][other], 0.0)
        # The observation carries the same offsets in the same slot order, padded with zeros.
        lo = obs[a]["leader_offsets"]
        nl = len(spec.leaders)
        np.testing.assert_array_equal(lo[:nl], spec.leader_offsets)
        np.testing.assert_array_equal(lo[nl:], 0.0)


@pytest.mark.parametrize("scenario", ["formation_lti_3", "hovercraft_6", "tube_lti_6"])
def test_agent_spec_costs_and_timing(scenario: str) -> None:
    env = drhc_env.parallel_env(scenario)
    cfg = env.config
    for a in env.possible_agents:
        spec = env.agent_spec(a)
        assert spec.model is env.model or spec.model.name == env.model.name
        assert spec.dt == env.dt
        assert spec.horizon_steps == env.horizon_steps
        assert spec.horizon == pytest.approx(env.horizon_steps * env.dt)
        np.testing.assert_array_equal(spec.Q, cfg.costs.Q)
        np.testing.assert_array_equal(spec.R, cfg.costs.R)
        np.testing.assert_array_equal(spec.S, cfg.costs.S)
        assert spec.Q.shape == spec.S.shape == (env.model.n, env.model.n)
        assert spec.R.shape == (env.model.m, env.model.m)


def test_agent_spec_unknown_agent() -> None:
    env = drhc_env.parallel_env("formation_lti_3")
    with pytest.raises(ValueError, match="vehicle_9"):
        env.agent_spec("vehicle_9")
    with pytest.raises(ValueError):
        env.agent_spec("")
    for space in (env.observation_space, env.action_space):  # KeyError, as a mapping would
        with pytest.raises(KeyError, match=r"unknown agent 'vehicle_9'; agents: \['vehicle_1'"):
            space("vehicle_9")


def test_state_and_render_before_reset_say_so() -> None:
    env = drhc_env.parallel_env("formation_lti_3", render_mode="rgb_array")
    for call, name in ((env.state, "state"), (env.render, "render")):
        with pytest.raises(RuntimeError, match=rf"{name}\(\) needs an episode: call reset\(\)"):
            call()
    env.reset(seed=0)
    assert env.state().shape == (12,) and env.render().shape[2] == 3


@pytest.mark.parametrize("scenario", ["formation_lti_3", "hovercraft_6", "tube_lti_6"])
def test_observation_leader_slots_follow_spec(scenario: str) -> None:
    """With healthy 1-step links, each leader slot holds that leader's previous broadcast."""
    env = drhc_env.parallel_env(scenario)
    obs, _ = env.reset(seed=3)
    for a in env.agents:
        np.testing.assert_array_equal(obs[a]["leader_mask"], 0.0)
    rng = np.random.default_rng(0)
    h, n = env.horizon_steps + 1, env.model.n
    for _ in range(3):
        actions = {
            a: {"u": np.zeros(env.model.m), "plan": rng.normal(size=(h, n))} for a in env.agents
        }
        obs, *_ = env.step(actions)
        for a in env.possible_agents:
            spec = env.agent_spec(a)
            nl = len(spec.leaders)
            np.testing.assert_array_equal(obs[a]["leader_mask"][:nl], 1.0)
            np.testing.assert_array_equal(obs[a]["leader_mask"][nl:], 0.0)
            np.testing.assert_array_equal(obs[a]["leader_ages"][:nl], 1.0)
            for s, lead in enumerate(spec.leaders):
                np.testing.assert_array_equal(obs[a]["leader_plans"][s], actions[lead]["plan"])
            np.testing.assert_array_equal(obs[a]["leader_plans"][nl:], 0.0)
            assert obs[a]["time"][0] == pytest.approx(env.k * env.dt)


def test_config_from_a_user_file_takes_overrides(tmp_path: Path) -> None:
    """A ScenarioConfig loaded from the user's own TOML file keeps its table under overrides."""
    src = Path(drhc_env.__file__).parent / "scenarios" / "data" / "formation_lti_3.toml"
    path = tmp_path / "my_fleet.toml"
    path.write_text(src.read_text().replace('name = "formation_lti_3"', 'name = "my_fleet"'))
    cfg = drhc_env.load_scenario(path)
    env = drhc_env.parallel_env(cfg, delay=7, duration=2.0)
    assert env.config.name == "my_fleet"
    assert env.config.network.delay == 7 and env.max_steps == 20
    assert drhc_env.parallel_env(cfg).config is cfg  # no overrides: the config as given
