"""The fleet's network: plans travel leader → follower with delays, loss and faults (DESIGN §3).

Per step k the :class:`Network`

1. computes each link's delay: d = 1 on the healthy high-performance channel (or a fixed
   override); on a bandwidth-limited or backup link d_ij = ⌈τ_ij/δ⌉ with τ_ij = K_ij / B_ij and
   B_ij = s_ij B the sender's share for that follower (eqs. 7.37–7.40); a fault may fix d instead;
   optional jitter adds 0..J steps;
2. sends every vehicle's plan to its followers (the loss model may drop packets);
3. delivers at k + 1 everything due, keeping the newest plan per link with its age.

Each delivered plan packet is acknowledged over the reverse link, which follows the same channel
rules; ``ack_age`` is the age, at the sender, of the newest acknowledged packet (2 steps on healthy
links). The separate Healthy and Acknowledgment signals of the diagnosers (§3.2) are in
:mod:`drhc_env.network.signals`; their bytes may reduce the plans' bandwidth (``signal_rate``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drhc_env.arrays import filled
from drhc_env.network.bandwidth import delivery_steps
from drhc_env.network.faults import FaultSchedule
from drhc_env.network.lane import NONE, MessageLane
from drhc_env.network.loss import LossModel, NoLoss
from drhc_env.network.message import Message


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
        jitter_steps: Extra random delay, uniform in 0..J steps.
        max_delay: Largest deliverable delay in steps before jitter; a message due later than
            ``max_delay + jitter_steps`` steps after sending is dropped as overdue.
    """

    dt: float
    channel: str = "high_performance"
    delay: int | None = None
    packet_bytes: float = 1000.0
    bandwidth: float = 500.0
    jitter_steps: int = 0
    max_delay: int = 64


