"""``tube_drhc``: the fault-tolerant Tube-DRHC of Algorithm 5.3 (thesis §5.3, Problem 5.3).

The delayed DRHC of Ch. 4 (:class:`~controllers.drhc.DelayedDRHC`, tail estimation) plus, for a
vehicle *involved in a fault*:

* the manoeuvrability constraint |u_{t_k}(t) − u_{t_{k−1}}(t)| ≤ μ on the overlap
  [t_k, t_{k−1} + T] (5.31f): the own inputs h = 0 … N − 2 stay within μ of the previous plan's
  inputs h + 1 (the last input, beyond the overlap, is free in U). It is a box on the inputs, so
  the problem stays a QP (or the same NLP) and the shifted previous plan remains feasible;
* the desired offsets enlarged by the tube radius around each delayed leader (5.28–5.29):
  r^{ij} ← r^{ij} + sign(r^{ij}) α^j on the position axes, where α^j is the leader's tube at its
  plan's age d (eq. 5.9 with β(d) = d³ δ μ′μ for LTI models; the Alg. 5.2 table at t_k for
  nonlinear ones, constant over the horizon).

Involved (decentralized: from the observation only): the own device or a leader link is faulty
(by the vehicle's own diagnosis ``diagnosed_faults`` when the scenario runs a diagnoser, Ch. 3;
by the ground-truth ``fault_flags`` without one or with ``oracle_diagnosis``), or an outgoing
link is slow (``follower_delays`` > 1: the followers see this vehicle's plans late, so it must
restrict its manoeuvrability for their tubes to hold).

Formations (§5.3.2): ``"tight"`` enlarges only the offsets to delayed leaders (the thesis's
default); ``"loose"`` enlarges every offset of an involved vehicle radially by the largest tube
radius, r ← r (‖r‖ + α*)/‖r‖, keeping the formation's shape. A vehicle that neither sees a fault
nor a delayed leader cannot know about it, so in a decentralized fleet "loose" spreads only as
far as the fault is observed.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar, Literal

import numpy as np

from controllers.drhc import DRHCController
from controllers.qp import Solution
from controllers.settings import DRHCSettings
from controllers.tubes.monitor import TubeMonitor
from controllers.tubes.provider import TubeRadii
from controllers.tubes.report import default_mu
from drhc_env.controller import ControllerError, settings_from
from drhc_env.spec import AgentSpec


@dataclass(frozen=True)
class TubeSettings:
    """Settings of the tube controllers (next to :class:`~controllers.settings.DRHCSettings`).

    Attributes:
        mu: Manoeuvrability μ on every input component (input units); ``None``: 2.5 % of the
            range of U (:func:`~controllers.tubes.report.default_mu`). The same μ is assumed for
            the neighbours (homogeneous fleet).
        formation: ``"tight"`` or ``"loose"`` (§5.3.2).
        min_delay: Leaders whose plan is at least this old (steps) get a tube (1: always).
        tube_method: LTI tube method: ``"auto"``, ``"lmi"`` or ``"gramian"``.
        tube_starts: Multi-start count of the nonlinear tube NLPs (Alg. 5.2).
    """

    mu: float | None = None
    formation: Literal["tight", "loose"] = "tight"
    min_delay: int = 2
    tube_method: Literal["auto", "lmi", "gramian"] = "auto"
    tube_starts: int = 4

    def __post_init__(self) -> None:
        if self.mu is not None and not (np.isfinite(self.mu) and self.mu >= 0):
            raise ValueError(f"mu must be finite and >= 0, got {self.mu}")
        if self.min_delay < 1:
            raise ValueError(f"min_delay must be >= 1, got {self.min_delay}")
        if self.tube_starts < 1:
            raise ValueError(f"tube_starts must be >= 1, got {self.tube_starts}")


def split_settings(
    settings: Mapping[str, Any], own: type[Any], owner: str
) -> tuple[dict[str, Any], Any]:
    """Split ``settings`` into the DRHC ones and ``own`` (a dataclass); unknown keys raise."""
    mine = {f.name for f in fields(own)}
    base = {f.name for f in fields(DRHCSettings)}
    unknown = sorted(set(settings) - mine - base)
    if unknown:
        raise ControllerError(
            f"{owner}: unknown setting(s) {unknown}; allowed: {sorted(mine | base)}"
        )
    return (
        {k: v for k, v in settings.items() if k in base},
        settings_from(own, {k: v for k, v in settings.items() if k in mine}, owner),
    )


class TubeDRHC(DRHCController):
    """Alg. 5.3: delayed DRHC with manoeuvrability bound (5.31f) and tube-enlarged offsets."""

    name: ClassVar[str] = "tube_drhc"
    default_tail: ClassVar[str] = "estimate"

    def __init__(self, **settings: Any) -> None:
        base, self.tube_settings = split_settings(settings, TubeSettings, self.name)
        super().__init__(**base)

    def reset(self, spec: AgentSpec, seed: int | None = None) -> None:
        """Prepare the problems and the tube radii (offline: LMI/Gramian or Alg. 5.2 cache)."""
        super().reset(spec, seed)
        ts = self.tube_settings
        model = spec.model
        self.mu = default_mu(model) if ts.mu is None else np.full(model.m, float(ts.mu))
        nonlinear = {} if model.is_lti else {"starts": ts.tube_starts}
        self.radii = TubeRadii(model, spec.dt, spec.horizon_steps, ts.tube_method, **nonlinear)
        self.monitor = TubeMonitor()
        self._own_box: tuple[np.ndarray, np.ndarray] | None = None
        self._now_tubes: dict[str, np.ndarray] = {}
        self.constrained_steps = 0
        self.enlarged_steps = 0
        self._prepare_box(spec)

    # -- Alg. 5.3 -----------------------------------------------------------------------------
    def involved(self, obs: Mapping[str, np.ndarray]) -> bool:
        """Whether this vehicle is involved in a fault (own/leader fault, or slow followers)."""
        if self.fault_view(obs).max() > 0.5:
            return True
        nf = self._n_followers
        return nf > 0 and float(np.asarray(obs["follower_delays"])[:nf].max()) > 1.5

    def fault_view(self, obs: Mapping[str, np.ndarray]) -> np.ndarray:
        """Faulty-or-not of [own device, leader slots] that Alg. 5.3 acts on.

        :meth:`fault_source` (own diagnosis, or ground truth with ``oracle_diagnosis``); the
        ground-truth ``fault_flags`` when the scenario runs no diagnoser.
        """
        flags = self.fault_source(obs)
        return np.asarray(obs["fault_flags"]) if flags is None else flags

    def leader_tubes(self, obs: Mapping[str, np.ndarray]) -> dict[int, np.ndarray]:
        """α^j tables (N + 1, p) per leader slot that gets a tube (delayed or faulty)."""
        flags = self.fault_view(obs).tolist()
        ages = np.asarray(obs["leader_ages"]).tolist()
        min_delay = self.tube_settings.min_delay
        out = {}
        for slot, present in enumerate(np.asarray(obs["leader_mask"]).tolist()):
            if present > 0.5:
                d = max(round(ages[slot]), 1)
                if d >= min_delay or flags[1 + slot] > 0.5:
                    out[slot] = self.radii.table(d, self.mu)
        return out

    def enlarged_offsets(
        self, obs: Mapping[str, np.ndarray], tubes: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """The offsets r^{ij} after eqs. 5.28–5.29 (tight) or the radial expansion (loose)."""
        spec = self._spec
        assert spec is not None
        pos = list(spec.model.position_index)
        offsets = np.array(obs["leader_offsets"], dtype=float)
        if not tubes:
            return offsets
        ages = np.asarray(obs["leader_ages"]).tolist()
        alpha = np.zeros((len(offsets), len(pos)))  # α^j now, per leader slot (0: no tube)
        for s, tab in tubes.items():
            alpha[s] = tab[min(max(round(ages[s]), 1), len(tab) - 1)]
        r = offsets[:, pos]
        if self.tube_settings.formation == "tight":
            offsets[:, pos] = r + np.sign(r) * alpha
            return offsets
        norm = np.linalg.norm(r, axis=1)
        grow = float(alpha.max())
        scale = np.where(
            (np.asarray(obs["leader_mask"]) > 0.5) & (norm > 0),
            (norm + grow) / np.where(norm > 0, norm, 1.0),
            1.0,
        )
        offsets[:, pos] = r * scale[:, None]
        return offsets

    def act(self, obs: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Steps 2–7 of Alg. 5.3 for one observation."""
        spec = self._spec
        if spec is None:
            raise RuntimeError(f"{self.name}: call reset(spec) before act()")
        involved = self.involved(obs)
        tubes = self.leader_tubes(obs) if involved else {}
        self._track_tubes(obs, tubes)
        self._own_box = self.manoeuvrability_box() if involved else None
        self.constrained_steps += int(self._own_box is not None)
        if tubes:
            self.enlarged_steps += 1
            obs = {**obs, "leader_offsets": self.enlarged_offsets(obs, tubes)}
        return super().act(obs)

    def _prepare_box(self, spec: AgentSpec) -> None:
        """U over the horizon (N, m), the start of every box of eq. 5.31f, and N_f."""
        self._u_lo = np.tile(spec.model.u_min, (spec.horizon_steps, 1))
        self._u_hi = np.tile(spec.model.u_max, (spec.horizon_steps, 1))
        self._n_followers = len(spec.followers)

    def manoeuvrability_box(self) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounds (N, m) of eq. 5.31f around the previous plan's inputs (None before one)."""
        prev = self._prev
        spec = self._spec
        if prev is None or spec is None or not np.all(np.isfinite(prev.u)):
            return None
        lo, hi = self._u_lo.copy(), self._u_hi.copy()
        np.maximum(lo[:-1], prev.u[1:] - self.mu, out=lo[:-1])
        np.minimum(hi[:-1], prev.u[1:] + self.mu, out=hi[:-1])
        return lo, hi

    def tube_radii(self) -> dict[str, np.ndarray]:
        """α^j (p,) now, by leader agent name, of the tubes this step used (for plots)."""
        return dict(self._now_tubes)

    def _solve(self, problem: Any, theta: np.ndarray, x0: np.ndarray) -> Solution:
        if self._own_box is None:
            return super()._solve(problem, theta, x0)
        sol: Solution = problem.solve(theta, x0, own_box=self._own_box)
        return sol

    def _track_tubes(self, obs: Mapping[str, np.ndarray], tubes: Mapping[int, np.ndarray]) -> None:
        """Feed the tube monitor with this step's held plans and predicted tubes."""
        pending = self.monitor.pending_slots()
        if not tubes and not pending:  # nothing to check, store or draw (the usual case)
            if self._now_tubes:
                self._now_tubes = {}
            return
        spec = self._spec
        assert spec is not None
        k = round(float(obs["time"][0]) / spec.dt)
        pos = list(spec.model.position_index)
        ages = obs["leader_ages"]
        self._now_tubes = {
            spec.leaders[s]: tab[min(max(round(float(ages[s])), 1), len(tab) - 1)]
            for s, tab in tubes.items()
            if s < len(spec.leaders)
        }
        # Only slots with a tube now or a prediction pending need the monitor (it has nothing
        # to check or store for the others).
        for slot in [int(s) for s in np.flatnonzero(obs["leader_mask"] > 0.5)]:
            if slot in tubes or slot in pending:
                send = k - round(float(ages[slot]))
                self.monitor.update(slot, send, obs["leader_plans"][slot][:, pos], tubes.get(slot))

    def counters(self) -> dict[str, float]:
        """Solver counters plus the tube counters (checks, violations, constrained steps)."""
        return {
            **super().counters(),
            **self.monitor.counters(),
            "manoeuvrability_steps": float(self.constrained_steps),
            "enlarged_steps": float(self.enlarged_steps),
        }
