"""``mismatch``: Algorithm 7.1, bandwidth allocation by the mismatch cost bound (thesis §7.1–7.2).

Per step k, vehicle i (Alg. 7.1 step 3):

a. finds, with its :class:`~controllers.allocators.bookkeeping.DelayBook`, the age d_ij of the
   plan x^{i,i}_{t_{k−d_ij}} each follower j is using now;
b. measures the mismatch ε^{i,j}(t) = x^{i,i}_{t_k}(t) − x^{i,i}_{t_{k−d_ij}}(t) at t_k and
   t_{k+1} and reduces it to one vector ε̄ (Remark 7.1, eq. 7.34);
c. solves Problem 7.1 (eq. 7.43) for the integer delays σ_ij that minimize the summed bound of
   Theorem 7.1, Σ_j ε̄_j′ W_j(σ_j) ε̄_j, subject to Σ_j K/(δ σ_ij) ≤ B (7.37);
d. returns the shares B_ij / B = K / (δ σ_ij B) (eq. 7.39), so the plan it broadcasts this step
   reaches follower j after exactly σ_ij steps.

Step 1 (initialization) and any step at which a follower holds none of my plans yet use the
equal split of eq. 7.40.

Eq. 7.34 is printed as ε̄ = (ε(t_{k+1}) − ε(t_k)) / 2. Read literally, that is half the change of
the mismatch over the step, which vanishes for a constant mismatch; the remark calls it an
approximation of the mismatch "for interval [t_k, t_{k+1}]", i.e. a constant standing in for
ε(·) there, so the default is the trapezoidal mean (ε(t_k) + ε(t_{k+1})) / 2
(``mismatch_estimate="mean"``); ``"as_printed"`` uses the printed formula.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from controllers.allocators.bookkeeping import DelayBook
from controllers.allocators.bound import (
    W_LIMIT,
    FollowerModel,
    MismatchBound,
    printed_bound_matrices,
)
from controllers.allocators.equal import equal_shares
from controllers.allocators.problem71 import REL_TIE, Problem71, shares_for_delays
from controllers.allocators.unrolled import Unrolled, build_totals
from controllers.terminal import shared_terminal_penalty
from drhc_env.controller import ControllerError, settings_from
from drhc_env.network.bandwidth import bandwidth_share, delivery_steps
from drhc_env.spec import AgentSpec

FORM_LIMIT = 1 << 18
"""Largest :func:`choice_forms` (entries) built at ``reset``; beyond it, per step, the bound of
every follower and delay is computed and Problem 7.1 solved from that table."""


def choice_forms(w: np.ndarray, table: np.ndarray) -> np.ndarray:
    """The summed bound of Theorem 7.1 of every choice as quadratic forms in u = 2ε̄.

    Σ_j ε̄_j′W(σ_{t,j})ε̄_j = u′B_t u with B_t block-diagonal in ¼W(σ_{t,j}) (¼: a power of two,
    exact). Returns every B_t side by side, (F · n, T · F · n): ``(u @ B).reshape(T, -1) @ u``
    is the bound of all T choices in one go.

    Args:
        w: W(σ) per candidate delay, (len(σ), n, n).
        table: Problem 7.1's feasible choices as candidate indices, (T, F).
    """
    n = w.shape[1]
    t, f = table.shape
    out = np.zeros((f, n, t, f, n))
    for j in range(f):
        out[j, :, :, j, :] = 0.25 * w[table[:, j]].transpose(1, 0, 2)  # [b, t, a] = W_ba
    return out.reshape(f * n, t * f * n)


def first_within_tie(totals: Sequence[float]) -> int:
    """The first choice whose bound is within the tie tolerance of the cheapest (Problem 7.1).

    Returns -1 for a negative or non-finite bound (Problem 7.1 rejects those; the caller
    solves it from the table, which raises or handles them as it does).
    """
    best = min(totals)
    if not (best >= 0.0 and math.isfinite(sum(totals))):
        return -1
    bar = best * (1.0 + REL_TIE)
    for i, t in enumerate(totals):
        if t <= bar:
            return i
    return -1  # (unreachable: best itself qualifies)


@dataclass(frozen=True)
class MismatchSettings:
    """Settings of the ``mismatch`` allocator.

    Attributes:
        max_delay: Largest delay σ (steps) Problem 7.1 may assign; 0 = max(N, 2 × the delay of
            the equal split). Keep it within the scenario's ``network.max_delay_steps``, beyond
            which the network drops messages as overdue.
        mismatch_estimate: ``"mean"`` (ε(t_k) + ε(t_{k+1}))/2 or ``"as_printed"``
            (ε(t_{k+1}) − ε(t_k))/2 for ε̄ of eq. 7.34.
        follower_leaders: N_l^j of every follower; 0 = as many as this vehicle has (the fleet is
            homogeneous; exact for the undirected triangle).
        propagation: ``"exact"`` — Δx, Δu are the halves of e^{τĀ} M Δȳ (eqs. 7.26–7.30);
            ``"as_printed"`` — the block-wise exponentials of eqs. 7.14–7.15 as printed (see
            :mod:`controllers.allocators.bound`).
    """

    max_delay: int = 0
    mismatch_estimate: Literal["mean", "as_printed"] = "mean"
    follower_leaders: int = 0
    propagation: Literal["exact", "as_printed"] = "exact"

    def __post_init__(self) -> None:
        if self.max_delay < 0:
            raise ValueError(f"max_delay must be >= 0 (0: automatic), got {self.max_delay}")
        if self.follower_leaders < 0:
            raise ValueError(
                f"follower_leaders must be >= 0 (0: automatic), got {self.follower_leaders}"
            )


class MismatchAllocator:
    """Alg. 7.1: more bandwidth to the follower whose mismatch bound (Thm 7.1) is larger.

    Args:
        **settings: Fields of :class:`MismatchSettings` (unknown keys raise).

    Attributes:
        delays: σ_ij chosen at the last step (the equal split's delays before the first
            allocation).
        eps_bar: ε̄ per follower at the last step, (F, n) (a property).

    At these sizes NumPy's per-call cost, not arithmetic, is what a step costs. The book keeps
    every plan as its bytes, so the samples t_k and t_{k+1} of today's plan and of every held
    plan are one :mod:`struct` read each; when Problem 7.1 is small, the bounds of the choices
    that can win are one straight-line Python function written at ``reset``
    (:func:`~controllers.allocators.unrolled.build_totals`), else the bound of every choice is
    two products with a matrix built at ``reset`` (:func:`choice_forms`, up to
    :data:`FORM_LIMIT`) or Problem 7.1 is solved from the bound table. The first choice within
    the tie tolerance of the cheapest wins (the tie-break of
    :class:`~controllers.allocators.problem71.Problem71`).
    """

    name = "mismatch"

    def __init__(self, **settings: Any) -> None:
        self.settings = settings_from(MismatchSettings, settings, self.name)
        self._spec: AgentSpec | None = None

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Precompute W(σ) for every candidate delay (Theorem 7.1) and clear the buffer.

        Resetting for the same (frozen) spec object again keeps W(σ), Problem 7.1 and its
        unrolled code, and only clears the episode's state (the delay book, ε̄, the counters).
        """
        if spec is self._spec:
            self._new_episode()
            return
        st = self.settings
        self._spec = spec
        n_f = len(spec.followers)
        self.n_followers = n_f
        dt, k_bytes, band = spec.dt, spec.packet_bytes, spec.bandwidth
        self._packets = np.full(n_f, k_bytes)
        self._unpadded = spec.max_followers == n_f  # (else the delays of empty slots follow)
        self._equal = equal_shares(spec)
        self._equal.flags.writeable = False
        lo = max(1, int(delivery_steps(k_bytes, band, dt)))  # the whole of B for one follower
        equal_delay = max(1, int(delivery_steps(n_f * k_bytes, band, dt)))  # eq. 7.40
        hi = st.max_delay or max(spec.horizon_steps, 2 * equal_delay)
        self.equal_delays = tuple([equal_delay] * n_f)
        self.delays: tuple[int, ...] = self.equal_delays
        self._u = np.zeros(n_f * spec.model.n)  # 2ε̄ of every follower at the last step
        # (today's plan, k, held send steps, held plans) of the last step that computed ε̄
        self._samples: tuple[bytes, int, list[int], list[bytes | None]] | None = None
        self.book = DelayBook(n_f, capacity=2 * max(hi, lo) + 16)
        self._mean = st.mismatch_estimate == "mean"
        self._dt, self._n = spec.dt, spec.model.n
        self._last = spec.horizon_steps  # a plan's last sample
        n = spec.model.n
        self._two, self._one, self._row = struct.Struct(f"{2 * n}d"), struct.Struct(f"{n}d"), 8 * n
        self._forms: np.ndarray | None = None
        self._unrolled: Unrolled | None = None
        self._kept_delays: list[tuple[int, ...]] = []  # (their 0/1 reallocation, their shares)
        self._kept_moved: list[int] = []
        self._kept_shares: list[np.ndarray] = []
        self.reallocations = 0
        self.calls = 0
        if n_f == 0:
            self._candidates = range(lo, lo + 1)
            return
        model = spec.model
        a, b = model.linearize(np.zeros(model.n), np.zeros(model.m))
        n_lead = st.follower_leaders or len(spec.leaders)
        p = spec.P
        if p is None:
            try:
                p = shared_terminal_penalty(a, b, spec.Q, spec.R, spec.S, n_lead)[0]
            except (ValueError, np.linalg.LinAlgError):  # not stabilizable: no terminal term
                p = np.zeros((model.n, model.n))
        follower = FollowerModel(a, b, spec.Q, spec.R, spec.S, p, n_lead, dt, spec.horizon)
        delays = range(lo, max(hi, lo) + 1)
        if st.propagation == "as_printed":
            with np.errstate(over="ignore", invalid="ignore"):
                mats = printed_bound_matrices(follower, delays)
        else:
            mats = MismatchBound(follower, delays).matrices
        ok = [bool(np.all(np.abs(w) <= W_LIMIT)) for w in mats]  # (all, for "exact")
        last = len(ok) if all(ok) else max(ok.index(False), 1)
        self._candidates = range(lo, lo + last)
        self._w = mats[:last]
        self._w_flat = np.ascontiguousarray(self._w.reshape(last, -1).T)  # (n², len(σ))
        # The budget must admit every follower at the largest delay offered.
        if bandwidth_share(n_f * k_bytes, lo + last - 1, dt, band) > 1 + 1e-12:
            need = int(delivery_steps(n_f * k_bytes, band, dt))
            raise ControllerError(
                f"mismatch: max_delay={lo + last - 1} steps cannot serve {n_f} followers with"
                f" K={k_bytes:g} B and B={band:g} B/s; it must be at least {need}"
            )
        self._problem = Problem71(self._candidates, self._packets, dt, band)
        self._shares_of: dict[tuple[int, ...], np.ndarray] = {}
        # Followers holding the same plan see the same ε̄; often one choice is optimal for any ε̄.
        common = self._problem.common_mismatch_choice(self._w)
        self._common_delays = None if common is None else common.delays
        table = self._problem.table
        built = self._build_unrolled()
        if built is not None:
            self._unrolled = built
            self._kept_delays = [self._problem.choices[i] for i in built.kept]
            self._kept_moved = [int(d != self.equal_delays) for d in self._kept_delays]
            self._kept_shares = [self._new_shares(d) for d in self._kept_delays]
        elif table is not None and len(table) * (n_f * model.n) ** 2 <= FORM_LIMIT:
            self._forms = choice_forms(self._w, table)

    def _new_episode(self) -> None:
        """Clear what an episode changes (the delay book, ε̄, the counters)."""
        self.delays = self.equal_delays
        self._u = np.zeros(self.n_followers * self._n)
        self._samples = None
        self.book = DelayBook(self.n_followers, capacity=self.book.capacity)
        self.reallocations = self.calls = 0

    def _build_unrolled(self) -> Unrolled | None:
        assert self._spec is not None
        choices = self._problem.choices
        return build_totals(self._w, self._candidates, choices, self._mean, self._last)

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in ("_two", "_one", "_unrolled"):  # (struct and generated code: rebuilt)
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._unrolled = None
        if self._spec is None:
            return
        n = self._n
        self._two, self._one = struct.Struct(f"{2 * n}d"), struct.Struct(f"{n}d")
        if self._kept_delays:
            self._unrolled = self._build_unrolled()

    def allocate(self, obs: Mapping[str, np.ndarray], plan: np.ndarray) -> np.ndarray:
        """Alg. 7.1 step 3: the shares for the plan broadcast this step (a read-only array)."""
        if self._spec is None:
            raise RuntimeError("mismatch: call reset(spec) before allocate()")
        self.calls += 1
        n_f = self.n_followers
        k = round(obs["time"].item() / self._dt)
        book = self.book
        # the message sent at k − 1 travels with the delays the env reports now; the book keeps
        # today's plan (as bytes) and reads what has arrived by t_k
        delays = obs["follower_delays"].tolist()
        today, held = book.advance(k, delays if self._unpadded else delays[:n_f], plan)
        if n_f == 0:
            return self._equal
        if -1 in held:  # a follower holds none of my plans yet
            self.delays = self.equal_delays
            return self._equal
        if self._common_delays is not None and held.count(held[0]) == n_f:
            return self._shares(self._common_delays)  # exact: see Problem71.common_mismatch_choice
        # Sample h of a plan sent at t_s predicts t_s + hδ: the old plan's prediction for t_k is
        # its sample d_ij; past its end, its last sample stands in.
        data = book.held_data()
        self._samples = (today, k, held[:], data[:])
        unrolled = self._unrolled
        if unrolled is not None:
            i = unrolled.step(today, k, held, data)
            if i >= 0:  # (as _shares, with the choice's shares and counter at hand)
                self.delays = self._kept_delays[i]
                self.reallocations += self._kept_moved[i]
                return self._kept_shares[i]
        return self._shares(self.choice(self.u))

    @property
    def u(self) -> np.ndarray:
        """2ε̄ (u) of every follower at the last step that computed it (eq. 7.34), (F · n,).

        ε^{i,j}(t) = x^{i,i}_{t_k}(t) − x^{i,i}_{t_{k−d_ij}}(t) at t_k and t_{k+1}; u_j is their
        sum (``mean``) or difference (as printed), each rounded once.
        """
        if self._samples is not None:
            today, k, held, data = self._samples
            last, two, one, row = self._last, self._two, self._one, self._row
            now = two.unpack_from(today) if last else one.unpack_from(today) * 2
            n, mean, u = self._n, self._mean, list[float]()
            for s, d in zip(held, data, strict=True):
                assert d is not None
                o = (
                    two.unpack_from(d, (k - s) * row)
                    if k - s < last
                    else one.unpack_from(d, last * row) * 2
                )
                u += [
                    (now[a] - o[a]) + (now[n + a] - o[n + a])
                    if mean
                    else (now[n + a] - o[n + a]) - (now[a] - o[a])
                    for a in range(n)
                ]
            self._u, self._samples = np.array(u), None
        return self._u

    def choice(self, u: np.ndarray | Sequence[float]) -> tuple[int, ...]:
        """Problem 7.1's delays for u = 2ε̄ of every follower, (F · n,) (eq. 7.34, Theorem 7.1).

        By the unrolled bound of :func:`~controllers.allocators.unrolled.build_totals` or by
        :func:`choice_forms` when either was built, else (and for a negative or non-finite best
        bound, which :class:`~controllers.allocators.problem71.Problem71` rejects) by
        :meth:`table_choice`. They agree up to the order of the sums: only two choices whose
        bounds differ by 1e-12 relative (the tie tolerance) to within rounding could swap.
        """
        unrolled = self._unrolled
        if unrolled is not None:
            n, zero = self._n, (0.0,) * self._n
            flat = np.asarray(u, dtype=float).ravel().tolist()
            # u_j = (0 − (−u_j)) ± (0 − 0): the samples that give u exactly
            neg = [tuple(-x for x in flat[j * n : (j + 1) * n]) for j in range(self.n_followers)]
            old = [v + zero if self._mean else zero + v for v in neg]
            i = unrolled.decide(zero * 2, *old)
            if i >= 0:
                return self._kept_delays[i]
            return self.table_choice(np.asarray(u, dtype=float))
        forms = self._forms
        u = np.asarray(u, dtype=float)
        if forms is not None:
            total = np.dot(np.dot(u, forms).reshape(-1, len(u)), u)  # the bound of every choice
            i = int(total.argmin())
            best = float(total[i])
            if best >= 0.0 and math.isfinite(best):
                if i:  # the first choice within the tie tolerance of the cheapest
                    bar = best * (1.0 + REL_TIE)
                    first = int((total[:i] <= bar).argmax())
                    if total[first] <= bar:
                        i = first
                return self._problem.choices[i]
        return self.table_choice(u)

    def table_choice(self, u: np.ndarray) -> tuple[int, ...]:
        """Problem 7.1 solved from the table of every follower's bound at every delay.

        Args:
            u: 2ε̄ of every follower, (F · n,) or (F, n).
        """
        eps = 0.5 * np.reshape(u, (self.n_followers, -1))  # eq. 7.34
        outer = (eps[:, :, None] * eps[:, None, :]).reshape(len(eps), -1)
        costs = outer @ self._w_flat  # ε̄′W(σ)ε̄ for every σ (Theorem 7.1), (F, len(σ))
        return self._problem.solve(costs).delays

    @property
    def eps_bar(self) -> np.ndarray:
        """ε̄ per follower at the last step that computed it (eq. 7.34), (F, n)."""
        return 0.5 * self.u.reshape(-1, self._n)

    def _shares(self, delays: tuple[int, ...]) -> np.ndarray:
        """Alg. 7.1 step 3.d for the chosen delays (cached per choice)."""
        self.delays = delays
        self.reallocations += int(delays != self.equal_delays)
        out = self._shares_of.get(delays)
        return self._new_shares(delays) if out is None else out

    def _new_shares(self, delays: tuple[int, ...]) -> np.ndarray:
        assert self._spec is not None
        spec = self._spec
        out = np.zeros_like(self._equal)
        out[: self.n_followers] = shares_for_delays(delays, self._packets, spec.dt, spec.bandwidth)
        out.flags.writeable = False  # handed out as is: callers cannot corrupt the cache
        self._shares_of[delays] = out
        return out

    def counters(self) -> dict[str, float]:
        """Per-episode counters: steps whose delays differ from the equal split's."""
        return {"alloc_reallocations": float(self.reallocations)}
