"""The Healthy and Acknowledgment signals of §3.2 on their own links.

Every step each vehicle sends a small *Healthy* signal to each vehicle that listens to it
(§3.2, Figs. 3.2–3.5); with separate TX/RX devices (§3.2.3.2) every received Healthy signal is
acknowledged over the reverse link (Fig. 3.7). The signals travel on the same channels as the
plans:

- a healthy high-performance link delivers after the channel's delay (1 step, Assumption 4.1,
  or the scenario's fixed ``network.delay``);
- on a bandwidth-limited channel a vehicle sends its signals first, at the full rate B:
  d = max(1, ⌈σ_j / (B δ)⌉) with σ_j the bytes of all signals vehicle j sends per step
  (1 step when the signals do not count against bandwidth);
- a failed device moves its signals to the backup channel: the fault's fixed delay if it has
  one, else max(2, ⌈σ_j / (B δ)⌉) — the low-performance channel always has a large delay
  τ_L ≥ δ (§3.2, §4), so a signal on it arrives at least 2 steps after sending;
- a failed device without backup drops them; the scenario's loss model and jitter apply to
  signals too (independent draws).

Each listener keeps the newest Healthy signal per link (its age, in steps, is what the
diagnosers of :mod:`drhc_env.diagnosis` read), and each sender the newest acknowledged one.
"""

from __future__ import annotations

import numpy as np

from drhc_env.network.bandwidth import delivery_steps
from drhc_env.network.faults import DeviceStatus, FaultSchedule
from drhc_env.network.lane import NONE, MessageLane
from drhc_env.network.loss import LossModel, NoLoss
from drhc_env.network.network import LinkSettings

BACKUP_MIN_DELAY = 2
"""Smallest delay (steps) of anything on the low-performance backup channel (τ_L ≥ δ)."""


def signal_bytes(
    listener: np.ndarray,
    sender: np.ndarray,
    n_vehicles: int,
    healthy_bytes: float,
    ack_bytes: float,
    with_acks: bool,
) -> np.ndarray:
    """σ_j: bytes of signals vehicle j sends per step (Healthy to listeners, acks to senders)."""
    out: np.ndarray = healthy_bytes * np.bincount(sender, minlength=n_vehicles).astype(float)
    if with_acks:
        out = out + ack_bytes * np.bincount(listener, minlength=n_vehicles)
    return out


