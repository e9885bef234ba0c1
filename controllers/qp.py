"""The DRHC problem of an LTI vehicle as a condensed QP (eqs. 2.32 / 4.3–4.5).

States are eliminated with the exact ZOH discretization (x_h = Φ_h x_0 + Γ_h U), so the decision
vector is z = [U; V_1; …] (own inputs and each estimated tail's inputs). Every per-step datum
(x_0, the targets, the leaders' aligned plans, offsets, tail starts) enters through one parameter
vector θ, and every residual of the cost is affine in (z, θ). Hence

* the unconstrained optimum is z* = K θ with K precomputed once per coupling pattern (one
  matrix-vector product per solve), and it *is* the constrained optimum whenever it satisfies the
  constraints (the problem is convex);
* otherwise the QP min ½ z′Hz + (Gθ)′z s.t. box(U), box(V), polygonal speed bounds is solved by
  DAQP through its own workspace (:mod:`controllers.daqp_qp`), warm-started from the last
  active set.

With a terminal set (``terminal_set=true``, eqs. 2.34c / 4.5e) its polytopic inner
approximation C(x_N − x^c_N) ≤ d (:mod:`controllers.terminal_set`) is one more block of general
rows, and so is C(y_d − x^{c,j}) ≤ d for the last state of each estimated tail (the second line
of eq. 4.5e): in the fast path's bounds (``_fast_lo``/``_fast_hi``, the last rows of w) and in
both DAQP workspaces, so a feasible answer has x_N and every tail's end inside the ellipsoid.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from controllers.condensing import LiftedDynamics, SpeedBound, WeightRoots, condense
from controllers.cost import CostBlock, LeaderTerm, cost_blocks, theta_layout
from controllers.daqp_qp import CondensedSolves
from controllers.problem import OwnBox, Solution, own_box_bounds
from controllers.terminal_set import TailEnd, TerminalSet, condensed_rows
from drhc_env.models import LTIModel
from drhc_env.spec import AgentSpec


def satisfies_bounds(qp: Any, z: np.ndarray, theta: np.ndarray, tol: float = 1e-9) -> bool:
    """Whether z of a condensed QP ``qp`` meets its input boxes and the true ‖v‖ ≤ v_max.

    ``qp`` provides ``lbz``, ``ubz`` and ``speed`` (a :class:`~controllers.condensing.SpeedBound`).
    """
    if (z < qp.lbz - tol).any() or (z > qp.ubz + tol).any():
        return False
    speed: SpeedBound = qp.speed
    return not speed.bounded or speed.within(z, speed.offset(theta))


_SCRATCH = ("_bounds_buffer", "_narrow_views", "_scratch", "_w", "_y", "_w_head", "_w_u", "_y_x",
            "_y_v", "_speeds")  # fmt: skip
"""A :class:`CondensedQP`'s per-copy buffers and views (made by ``_own_buffers``, not pickled)."""


