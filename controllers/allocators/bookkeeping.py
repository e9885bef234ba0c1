"""Algorithm 7.1 step 3.a: which of my past plans is each follower using now?

Vehicle i keeps, per follower j, the history of its send steps and the delay each message
travelled with. At step k the follower holds the newest plan that has arrived, i.e. the plan sent
at the largest s with s + d_s ≤ k, so d_ij = k − s. The thesis's example (δ = 0.5 s): sends at
T = {0.5, 1.0, 1.5, 2.0} s with delays D = {4, 1, 2, 3} steps give d_ij = 2 at t = 2.5 s. When two
messages qualify the newest wins, and older entries are dropped: they can never be held again.

The plans are kept in a ring of ``capacity`` send steps and the messages in flight in buckets by
arrival step (memory stays bounded); a message whose delay reaches the capacity would outlive its
plan and is treated as never delivered, as the network treats messages past its largest delay.
A plan is stored as its float64 bytes (one immutable ``bytes`` per send step, C order), so the
plan a follower holds is a reference to those bytes: it stays correct after the ring moves on,
without a copy, and the allocator reads the few samples it needs with :mod:`struct`.

The delays are read from the observation key ``follower_delays`` (the delay of the message sent
the step before, as the network applied it, faults and jitter included). A message the loss model
drops is not known to the sender, so the book then assumes it arrived (the thesis assumes no loss).
"""

from __future__ import annotations

import math

import numpy as np

_F64 = np.dtype(np.float64)
_NDARRAY = np.ndarray


