"""Each diagnoser finds the faulty vehicle within its latency, and refuses graphs it cannot use."""

from __future__ import annotations

import numpy as np
import pytest

import drhc_env
from drhc_env.diagnosis import DiagnosisGraphError, make_diagnoser
from drhc_env.graph import InteractionGraph
from tests.diagnosis.diagnosis_fleets import CASES, END, K0, K1, START, fleet, trace

V = 2  # 0-based: vehicle 3 fails


@pytest.mark.parametrize("directed", [False, True], ids=["undirected_graph", "directed_graph"])
@pytest.mark.parametrize("delay", [5, None], ids=["fixed_delay", "bandwidth_backup"])
@pytest.mark.parametrize(("mode", "kind"), list(CASES))
def test_faulty_vehicle_identified_within_latency(mode, kind, delay, directed):
    if mode == "undirected" and directed:
        directed = False  # the undirected diagnoser symmetrizes anyway: same as the ring
    own_expected, tx, rx, latency = CASES[(mode, kind)]
    fault = {"vehicle": V + 1, "start": START, "end": END, "kind": kind}
    if delay is not None:
        fault["delay"] = delay
    env = fleet(mode, directed, [fault])
    tr = trace(env)
    ident, own, device = tr["identified"], tr["flags"][:, :, 0], tr["device"]
    others = np.arange(env.n_vehicles) != V
    # nothing before the fault, and never anyone else
    assert not ident[:K0].any() and not own[:K0].any()
    assert not ident[:, others].any(), np.argwhere(ident[:, others])
    assert not own[:, others].any()
    # the faulty vehicle is identified one step after the fault starts, until it ends
    assert not ident[K0, V]
    assert ident[K0 + 1 : K1, V].all()
    assert not ident[K1 + 2 :].any()
    if own_expected:
        assert not own[K0 + latency - 1, V] and own[K0 + latency : K1, V].all()
        assert (device[K0 + latency : K1, V] == [tx, rx]).all()
        assert tr["since"][K1 - 1, V, 0] == pytest.approx((K0 + latency) * env.dt)
    else:
        assert not own[:, V].any()
    # the metrics agree: latency 1 step (identification by someone), no false alarm or miss
    m = drhc_env.episode_metrics(env.log)
    assert m["diagnosis_latency_mean"] == pytest.approx(env.dt)
    assert m["diagnosis_false_positives"] == 0
    assert m["diagnosis_false_negatives"] == 0


@pytest.mark.parametrize("mode", ["undirected", "directed"])
def test_v_f_holds_the_faulty_leader_or_all_leaders(mode):
    """§4.1: listeners put the faulty vehicle in V_F^i; the faulty one puts all its leaders."""
    env = fleet(mode, mode == "directed", [{"vehicle": V + 1, "start": START, "kind": "duplex"}])
    tr = trace(env)
    k = K0 + 3
    spec = {a: env.agent_spec(a) for a in env.possible_agents}
    for i, a in enumerate(env.possible_agents):
        leaders = [env.possible_agents.index(b) for b in spec[a].leaders]
        flags = tr["flags"][k, i, 1 : 1 + len(leaders)]
        want = [1.0] * len(leaders) if i == V else [float(j == V) for j in leaders]
        np.testing.assert_array_equal(flags, want, err_msg=a)
        np.testing.assert_array_equal(tr["flags"][K0 - 1, i], 0.0)


def test_undirected_refuses_vehicles_with_one_neighbour():
    with pytest.raises(drhc_env.ScenarioError) as e:  # already when the scenario is read
        drhc_env.load_scenario("formation_lti_6", diagnosis__mode="undirected")
    assert str(e.value).startswith("formation_lti_6.toml: diagnosis.mode:")
    with pytest.raises(drhc_env.ScenarioError) as e:
        drhc_env.parallel_env("formation_lti_6", diagnosis__mode="undirected")
    msg = str(e.value)  # eq. 2.37: vehicles 1, 5 and 6 have a single neighbour
    for v in (1, 5, 6):
        assert f"{v} (N_n = 1)" in msg
    for v in (2, 3, 4):
        assert f"{v} (N_n" not in msg
    assert "extra_edges" in msg


def test_extra_healthy_edges_make_a_graph_diagnosable():
    env = drhc_env.parallel_env(
        "formation_lti_6", diagnosis__mode="undirected", diagnosis__extra_edges=[[1, 3], [5, 6]]
    )
    assert env.diagnosis is not None
    assert (env.diagnosis.diagnoser.listens >= 2).all()


def test_directed_refuses_pure_leaders_and_single_leaders():
    with pytest.raises(drhc_env.ScenarioError) as e:
        drhc_env.parallel_env("hovercraft_6", diagnosis__mode="directed")
    for v in range(1, 7):  # every vehicle of eq. 4.10 has exactly one leader
        assert f"{v} (N_l = 1)" in str(e.value)
    g = InteractionGraph.from_edges(3, [(1, 2), (1, 3), (2, 3)], "directed")
    with pytest.raises(DiagnosisGraphError, match=r"2 \(N_l = 1\), 3 \(N_l = 0\)"):
        make_diagnoser("directed", g)


def test_txrx_needs_two_listeners_for_the_tx_rule():
    # vehicle i follows i+1 and i+2, except that vehicle 1 follows 2 and 4: vehicle 3 then has a
    # single follower (2), vehicle 4 three.
    arcs = [(i, (i + s) % 6 + 1) for i in range(1, 7) for s in (0, 1)]
    arcs[1] = (1, 4)
    g = InteractionGraph.from_edges(6, arcs, "directed")
    make_diagnoser("directed", g)  # N_l = 2 everywhere: the RX part alone would work
    with pytest.raises(DiagnosisGraphError, match=r"N_f >= 2 fails for vehicle\(s\) 3 \(N_f = 1\)"):
        make_diagnoser("txrx", g)


def test_diagnosis_error_is_a_scenario_error_at_construction():
    with pytest.raises(drhc_env.ScenarioError, match=r"diagnosis\.mode"):
        drhc_env.parallel_env("hovercraft_6", diagnosis__mode="txrx")


def test_longer_timeouts_trade_latency_for_fewer_false_alarms():
    lossy = {"loss": {"kind": "bernoulli", "p": 0.2}}
    fault = [{"vehicle": V + 1, "start": START, "kind": "duplex", "delay": 6}]
    alarms, latency = {}, {}
    for timeout in (1, 3):
        env = fleet("undirected", faults=fault, duration=6.0,
                    diagnosis__healthy_timeout_steps=timeout, **lossy)  # fmt: skip
        trace(env, seed=1)
        m = drhc_env.episode_metrics(env.log)
        alarms[timeout] = m["diagnosis_false_positives"]
        clean = fleet("undirected", faults=fault, diagnosis__healthy_timeout_steps=timeout)
        tr = trace(clean)
        latency[timeout] = int(np.argmax(tr["flags"][K0:, V, 0]))
    assert alarms[3] < alarms[1] and alarms[1] > 0
    assert latency == {1: 1, 3: 3}


def test_a_timeout_matched_to_a_slow_channel_keeps_it_healthy():
    env = fleet("txrx", delay=3, diagnosis__healthy_timeout_steps=3)  # acks: 6 steps by default
    tr = trace(env)
    assert not tr["identified"].any() and not tr["flags"].any()