class Network:
    """Links, in-flight messages and the newest plan each follower holds of each leader.

    Args:
        arcs: Array (n_links, 2) of (follower, leader) pairs: leader sends to follower.
        n_vehicles: Number of vehicles.
        plan_shape: Shape (N + 1, n) of a plan.
        settings: Channel parameters.
        faults: Device-fault schedule.
        loss: Loss model for plan packets; acknowledgments get an independent copy.
        ack_loss: Loss model of the acknowledgment packets (default: lossless).
        force_general: Always use the general message queue, even where delays are fixed
            (for testing the fast path against it).
        signal_rate: Bytes/s per vehicle taken by the diagnosis signals on bandwidth-limited
            links (:mod:`drhc_env.network.signals`); plans share what is left, B − rate.
    """

    def __init__(
        self,
        arcs: np.ndarray,
        n_vehicles: int,
        plan_shape: tuple[int, int],
        settings: LinkSettings,
        faults: FaultSchedule,
        loss: LossModel | None = None,
        ack_loss: LossModel | None = None,
        force_general: bool = False,
        signal_rate: np.ndarray | None = None,
    ) -> None:
        self.settings = settings
        self._signal_rate = signal_rate
        self._plan_bandwidth = settings.bandwidth - (0.0 if signal_rate is None else signal_rate)
        self.faults = faults
        self.loss = loss or NoLoss()
        self.ack_loss = ack_loss or NoLoss()
        self.n_vehicles = n_vehicles
        self.receiver = arcs[:, 0].copy()
        self.sender = arcs[:, 1].copy()
        self.n_links = len(arcs)
        self.plan_shape = plan_shape
        # Follower slot of each link within its sender's follower list (sorted, as in the graph).
        self.follower_slot = np.zeros(self.n_links, dtype=np.intp)
        counts = np.zeros(n_vehicles, dtype=np.intp)
        for link in np.lexsort((self.receiver, self.sender)):
            self.follower_slot[link] = counts[self.sender[link]]
            counts[self.sender[link]] += 1
        self.n_followers = counts
        self.max_followers = int(counts.max(initial=0))
        self.equal_shares = np.zeros((n_vehicles, max(self.max_followers, 1)))
        for v in range(n_vehicles):
            if counts[v]:
                self.equal_shares[v, : counts[v]] = 1.0 / counts[v]  # eq. 7.40
        self._jitter = int(settings.jitter_steps)
        self.force_general = force_general
        self._ones = np.ones(self.n_links, dtype=np.int64)
        self._lane_delay = int(settings.max_delay) + self._jitter
        self._all_links = np.ones(self.n_links, dtype=bool)
        # Both depend only on the configuration: decide once which fast paths apply.
        self._ideal_acks = not self.faults.events and isinstance(self.ack_loss, NoLoss)
        self._static = self._static_delays()
        self._ring: np.ndarray = np.zeros((0,))  # sized by reset
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """Empty every queue and start a new episode drawing from ``rng``."""
        self.rng = rng
        self.plans = MessageLane(self.n_links, self._lane_delay)
        self.acks = MessageLane(self.n_links, self._lane_delay)
        size = self.plans.size
        ring_shape = (size, self.n_vehicles, *self.plan_shape)
        if self._ring.shape != ring_shape:
            # Rows are read only where _ring_step says they were written this episode, so the
            # ring is allocated once and reused across episodes.
            self._ring = np.zeros(ring_shape)
        self._ack_value = filled((size, self.n_links), NONE, np.int64)
        # Index n_links of the *_ext arrays is a padding slot that never holds anything.
        self.held_plan_ext = np.zeros((self.n_links + 1, *self.plan_shape))
        self.held_plan = self.held_plan_ext[: self.n_links]
        self.acked_ext = filled(self.n_links + 1, NONE, np.int64)
        self.acked_sent = self.acked_ext[: self.n_links]
        self._held_before = filled(self.n_links, NONE, np.int64)
        self.settle_step: int | None = None
        """With fixed delays: the step from which plan ages and acknowledgments stay constant."""
        self.delay = np.ones(self.n_links, dtype=np.int64)
        self._last_sent = NONE
        self._run_start = 0
        self._ring_step = filled(size, NONE, np.int64)  # send step held by each ring row
        if self._static is not None:
            self.delay = self._static.copy()
            self._static_max = int(self._static.max(initial=0))
            self._static_min = int(self._static.min())
            self.settle_step = self._static_max + 1
        self.shares = self.equal_shares.copy()
        self.bandwidth_used: np.ndarray = np.zeros(self.n_vehicles)
        self.loss.reset(self.n_links, rng)
        self.ack_loss.reset(self.n_links, rng)
        self.step_index = 0
        self._delivered_step = 0

    def _static_delays(self) -> np.ndarray | None:
        """Per-link delays when they can never change, else ``None``.

        They are fixed without faults, jitter, loss and bandwidth-dependent delays.
        """
        st = self.settings
        if (
            self.faults.events
            or self._jitter
            or not isinstance(self.loss, NoLoss)
            or not self._ideal_acks
            or (st.channel == "bandwidth" and st.delay is None)
            or self.n_links == 0
            or self.force_general
        ):
            return None
        delay = 1 if st.delay is None else st.delay
        if delay > st.max_delay:
            return None
        return np.full(self.n_links, delay, dtype=np.int64)

    # -- delays ---------------------------------------------------------------------------
    def _bandwidth_delay(self, shares: np.ndarray) -> np.ndarray:
        """d_ij = ⌈K/(s_ij B δ)⌉ per link; 0 share gives an overdue delay."""
        s = shares[self.sender, self.follower_slot]
        b_ij = s * (
            self.settings.bandwidth
            if self._signal_rate is None
            else np.asarray(self._plan_bandwidth)[self.sender]
        )
        with np.errstate(divide="ignore"):
            steps = delivery_steps(self.settings.packet_bytes, b_ij, self.settings.dt)
        big = self._lane_delay + 1
        return np.where(np.isfinite(steps), np.clip(steps, 1, big), big).astype(np.int64)

    def link_delays(
        self, t: float, shares: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """Return (delay, bandwidth-limited, blocked or ``None``) per link at ``t``, no jitter."""
        st = self.settings
        status = self.faults.status(t)
        snd, rcv = self.sender, self.receiver
        if st.channel == "bandwidth":
            base = (
                self._bandwidth_delay(shares)
                if st.delay is None
                else np.full(self.n_links, st.delay, dtype=np.int64)
            )
            limited = np.full(self.n_links, st.delay is None)
        else:
            base = np.full(self.n_links, 1 if st.delay is None else st.delay, dtype=np.int64)
            limited = np.zeros(self.n_links, dtype=bool)
        if not status.any:
            return base, limited, None
        lf = status.link_delays(snd, rcv, base, self._bandwidth_delay(shares))
        return lf.delay, (limited & ~lf.degraded) | lf.on_model, lf.blocked

    # -- one step -----------------------------------------------------------------------------
    def send(self, step: int, plans: np.ndarray, shares: np.ndarray | None = None) -> None:
        """Send every vehicle's plan (array (N_v, N + 1, n)) to its followers at ``step``.

        Args:
            step: Current step k.
            plans: Each vehicle's predicted trajectory.
            shares: Bandwidth shares (N_v, max_followers), rows in {s ≥ 0, Σ s ≤ 1}; ``None``
                keeps the last ones (initially the equal split of eq. 7.40).
        """
        if shares is not None:
            self.shares = np.array(shares, dtype=float)
        slot = step % self.plans.size
        self._ring[slot] = plans
        self._ring_step[slot] = step
        if self._static is not None:
            self.plans.counts["sent"] += self.n_links
            if step != self._last_sent + 1:
                self._run_start = step  # first step of the current unbroken run of sends
            self.step_index = self._last_sent = step
            return
        t = step * self.settings.dt
        delay, limited, blocked = self.link_delays(t, self.shares)
        if self._jitter:
            delay = delay + self.rng.integers(0, self._jitter + 1, self.n_links)
        self.delay = delay
        if limited.any():
            used = np.where(limited, self.shares[self.sender, self.follower_slot], 0.0)
            self.bandwidth_used = np.bincount(self.sender, used, self.n_vehicles) * (
                self.settings.bandwidth
            )
            if self._signal_rate is not None:  # signals first, plans in what is left (7.37)
                plans_bw = np.bincount(self.sender, used, self.n_vehicles) * self._plan_bandwidth
                signalling = np.bincount(self.sender, limited, self.n_vehicles) > 0
                self.bandwidth_used = plans_bw + np.where(signalling, self._signal_rate, 0.0)
        elif self.bandwidth_used.any():
            self.bandwidth_used = np.zeros(self.n_vehicles)
        self.plans.send(step, delay, self.loss.draw(self.rng), blocked)
        self.step_index = step

    def deliver(self, step: int) -> np.ndarray:
        """Deliver plans and acknowledgments due at ``step``; return the mask of updated links."""
        if self._static is not None:
            return self._deliver_static(step)
        changed = self.plans.deliver(step)
        idx = np.flatnonzero(changed)
        if idx.size:
            slots = self.plans.held_sent[idx] % self.plans.size
            self.held_plan[idx] = self._ring[slots, self.sender[idx]]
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
            reverse_delay, reverse_blocked = self._reverse_delays(step)
            lost = self.ack_loss.draw(self.rng)
            self.acks.send(step, reverse_delay, lost, reverse_blocked, active=changed)
            self._ack_value[step % self.acks.size] = np.where(changed, self.plans.held_sent, NONE)
        return changed

    def _deliver_static(self, step: int) -> np.ndarray:
        """Fixed delays, no loss, no faults: the plan sent at k − d_l arrives on link l at k.

        Same result as the general lane (a test checks it), in a handful of array operations.
        """
        assert self._static is not None
        sent: np.ndarray = step - self._static
        steady = (
            step == self._delivered_step + 1
            and step - self._static_max >= self._run_start
            and step - self._static_min <= self._last_sent
        )
        self._delivered_step = step
        changed: np.ndarray
        if steady:  # every link gets the plan sent d_l steps ago (the usual case)
            changed = self._all_links
            self.held_plan[:] = self._ring[sent % self.plans.size, self.sender]
            self.plans.held_sent[:] = sent
            self.plans.counts["delivered"] += self.n_links
        else:  # warm-up, repeated or draining deliveries: only plans actually sent and newer
            really_sent = self._ring_step[sent % self.plans.size] == sent
            changed = really_sent & (sent >= 0) & (sent > self.plans.held_sent)
            idx = np.flatnonzero(changed)
            if idx.size:
                self.held_plan[idx] = self._ring[sent[idx] % self.plans.size, self.sender[idx]]
                self.plans.held_sent[idx] = sent[idx]
            self.plans.counts["delivered"] += int(idx.size)
        self._ack_one_step()
        return changed

    def _ack_one_step(self) -> None:
        """Lossless acks without faults: at k the sender has the ack of what was held at k − 1.

        Every acknowledgment then takes exactly one step over the reverse link.
        """
        self.acked_sent[:] = self._held_before
        self._held_before[:] = self.plans.held_sent

    def _reverse_delays(self, step: int) -> tuple[np.ndarray, np.ndarray | None]:
        """Acknowledgment delays: healthy → 1 step; a faulty end → its backup rules."""
        status = self.faults.status(step * self.settings.dt)
        if not status.any:
            return self._ones.astype(np.int64), None
        # Acknowledgments are tiny: on a backup link without a fixed delay they take one step
        # more than a healthy link, enough for the two-step rule of §3.2.3.2 to notice.
        lf = status.link_delays(self.receiver, self.sender, 1, 2)
        return lf.delay, lf.blocked

    def __setstate__(self, state: dict[str, object]) -> None:
        self.__dict__.update(state)
        # Pickling turns views into copies: make the held arrays views of their *_ext again.
        self.held_plan = self.held_plan_ext[: self.n_links]
        self.acked_sent = self.acked_ext[: self.n_links]

    # -- inspection ---------------------------------------------------------------------------
    def plan_age(self, step: int) -> np.ndarray:
        """Age in steps of the held plan per link (−1: nothing received yet)."""
        return self.plans.age(step)

    def ack_age(self, step: int) -> np.ndarray:
        """Age at the sender of the newest acknowledged packet per link (−1: none yet)."""
        return np.where(self.acked_sent == NONE, NONE, step - self.acked_sent)

    def held_message(self, receiver: int, sender: int) -> Message | None:
        """The newest plan ``receiver`` holds from ``sender``, or ``None``."""
        hit = np.flatnonzero((self.receiver == receiver) & (self.sender == sender))
        if hit.size == 0:
            raise ValueError(f"no link from vehicle {sender} to vehicle {receiver}")
        link = int(hit[0])
        if self.plans.held_sent[link] == NONE:
            return None
        return Message(
            sender,
            receiver,
            int(self.plans.held_sent[link]),
            self.held_plan[link].copy(),
            self.settings.packet_bytes,
        )

    def stats(self) -> dict[str, int]:
        """Counters of the plan lane (sent = delivered + superseded + dropped + in flight)."""
        out = dict(self.plans.counts)
        if self._static is None:
            out["in_flight"] = self.plans.in_flight
        else:  # fixed delays: nothing is dropped or superseded, so the rest is in flight
            out["in_flight"] = out["sent"] - out["delivered"]
        return out


def default_packet_bytes(plan_shape: tuple[int, int]) -> float:
    """Bytes of a plan sent as float64 samples: 8 (N + 1) n."""
    return float(8 * math.prod(plan_shape))
