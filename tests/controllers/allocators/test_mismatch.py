"""``equal`` and ``mismatch`` (Alg. 7.1) as plug-ins: registry, behaviour, budget, the network."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drhc_env
from controllers.allocators.mismatch import MismatchAllocator, choice_forms, first_within_tie
from drhc_env.plugins import PluginError

JITTERY = {"jitter_steps": 2, "initial__jitter": 8.0}
"""bandwidth_3 with 0-2 steps of channel jitter and a spread start (see the reproduction)."""


def _spec(agent: str = "vehicle_1"):
    return drhc_env.parallel_env("bandwidth_3").agent_spec(agent)


def test_registry_builds_both_and_lists_them_on_a_typo():
    assert {"equal", "mismatch"} <= set(drhc_env.allocator_names())
    for name in ("equal", "mismatch"):
        al = drhc_env.make_allocator(name, _spec())
        assert isinstance(al, drhc_env.Allocator) and al.name == name
    with pytest.raises(PluginError, match=r"unknown allocator 'mismatc'.*equal, mismatch"):
        drhc_env.make_allocator("mismatc", _spec())
    with pytest.raises(PluginError, match="max_delay"):
        drhc_env.make_allocator("mismatch", _spec(), max_delay=-1)
    with pytest.raises(PluginError, match="unknown setting"):
        drhc_env.make_allocator("mismatch", _spec(), delay=3)
    with pytest.raises(PluginError, match="at least 4"):
        drhc_env.make_allocator("mismatch", _spec(), max_delay=3)  # (3, 3) breaks 7.37
    with pytest.raises(PluginError, match="no settings"):
        drhc_env.make_allocator("equal", _spec(), x=1)


def test_equal_split_is_eq_7_40():
    al = drhc_env.make_allocator("equal", _spec())
    np.testing.assert_array_equal(al.allocate({}, np.zeros((9, 4))), [0.5, 0.5])


def _obs(k: int, delays: tuple[int, int], dt: float = 1.0) -> dict[str, np.ndarray]:
    return {"time": np.array([k * dt]), "follower_delays": np.array(delays, dtype=float)}


def test_larger_mismatch_gets_the_shorter_delay():
    """Follower 1 holds a plan 8 steps old that is far off, follower 2 one 2 steps old."""
    spec = _spec()
    al = MismatchAllocator()
    al.reset(spec)
    n_h = spec.horizon_steps + 1
    plan_at = {k: np.zeros((n_h, 4)) for k in range(12)}
    for k in range(4):
        plan_at[k] = np.full((n_h, 4), 5.0)  # the old plans disagree with today's by 5 m
    for k in range(11):
        # step k reports the delays of the message sent at k − 1: the channel to follower 1 is
        # slow (8 steps), the one to follower 2 fast (2 steps), as if earlier allocations or the
        # channel had skewed them
        shares = al.allocate(_obs(k, (8, 2)), plan_at[k])
    # at k = 10 follower 1 holds the plan of step 2 (far off), follower 2 the one of step 8
    assert al.book.ages(10) == [8, 2]
    assert al.delays == (3, 6)
    np.testing.assert_allclose(shares, [2 / 3, 1 / 3])
    assert al.counters()["alloc_reallocations"] >= 1


def test_symmetric_fleet_reduces_to_the_equal_split_exactly():
    """Without any asymmetry the ε̄ of both followers coincide: Alg. 7.1 ≡ eq. 7.40."""
    env = drhc_env.parallel_env("bandwidth_3", duration=20.0)
    plain = drhc_env.rollout(env, "delayed_drhc", seed=1)
    env = drhc_env.parallel_env("bandwidth_3", duration=20.0)
    mism = drhc_env.rollout(env, "delayed_drhc", seed=1, allocators="mismatch")
    np.testing.assert_array_equal(mism.states, plain.states)
    assert mism.extra["alloc_reallocations"] == 0
    assert (mism.link_delays == 4).all()
    assert mism.allocator == "mismatch" and plain.allocator is None


@settings(deadline=None, max_examples=40)
@given(
    seed=st.integers(0, 2**32 - 1),
    steps=st.integers(1, 25),
    scale=st.sampled_from([1e-3, 1.0, 1e3]),
    estimate=st.sampled_from(["mean", "as_printed"]),
    propagation=st.sampled_from(["exact", "as_printed"]),
)
def test_allocations_never_violate_eq_7_37(seed, steps, scale, estimate, propagation):
    spec = _spec("vehicle_2")
    al = MismatchAllocator(mismatch_estimate=estimate, propagation=propagation)
    al.reset(spec)
    rng = np.random.default_rng(seed)
    n_h = spec.horizon_steps + 1
    k_bytes, b, dt = spec.packet_bytes, spec.bandwidth, spec.dt
    for k in range(steps):
        obs = _obs(k, tuple(int(d) for d in rng.integers(1, 12, 2)))
        s = al.allocate(obs, rng.normal(0, scale, (n_h, 4)))
        assert s.shape == (spec.max_followers,)
        assert np.all(np.isfinite(s)) and np.all(s >= 0) and s.sum() <= 1.0
        d = [math.ceil(k_bytes / (sj * b * dt) - 1e-9) for sj in s]  # the network's rule
        assert d == list(al.delays)
        assert sum(k_bytes / (dt * dj) for dj in d) <= b * (1 + 1e-12)  # eq. 7.37


def test_chosen_shares_feed_the_network():
    env = drhc_env.parallel_env("bandwidth_3", duration=30.0, **JITTERY)
    obs, _ = env.reset(seed=4)
    ctrls = {a: drhc_env.make_controller("delayed_drhc", env.agent_spec(a)) for a in env.agents}
    allocs = {a: drhc_env.make_allocator("mismatch", env.agent_spec(a)) for a in env.agents}
    skewed = 0
    while env.agents:
        acts = {a: ctrls[a].act(obs[a]) for a in env.agents}
        for a in env.agents:
            acts[a]["alloc"] = allocs[a].allocate(obs[a], acts[a]["plan"])
        obs, *_ = env.step(acts)
        for i, a in enumerate(env.possible_agents):
            links = np.flatnonzero(env.network.sender == i)
            links = links[np.argsort(env.network.follower_slot[links])]
            extra = env.network.delay[links] - np.array(allocs[a].delays)
            assert ((extra >= 0) & (extra <= 2)).all()  # σ_ij plus the channel's jitter
            skewed += len(set(allocs[a].delays)) > 1
    assert skewed > 0
    assert env.network_stats()["alloc_projected"] == 0


def test_mismatch_beats_equal_on_bandwidth_3():
    costs = {}
    for name in ("equal", "mismatch"):
        env = drhc_env.parallel_env("bandwidth_3", duration=30.0, **JITTERY)
        res = drhc_env.rollout(env, "delayed_drhc", seed=4, allocators=name)
        costs[name] = res.metrics["cooperation_cost_mean"]
        assert res.summary()["allocator"] == name
    assert costs["mismatch"] < costs["equal"]


def test_allocator_pickles_mid_episode():
    spec = _spec()
    al = MismatchAllocator()
    al.reset(spec)
    for k in range(6):
        al.allocate(_obs(k, (4, 4)), np.full((spec.horizon_steps + 1, 4), float(k)))
    clone = pickle.loads(pickle.dumps(al))
    rng = np.random.default_rng(0)
    for k in range(6, 30):  # the clone keeps its own plan buffer, delays and choices
        plan = rng.normal(0.0, 3.0, (spec.horizon_steps + 1, 4))
        obs = _obs(k, (int(rng.integers(2, 9)), int(rng.integers(2, 9))))
        np.testing.assert_array_equal(clone.allocate(obs, plan), al.allocate(obs, plan))
        assert clone.delays == al.delays
        np.testing.assert_array_equal(clone.eps_bar, al.eps_bar)


def test_rollout_allocator_forms_and_errors():
    env = drhc_env.parallel_env("bandwidth_3", duration=5.0)
    ref = drhc_env.rollout(env, "delayed_drhc", seed=0, allocators="equal")
    factory = drhc_env.rollout(
        env, "delayed_drhc", seed=0, allocators=lambda a: drhc_env.make_allocator("equal", _spec(a))
    )
    np.testing.assert_array_equal(ref.states, factory.states)
    with pytest.raises(ValueError, match=r"allocators missing for agent\(s\) \['vehicle_3'\]"):
        two = {a: drhc_env.make_allocator("equal", _spec(a)) for a in ("vehicle_1", "vehicle_2")}
        drhc_env.rollout(env, "delayed_drhc", seed=0, allocators=two)
    u_env = drhc_env.parallel_env("bandwidth_3", duration=2.0, action_mode="u")
    with pytest.raises(ValueError, match="action_mode='plan'"):
        drhc_env.rollout(u_env, "delayed_drhc", seed=0, allocators="equal")
    summary = ref.summary()
    assert summary["link_delay_mean"] == 4.0 and summary["link_delay_max"] == 4
    assert ref.alloc_ms.shape == (5, 3)


@pytest.mark.parametrize("scenario", drhc_env.list_scenarios())
def test_builds_for_every_shipped_scenario(scenario):
    """Including the hovercraft, whose bound overflows float64 for long delays (clamped)."""
    env = drhc_env.parallel_env(scenario)
    obs, _ = env.reset(seed=0)
    for a in env.possible_agents:
        spec = env.agent_spec(a)
        al = drhc_env.make_allocator("mismatch", spec)
        s = al.allocate(obs[a], np.tile(obs[a]["state"], (spec.horizon_steps + 1, 1)))
        assert s.shape == (spec.max_followers,) and s.sum() <= 1.0 and (s >= 0).all()
        if spec.followers:
            assert np.all(np.isfinite(al._w)) and len(al._candidates) > 1


def test_same_seed_same_rollout_with_the_allocator():
    runs = []
    for _ in range(2):
        env = drhc_env.parallel_env("bandwidth_3", duration=30.0, **JITTERY)
        runs.append(drhc_env.rollout(env, "delayed_drhc", seed=4, allocators="mismatch"))
    np.testing.assert_array_equal(runs[0].states, runs[1].states)
    np.testing.assert_array_equal(runs[0].link_delays, runs[1].link_delays)
    assert runs[0].network == runs[1].network


def _mismatches(rng: np.random.Generator, n_f: int, n: int, scale: float, kind: str):
    """u = 2ε̄ per follower, (F · n,): random, or shaped so that choices tie exactly."""
    u = rng.normal(0.0, scale, (n_f, n))
    if kind == "one_zero":  # choices differing only in that follower's delay tie exactly
        u[rng.integers(n_f)] = 0.0
    elif kind == "same":  # swapping the two followers' delays ties exactly
        u[:] = u[0]
    elif kind == "opposite":  # the same ε̄′Wε̄ up to sign
        u[1:] = -u[0]
    elif kind == "zero":  # every choice costs 0: the equal split (eq. 7.40) by the tie-break
        u[:] = 0.0
    elif kind == "integers":  # few distinct values: near and exact ties among many choices
        u = np.round(u / scale) * scale
    return u.ravel()


def _path(al: MismatchAllocator, path: str) -> None:
    """Force one per-step path: the unrolled bound (as built for bandwidth_3) or the forms."""
    if path == "unrolled":
        assert al._unrolled is not None  # bandwidth_3's choices are few: the bound is unrolled
    else:
        al._unrolled = None
        assert al._problem.table is not None
        al._forms = choice_forms(al._w, al._problem.table)


@settings(deadline=None, max_examples=60)
@given(
    seed=st.integers(0, 2**32 - 1),
    scale=st.sampled_from([1e-6, 1e-3, 1.0, 1e3]),
    kind=st.sampled_from(["random", "one_zero", "same", "opposite", "zero", "integers"]),
    estimate=st.sampled_from(["mean", "as_printed"]),
    agent=st.sampled_from(["vehicle_1", "vehicle_2"]),
    path=st.sampled_from(["unrolled", "forms"]),
)
def test_fast_paths_choose_as_problem71(seed, scale, kind, estimate, agent, path):
    """The per-step paths pick what Problem71.solve picks from the bound table."""
    al = MismatchAllocator(mismatch_estimate=estimate)
    al.reset(_spec(agent))
    _path(al, path)
    rng = np.random.default_rng(seed)
    for _ in range(20):
        u = _mismatches(rng, al.n_followers, 4, scale, kind)
        assert al.choice(u) == al.table_choice(u)


def test_zero_mismatch_picks_the_equal_split_on_both_paths():
    al = MismatchAllocator()
    al.reset(_spec())
    u = np.zeros(al.n_followers * 4)
    assert al.choice(u) == al.table_choice(u) == al.equal_delays


def test_closed_loop_with_the_unrolled_bound_equals_the_table_path():
    """Whole jittery episodes: the shares of every step are those of Problem71.solve's choice."""
    env = drhc_env.parallel_env("bandwidth_3", duration=30.0, **JITTERY)
    specs = {a: env.agent_spec(a) for a in env.possible_agents}
    ctrls = {a: drhc_env.make_controller("delayed_drhc", s) for a, s in specs.items()}
    fast = {a: MismatchAllocator() for a in specs}
    table = {a: MismatchAllocator() for a in specs}
    steps = skewed = 0
    for seed in (4, 5):
        obs, _ = env.reset(seed=seed)
        for a, s in specs.items():
            fast[a].reset(s)
            table[a].reset(s)
            table[a]._forms = table[a]._unrolled = None  # Problem 7.1 from the table every step
        while env.agents:
            acts = {a: ctrls[a].act(obs[a]) for a in env.agents}
            for a in env.agents:
                shares = fast[a].allocate(obs[a], acts[a]["plan"])
                np.testing.assert_array_equal(shares, table[a].allocate(obs[a], acts[a]["plan"]))
                assert fast[a].delays == table[a].delays
                np.testing.assert_array_equal(fast[a].eps_bar, table[a].eps_bar)
                skewed += len(set(fast[a].delays)) > 1
                acts[a]["alloc"] = shares
            obs, *_ = env.step(acts)
            steps += 1
    assert skewed > 0 and steps > 0


