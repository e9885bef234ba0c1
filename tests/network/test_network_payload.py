"""Held-input payloads: a network carrying (x, u) reads back the plans a plan network holds.

The vector env's u-mode network sends each vehicle's (x, u) and rebuilds the held-input plan
x_h = Φ_h x + Γ_h u only where it is read (``drhc_env.network.payload``). These tests check that
every reader returns, bit for bit, what a network fed the whole plans returns (fixed delays on
the ring and the general queue with jitter and loss, a union of fleets included), and that the
rebuilt plans are those of :class:`~drhc_env.held_input.HeldInputPlans`.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import drhc_env
from drhc_env.held_input import HeldInputPlans
from drhc_env.network import FaultSchedule, LinkSettings, LinkTable, Network
from drhc_env.network import payload as payload_module
from drhc_env.network.effects import BernoulliLoss, Jitter
from drhc_env.network.fleets import FleetClock, FleetGenerators
from drhc_env.network.payload import HeldInputPayload
from tests.network.random_networks import random_arcs

N_STEPS = 6  # horizon N of the tests' plans


def _model_and_stepper() -> tuple[object, object]:
    env = drhc_env.parallel_env("formation_lti_6", action_mode="u")
    model = env.model
    return model, model.make_stepper(0.1)


def _payload() -> tuple[HeldInputPayload, HeldInputPlans]:
    model, stepper = _model_and_stepper()
    held = HeldInputPlans(model, stepper, N_STEPS)
    return HeldInputPayload(stepper, model.n, model.m, N_STEPS), held  # type: ignore[attr-defined]


CHUNK = payload_module.CHUNK_ROWS


@pytest.mark.parametrize("rows", [1, 2, 3, CHUNK, CHUNK + 1])
def test_expand_equals_held_input_plans(rows: int) -> None:
    payload, held = _payload()
    rng = np.random.default_rng(rows)
    x, u = rng.normal(size=(rows, 4)) * 30, rng.normal(size=(rows, 2)) * 5
    plans = payload.expand(np.concatenate([x, u], axis=1))
    assert plans.tobytes() == held(x, u).tobytes()  # bit for bit, not merely close
    zero = payload.expand(np.zeros((rows, 6)))
    assert not zero.any() and not np.signbit(zero).any()  # "no plan" is +0, as np.zeros


def test_samples_of_one_age_are_the_plans_samples() -> None:
    payload, _ = _payload()
    rng = np.random.default_rng(0)
    xu = rng.normal(size=(40, 6)) * 20
    xu[::7] = 0.0  # padding rows
    plans = payload.expand(xu)
    zero = ~xu.any(axis=1)
    for h in (0, 1, 3, N_STEPS):
        index = np.where(zero, 0, h)  # padding rows report their own (ignored) index
        got = payload.samples(xu, index, zero)
        assert got.tobytes() == np.ascontiguousarray(plans[:, h]).tobytes()
    mixed = rng.integers(0, N_STEPS + 1, size=40)
    got = payload.samples(xu, mixed, zero)
    assert got.tobytes() == np.ascontiguousarray(plans[np.arange(40), mixed]).tobytes()


def test_fleet_plans_gather_every_fleets_senders() -> None:
    payload, _ = _payload()
    rng = np.random.default_rng(1)
    source = rng.normal(size=(37, 5, 6))  # 37 fleets: chunks that do not divide them
    senders = np.array([1, 5, 0, 4, 5, 5, 2, 3])  # 5 = N_v: a zero plan
    got = payload.fleet_plans(source, senders)
    padded = np.concatenate([payload.expand(source), np.zeros((37, 1, N_STEPS + 1, 4))], axis=1)
    assert got.tobytes() == padded[:, senders].tobytes()
    assert not np.signbit(got[:, senders == 5]).any()


def _pair(
    arcs: np.ndarray, nv: int, delay: int | None, jitter: int, loss: float, fleets: int
) -> tuple[Network, Network]:
    """A plan network and a held-input network over the same links and effects."""
    _, stepper = _model_and_stepper()
    one = LinkTable.from_arcs(arcs, nv)
    links = one.tiled(fleets) if fleets > 1 else one
    clock = FleetClock(fleets) if fleets > 1 else None
    link = LinkSettings(dt=0.1, delay=delay, max_delay=4)
    nets = []
    for payload in (None, HeldInputPayload(stepper, 4, 2, N_STEPS)):
        effects = ([Jitter(jitter)] if jitter else []) + ([BernoulliLoss(loss)] if loss else [])
        faults = FaultSchedule(nv * fleets)
        shape = (N_STEPS + 1, 4)
        nets.append(Network(links, shape, link, faults, effects, clock=clock, payload=payload))
    return nets[0], nets[1]


@settings(deadline=None, max_examples=25)
@given(
    nv=st.integers(2, 5),
    delay=st.one_of(st.none(), st.integers(1, 3)),
    jitter=st.integers(0, 2),
    loss=st.sampled_from([0.0, 0.3]),
    fleets=st.sampled_from([1, 3]),
    seed=st.integers(0, 2**32 - 1),
)
def test_held_input_network_reads_the_plans_a_plan_network_holds(
    nv: int, delay: int | None, jitter: int, loss: float, fleets: int, seed: int
) -> None:
    rng = np.random.default_rng(seed)
    arcs = random_arcs(rng, nv)
    plans_net, xu_net = _pair(arcs, nv, delay, jitter, loss, fleets)
    _, held = _payload()
    for net in (plans_net, xu_net):
        gens = [np.random.default_rng(seed + b) for b in range(fleets)]
        net.reset(gens[0] if fleets == 1 else FleetGenerators(gens, net.links_per_fleet))
    links = plans_net.links
    rows = nv * fleets
    for k in range(12):
        x, u = rng.normal(size=(rows, 4)) * 10, rng.normal(size=(rows, 2))
        plans_net.send(k, held(x, u))
        buffer = xu_net.plan_buffer(k)
        assert buffer is not None
        xu_net.send(k, np.concatenate([x, u], axis=1, out=buffer))
        plans_net.deliver(k + 1)
        xu_net.deliver(k + 1)
        leader = links.leader_link
        want = plans_net.held_plans(leader)
        assert xu_net.held_leader_plans().tobytes() == want.tobytes()
        assert plans_net.held_leader_plans().tobytes() == want.tobytes()
        ages = np.minimum(np.maximum(plans_net.plan_age(k + 1), 0), N_STEPS)
        index = np.where(leader < links.n_links, np.append(ages, 0)[leader], 0)
        samples = plans_net.held_plan_samples(leader, index)
        assert xu_net.held_plan_samples(leader, index).tobytes() == samples.tobytes()
        assert xu_net.held_plan.tobytes() == plans_net.held_plan.tobytes()
        mine, theirs = xu_net.stats(), plans_net.stats()
        assert all(np.array_equal(mine[key], theirs[key]) for key in theirs)
