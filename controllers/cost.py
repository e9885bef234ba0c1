"""The decentralized cost of the thesis, in one place (eqs. 2.32 and 4.3).

Both back-ends (the condensed QP of LTI models and the NLP of nonlinear ones) build their problem
from the :class:`CostBlock` list of :func:`cost_blocks`, so the cost is written once.

Time discretization (the quadrature of the integrals): the horizon [t_k, t_k + T] has N = T/δ
intervals; the state terms use the right end of each interval (h = 1 … N, x_0 is fixed) and the
input terms the left end (h = 0 … N − 1, the zero-order-hold input), each weighted by δ; the
terminal term is ‖x_N − x^c‖²_P. With a leader's plan of age d (sent at t_{k−d}), the coupling of
eq. 4.3b pairs own sample h with the plan's sample h + d while h + d ≤ N, and with the tail
sample s = h − N + d of the estimated continuation beyond t_{k−d} + T otherwise. The tail
(eq. 4.3c) starts at the plan's last sample (4.5c) and carries its own cost
Σ_s δ(‖y_s − x^{c,j}‖²_Q + ‖v_{s−1}‖²_R) + ‖y_d − x^{c,j}‖²_P.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from drhc_env.spec import AgentSpec


@dataclass(frozen=True)
class LeaderTerm:
    """How one leader enters the cost this step.

    Attributes:
        slot: Leader slot in the observation.
        delay: Age d used to align the plan (1 for ``"as_current"``).
        tail: Length of the estimated tail (decision variables), 0 if the tail is fixed.
    """

    slot: int
    delay: int
    tail: int


def coupling_pattern(
    mask: np.ndarray, ages: np.ndarray, mode: str, horizon: int, max_tail: int
) -> tuple[LeaderTerm, ...]:
    """The leader terms of one step (their structure fixes the problem's shape).

    Args:
        mask: Leader slots present (> 0.5), (L,).
        ages: Age d (steps) of each slot's plan, (L,).
        mode: Tail mode (see :class:`~controllers.settings.DRHCSettings`).
        horizon: N.
        max_tail: Longest tail estimated; older plans are aged to it.
    """
    if mode == "none":
        return ()
    out = []
    for slot in np.flatnonzero(mask > 0.5):
        age = round(float(ages[slot]))
        d = 1 if mode == "as_current" else min(max(age, 1), max_tail)
        tail = d if mode in ("estimate", "as_current") else 0
        out.append(LeaderTerm(int(slot), d, tail))
    return tuple(out)


def write_references(
    out: np.ndarray,
    plans: np.ndarray,
    pattern: tuple[LeaderTerm, ...],
    mode: str,
    free_step: Callable[[np.ndarray], np.ndarray],
) -> None:
    """Write each leader's known state at t_k + h δ, h = 0 … N, into ``out`` (rows, N + 1, n).

    Samples where a tail variable stands in (an estimated tail) are left as they are.

    Args:
        out: The references, written in place.
        plans: The leaders' plans (L, N + 1, n) by slot.
        pattern: Leader terms of this step.
        mode: Tail mode (see :class:`~controllers.settings.DRHCSettings`).
        free_step: One step of the leader's dynamics with zero input (for ``"zero_input"``).
    """
    horizon = out.shape[1] - 1
    for row, term in enumerate(pattern):
        plan = plans[term.slot]
        if mode == "hold_last":
            out[row] = plan[0]
            continue
        d = term.delay
        known = max(0, horizon + 1 - d)
        out[row, :known] = plan[d : d + known] if d <= horizon else plan[:0]
    if mode == "zero_input":
        zero_input_tails(out, plans, pattern, free_step)


def zero_input_tails(
    out: np.ndarray,
    plans: np.ndarray,
    pattern: tuple[LeaderTerm, ...],
    free_step: Callable[[np.ndarray], np.ndarray],
) -> None:
    """Write the ``"zero_input"`` tails: each plan's last sample propagated with u = 0.

    Args:
        out: The references (rows, N + 1, n), written in place beyond each known part.
        plans: The leaders' plans (L, N + 1, n) by slot.
        pattern: Leader terms of this step.
        free_step: One step of the leader's dynamics with zero input.
    """
    horizon = out.shape[1] - 1
    for row, term in enumerate(pattern):
        y = plans[term.slot, -1]
        for s in range(1, term.delay + 1):
            y = free_step(y)
            h = horizon - term.delay + s
            if 0 <= h <= horizon:
                out[row, h] = y


def aligned_references(
    plans: np.ndarray,
    pattern: tuple[LeaderTerm, ...],
    mode: str,
    horizon: int,
    free_step: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """Each leader's known state at t_k + h δ, h = 0 … N (NaN where a tail variable stands in).

    Args:
        plans: The leaders' plans (L, N + 1, n) by slot.
        pattern: Leader terms of this step.
        mode: Tail mode (see :class:`~controllers.settings.DRHCSettings`).
        horizon: N.
        free_step: One step of the leader's dynamics with zero input (for ``"zero_input"``).

    Returns:
        Array (len(pattern), N + 1, n).
    """
    out = np.full((len(pattern), horizon + 1, plans.shape[-1]), np.nan)
    write_references(out, plans, pattern, mode, free_step)
    return out


@dataclass(frozen=True)
class CostBlock:
    """One weighted residual ‖z − ref‖²_W of the cost.

    Attributes:
        kind: ``"own_x"`` (own state at ``index``, ref = own target), ``"own_u"`` (own input),
            ``"couple_ref"`` (own state − known leader state − r^{ij}),
            ``"couple_tail"`` (own state − tail state − r^{ij}), ``"tail_x"`` (tail state −
            the leader's target), ``"tail_u"`` (tail input).
        index: Horizon index h (own terms, couplings) or tail index s (tail terms).
        row: Row of the leader term in the pattern (−1 for own terms).
        weight: Weight matrix W.
        tail_index: For ``"couple_tail"``: the tail sample s paired with own sample h.
    """

    kind: str
    index: int
    row: int
    weight: np.ndarray
    tail_index: int = -1


def cost_blocks(spec: AgentSpec, p: np.ndarray, pattern: tuple[LeaderTerm, ...]) -> list[CostBlock]:
    """The residual blocks of J^i (eq. 2.32 when every d = 1, eq. 4.3 otherwise).

    Args:
        spec: The vehicle's a-priori knowledge (N, δ, Q, R, S).
        p: Terminal penalty P (also used for the leaders' tails: the fleet is homogeneous).
        pattern: Leader terms of this step.
    """
    n_h, dt = spec.horizon_steps, spec.dt
    q, r, s = dt * spec.Q, dt * spec.R, dt * spec.S
    blocks = [CostBlock("own_x", h, -1, q) for h in range(1, n_h + 1)]
    blocks.append(CostBlock("own_x", n_h, -1, p))
    blocks += [CostBlock("own_u", h, -1, r) for h in range(n_h)]
    for row, term in enumerate(pattern):
        d = term.delay
        for h in range(1, n_h + 1):
            if term.tail and h + d > n_h:
                blocks.append(CostBlock("couple_tail", h, row, s, tail_index=h - n_h + d))
            else:
                blocks.append(CostBlock("couple_ref", h, row, s))
        if term.tail:
            blocks += [CostBlock("tail_x", k, row, q) for k in range(1, term.tail + 1)]
            blocks.append(CostBlock("tail_x", term.tail, row, p))
            blocks += [CostBlock("tail_u", k, row, r) for k in range(term.tail)]
    return blocks


class ThetaLayout(NamedTuple):
    """Where each part of θ (:func:`stack_theta`) starts, for one problem's shape.

    Attributes:
        xc: Own target x^c (``target_samples`` rows of n).
        ref: Leaders' aligned plans (rows × (N + 1) × n).
        offsets: r^{ij} per leader term (rows × n).
        leader_xc: Leaders' targets (rows × n).
        y0: Tails' starts (rows × n).
        size: Length of θ.
    """

    xc: int
    ref: int
    offsets: int
    leader_xc: int
    y0: int
    size: int


def theta_layout(n: int, rows: int, horizon: int, target_samples: int) -> ThetaLayout:
    """The layout of θ for n states, ``rows`` leader terms, N = ``horizon``; x0 starts at 0.

    Raises:
        ValueError: ``target_samples`` is neither 1 (the held target) nor N + 1 (its trajectory).
    """
    if target_samples not in (1, horizon + 1):
        raise ValueError(f"target_samples must be 1 or N + 1 = {horizon + 1}, got {target_samples}")
    ref = n + target_samples * n
    offsets = ref + rows * (horizon + 1) * n
    leader_xc = offsets + rows * n
    y0 = leader_xc + rows * n
    return ThetaLayout(n, ref, offsets, leader_xc, y0, y0 + rows * n)


def stack_theta(
    x0: np.ndarray,
    xc: np.ndarray,
    refs: np.ndarray,
    offsets: np.ndarray,
    leader_xc: np.ndarray,
    y0: np.ndarray,
) -> np.ndarray:
    """The parameter vector θ every back-end takes (unused reference samples, NaN, become 0).

    Layout: [x0 (n), x^c, refs, offsets, leader targets, y0]; x^c is (n,) for a problem built
    with one target sample, (N + 1)·n for one built with the target's trajectory.

    Args:
        x0: Own state (n,).
        xc: Own target x^{c,i}: (n,) held over the horizon (eq. 2.32 as written: the target as
            known now), or (N + 1, n) its trajectory over the horizon when the vehicle knows it.
        refs: Leaders' aligned plans (rows, N + 1, n), NaN where a tail stands in.
        offsets: r^{ij} per leader term (rows, n).
        leader_xc: Leaders' targets x^{c,j} (rows, n), for the tail cost (4.3c).
        y0: Last sample of each leader's plan (rows, n): the tails' start (4.5c).
    """
    known = np.where(np.isnan(refs), 0.0, refs)  # a fifth of np.nan_to_num's cost here
    return np.concatenate(
        [x0, np.ravel(xc), known.ravel(), offsets.ravel(), leader_xc.ravel(), y0.ravel()]
    )


class ThetaBuilder:
    """θ (:func:`stack_theta`'s layout) of one coupling pattern, gathered in one call per step.

    The same vector as ``stack_theta(x0, xc, aligned_references(...), …)``: every entry of θ is
    one entry of the step's data (x0, x^c, the leaders' plans, offsets and targets, laid end to
    end) or 0 (a sample a tail stands in for), so θ is one ``take`` with an index built once.
    The ``"zero_input"`` tails are then propagated in place. The vector is reused by the next
    :meth:`fill`.

    Args:
        pattern: Leader terms.
        mode: Tail mode (see :class:`~controllers.settings.DRHCSettings`).
        horizon: N.
        n: State dimension.
        target_samples: 1 (the target held) or N + 1 (its trajectory).
    """

    def __init__(
        self, pattern: tuple[LeaderTerm, ...], mode: str, horizon: int, n: int, target_samples: int
    ) -> None:
        self.pattern, self.mode = pattern, mode
        self._horizon, self._n, self._samples = horizon, n, target_samples
        self._layout = theta_layout(n, len(pattern), horizon, target_samples)
        self.theta = np.zeros(self._layout.size)
        self._leaders = -1  # leader slots the index was built for
        self._index = np.zeros(0, dtype=np.intp)
        self._data = np.zeros(1)
        self._pieces: tuple[np.ndarray, ...] = ()

    def _build_index(self, leaders: int) -> None:
        """Where each entry of θ comes from in [x0, x^c, plans, offsets, targets, 0]."""
        n, nh, lay = self._n, self._horizon, self._layout
        plans = n + self._samples * n  # offsets of the parts in the data vector
        offsets = plans + leaders * (nh + 1) * n
        targets = offsets + leaders * n
        zero = targets + leaders * n
        per = np.arange(n)
        index = np.full(lay.size, zero, dtype=np.intp)
        index[: lay.ref] = np.arange(lay.ref)  # x0, x^c
        for row, term in enumerate(self.pattern):
            plan = plans + term.slot * (nh + 1) * n
            for h in range(nh + 1):
                if self.mode == "hold_last":
                    src = 0
                elif h + term.delay <= nh:
                    src = h + term.delay
                else:
                    continue  # a tail stands in (or zero_input propagates it below)
                dst = lay.ref + (row * (nh + 1) + h) * n
                index[dst : dst + n] = plan + src * n + per
            for part, start in ((lay.offsets, offsets), (lay.leader_xc, targets)):
                dst = part + row * n
                index[dst : dst + n] = start + term.slot * n + per
            dst = lay.y0 + row * n
            index[dst : dst + n] = plan + nh * n + per  # y0: the plan's last sample
        self._index, self._leaders = index, leaders
        # the data vector, its last entry the 0 of the tails' samples, and one view per piece
        # (written in place by fill: no concatenation)
        self._data = data = np.zeros(zero + 1)
        xc_shape = (self._samples, n) if self._samples > 1 else (n,)
        self._pieces = (
            data[:n],
            data[n:plans].reshape(xc_shape),
            data[plans:offsets].reshape(leaders, nh + 1, n),
            data[offsets:targets].reshape(leaders, n),
            data[targets:zero].reshape(leaders, n),
        )

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        state["_leaders"] = -1  # the pieces are views of the data: made again after unpickling
        state["_data"], state["_pieces"] = np.zeros(1), ()
        return state

    def fill(
        self,
        x0: np.ndarray,
        xc: np.ndarray,
        plans: np.ndarray,
        offsets: np.ndarray,
        leader_xc: np.ndarray,
        free_step: Callable[[np.ndarray], np.ndarray],
    ) -> np.ndarray:
        """θ for this step's data (the builder's own vector, valid until the next call).

        Args:
            x0: Own state (n,).
            xc: Own target (n,), or its trajectory (N + 1, n) for a builder of N + 1 samples.
            plans: The leaders' plans (L, N + 1, n) by slot.
            offsets: r^{ij} by slot (L, n).
            leader_xc: The leaders' targets x^{c,j} by slot (L, n).
            free_step: One zero-input step of a leader (``"zero_input"`` mode).
        """
        if len(plans) != self._leaders:
            self._build_index(len(plans))
        p_x0, p_xc, p_plans, p_offsets, p_targets = self._pieces
        p_x0[...] = x0
        p_xc[...] = xc
        p_plans[...] = plans
        p_offsets[...] = offsets
        p_targets[...] = leader_xc
        self._data.take(self._index, out=self.theta, mode="wrap")  # valid by construction
        if self.mode == "zero_input" and self.pattern:
            lay, rows = self._layout, len(self.pattern)
            refs = self.theta[lay.ref : lay.offsets].reshape(rows, self._horizon + 1, self._n)
            zero_input_tails(refs, plans, self.pattern, free_step)
        return self.theta