@pytest.mark.parametrize(
    ("first", "expected"), [(1.0 + 1e-14, 0), (1.0 - 1e-14, 0), (1.0 + 3e-12, 2)]
)
def test_forms_break_ties_as_problem71(first, expected):
    """Within 1e-12 relative of the cheapest, the first choice in tie-break order wins."""
    al = MismatchAllocator()
    al.reset(_spec())
    _path(al, "forms")
    assert al._forms is not None
    width = al.n_followers * 4
    n_choices = al._forms.shape[1] // width
    totals = np.full(n_choices, 5.0)
    totals[[0, 2]] = first, 1.0  # choice 2 is the cheapest by a hair (or by more than the tie)
    al._forms = np.zeros_like(al._forms)
    al._forms[0, ::width] = totals  # with u = e_0 the bound of choice t is forms[0, t · width]
    u = np.zeros(width)
    u[0] = 1.0
    assert al.choice(u) == al._problem.choices[expected]
    assert first_within_tie(totals.tolist()) == expected  # the unrolled path's rule


def test_first_within_tie_rejects_what_problem71_rejects():
    assert first_within_tie([3.0, 0.0, 0.0]) == 1  # zero bounds tie exactly: the first
    for bad in ([1.0, -1e-300], [1.0, math.nan], [math.inf, 2.0], [math.nan, 2.0]):
        assert first_within_tie(bad) == -1


def test_reset_for_the_same_spec_starts_a_clean_episode():
    """A second reset with the same spec keeps W(σ) and the unrolled code, not the episode."""
    spec = _spec()
    used, fresh = MismatchAllocator(), MismatchAllocator()
    used.reset(spec)
    unrolled = used._unrolled
    for seed in (0, 1):
        rng = np.random.default_rng(seed)
        used.reset(spec)
        fresh.reset(_spec())  # another spec object: everything rebuilt
        for k in range(25):
            plan = rng.normal(0.0, 3.0, (spec.horizon_steps + 1, 4))
            obs = _obs(k, (int(rng.integers(2, 9)), int(rng.integers(2, 9))))
            np.testing.assert_array_equal(used.allocate(obs, plan), fresh.allocate(obs, plan))
            assert used.delays == fresh.delays
        assert used.counters() == fresh.counters() and used.calls == fresh.calls == 25
    assert used._unrolled is unrolled