class CondensedQP:
    """The QP of one vehicle for one coupling pattern (built once, solved every step).

    Args:
        spec: The vehicle's a-priori knowledge.
        model: Its LTI model (also the leaders' model).
        p: Terminal penalty.
        pattern: Leader terms (slots, delays, tail lengths).
        speed_sides: Sides of the polygon inscribed in ‖v‖ ≤ v_max.
        target_samples: 1 (the target held over the horizon) or N + 1 (its trajectory).
        terminal: The terminal set Ω of x_N (eq. 2.34c / 4.5e), imposed through its inner
            polytope; ``None``: no terminal constraint (the default).
        terminal_tails: With ``terminal``, also put each estimated tail's last state in its
            leader's X_f^j (the second line of eq. 4.5e; :mod:`controllers.terminal_set`).

    Attributes:
        terminal: The terminal rows (:class:`~controllers.terminal_set.TerminalRows`) or
            ``None``.
    """

    def __init__(
        self,
        spec: AgentSpec,
        model: LTIModel,
        p: np.ndarray,
        pattern: tuple[LeaderTerm, ...],
        speed_sides: int = 16,
        target_samples: int = 1,
        terminal: TerminalSet | None = None,
        terminal_tails: bool = True,
    ) -> None:
        stepper = model.make_stepper(spec.dt)
        n, m, nh = model.n, model.m, spec.horizon_steps
        self.n, self.m, self.nh, self.pattern = n, m, nh, pattern
        rows = len(pattern)
        tails = [t.tail for t in pattern]
        # z = [U (nh·m), V_row (tail·m) …]
        z_off = np.cumsum([0, nh * m, *[t * m for t in tails]])
        self.nz = nz = int(z_off[-1])
        # θ = [x0, xc (target_samples, n), refs (rows, nh+1, n), offsets, leader targets, y0]
        self._theta_layout = lay = theta_layout(n, rows, nh, target_samples)
        self.target_samples = target_samples
        th_x0, th_y0 = 0, lay.y0
        self.ntheta = nth = lay.size

        lifted = LiftedDynamics(stepper.ad, stepper.bd, max([nh, *tails]))
        self._phi = lifted.phi(nh)  # (nh+1, n, n)
        self._gamma = lifted.gammas(nh)  # (nh+1, n, nh·m)
        self._nu = nh * m
        self._phi_flat = self._phi.reshape(-1, n)  # the plan of every sample in one product
        self._gamma_flat = self._gamma.reshape(-1, nh * m)

        roots = WeightRoots()
        a_rows, b_rows = [], []
        for blk in cost_blocks(spec, p, pattern):
            a_blk, b_blk = self._affine_block(blk, lifted, z_off)
            w = roots(blk.weight)
            a_rows.append(w @ a_blk)
            b_rows.append(w @ b_blk)
        self._k, self._h, self._g = condense(a_rows, b_rows)  # z* = Kθ; ∇ = Hz + Gθ

        # Bounds: own inputs in U, tail inputs in U^j (homogeneous fleet).
        self.lbz = np.tile(model.u_min, nz // m)
        self.ubz = np.tile(model.u_max, nz // m)
        # Planar velocity of a state is C_v x (linear for LTI models).
        cv = np.stack([model.planar_velocity(e) for e in np.eye(n)], axis=1)  # (2, n)
        vel_z, vel_t = [], []  # velocity at each own and tail sample = vel_z z + vel_t θ
        for h in range(1, nh + 1):
            vz = np.zeros((2, nz))
            vz[:, : nh * m] = cv @ self._gamma[h]
            vt = np.zeros((2, nth))
            vt[:, th_x0 : th_x0 + n] = cv @ self._phi[h]
            vel_z.append(vz)
            vel_t.append(vt)
        for row, t in enumerate(tails):
            for s in range(1, t + 1):
                vz = np.zeros((2, nz))
                vz[:, z_off[1 + row] : z_off[2 + row]] = cv @ lifted.gamma(s, t)
                vt = np.zeros((2, nth))
                vt[:, th_y0 + row * n : th_y0 + (row + 1) * n] = cv @ lifted.powers[s]
                vel_z.append(vz)
                vel_t.append(vt)
        self.speed = SpeedBound(
            np.vstack(vel_z) if vel_z else np.zeros((0, nz)),
            np.vstack(vel_t) if vel_t else np.zeros((0, nth)),
            model.speed_max,
            speed_sides,
        )
        self.terminal = None
        if terminal is not None:  # x_N − x^c_N, with x^c_N the target's last sample (or held)
            xc_n = lay.xc + (nh * n if target_samples > 1 else 0)
            ends = tuple(
                TailEnd(
                    int(z_off[1 + row]),
                    lifted.gamma(t, t),
                    lifted.powers[t],
                    th_y0 + row * n,
                    lay.leader_xc + row * n,
                )
                for row, t in enumerate(tails)
                if t and terminal_tails
            )
            self.terminal = condensed_rows(
                terminal, self._gamma[nh], self._phi[nh], nz, nth, xc_n, ends
            )
        self._fast_maps(cv)
        # DAQP's workspaces (set up on the first constrained solve, shared by every clone)
        self.constrained = CondensedSolves(self._h, self.speed, self.terminal)
        self._own_buffers()

    def _fast_maps(self, cv: np.ndarray) -> None:
        """The two products of a solve, and the bounds that make z* feasible.

        ``_fast`` maps θ to w = [U*; x0; V*; v_tails]: the own inputs of z* = Kθ, x0 copied
        from θ (exactly: a row of 1 and 0s), the tails' inputs, and the tails' planar
        velocities, then (with a terminal set) the terminal rows C(x_N − x^c_N), from
        ``_tails_end`` on. ``_plan`` maps [U; x0] to [x_0 … x_N; v_1 … v_N]: the plan and its own
        planar velocities. z* is feasible when w lies in [``_fast_lo``, ``_fast_hi``] (U in U,
        |v_x|, |v_y| ≤ v_max/√2 on the tails, C(x_N − x^c_N) ≤ d) and so do the own velocities;
        otherwise the bounds, then the disc ‖v‖ ≤ v_max itself, decide.
        """
        n, nh, nu, nz = self.n, self.nh, self._nu, self.nz
        speed = self.speed
        eye = np.zeros((n, self.ntheta))
        eye[:, :n] = np.eye(n)
        parts = [self._k[:nu], eye, self._k[nu:]]
        own_v = np.zeros((0, nu + n))
        tails_v = 0
        if speed.bounded:
            vk = speed.vel_z @ self._k
            vk[:, speed.t_cols] += speed.vel_t
            parts.append(vk[2 * nh :])  # the tails' velocities (the own ones come with the plan)
            tails_v = len(vk) - 2 * nh
            own_x0 = np.zeros((2 * nh, n))  # the own velocities' map of x0 (θ's first block)
            in_x0 = speed.t_cols < n
            own_x0[:, speed.t_cols[in_x0]] = speed.vel_t[: 2 * nh, in_x0]
            own_v = np.hstack([speed.vel_z[: 2 * nh, :nu], own_x0])
        term = self.terminal
        if term is not None:
            parts.append(term.a_z @ self._k + term.a_theta)
        self._fast = np.vstack(parts)
        self._tails_end = n + nz + tails_v  # w's tail velocities end here
        self._plan = np.vstack([np.hstack([self._gamma_flat, self._phi_flat]), own_v])
        c = speed.vmax * math.sqrt(0.5) if speed.bounded else math.inf
        self._v_max_component = c
        inf = np.full(n, np.inf)
        pad = np.full(tails_v, c)
        rows = np.zeros(0) if term is None else term.rhs
        self._fast_lo = np.concatenate(
            [self.lbz[:nu], -inf, self.lbz[nu:], -pad, np.full(len(rows), -np.inf)]
        )
        self._fast_hi = np.concatenate([self.ubz[:nu], inf, self.ubz[nu:], pad, rows])
        self._z_of_w = np.r_[0:nu, nu + n : nz + n]  # where z's entries sit in w

    def clone(self) -> CondensedQP:
        """A copy sharing the built matrices and solvers (:mod:`controllers.problem_cache`).

        The matrices are never written; the copy has its own warm starts.
        """
        twin = object.__new__(type(self))  # not copy.copy: that drops solvers (pickle state)
        twin.__dict__.update(self.__dict__)
        twin.constrained = self.constrained.clone()
        twin._own_buffers()
        return twin

    def _own_buffers(self) -> None:
        """This copy's scratch: the own-box bounds, the screen and the two products' outputs.

        :meth:`solve` writes w and y into ``_w``/``_y`` and reads them through views made
        here once (the plan, the own inputs, the own velocities); a :class:`Solution` gets
        copies, so the buffers are free again when :meth:`solve` returns. Views do not survive
        pickling as views, so :meth:`__setstate__` makes them again.
        """
        lw = len(self._fast_lo)
        self._bounds_buffer = (self._fast_lo.copy(), self._fast_hi.copy())  # own box (5.31f)
        self._narrowed = 0  # entries of the buffers an own box last wrote
        self._narrow_views: dict[tuple[int, ...], tuple[np.ndarray, ...]] = {}
        self._scratch = (np.empty(lw), np.empty(lw))  # the screen's slack
        nu, n, nh, npl = self._nu, self.n, self.nh, (self.nh + 1) * self.n
        self._w = np.empty(lw)
        self._y = np.empty(len(self._plan))
        self._w_head = self._w[: nu + n]  # [U*; x0], the plan product's input
        self._w_u = self._w[:nu].reshape(nh, self.m)
        self._y_x = self._y[:npl].reshape(nh + 1, n)
        self._y_v = self._y[npl:]  # the own planar velocities
        self._speeds = np.empty(len(self._y_v))

    def __getstate__(self) -> dict[str, Any]:
        state = self.__dict__.copy()
        for key in _SCRATCH:
            state.pop(key, None)
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        self._own_buffers()

    def _affine_block(
        self, blk: CostBlock, lifted: LiftedDynamics, z_off: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(A, B) with residual = A z − B θ for one cost block."""
        n, m, nh, nz, nth = self.n, self.m, self.nh, self.nz, self.ntheta
        lay = self._theta_layout
        th_x0, th_xc = 0, lay.xc
        powers, gamma = lifted.powers, lifted.gamma
        th_ref, th_off, th_lxc, th_y0 = lay.ref, lay.offsets, lay.leader_xc, lay.y0
        eye = np.eye(n)
        if blk.kind == "own_u":
            a = np.zeros((m, nz))
            a[:, blk.index * m : (blk.index + 1) * m] = np.eye(m)
            return a, np.zeros((m, nth))
        a = np.zeros((n, nz))
        b = np.zeros((n, nth))
        row = blk.row
        if blk.kind in ("own_x", "couple_ref", "couple_tail"):
            h = blk.index
            a[:, : nh * m] = self._gamma[h]
            b[:, th_x0 : th_x0 + n] = -self._phi[h]
        if blk.kind == "own_x":  # the target at the block's sample h (or the one held target)
            j = blk.index if self.target_samples > 1 else 0
            b[:, th_xc + j * n : th_xc + (j + 1) * n] = eye
        elif blk.kind == "couple_ref":
            ref = th_ref + (row * (nh + 1) + blk.index) * n
            b[:, ref : ref + n] += eye
            b[:, th_off + row * n : th_off + (row + 1) * n] += eye
        elif blk.kind == "couple_tail":
            s, t = blk.tail_index, self.pattern[row].tail
            a[:, z_off[1 + row] : z_off[2 + row]] = -gamma(s, t)
            b[:, th_y0 + row * n : th_y0 + (row + 1) * n] += powers[s]
            b[:, th_off + row * n : th_off + (row + 1) * n] += eye
        elif blk.kind == "tail_x":
            s, t = blk.index, self.pattern[row].tail
            a[:, z_off[1 + row] : z_off[2 + row]] = gamma(s, t)
            b[:, th_y0 + row * n : th_y0 + (row + 1) * n] = -powers[s]
            b[:, th_lxc + row * n : th_lxc + (row + 1) * n] = eye
        elif blk.kind == "tail_u":
            s = blk.index
            a = np.zeros((m, nz))
            lo = z_off[1 + row] + s * m
            a[:, lo : lo + m] = np.eye(m)
            return a, np.zeros((m, nth))
        else:  # pragma: no cover - cost_blocks only produces the kinds above
            raise ValueError(f"unknown cost block {blk.kind!r}")
        return a, b

    def feasible(self, z: np.ndarray, theta: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether z satisfies the input boxes, the true speed bound and the terminal rows."""
        term = self.terminal
        return satisfies_bounds(self, z, theta, tol) and (term is None or term.met(z, theta, tol))

    def solve(
        self,
        theta: np.ndarray,
        x0: np.ndarray,
        own_box: OwnBox | None = None,
        products: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Solution:
        """:meth:`controllers.problem.DRHCProblem.solve`: z* = Kθ when it is feasible.

        Otherwise DAQP (:class:`~controllers.daqp_qp.CondensedSolves`): with an own box, the
        box alone first, kept when its answer meets the speed bound; else box and polygon.
        ``products`` are this θ's rows of :meth:`unconstrained_batch`'s two products, when
        they are already computed.
        """
        # [U*; x0; V*; tails' velocities] (np.dot: matmul's BLAS call, less dispatch), then
        # [the plan of z*; its own velocities], into this problem's buffers
        nu, npl = self._nu, (self.nh + 1) * self.n
        if products is None:
            w = np.dot(self._fast, theta, out=self._w)
            y = np.dot(self._plan, self._w_head, out=self._y)
            own_v = self._y_v
        else:
            w, y = products
            own_v = y[npl:]
        lo, hi = (self._fast_lo, self._fast_hi) if own_box is None else self._narrow(own_box)
        # in the box, x0 finite and |v_x|, |v_y| ≤ v_max/√2: feasible (the usual case). The
        # largest entry through argmax (a third of a max reduction's cost; NaN is its answer)
        below, above = self._scratch
        slack = np.maximum(np.subtract(lo, w, out=below), np.subtract(w, hi, out=above), out=below)
        constrained = not slack[slack.argmax()] <= 1e-9
        if not constrained and len(own_v):
            speeds = np.abs(own_v, out=self._speeds)
            constrained = not speeds[speeds.argmax()] <= self._v_max_component
        if not constrained:
            if products is None:  # copies: the buffers are this problem's scratch
                return Solution(self._w_u.copy(), self._y_x.copy(), True, False)
            return Solution(
                w[:nu].reshape(self.nh, self.m), y[:npl].reshape(-1, self.n), True, False
            )
        return self._constrained(theta, x0, own_box, w, y, lo, hi, slack)

    def _constrained(
        self,
        theta: np.ndarray,
        x0: np.ndarray,
        own_box: OwnBox | None,
        w: np.ndarray,
        y: np.ndarray,
        lo: np.ndarray,
        hi: np.ndarray,
        slack: np.ndarray,
    ) -> Solution:
        """:meth:`solve` when z* = Kθ failed the quick screen: the exact tests, then DAQP.

        ``slack`` is the screen's max(lo − w, w − hi): its entries at z's rows are z*'s bound
        violations. The disc ‖v‖ ≤ v_max is tested only when it decides something: z* within
        the box, or (with a terminal set) which DAQP problem comes first.
        """
        nu, npl, n = self._nu, (self.nh + 1) * self.n, self.n
        speed = self.speed
        rows = self._z_of_w
        gaps = slack[: n + self.nz]  # U, x0 (bounds ±inf: −inf unless NaN) and V: z's rows
        violation = gaps[gaps.argmax()]  # the max (NaN first), a third of .max()'s cost
        box_first = own_box is not None
        in_disc = True
        if violation <= 1e-9 or self.terminal is not None:
            velocities = np.concatenate([y[npl:], w[n + self.nz : self._tails_end]])
            in_disc = speed.within_velocities(velocities)  # z* meets ‖v‖ ≤ v_max
        constrained = not violation <= 1e-9 or not in_disc
        # with a terminal set, w ends with C(x_N − x^c_N) (≤ d); when z* meets the speed
        # bound, the box with the terminal rows (and no polygon) is tried first
        if self.terminal is not None:
            ends = w[self._tails_end :] - self._fast_hi[self._tails_end :]
            constrained = constrained or not ends.max(initial=-1.0) <= 1e-9
            box_first = box_first or in_disc
        if constrained:  # the optimum is on a bound: DAQP
            if not math.isfinite(theta.sum()):  # any NaN or ±inf (or a sum beyond 1e308)
                return self._failed(x0)
            vel_theta = speed.offset(theta) if speed.bounded else None
            # z's bounds: U's as built (w's rows of them), or the own box's narrowed ones
            bounds = (self.lbz, self.ubz) if own_box is None else (lo[rows], hi[rows])
            f = np.dot(self._g, theta)
            ans = self.constrained.solve(f, bounds, theta, vel_theta, box_first)
            if not ans.ok:
                return self._failed(x0)
            if w is self._w:  # [U; x0] in the buffer's head (its x0 rows are θ's x0, exactly)
                self._w_head[:nu] = ans.z[:nu]
                y = np.dot(self._plan, self._w_head)
            else:
                y = np.dot(self._plan, np.concatenate([ans.z[:nu], x0]))
            w = ans.z
        u = w[:nu].reshape(self.nh, self.m)
        x = y[:npl].reshape(self.nh + 1, n)
        if not constrained and w is self._w:  # z* after all: copies of the buffers
            u, x = u.copy(), x.copy()
        return Solution(u, x, True, constrained)

    def unconstrained_batch(
        self, thetas: np.ndarray, margin: float = 1e-10
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`solve`'s two products for many vehicles of this pattern in two matrix products.

        Args:
            thetas: (V, ntheta) one θ per vehicle (problems built for this pattern share the
                matrices: any clone answers for all of them).
            margin: How far inside :meth:`solve`'s feasibility test a row must be to count.

        Returns:
            (feasible (V,), w (V, ·), y (V, ·)): :meth:`solve`'s two products per row (to
            rounding: summed in a matrix-matrix kernel). For the feasible rows — z* = Kθ
            clearly meets the bounds — :meth:`unconstrained_solution` is the answer; the
            others (constrained, near a bound, non-finite data) go to :meth:`solve` with their
            rows as ``products``.
        """
        w = thetas @ self._fast.T  # (V, [U*; x0; V*; tails' velocities])
        nu, npl = self._nu, (self.nh + 1) * self.n
        y = w[:, : nu + self.n] @ self._plan.T  # (V, [plan; own velocities])
        slack = np.maximum(self._fast_lo - w, w - self._fast_hi).max(axis=1)
        fast = np.abs(y[:, npl:]).max(axis=1, initial=0.0)
        ok = (slack <= 1e-9 - margin) & (fast <= self._v_max_component - margin)
        return ok, w, y

    def unconstrained_solution(self, w: np.ndarray, y: np.ndarray) -> Solution:
        """The solution of one feasible row of :meth:`unconstrained_batch`."""
        nu, npl = self._nu, (self.nh + 1) * self.n
        u = w[:nu].reshape(self.nh, self.m)
        return Solution(u, y[:npl].reshape(self.nh + 1, self.n), True, False)

    def _failed(self, x0: np.ndarray) -> Solution:
        """A failed solve: NaN inputs and plan (the controller applies eq. 6.8a)."""
        x = np.full((self.nh + 1, self.n), np.nan)
        x[0] = x0
        return Solution(np.full((self.nh, self.m), np.nan), x, False, True)

    def narrowed_bounds(self, own_box: OwnBox) -> tuple[np.ndarray, np.ndarray]:
        """(lbz, ubz) with the first own inputs' bounds intersected with ``own_box``."""
        lbz, ubz = self._narrow(own_box)
        return lbz[self._z_of_w], ubz[self._z_of_w]

    def _narrow(self, own_box: OwnBox) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`narrowed_bounds` in this problem's own buffers, valid until the next solve.

        The buffers are the bounds of w checked by :meth:`solve` (the own inputs first).
        """
        lower, upper = own_box_bounds(own_box, self.nh, self.m)
        k = lower.size  # the first h own inputs
        views = self._narrow_views.get(lower.shape)
        lbz, ubz = self._bounds_buffer
        if views is None:  # (h, m) views of the buffers and of U's bounds, made once per h
            h, m = lower.shape
            views = self._narrow_views[lower.shape] = (
                lbz[:k].reshape(h, m), ubz[:k].reshape(h, m),
                self.lbz[:k].reshape(h, m), self.ubz[:k].reshape(h, m),
            )  # fmt: skip
        lb_box, ub_box, lb_u, ub_u = views
        if k < self._narrowed:  # a shorter box than last time: the rest is back to U
            lbz[k : self._narrowed] = self.lbz[k : self._narrowed]
            ubz[k : self._narrowed] = self.ubz[k : self._narrowed]
        self._narrowed = k
        np.maximum(lb_u, lower, out=lb_box)
        np.minimum(ub_u, upper, out=ub_box)
        return lbz, ubz
