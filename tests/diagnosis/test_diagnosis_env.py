"""The diagnosis in the env: observation keys, spaces, determinism, pickling, properties."""

from __future__ import annotations

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drhc_env
from tests.diagnosis.diagnosis_fleets import CASES, N, fleet, trace


def test_keys_only_with_a_diagnoser_and_inside_the_space():
    off = drhc_env.parallel_env("formation_lti_3")
    obs, _ = off.reset(seed=0)
    assert "diagnosed_faults" not in obs["vehicle_1"] and off.diagnosis is None
    env = drhc_env.parallel_env("tube_lti_6", action_mode="u")
    obs, _ = env.reset(seed=0)
    for a in env.agents:
        space = env.observation_space(a)
        assert space.contains(obs[a])
        assert obs[a]["diagnosed_faults"].shape == (1 + env.agent_spec(a).max_leaders,)
        assert obs[a]["diagnosed_device"].shape == (2,)
        assert "fault_flags" in obs[a]  # the ground truth stays, for oracles
    zero = {a: np.zeros(2) for a in env.agents}
    for _ in range(60):  # past the fault at 5 s
        obs, *_ = env.step(zero)
    for a in env.agents:
        assert env.observation_space(a).contains(obs[a])
    assert obs["vehicle_2"]["diagnosed_faults"][0] == 1.0
    assert obs["vehicle_2"]["diagnosed_since"][0] == pytest.approx(5.1)
    np.testing.assert_array_equal(obs["vehicle_2"]["fault_flags"][0], 1.0)


def test_same_seed_same_diagnosis_with_loss_and_jitter():
    def run(seed):
        env = fleet("txrx", faults=[{"vehicle": 2, "start": 1.0, "kind": "tx"}],
                    loss={"kind": "bernoulli", "p": 0.2}, jitter_steps=1)  # fmt: skip
        tr = trace(env, seed)
        return tr, drhc_env.episode_metrics(env.log)

    (a, ma), (b, mb), (c, _) = run(3), run(3), run(4)
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
    np.testing.assert_equal(ma, mb)  # (NaN-aware)
    assert ma["diagnosis_false_positives"] > 0  # lost and late Healthy signals raise alarms
    assert any(not np.array_equal(a[k], c[k]) for k in a)


def test_pickle_mid_episode_continues_identically():
    env = fleet("undirected", faults=[{"vehicle": 4, "start": 0.5, "end": 1.5, "delay": 4}],
                loss={"kind": "bernoulli", "p": 0.1})  # fmt: skip
    env.reset(seed=5)
    zero = {a: np.zeros(2) for a in env.agents}
    for _ in range(8):
        env.step(zero)
    twin = pickle.loads(pickle.dumps(env))
    for _ in range(12):
        o1, *_ = env.step(zero)
        o2, *_ = twin.step(zero)
        for a in o1:
            np.testing.assert_array_equal(o1[a]["diagnosed_faults"], o2[a]["diagnosed_faults"])
            np.testing.assert_array_equal(o1[a]["diagnosed_since"], o2[a]["diagnosed_since"])


def test_fixed_delays_settle_and_stay_healthy():
    env = fleet("txrx", duration=5.0, delay=1)
    tr = trace(env)
    assert env.diagnosis.signals.static
    assert not tr["flags"].any() and not tr["identified"].any()
    slow = fleet("undirected", duration=2.0, delay=3)
    tr = trace(slow)  # a uniformly slow channel: every vehicle concludes its own device failed
    assert tr["flags"][1:, :, 0].all()
    assert drhc_env.episode_metrics(slow.log)["diagnosis_false_positives"] == N


@st.composite
def graphs(draw):
    """Random undirected graphs on 4-7 vehicles in which every vehicle has >= 2 neighbours."""
    n = draw(st.integers(4, 7))
    edges = {(i, (i + 1) % n) for i in range(n)}  # a ring guarantees N_n >= 2
    extra = draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1)), max_size=6))
    edges |= {(i, j) for i, j in extra if i != j}
    return n, sorted([i + 1, j + 1] for i, j in edges)