class DelayBook:
    """Per-follower history of (send step, delay) and my own past plans.

    Args:
        n_followers: Number of followers F.
        capacity: Send steps whose plans are kept (a ring); a message with a longer delay is
            treated as never delivered.
    """

    def __init__(self, n_followers: int, capacity: int = 64) -> None:
        self.n_followers = n_followers
        self.capacity = capacity
        self._held = [-1] * n_followers  # send step of the plan each follower holds (−1: none)
        self._held_data: list[bytes | None] = [None] * n_followers  # that plan's bytes
        self._ring: list[bytes | None] = [None] * capacity  # the plan sent at each ring slot
        self._shape: tuple[int, ...] | None = None  # (N + 1, n), fixed by the first plan
        self._sent = [-1] * capacity  # send step held by each ring slot
        # messages in flight as (arrival, send step, follower), bucketed by arrival % capacity
        self._due: list[list[tuple[int, int, int]]] = [[] for _ in range(capacity)]
        self._late: list[tuple[int, int, int]] = []  # recorded after their arrival was read
        self._read = -1  # arrivals up to this step have been read

    @property
    def held(self) -> np.ndarray:
        """Send step of the plan each follower holds (−1: none yet), (F,) int."""
        return np.array(self._held, dtype=np.int64)

    @property
    def held_plan(self) -> np.ndarray | None:
        """(F, N + 1, n) copy of the plan each follower holds (zeros: none yet).

        ``None`` before the first plan is remembered.
        """
        shape = self._shape
        if shape is None:
            return None
        zeros = bytes(8 * math.prod(shape))
        data = b"".join(zeros if d is None else d for d in self._held_data)
        return np.frombuffer(data).reshape(self.n_followers, *shape).copy()

    def remember_plan(self, step: int, plan: np.ndarray) -> bytes:
        """Keep the plan broadcast at ``step``; its delays follow with :meth:`record`.

        Returns:
            The plan as stored: its float64 bytes in C order (sample h, coordinate a at
            offset 8 (h n + a)).

        Raises:
            ValueError: if the plan's shape differs from the first plan's.
        """
        if type(plan) is not np.ndarray or plan.dtype is not _F64:
            plan = np.asarray(plan, dtype=float)
        shape = plan.shape
        if shape != self._shape:
            if self._shape is not None:
                raise ValueError(
                    f"plan: expected shape {self._shape} (the first plan's), got {shape}"
                )
            self._shape = shape
        data = plan.tobytes()
        slot = step % self.capacity
        self._ring[slot] = data
        self._sent[slot] = step
        return data

    def held_data(self) -> list[bytes | None]:
        """The bytes of the plan each follower holds, as :meth:`remember_plan` returned them.

        ``None``: none yet. The book's own list: do not change it.
        """
        return self._held_data

    def advance(self, step: int, delays: list[float], plan: np.ndarray) -> tuple[bytes, list[int]]:
        """:meth:`record` (step − 1, delays) if step > 0, :meth:`remember_plan`, :meth:`held_list`.

        The allocator's step in one call. When the book is read one step at a time (the last
        read was step − 1, nothing recorded late) the messages due now are those of the bucket
        of ``step``; otherwise it makes the three calls.

        Returns:
            The plan's bytes (see :meth:`remember_plan`) and :meth:`held_list` (step).
        """
        if step != self._read + 1 or self._late or type(plan) is not _NDARRAY:
            if step > 0:
                self.record(step - 1, delays)
            data = self.remember_plan(step, plan)
            return data, self.held_list(step)
        cap, due = self.capacity, self._due
        if step > 0:
            sent = step - 1
            for j, d in enumerate(delays):
                if 1 <= d < cap:  # (arrival > the last read: never late here)
                    arrival = sent + int(d)
                    due[arrival % cap].append((arrival, sent, j))
        slot = step % cap
        if plan.dtype is not _F64 or plan.shape != self._shape:
            data = self.remember_plan(step, plan)  # (first plan, conversion or a bad shape)
        else:
            data = plan.tobytes()
            self._ring[slot] = data
            self._sent[slot] = step
        self._read = step
        bucket = due[slot]
        if bucket:
            due[slot] = []
            held, sent_at = self._held, self._sent
            for arrival, sent, j in bucket:
                if arrival > step:  # a later lap of the ring's buckets (a send recorded ahead)
                    due[slot].append((arrival, sent, j))
                elif sent > held[j]:
                    held[j] = sent
                    b = sent % cap
                    if sent_at[b] == sent:  # (else it left the ring: the last one stays)
                        self._held_data[j] = self._ring[b]
        return data, self._held

    def record(self, step: int, delays: np.ndarray | list[float]) -> None:
        """Note that the message sent at ``step`` travels ``delays[j]`` steps to follower j."""
        cap, due = self.capacity, self._due
        ds = delays.tolist() if isinstance(delays, np.ndarray) else delays
        for j, d in enumerate(ds):
            d = int(d)
            if 1 <= d < cap:  # longer: its plan leaves the ring before it arrives
                arrival = step + d
                if arrival <= self._read:
                    self._late.append((arrival, step, j))
                else:
                    due[arrival % cap].append((arrival, step, j))

    def held_list(self, step: int) -> list[int]:
        """:meth:`held_step` as the book's own list (read it, do not change it)."""
        if step > self._read or self._late:  # (late: recorded after its arrival step was read)
            self._read_arrivals(step)
        return self._held

    def held_step(self, step: int) -> np.ndarray:
        """Send step of the plan each follower holds at ``step`` (−1: nothing arrived yet).

        The newest arrived message wins; older entries are dropped as they are read, so the
        history only holds messages still in flight.
        """
        return np.array(self.held_list(step), dtype=np.int64)

    def _read_arrivals(self, step: int) -> None:
        cap, due, held, sent_at = self.capacity, self._due, self._held, self._sent
        arrived, self._late = self._late, []
        start = self._read + 1
        if step >= start:
            for a in range(start, step + 1) if step - start < cap else range(cap):
                b = a % cap
                if due[b]:
                    arrived += due[b]
                    due[b] = []
            self._read = max(self._read, step)
        for entry in arrived:
            arrival, sent, j = entry
            if arrival > step:  # a later lap of the ring's buckets (or late and not yet due)
                (self._late if arrival <= self._read else due[arrival % cap]).append(entry)
            elif sent > held[j]:
                held[j] = sent
                slot = sent % cap
                if sent_at[slot] == sent:  # (else it left the ring: the last one stays)
                    self._held_data[j] = self._ring[slot]

    def in_flight(self) -> int:
        """Messages recorded and not yet arrived."""
        return sum(map(len, self._due)) + len(self._late)

    def ages(self, step: int) -> list[int | None]:
        """d_ij = k − s for every follower (``None`` before the first arrival)."""
        return [None if s < 0 else step - s for s in self.held_list(step)]
