"""Channel effects: the registry, validation and combinations, the legacy keys, ``range_loss``,
and buffers that hold every delay a scenario can produce (DESIGN §8)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import binom

import drhc_env
from drhc_env.network import (
    Channel,
    LinkSet,
    RangeLoss,
    build_effects,
    effect_kinds,
)
from drhc_env.network.effects import FixedDelay
from drhc_env.scenarios import ScenarioError, load_scenario


def _error(**overrides: object) -> str:
    with pytest.raises(ScenarioError) as err:
        load_scenario("formation_lti_3", **overrides)
    return str(err.value)


# -- the registry and bad input ------------------------------------------------------------------
def test_built_in_effects_are_registered_as_plugins() -> None:
    assert {"jitter", "bernoulli_loss", "gilbert_elliott_loss", "range_loss"} <= set(effect_kinds())


def test_an_unknown_effect_lists_the_known_ones() -> None:
    msg = _error(effects=[{"kind": "rain_fade"}])
    assert "network.effects[0]" in msg and "'rain_fade'" in msg
    for kind in effect_kinds():
        assert kind in msg
    assert "kind" in _error(effects=[{"r0": 3.0}])


@pytest.mark.parametrize(
    ("table", "words"),
    [
        ({"kind": "range_loss", "r0": -1.0}, ["range_loss", "r0", "> 0", "-1.0"]),
        ({"kind": "range_loss", "r0": 5.0, "exponent": 0}, ["range_loss", "exponent", "> 0"]),
        ({"kind": "range_loss"}, ["range_loss", "missing", "r0"]),
        ({"kind": "range_loss", "r0": 5.0, "radius": 1}, ["unknown parameter", "'radius'", "r0"]),
        ({"kind": "jitter", "steps": 0}, ["jitter", "steps", "integer >= 1"]),
        ({"kind": "jitter", "steps": 1.5}, ["jitter", "steps"]),
        ({"kind": "bernoulli_loss", "p": 1.5}, ["bernoulli_loss", "p", "[0, 1]", "1.5"]),
        ({"kind": "gilbert_elliott_loss", "p_good_bad": 0.1, "p_bad_good": -1}, ["p_bad_good"]),
    ],
)
def test_a_bad_parameter_names_the_effect_the_key_and_the_range(table, words) -> None:
    msg = _error(effects=[{"kind": "jitter", "steps": 1}, table])
    assert "network.effects[1]" in msg
    for w in words:
        assert w in msg, (w, msg)


def test_effects_that_cannot_be_combined_say_so() -> None:
    msg = _error(effects=[{"kind": "jitter", "steps": 1}, {"kind": "jitter", "steps": 2}])
    assert "'jitter' is given 2 times" in msg
    msg = _error(jitter_steps=2, effects=[{"kind": "jitter", "steps": 1}])
    assert "'jitter' is given 2 times" in msg and "jitter_steps" in msg
    # two radios' range curves compose (a message must survive both)
    load_scenario("formation_lti_3", effects=[{"kind": "range_loss", "r0": 9.0}] * 2)
    assert "array of tables" in _error(effects={"kind": "jitter"})


def test_the_legacy_keys_are_the_same_effects() -> None:
    legacy = drhc_env.parallel_env(
        "formation_lti_3", jitter_steps=2, loss={"kind": "gilbert_elliott", "p_good_bad": 0.2,
                                                  "p_bad_good": 0.4}, duration=4.0,
    )  # fmt: skip
    listed = drhc_env.parallel_env(
        "formation_lti_3",
        effects=[
            {"kind": "jitter", "steps": 2},
            {"kind": "gilbert_elliott_loss", "p_good_bad": 0.2, "p_bad_good": 0.4},
        ],
        duration=4.0,
    )
    assert legacy.config.network.effects == listed.config.network.effects

    def run(env):
        obs, _ = env.reset(seed=5)
        out = []
        while env.agents:
            act = {a: {"u": np.full(2, 1.0), "plan": np.zeros((31, 4))} for a in env.agents}
            obs, *_ = env.step(act)
            out.append(np.concatenate([o["leader_ages"] for o in obs.values()]))
        return np.array(out), env.network_stats()

    ages_a, stats_a = run(legacy)
    ages_b, stats_b = run(listed)
    np.testing.assert_array_equal(ages_a, ages_b)
    assert stats_a == stats_b and stats_a["dropped_loss"] > 0


# -- range_loss ---------------------------------------------------------------------------------
def test_range_loss_probability_against_hand_values() -> None:
    e = RangeLoss(r0=10.0, exponent=2.0)
    p = e.loss_probability(np.array([0.0, 10.0, 20.0, 5.0]))
    np.testing.assert_allclose(p, [0.0, 1 - math.exp(-1), 1 - math.exp(-4), 1 - math.exp(-0.25)])
    sharp = RangeLoss(r0=10.0, exponent=8.0).loss_probability(np.array([9.0, 12.0]))
    assert sharp[0] < 0.4 < 0.9 < sharp[1]  # a large exponent is a sharp edge of the range


@settings(deadline=None, max_examples=10)
@given(r0=st.floats(1.0, 50.0), k=st.floats(0.5, 6.0), seed=st.integers(0, 2**32 - 1))
def test_range_loss_rate_follows_the_distance(r0: float, k: float, seed: int) -> None:
    distances = np.array([0.2, 0.7, 1.0, 1.6, 3.0]) * r0
    links = LinkSet(np.zeros(5, dtype=np.intp), np.arange(1, 6), 6)
    positions = np.zeros((6, 2))
    positions[1:, 0] = distances
    channel = Channel([FixedDelay(1), RangeLoss(r0, k)])
    channel.reset(links, np.random.default_rng(seed))
    steps = 2000
    lost = np.zeros(5)
    for step in range(steps):
        ctx = channel.apply(step, step * 0.1, positions=positions)
        assert ctx.lost is not None
        lost += ctx.lost
    p = -np.expm1(-((distances / r0) ** k))
    # the counts are Binomial(steps, p): an exact interval, since 5 normal σ fail at p ~ 1e-4
    # (one loss in 2000 is then 7 σ off; at k = 6, d = 0.2 r0 it happens in 12 % of the seeds)
    low, high = binom.interval(1 - 1e-7, steps, p)
    assert np.all((low <= lost) & (lost <= high)), (lost, low, high)


def test_range_loss_in_an_env_drops_more_the_farther_apart() -> None:
    def dropped(r0: float, seed: int = 0) -> dict[str, int]:
        env = drhc_env.parallel_env(
            "formation_lti_6", effects=[{"kind": "range_loss", "r0": r0}], duration=3.0
        )
        assert env.network.needs_positions
        env.reset(seed=seed)
        while env.agents:
            env.step({a: {"u": np.zeros(2), "plan": np.zeros((31, 4))} for a in env.agents})
        return env.network_stats()

    near, far = dropped(1e4), dropped(5.0)
    assert near["dropped_loss"] < 0.01 * near["sent"]
    assert far["dropped_loss"] > 0.5 * far["sent"]
    assert dropped(5.0) == far  # the same seed replays every loss
    assert dropped(5.0, seed=1) != far


# -- buffers hold every delay the scenario can produce (DESIGN §8) -----------------------------
def test_a_long_fault_delay_enlarges_the_buffer_and_the_space() -> None:
    env = drhc_env.parallel_env("formation_lti_3", faults=["2@0.1:100"], duration=15.0)
    assert env.network.capacity >= 100
    obs, _ = env.reset(seed=0)
    space = env.observation_space("vehicle_1")
    while env.agents:
        act = {a: {"u": np.zeros(2), "plan": np.zeros((31, 4))} for a in env.agents}
        obs, *_ = env.step(act)
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), a
    stats = env.network_stats()
    assert stats["dropped_overdue"] == 0 and stats["in_flight"] > 0
    assert space["follower_delays"].high.max() == env.network.capacity + 1


def test_a_faulty_vehicle_with_many_followers_gets_its_equal_split_delay() -> None:
    # lattice: the middle vehicle has 6 followers; on the backup each plan gets B/6: the delay
    # of the equal split is what the buffer must hold, whatever max_delay_steps says
    env = drhc_env.parallel_env(
        "lattice_lti", vehicles=19, faults=["10@0.1"], bandwidth=60.0, max_delay_steps=8,
        duration=6.0,
    )  # fmt: skip
    k = env.network.settings.packet_bytes
    n_f = int(env.links.n_followers[9])
    expected = math.ceil(k * n_f / (60.0 * env.dt) - 1e-9)
    assert expected > 8 and env.network.capacity >= expected
    obs, _ = env.reset(seed=0)
    while env.agents:
        act = {a: {"u": np.zeros(2), "plan": np.zeros((31, 4))} for a in env.agents}
        obs, *_ = env.step(act)
        assert all(env.observation_space(a).contains(o) for a, o in obs.items())
    assert env.network_stats()["dropped_overdue"] == 0


def test_a_zero_share_is_overdue_and_reported_inside_the_space() -> None:
    env = drhc_env.parallel_env("bandwidth_3", jitter_steps=2, duration=5.0)
    obs, _ = env.reset(seed=0)
    zero = {"u": np.zeros(2), "plan": np.zeros((9, 4)), "alloc": np.array([0.0, 1.0])}
    while env.agents:
        obs, *_ = env.step(dict.fromkeys(env.agents, zero))
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), (a, o["follower_delays"])
    assert env.network_stats()["dropped_overdue"] > 0
    assert env.network.delay.max() == env.network.capacity + 1


def test_buffers_that_would_exhaust_memory_are_refused_with_the_estimate() -> None:
    with pytest.raises(ScenarioError) as err:
        drhc_env.parallel_env("lattice_lti", vehicles=500, faults=["2@1:100000"])
    msg = str(err.value)
    assert "100,001 steps of plans in flight" in msg and "GB" in msg and "limit" in msg


def test_effects_reach_every_lane_as_independent_copies() -> None:
    env = drhc_env.parallel_env("tube_lti_6", effects=[{"kind": "bernoulli_loss", "p": 0.2}])
    plan, ack = env.network.channel.effects[-1], env.network.ack_channel.effects[-1]
    assert env.diagnosis is not None
    sig = env.diagnosis.signals.channel.effects[-1]
    kind = type(build_effects([{"kind": "bernoulli_loss", "p": 0.2}])[0])
    assert {type(plan), type(ack), type(sig)} == {kind}
    assert plan is not ack and plan is not sig and ack is not sig
