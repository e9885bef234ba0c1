"""What the network carries for a plan, and how a held plan is read back from it.

A :class:`~drhc_env.network.network.Network` keeps every plan in flight and every held plan as
a *payload* row:

- :class:`PlanPayload` (the default): the plan itself, (N + 1, n) numbers. Any plan a controller
  makes travels this way (``action_mode="plan"``).
- :class:`HeldInputPayload`: the state and input (x, u) of the sender, n + m numbers, for the
  held-input plans of ``action_mode="u"`` (x_h = Φ_h x + Γ_h u, h = 0 … N, see
  :class:`~drhc_env.held_input.HeldInputPlans`). The plan is rebuilt only where an observation
  reads it, by the same matrix product the sender would have used, so the plans read are the
  plans sent, bit for bit (the product's rows do not depend on the rows stacked with them; a
  test checks it). A union of B fleets then moves B·N_v·(n + m) numbers a step through its
  ring instead of B·N_v·(N + 1)·n.

Rows of zeros are "no plan": they read as zero plans under either payload.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from drhc_env.held_input import held_input_matrix

CHUNK_ROWS = 1024
"""Rows of a held-input product computed at once: the plans of a chunk stay in the cache
between the product and the gather that reads them (one large product is several times slower
per row once its output leaves the cache)."""


class PlanPayload:
    """The plan itself travels: payload shape (N + 1, n), read back unchanged.

    Args:
        plan_shape: (N + 1, n).
    """

    def __init__(self, plan_shape: tuple[int, int]) -> None:
        self.plan_shape = plan_shape
        self.shape: tuple[int, ...] = plan_shape
        """The shape of one payload row."""

    def expand(self, rows: np.ndarray) -> np.ndarray:
        """The plans (…, N + 1, n) of payload rows (…, *shape) (here: the rows themselves)."""
        return rows

    def samples(self, rows: np.ndarray, index: np.ndarray, zero: np.ndarray) -> np.ndarray:
        """Sample ``index`` (M,) of the plans of payload rows (M, *shape): (M, n).

        ``zero`` (M,) marks the rows known to be zero (padding slots), whose index is ignored.
        """
        out: np.ndarray = rows[np.arange(len(rows)), index]
        return out


class HeldInputPayload(PlanPayload):
    """(x, u) travels; the held-input plan x_h = Φ_h x + Γ_h u is rebuilt on read.

    Args:
        stepper: The env's LTI one-step map (``ad`` A_d and ``bd`` B_d, eq. 2.3 discretized).
        n: State size.
        m: Input size.
        horizon_steps: N.
    """

    def __init__(self, stepper: Any, n: int, m: int, horizon_steps: int) -> None:
        super().__init__((horizon_steps + 1, n))
        self.shape = (n + m,)
        self.n, self.m = n, m
        samples = horizon_steps + 1
        self.matrix = held_input_matrix(stepper, n, m, horizon_steps)  # HeldInputPlans's
        """G ((n + m), (N + 1) n): [x u] @ G is every x_h of the held-input plan at once."""
        self._sample_matrix = [
            np.ascontiguousarray(self.matrix[:, h * n : (h + 1) * n]) for h in range(samples)
        ]

    def expand(self, rows: np.ndarray) -> np.ndarray:
        """The plans (…, N + 1, n) of payload rows (…, n + m), in cache-sized chunks."""
        lead = rows.shape[:-1]
        flat = np.ascontiguousarray(rows).reshape(-1, self.shape[0])
        out = np.empty((len(flat), self.matrix.shape[1]))
        if len(flat) == 1:  # numpy multiplies a single row by another kernel: a block of two
            out[:] = (np.concatenate([flat, flat]) @ self.matrix)[:1]
        else:
            for lo in range(0, len(flat), CHUNK_ROWS):
                hi = min(lo + CHUNK_ROWS, len(flat))
                if hi - lo == 1:  # a last chunk of one row: take one more with it
                    lo -= 1
                np.matmul(flat[lo:hi], self.matrix, out=out[lo:hi])
        return out.reshape(*lead, *self.plan_shape)

    def samples(self, rows: np.ndarray, index: np.ndarray, zero: np.ndarray) -> np.ndarray:
        """Sample ``index`` (M,) of the held-input plans of payload rows (M, n + m): (M, n).

        One product with the columns of G for sample h when every index of a row not marked
        ``zero`` is h (fixed equal delays: every held plan has the same age), else the whole
        plans. (The columns of G give the same numbers as the whole product; a test checks it.)
        """
        used = index[~zero]
        if len(rows) > 1 and (used.size == 0 or (used == used[0]).all()):
            h = int(used[0]) if used.size else 0
            out: np.ndarray = rows @ self._sample_matrix[h]
            return out
        return super().samples(self.expand(rows), index, zero)

    def fleet_plans(self, source: np.ndarray, senders: np.ndarray) -> np.ndarray:
        """The plans of senders ``senders`` of every fleet: the leader plans of a union.

        Args:
            source: Payload rows (B, N_v, n + m) of every fleet's vehicles.
            senders: (S,) fleet-local vehicle per output slot, N_v for a zero plan.

        Returns:
            (B, S, N + 1, n): slot s of fleet b holds the plan of ``source[b, senders[s]]``.
        """
        b, nv, width = source.shape
        per = max(1, CHUNK_ROWS // (nv + 1))  # fleets per chunk
        out = np.empty((b, len(senders), self.matrix.shape[1]))
        padded = np.zeros((per, nv + 1, width))  # row N_v of every fleet stays zero
        plans = np.empty((per * (nv + 1), self.matrix.shape[1]))
        for lo in range(0, b, per):
            c = min(per, b - lo)
            padded[:c, :nv] = source[lo : lo + c]
            block = plans[: c * (nv + 1)]
            np.matmul(padded[:c].reshape(-1, width), self.matrix, out=block)
            block.reshape(c, nv + 1, -1)[:, nv] = 0.0  # a zero payload is a zero plan
            block.reshape(c, nv + 1, -1).take(senders, axis=1, out=out[lo : lo + c], mode="clip")
        return out.reshape(b, len(senders), *self.plan_shape)
