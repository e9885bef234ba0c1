"""The plan of a vehicle that holds its input over the horizon (one implementation for all).

The env broadcasts it in ``action_mode="u"``; the learned and random policies of ``baselines``
broadcast it with their input (what the training env broadcast).
"""

from __future__ import annotations

from typing import Any

import numpy as np


def held_input_matrix(stepper: Any, n: int, m: int, horizon_steps: int) -> np.ndarray:
    """G = [Φ_h′; Γ_h′] over h = 0 … N, (n + m, (N + 1) n): [x u] @ G is every x_h at once.

    Φ_h = A_d^h and Γ_h = Σ_{j<h} A_d^j B_d of the LTI one-step map ``stepper`` (its ``ad``,
    ``bd``): the plan of a vehicle holding u from x (eq. 2.3 discretized).
    """
    samples = horizon_steps + 1
    phi = np.empty((samples, n, n))
    gam = np.empty((samples, n, m))
    phi[0], gam[0] = np.eye(n), np.zeros((n, m))
    for s in range(1, samples):
        phi[s] = stepper.ad @ phi[s - 1]
        gam[s] = stepper.ad @ gam[s - 1] + stepper.bd
    rows = np.concatenate([phi, gam], axis=2)  # (N + 1, n, n + m)
    return np.ascontiguousarray(rows.transpose(2, 0, 1).reshape(n + m, -1))


class HeldInputPlans:
    """x_h of every vehicle holding u for h = 0 … N steps from its state (N_v, N + 1, n).

    LTI models use x_h = Φ_h x_0 + Γ_h u with Φ_h = A_d^h and Γ_h = Σ_{j<h} A_d^j B_d,
    precomputed once; other models step the env's own stepper N times.

    Args:
        model: The vehicle model.
        stepper: The env's one-step map F_δ(x, u) (with ``ad``/``bd`` for LTI models).
        horizon_steps: N.
    """

    def __init__(self, model: Any, stepper: Any, horizon_steps: int) -> None:
        self._stepper = stepper
        self._samples = horizon_steps + 1
        self._lti: np.ndarray | None = None
        if model.is_lti:
            self._lti = held_input_matrix(stepper, model.n, model.m, horizon_steps)

    def __call__(self, x: np.ndarray, u: np.ndarray, out: np.ndarray | None = None) -> np.ndarray:
        """The plans (N_v, N + 1, n) from states ``x`` (N_v, n) under inputs ``u`` (N_v, m).

        An LTI fleet's plans are one matrix product, whose rows do not depend on how many
        vehicles are stacked (a union of fleets gets each fleet's plans bit for bit); a single
        vehicle is computed as a block of two, for the same reason. ``out`` (contiguous, of
        the plans' shape) receives them when given (e.g. :meth:`Network.plan_buffer`).
        """
        n = x.shape[-1]
        if self._lti is not None:
            xu = np.concatenate([x, u], axis=1)
            if len(xu) == 1:  # numpy multiplies a single row by another kernel
                plan = (np.concatenate([xu, xu]) @ self._lti)[:1].reshape(1, -1, n)
                if out is None:
                    return np.asarray(plan)
                out[...] = plan
                return out
            if out is None:
                return np.asarray((xu @ self._lti).reshape(len(xu), -1, n))
            np.matmul(xu, self._lti, out=out.reshape(len(xu), -1))
            return out
        if out is None:
            out = np.empty((len(x), self._samples, n))
        out[:, 0] = x
        for s in range(1, self._samples):
            x = self._stepper(x, u)
            out[:, s] = x
        return out

    def one(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The plan (N + 1, n) of one vehicle from its state ``x`` (n,) under ``u`` (m,)."""
        plans = self(np.asarray(x, dtype=float)[None], np.asarray(u, dtype=float)[None])
        plan: np.ndarray = plans[0]
        return plan