def _env(n, edges, mode, faults=(), seed_loss=False):
    return drhc_env.parallel_env(
        "lattice_lti", vehicles=n, action_mode="u", graph__kind="undirected", graph__edges=edges,
        diagnosis__mode=mode, faults=list(faults), duration=2.0,
    )  # fmt: skip


@settings(max_examples=15, deadline=None)
@given(graphs(), st.sampled_from(["undirected", "directed", "txrx"]), st.integers(0, 2**16))
def test_no_false_positive_on_a_fault_free_network(graph, mode, seed):
    n, edges = graph
    env = _env(n, edges, mode)
    tr = trace(env, seed)
    assert not tr["identified"].any() and not tr["flags"].any()
    assert drhc_env.episode_metrics(env.log)["diagnosis_false_positives"] == 0


@settings(max_examples=25, deadline=None)
@given(graphs(), st.sampled_from(sorted(CASES)), st.data())
def test_a_single_fault_is_found_within_its_latency(graph, case, data):
    """Any graph with N_n >= 2, any diagnoser, any fault kind: the table of the rule tests."""
    n, edges = graph
    mode, kind = case
    own_expected, tx, rx, latency = CASES[case]
    v = data.draw(st.integers(1, n))
    start = data.draw(st.sampled_from([0.3, 0.5, 1.0]))
    fault = {"vehicle": v, "start": start, "kind": kind, "delay": data.draw(st.integers(2, 6))}
    env = _env(n, edges, mode, [fault])
    tr = trace(env)
    k0 = round(start / env.dt)
    assert tr["identified"][k0 + 1 :, v - 1].all() and not tr["identified"][: k0 + 1].any()
    assert not np.delete(tr["identified"], v - 1, axis=1).any()
    own = tr["flags"][:, v - 1, 0]
    if own_expected:
        assert own[k0 + latency :].all() and not own[: k0 + latency].any()
        assert (tr["device"][k0 + latency :, v - 1] == [tx, rx]).all()
    else:
        assert not own.any()
    m = drhc_env.episode_metrics(env.log)
    assert m["diagnosis_latency_max"] == pytest.approx(env.dt)
    assert m["diagnosis_false_positives"] == 0 and m["diagnosis_false_negatives"] == 0


@pytest.mark.parametrize("mode", ["undirected", "txrx"])
def test_cached_beliefs_equal_a_recomputation_every_step(mode):
    """The layer reuses beliefs while the signal ages do not change; check it against the rules
    applied afresh to the ages at every step (faults starting and ending, lossy links)."""
    faults = [{"vehicle": 2, "start": 0.5, "end": 1.2, "kind": "tx", "delay": 4},
              {"vehicle": 5, "start": 1.5, "kind": "duplex"}]  # fmt: skip
    env = fleet(mode, faults=faults, loss={"kind": "bernoulli", "p": 0.05})
    obs, _ = env.reset(seed=2)
    layer, zero = env.diagnosis, np.zeros(2)
    d, sig = layer.diagnoser, layer.signals
    while env.agents:
        k = env.k
        fresh = d.update(k, sig.healthy_age(k), sig.ack_age(k) if d.uses_acks else None)
        got = np.array([obs[a]["diagnosed_faults"][0] for a in env.possible_agents])
        np.testing.assert_array_equal(got, fresh.own, err_msg=f"step {k}")
        obs, *_ = env.step(dict.fromkeys(env.agents, zero))


def test_fixed_delay_shortcut_equals_the_queues():
    """No faults, fixed delays: signal ages in closed form; a zero-loss model forces the queues."""
    fast = fleet("txrx", delay=2, diagnosis__healthy_timeout_steps=2)
    slow = fleet("txrx", delay=2, diagnosis__healthy_timeout_steps=2,
                 loss={"kind": "bernoulli", "p": 0.0})  # fmt: skip
    assert fast.diagnosis.signals.static and not slow.diagnosis.signals.static
    a, b = trace(fast), trace(slow)
    assert not a["identified"].any()  # Healthy 2 steps out, acknowledgment 2 back: in time
    for key in a:
        np.testing.assert_array_equal(a[key], b[key])
