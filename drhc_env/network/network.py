"""The fleet's network: plans travel leader → follower with delays, loss and faults (DESIGN §3).

Per step k the :class:`Network`

1. runs the plans' :class:`~drhc_env.network.channel.Channel` over its links: the base channel
   sets each delay (d = 1 on the healthy high-performance channel, or a fixed override; on a
   bandwidth-limited link d_ij = ⌈τ_ij/δ⌉ with τ_ij = K_ij / B_ij and B_ij = s_ij B the sender's
   share for that follower, eqs. 7.37–7.40), device faults move degraded links onto the backup
   channel, and the scenario's channel effects (jitter, loss, …) follow in order;
2. sends every vehicle's plan to its followers;
3. delivers at k + 1 everything due, keeping the newest plan per link with its age.

Each delivered plan packet is acknowledged over the reverse link, whose channel is the base delay
of 1 step, the device faults (2 steps on a backup without a fixed delay: acknowledgments are tiny)
and the scenario's loss effects; ``ack_age`` is the age, at the sender, of the newest
acknowledged packet (2 steps on healthy links). The separate Healthy and Acknowledgment signals of
the diagnosers (§3.2) are in :mod:`drhc_env.network.signals`; their bytes may reduce the plans'
bandwidth (``signal_rate``).

The buffers hold every delay the channel can produce (:attr:`Network.capacity`): the scenario's
``max_delay_steps``, raised to the largest fixed, fault or equal-split delay, plus the jitter. A
share so small that its delay exceeds the capacity (an allocator's choice; a zero share) makes
the message overdue: it is dropped and counted, and its link reports ``capacity + 1``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from drhc_env.arrays import filled
from drhc_env.network.bandwidth import BandwidthModel
from drhc_env.network.channel import Channel
from drhc_env.network.effects import (
    BandwidthDelay,
    ChannelContext,
    ChannelEffect,
    DeviceFaults,
    FixedDelay,
    LinkSet,
)
from drhc_env.network.faults import FaultTimeline
from drhc_env.network.fleets import FleetClock, fleet_counts
from drhc_env.network.lane import NONE, MessageLane
from drhc_env.network.links import LinkTable
from drhc_env.network.payload import HeldInputPayload, PlanPayload

ACK_BACKUP_DELAY = 2
"""Steps an acknowledgment takes on a backup channel without a fixed delay (one more than on a
healthy link, enough for the two-step rule of §3.2.3.2 to notice)."""


@dataclass(frozen=True)
class LinkSettings:
    """Channel parameters the network needs (validated by the scenario layer).

    Attributes:
        dt: Sampling time δ in s.
        channel: ``"high_performance"`` (healthy links deliver after ``delay`` steps) or
            ``"bandwidth"`` (every link's delay follows from the bandwidth split).
        delay: Fixed delay in steps of healthy links, or ``None`` (1 step on the
            high-performance channel, the bandwidth model on a ``"bandwidth"`` channel).
        packet_bytes: Plan packet size K_ij in bytes.
        bandwidth: Bandwidth B in bytes/s of each vehicle's bandwidth-limited/backup channel.
        max_delay: Smallest buffer in steps before jitter; the network raises it to the largest
            delay the channel can produce (see :attr:`Network.capacity`).
    """

    dt: float
    channel: str = "high_performance"
    delay: int | None = None
    packet_bytes: float = 1000.0
    bandwidth: float = 500.0
    max_delay: int = 64


class Network:
    """Links, in-flight messages and the newest plan each follower holds of each leader.

    Args:
        links: The fleet's link table (shared, read-only).
        plan_shape: Shape (N + 1, n) of a plan.
        settings: Channel parameters.
        faults: Device-fault schedule.
        effects: The scenario's channel effects after the base channel and the faults, in
            order (jitter, loss, …); each lane gets its own copies.
        ack_effects: The effects of the acknowledgment lane after its base delay and faults
            (default: fresh copies of the ``"loss"`` effects of ``effects``).
        force_general: Always use the general message queue, even where delays are fixed
            (for testing the fast path against it).
        signal_rate: Bytes/s per vehicle taken by the diagnosis signals on bandwidth-limited
            links (:mod:`drhc_env.network.signals`); plans share what is left, B − rate.
        clock: For a union of fleets (:mod:`drhc_env.network.fleets`, ``links`` a
            :meth:`LinkTable.tiled` table, ``faults`` a :class:`FleetFaultSchedule`): the
            fleets' episode starts. Counters are then (B,) arrays, one per fleet, fleets reset
            on their own (:meth:`reset_fleets`), and a fleet's messages never reach it across
            its reset.
        payload: What travels for a plan (:mod:`drhc_env.network.payload`; default: the plan
            itself). :meth:`plan_buffer` and :meth:`send` take payload rows; the ``held_*``
            readers return plans.
    """

    def __init__(
        self,
        links: LinkTable,
        plan_shape: tuple[int, int],
        settings: LinkSettings,
        faults: FaultTimeline,
        effects: Sequence[ChannelEffect] = (),
        ack_effects: Sequence[ChannelEffect] | None = None,
        force_general: bool = False,
        signal_rate: np.ndarray | None = None,
        clock: FleetClock | None = None,
        payload: PlanPayload | None = None,
    ) -> None:
        self.links = links
        self.payload = PlanPayload(plan_shape) if payload is None else payload
        self._stored = self.payload.shape  # one payload row
        self.clock = clock
        self.n_fleets = 1 if clock is None else clock.n_fleets
        self._lane_fleets = None if clock is None else clock.n_fleets  # (B,) counters
        self.links_per_fleet = links.n_links // self.n_fleets
        self.settings = settings
        self.faults = faults
        self.n_vehicles = links.n_vehicles
        self.receiver = links.receiver
        self.sender = links.sender
        self.n_links = links.n_links
        self.plan_shape = plan_shape
        self.follower_slot = links.follower_slot
        self.n_followers = links.n_followers
        self.max_followers = int(links.n_followers.max(initial=0))
        # eq. 7.40: B / N_f for each follower slot in use
        self.equal_shares = links.follower_mask / np.maximum(links.n_followers, 1)[:, None]
        self.bandwidth_model = bw = BandwidthModel(
            settings.packet_bytes, settings.bandwidth, settings.dt, links.n_followers, signal_rate
        )
        self.channel, self.ack_channel = plan_channels(
            settings, bw, links.follower_slot, faults, self._backup_delay, effects, ack_effects
        )
        """The plans' channel (base delay, device faults, then the scenario's effects) and the
        acknowledgments' (over the reverse links)."""
        self.capacity = channel_capacity(self.channel, self.ack_channel, settings.max_delay)
        """Largest delay in steps the buffers hold; longer ones are overdue (dropped, counted)."""
        bw.overdue = self.capacity + 1
        base = self.channel.effects[0]
        self.force_general = force_general
        # Both depend only on the configuration: decide once which fast paths apply.
        self._ideal_acks = self.ack_channel.static
        self._static = self._static_delays(base)
        # Plans wait in the ring until delivered: fixed delays need only their largest + 1 rows.
        self._ring_rows = self.capacity + 1 if self._static is None else int(self._static.max()) + 1
        self.needs_positions = self.channel.needs_positions or self.ack_channel.needs_positions
        """Whether :meth:`send` and :meth:`deliver` need the vehicles' positions."""
        self._reverse = LinkSet.reverse_of(links)
        per = self.n_vehicles // self.n_fleets  # fleet 0's leader slots: every fleet's, shifted
        first = links.leader_link[:per]
        senders = np.where(first < self.n_links, links.sender_padded[first], per)
        self._leader_senders = senders.ravel().astype(np.intp)
        self._leader_rows: dict[int, np.ndarray] = {}  # see held_leader_plans
        self._all_links = np.ones(self.n_links, dtype=bool)
        self._ring: np.ndarray = np.zeros((0,))  # sized by reset
        self.reset(np.random.default_rng(0))

    def reset(self, rng: Any) -> None:
        """Empty every queue and start a new episode drawing from ``rng``.

        ``rng``: the episode's ``numpy.random.Generator``, or for a union of fleets a
        :class:`~drhc_env.network.fleets.FleetGenerators` of the fleets' generators.
        """
        self.rng = rng
        self.plans = MessageLane(self.n_links, self.capacity, self._lane_fleets)
        self.acks = MessageLane(self.n_links, self.capacity, self._lane_fleets)
        size = self.plans.size
        # One more row than the ring uses: never written, it reads as "no plan" (padding link).
        ring_shape = (self._ring_rows + 1, self.n_vehicles, *self._stored)
        if self._ring.shape != ring_shape:
            # Rows are read only where _ring_step says they were written this episode, so the
            # ring is allocated once and reused across episodes.
            self._ring = np.zeros(ring_shape)
            self._ring_views()
        self._ack_value = filled((size, self.n_links), NONE, np.int64)
        # Index n_links of the *_ext arrays is a padding slot that never holds anything.
        self._held_ext = np.zeros((self.n_links + 1, *self._stored))
        # With fixed delays every held plan is still in the ring: then _in_ring is set and
        # _ring_index holds per link (and the padding link) the flat ring row it is in;
        # otherwise _held_ext holds them (see held_plan).
        self._in_ring = False
        self._ring_index = np.zeros(self.n_links + 1, dtype=np.intp)
        self._ring_index[-1] = self._ring_rows * self.n_vehicles  # the zero row
        self._held_index = self._ring_index[: self.n_links]
        self.acked_ext = filled(self.n_links + 1, NONE, np.int64)
        self.acked_sent = self.acked_ext[: self.n_links]
        self._held_before = filled(self.n_links, NONE, np.int64)
        self.settle_step: int | None = None
        """With fixed delays: the step from which plan ages and acknowledgments stay constant."""
        self.delay_ext = np.zeros(self.n_links + 1, dtype=np.int64)
        """Per link the delay of the message sent last (0 in the padding slot n_links)."""
        self.delay = self.delay_ext[: self.n_links]
        self.delay[:] = 1
        self._last_sent = NONE
        self._run_start = 0
        self._ring_step = filled(self._ring_rows, NONE, np.int64)  # send step of each ring row
        if self._static is not None:
            self.delay[:] = self._static
            self._static_max = int(self._static.max(initial=0))
            self._static_min = int(self._static.min())
            self.settle_step = self._static_max + 1
        self.shares = self.equal_shares.copy()
        self.bandwidth_used: np.ndarray = np.zeros(self.n_vehicles)
        self.channel.reset(self.links, rng)
        self.ack_channel.reset(self._reverse, rng)
        self.step_index = 0
        self._delivered_step = 0

    def reset_fleets(self, fleets: np.ndarray, rngs: Sequence[np.random.Generator]) -> None:
        """Start new episodes of ``fleets`` (bool (B,)) of a union at the clock's current start.

        Their links forget what they held, acknowledged and had in flight, their counters and
        shares start again, and their effects draw from ``rngs`` (one generator per reset
        fleet, in fleet order) — as :meth:`reset` does for a single fleet. Call it after
        ``clock.restart``.
        """
        assert self.clock is not None, "reset_fleets() is for a union of fleets"
        links = np.repeat(fleets, self.links_per_fleet)
        vehicles = np.repeat(fleets, self.n_vehicles // self.n_fleets)
        self.plans.clear_fleets(fleets)
        self.acks.clear_fleets(fleets)
        self._ack_value[:, links] = NONE
        self._settle_held()
        self._held_ext[: self.n_links][links] = 0.0
        self.acked_sent[links] = NONE
        self._held_before[links] = NONE
        self.delay[links] = 1 if self._static is None else self._static[links]
        self.shares[vehicles] = self.equal_shares[vehicles]
        self.bandwidth_used = np.where(vehicles, 0.0, self.bandwidth_used)
        generators = self.rng.generators
        for b, g in zip(np.flatnonzero(fleets).tolist(), rngs, strict=True):
            generators[b] = g
        self.channel.reset_links(links)
        self.ack_channel.reset_links(links)

    def _backup_delay(self, ctx: ChannelContext) -> np.ndarray:
        """Plans on a backup without a fixed delay: the bandwidth model (eqs. 7.37–7.40)."""
        assert ctx.shares is not None
        return self.bandwidth_model.link_delays(ctx.shares, self.sender, self.follower_slot)

    def _static_delays(self, base: ChannelEffect) -> np.ndarray | None:
        """Per-link delays when they can never change, else ``None``.

        They are fixed when every effect of both lanes is static (no faults, jitter, loss or
        bandwidth-dependent delays).
        """
        if not (self.channel.static and self._ideal_acks) or self.n_links == 0:
            return None
        if self.force_general or not isinstance(base, FixedDelay):
            return None
        return np.full(self.n_links, base.steps, dtype=np.int64)

    # -- one step -----------------------------------------------------------------------------
    def _ring_views(self) -> None:
        """The ring's flat rows and one view per slot (what :meth:`plan_buffer` hands out)."""
        self._ring_flat = self._ring.reshape(len(self._ring) * self.n_vehicles, -1)
        self._slot_views: list[np.ndarray] = list(self._ring[: self._ring_rows])

    def plan_buffer(self, step: int) -> np.ndarray | None:
        """Where the payloads sent at ``step`` go, (N_v, *payload shape), to write them in place.

        Plans computed into this array and then passed to :meth:`send` are not copied again;
        ``None`` when there is nothing to send (no links). Valid until that :meth:`send`.
        """
        if self.n_links == 0:
            return None
        if self._in_ring and step != self._delivered_step:
            self._settle_held()  # off the deliver-then-send rhythm: the row may be a held plan
        return self._slot_views[step % self._ring_rows]

    def send(
        self,
        step: int,
        plans: np.ndarray,
        shares: np.ndarray | None = None,
        positions: np.ndarray | None = None,
    ) -> None:
        """Send every vehicle's plan (array (N_v, N + 1, n)) to its followers at ``step``.

        Args:
            step: Current step k.
            plans: Each vehicle's predicted trajectory.
            shares: Bandwidth shares (N_v, max_followers), rows in {s ≥ 0, Σ s ≤ 1}; ``None``
                keeps the last ones (initially the equal split of eq. 7.40).
            positions: The vehicles' planar positions (N_v, 2) in m at t_k; needed only when
                :attr:`needs_positions`.
        """
        if shares is not None:
            self.shares = np.array(shares, dtype=float)
        if self.n_links == 0:  # a fleet of one: nothing to send
            self.step_index = step
            return
        slot = step % self._ring_rows
        if plans is not self._slot_views[slot]:  # not written in place (plan_buffer)
            if self._in_ring and step != self._delivered_step:
                self._settle_held()  # off the deliver-then-send rhythm: the row may be held
            self._ring[slot] = plans
        self._ring_step[slot] = step
        if self._static is not None:
            self.plans.counts["sent"] += self.links_per_fleet
            if step != self._last_sent + 1:
                self._run_start = step  # first step of the current unbroken run of sends
            self.step_index = self._last_sent = step
            return
        dt = self.settings.dt
        t = step * dt if self.clock is None else self.clock.local(step) * dt
        ctx = self.channel.apply(step, t, self.shares, positions)
        delay = np.minimum(ctx.delay, self.capacity + 1)
        self.delay[:] = delay
        limited = ctx.limited
        if limited is not None and limited.any():
            used = np.where(limited, self.shares[self.sender, self.follower_slot], 0.0)
            self.bandwidth_used = np.bincount(self.sender, used, self.n_vehicles) * (
                self.settings.bandwidth
            )
            if self.bandwidth_model.signal_rate is not None:  # signals first, plans in the rest
                rate = self.bandwidth_model.signal_rate
                plans_bw = np.bincount(self.sender, used, self.n_vehicles) * (
                    self.bandwidth_model.plan_bandwidth
                )
                signalling = np.bincount(self.sender, limited, self.n_vehicles) > 0
                self.bandwidth_used = plans_bw + np.where(signalling, rate, 0.0)
        elif self.bandwidth_used.any():
            self.bandwidth_used = np.zeros(self.n_vehicles)
        self.plans.send(step, delay, ctx.lost, ctx.blocked)
        self.step_index = step

    def deliver(self, step: int, positions: np.ndarray | None = None) -> np.ndarray:
        """Deliver plans and acknowledgments due at ``step``; return the mask of updated links.

        Args:
            step: Current step k.
            positions: Planar positions (N_v, 2) in m at t_k, for the acknowledgments sent now
                (needed only when :attr:`needs_positions`).
        """
        if self._static is not None:
            return self._deliver_static(step)
        if self.n_links == 0:
            return np.zeros(0, dtype=bool)
        changed = self.plans.deliver(step)
        idx = np.flatnonzero(changed)
        if idx.size:
            slots = self.plans.held_sent[idx] % self._ring_rows
            self._held_ext[idx] = self._ring[slots, self.sender[idx]]
        if self._ideal_acks:
            self._ack_one_step()
            return changed
        # Acknowledge what arrived, over the reverse link (receiver's TX, sender's RX).
        ack_changed = self.acks.deliver(step)
        if ack_changed.any():
            ack_idx = np.flatnonzero(ack_changed)
            slots = self.acks.held_sent[ack_idx] % self.acks.size
            self.acked_sent[ack_idx] = self._ack_value[slots, ack_idx]
        if idx.size:
            dt = self.settings.dt
            if self.clock is None:
                ctx = self.ack_channel.apply(step, step * dt, positions=positions)
            else:  # only the fleets that received something acknowledge (and draw)
                receiving = np.asarray(changed.reshape(self.n_fleets, -1).any(axis=1))
                t = self.clock.local(step) * dt
                ctx = self.ack_channel.apply(step, t, positions=positions, active=receiving)
            self.acks.send(step, ctx.delay, ctx.lost, ctx.blocked, active=changed)
            self._ack_value[step % self.acks.size] = np.where(changed, self.plans.held_sent, NONE)
        return changed

    def _deliver_static(self, step: int) -> np.ndarray:
        """Fixed delays, no loss, no faults: the plan sent at k − d_l arrives on link l at k.

        Same result as the general lane (a test checks it), in a handful of array operations.
        """
        assert self._static is not None
        run_start = self._run_start
        if self.clock is not None:  # a union: runs start again where a fleet reset
            run_start = max(run_start, self.clock.latest)
        steady = (
            step == self._delivered_step + 1
            and step - self._static_max >= run_start
            and step - self._static_min <= self._last_sent
        )
        self._delivered_step = step
        changed: np.ndarray
        if steady:  # every link gets the plan sent d steps ago (the usual case)
            changed = self._all_links
            d = self._static_min  # fixed delays are the same on every link
            row = (step - d) % self._ring_rows
            # the plans stay in the ring (no copy): _ring_index[:n_links] points at them
            np.add(self.sender, row * self.n_vehicles, out=self._held_index)
            self._in_ring = True
            self.plans.held_sent.fill(step - d)
            self.plans.counts["delivered"] += self.links_per_fleet
        else:  # warm-up, repeated or draining deliveries: only plans actually sent and newer
            self._settle_held()
            sent: np.ndarray = step - self._static
            really_sent = self._ring_step[sent % self._ring_rows] == sent
            # (in a union: sent in the receiving fleet's current episode)
            start = 0 if self.clock is None else np.repeat(self.clock.start, self.links_per_fleet)
            changed = really_sent & (sent >= start) & (sent > self.plans.held_sent)
            idx = np.flatnonzero(changed)
            if idx.size:
                rows = sent[idx] % self._ring_rows
                self._held_ext[idx] = self._ring[rows, self.sender[idx]]
                self.plans.held_sent[idx] = sent[idx]
            self.plans.counts["delivered"] += (
                int(idx.size) if self.clock is None else fleet_counts(changed, self.n_fleets)
            )
        self._ack_one_step()
        return changed

    def _ack_one_step(self) -> None:
        """Lossless acks without faults: at k the sender has the ack of what was held at k − 1.

        Every acknowledgment then takes exactly one step over the reverse link.
        """
        np.copyto(self.acked_sent, self._held_before)
        np.copyto(self._held_before, self.plans.held_sent)

    def _settle_held(self) -> None:
        """Copy plans held in the ring into :attr:`held_plan` (before the ring moves on)."""
        if self._in_ring:
            rows = self._ring_flat[self._ring_index[: self.n_links]]
            self._held_ext[: self.n_links] = rows.reshape(self.n_links, *self._stored)
            self._in_ring = False

    @property
    def held_plan_ext(self) -> np.ndarray:
        """(n_links + 1, N + 1, n) the plan each link holds; row n_links (padding) is zero."""
        self._settle_held()
        return self.payload.expand(self._held_ext)

    @property
    def held_plan(self) -> np.ndarray:
        """(n_links, N + 1, n) the newest plan each link's receiver holds (zero: none yet)."""
        self._settle_held()
        return self.payload.expand(self._held_ext[: self.n_links])

    def _held_rows(self, slots: np.ndarray) -> np.ndarray:
        """The payload rows (*slots.shape, *payload shape) held on links ``slots`` (a copy).

        With fixed delays, read where they wait in the ring. ``take``: the rows of fancy
        indexing, several times faster for the large gathers of a union of fleets.
        """
        if not self._in_ring:
            out: np.ndarray = self._held_ext.take(slots, axis=0)
            return out
        flat: np.ndarray = self._ring_flat.take(self._ring_index.take(slots), axis=0)
        return flat.reshape(*slots.shape, *self._stored)

    def held_plans(self, slots: np.ndarray) -> np.ndarray:
        """The held plans of the links ``slots`` (any shape; n_links = padding: zeros), a copy."""
        return self.payload.expand(self._held_rows(slots))

    def held_leader_plans(self) -> np.ndarray:
        """Every vehicle's held leader plans (N_v, L, N + 1, n): ``held_plans(leader_link)``.

        Fixed equal delays, steady state: every link holds a plan of one ring row; held-input
        payloads are then rebuilt fleet by fleet (:meth:`HeldInputPayload.fleet_plans`).
        """
        if not self._in_ring:
            return self.held_plans(self.links.leader_link)
        payload = self.payload
        row = (self._delivered_step - self._static_min) % self._ring_rows  # delays are equal
        if isinstance(payload, HeldInputPayload):
            b = self.n_fleets
            source = self._ring[row].reshape(b, self.n_vehicles // b, *self._stored)
            plans = payload.fleet_plans(source, self._leader_senders)
            return plans.reshape(self.n_vehicles, -1, *self.plan_shape)
        rows = self._leader_rows.get(row)
        if rows is None:  # the ring rows of every leader slot when plans were sent at ``row``
            rows = self._ring_index.take(self.links.leader_link)
            if rows.size * self._ring_rows <= 2**22:  # small enough to keep (one per row)
                self._leader_rows[row] = rows
        held: np.ndarray = self._ring_flat.take(rows, axis=0)
        return held.reshape(*rows.shape, *self.plan_shape)

    def held_plan_samples(self, slots: np.ndarray, index: np.ndarray) -> np.ndarray:
        """Sample ``index`` (same shape as ``slots``) of the held plan of each link ``slots``.

        Returns (*slots.shape, n): x^{j,j}(t_{s + index}) of each newest plan, no whole plans.
        """
        if not isinstance(self.payload, HeldInputPayload):
            samples, n = self.plan_shape
            source: np.ndarray
            if self._in_ring:
                source, rows = self._ring_flat, self._ring_index.take(slots)
            else:
                source, rows = self._held_ext, slots
            out: np.ndarray = source.reshape(-1, n).take(rows * samples + index, axis=0)
            return out
        held = self._held_rows(slots).reshape(-1, *self._stored)
        picked = self.payload.samples(held, index.reshape(-1), slots.reshape(-1) >= self.n_links)
        return picked.reshape(*slots.shape, -1)

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        # Pickling turns views into copies: make the held arrays views of their *_ext again.
        self._ring_views()
        self.acked_sent = self.acked_ext[: self.n_links]
        self.delay = self.delay_ext[: self.n_links]
        self._held_index = self._ring_index[: self.n_links]

    # -- inspection ---------------------------------------------------------------------------
    def plan_age(self, step: int) -> np.ndarray:
        """Age in steps of the held plan per link (−1: nothing received yet)."""
        return self.plans.age(step)

    def ack_age(self, step: int) -> np.ndarray:
        """Age at the sender of the newest acknowledged packet per link (−1: none yet)."""
        return np.where(self.acked_sent == NONE, NONE, step - self.acked_sent)

    def stats(self) -> dict[str, Any]:
        """Counters of the plan lane (sent = delivered + superseded + dropped + in flight).

        Ints, or for a union of fleets (B,) arrays, one per fleet.
        """
        out = {k: v if self.clock is None else v.copy() for k, v in self.plans.counts.items()}
        if self._static is None:
            out["in_flight"] = self.plans.in_flight
        else:  # fixed delays: nothing is dropped or superseded, so the rest is in flight
            out["in_flight"] = out["sent"] - out["delivered"]
        return out


def plan_channels(
    settings: LinkSettings,
    bandwidth: BandwidthModel,
    follower_slot: np.ndarray,
    faults: FaultTimeline,
    backup: Callable[[ChannelContext], np.ndarray],
    effects: Sequence[ChannelEffect] = (),
    ack_effects: Sequence[ChannelEffect] | None = None,
) -> tuple[Channel, Channel]:
    """The plans' channel and their acknowledgments' channel (see the module docstring).

    Args:
        settings: Channel parameters.
        bandwidth: The bandwidth model (eqs. 7.37–7.40).
        follower_slot: (n_links,) each link's slot among its sender's followers.
        faults: Device-fault schedule.
        backup: Delays of plans on a backup without a fixed delay.
        effects: The scenario's effects after the base channel and the faults.
        ack_effects: The acknowledgments' effects (default: fresh copies of the ``"loss"`` ones).
    """
    if settings.channel == "bandwidth" and settings.delay is None:
        base: ChannelEffect = BandwidthDelay(bandwidth, follower_slot)
    else:
        base = FixedDelay(1 if settings.delay is None else settings.delay)
    on_backup = DeviceFaults(faults, backup, bandwidth.equal_split_delay())
    plans = Channel([base, on_backup, *effects])
    if ack_effects is None:
        ack_effects = [e.fresh() for e in effects if e.role == "loss"]
    acks = Channel(
        [FixedDelay(1), DeviceFaults(faults, ACK_BACKUP_DELAY, ACK_BACKUP_DELAY), *ack_effects]
    )
    return plans, acks


def channel_capacity(plans: Channel, acks: Channel, floor: int) -> int:
    """The buffer, in steps, that holds every delay the two channels produce (DESIGN §8).

    The largest fixed or fault delay plus the jitter; where bandwidth shares set a delay
    (which an allocator can make arbitrarily long), at least ``floor``
    (``network.max_delay_steps``) and the equal split's delay, plus the jitter. At least what
    the acknowledgments need.
    """
    return max(plans.max_delay(floor if plans.share_dependent else 0), acks.max_delay())


def largest_delay(
    settings: LinkSettings,
    n_followers: np.ndarray,
    faults: FaultTimeline,
    effects: Sequence[ChannelEffect] = (),
    signal_rate: np.ndarray | None = None,
) -> int:
    """:attr:`Network.capacity` of a network with these parts, without building its buffers.

    For size estimates and for what offline tubes must cover (``AgentSpec.delay_bound``).
    """
    bw = BandwidthModel(
        settings.packet_bytes, settings.bandwidth, settings.dt, n_followers, signal_rate
    )
    slots = np.zeros(0, dtype=np.intp)
    plans, acks = plan_channels(settings, bw, slots, faults, _never, effects)
    return channel_capacity(plans, acks, settings.max_delay)


def _never(ctx: ChannelContext) -> np.ndarray:  # pragma: no cover - sizing never applies it
    raise AssertionError("largest_delay's channels are for sizing only")


def default_packet_bytes(plan_shape: tuple[int, int]) -> float:
    """Bytes of a plan sent as float64 samples: 8 (N + 1) n."""
    return float(8 * math.prod(plan_shape))