class HealthSignals:
    """Healthy signals on ``n_links`` links (sender → listener) and their acknowledgments.

    Args:
        listener: Array (n_links,) of the vehicle that receives each Healthy signal.
        sender: Array (n_links,) of the vehicle that sends it.
        n_vehicles: Fleet size.
        settings: Channel parameters (shared with the plans).
        faults: Device-fault schedule.
        sigma: σ_j (bytes per step) per vehicle when signals count against bandwidth, else
            ``None`` (signals of negligible size).
        with_acks: Whether listeners acknowledge each Healthy signal (§3.2.3.2).
        loss: Loss model of the Healthy signals (default: lossless).
        ack_loss: Loss model of the acknowledgments (default: lossless).
    """

    def __init__(
        self,
        listener: np.ndarray,
        sender: np.ndarray,
        n_vehicles: int,
        settings: LinkSettings,
        faults: FaultSchedule,
        sigma: np.ndarray | None = None,
        with_acks: bool = False,
        loss: LossModel | None = None,
        ack_loss: LossModel | None = None,
    ) -> None:
        self.listener = np.asarray(listener, dtype=np.intp)
        self.sender = np.asarray(sender, dtype=np.intp)
        self.n_links = len(self.listener)
        self.n_vehicles = n_vehicles
        self.settings = settings
        self.faults = faults
        self.with_acks = with_acks
        self.loss = loss or NoLoss()
        self.ack_loss = ack_loss or NoLoss()
        self._jitter = int(settings.jitter_steps)
        self._lane_delay = int(settings.max_delay) + self._jitter
        st = settings
        per_vehicle = np.ones(n_vehicles, dtype=np.int64)
        backup = np.full(n_vehicles, BACKUP_MIN_DELAY, dtype=np.int64)
        if sigma is not None:
            steps = delivery_steps(sigma, st.bandwidth, st.dt).astype(np.int64)
            per_vehicle = np.maximum(per_vehicle, steps)
            backup = np.maximum(backup, steps)
        if st.delay is not None:
            per_vehicle[:] = st.delay
        elif st.channel != "bandwidth":
            per_vehicle[:] = 1
        self._healthy_delay = per_vehicle  # per sending vehicle, devices healthy
        self._backup_delay = backup  # per sending vehicle, on the backup channel
        self.static = (
            not faults.events
            and not self._jitter
            and isinstance(self.loss, NoLoss)
            and isinstance(self.ack_loss, NoLoss)
        )
        """Delays never change: signal ages follow in closed form (no queues)."""
        self._fwd = self._healthy_delay[self.sender]
        self._rev = self._healthy_delay[self.listener]
        self.settle_step = int((self._fwd + (self._rev if with_acks else 0)).max(initial=0))
        """With :attr:`static` delays: the step from which every signal age stays constant."""
        self._delay_memo: dict[
            tuple[int, bool], tuple[DeviceStatus, np.ndarray, np.ndarray | None]
        ] = {}
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        """Empty every queue and start a new episode drawing from ``rng``."""
        self.rng = rng
        self.loss.reset(self.n_links, rng)
        self.ack_loss.reset(self.n_links, rng)
        if self.static:  # ages in closed form: no queues needed
            return
        self.healthy = MessageLane(self.n_links, self._lane_delay)
        self.acks = MessageLane(self.n_links, self._lane_delay)
        self._ack_value = np.full((self.acks.size, self.n_links), NONE, dtype=np.int64)
        self.acked_sent = np.full(self.n_links, NONE, dtype=np.int64)

    def delays(self, step: int, forward: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Per-link delay (steps, no jitter) and blocked mask of the signals sent at ``step``.

        Args:
            step: Send step k.
            forward: Healthy signals (sender → listener) if true, acknowledgments otherwise.
        """
        status = self.faults.status(step * self.settings.dt)
        base = self._fwd if forward else self._rev
        if not status.any:
            return base, None
        key = (id(status), forward)  # statuses are memoized per set of active faults
        hit = self._delay_memo.get(key)
        if hit is None or hit[0] is not status:
            src, dst = (self.sender, self.listener) if forward else (self.listener, self.sender)
            lf = status.link_delays(src, dst, base, self._backup_delay[src])
            hit = self._delay_memo[key] = (
                status,
                lf.delay,
                lf.blocked if lf.blocked.any() else None,
            )
        return hit[1], hit[2]

    def send(self, step: int) -> None:
        """Every sender emits its Healthy signal of ``step`` on each of its links."""
        if self.static:
            return
        delay, blocked = self.delays(step, True)
        if self._jitter:
            delay = delay + self.rng.integers(0, self._jitter + 1, self.n_links)
        self.healthy.send(step, delay, self.loss.draw(self.rng), blocked)

    def deliver(self, step: int) -> None:
        """Deliver Healthy signals and acknowledgments due at ``step``; acknowledge arrivals."""
        if self.static:
            return
        changed = self.healthy.deliver(step)
        if not self.with_acks:
            return
        ack_changed = self.acks.deliver(step)
        if ack_changed.any():
            idx = np.flatnonzero(ack_changed)
            slots = self.acks.held_sent[idx] % self.acks.size
            self.acked_sent[idx] = self._ack_value[slots, idx]
        if changed.any():
            delay, blocked = self.delays(step, False)
            if self._jitter:
                delay = delay + self.rng.integers(0, self._jitter + 1, self.n_links)
            self.acks.send(step, delay, self.ack_loss.draw(self.rng), blocked, active=changed)
            self._ack_value[step % self.acks.size] = np.where(changed, self.healthy.held_sent, NONE)

    def healthy_age(self, step: int) -> np.ndarray:
        """Age in steps of the newest Healthy signal per link at ``step`` (−1: none yet)."""
        if self.static:
            return np.where(step - self._fwd >= 0, self._fwd, NONE)
        return self.healthy.age(step)

    def ack_age(self, step: int) -> np.ndarray:
        """Age at the sender of the newest acknowledged Healthy signal per link (−1: none)."""
        if self.static:
            total = self._fwd + self._rev
            return np.where(step - total >= 0, total, NONE)
        return np.where(self.acked_sent == NONE, NONE, step - self.acked_sent)
