"""A straightforward CasADi ``Opti`` + IPOPT formulation of the delayed-DRHC problem.

It exists only as the benchmark anchor of DESIGN §7 ("a prebuilt Opti+IPOPT problem, parameters
set each step"): states and inputs are all decision variables, the dynamics are equality
constraints, and the cost is built from the same :func:`controllers.cost.cost_blocks` as the
condensed QP, so both solve the same problem. ``Opti`` objects do not pickle; do not keep one in a
controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controllers.cost import LeaderTerm, cost_blocks
from drhc_env.models import LTIModel
from drhc_env.spec import AgentSpec


class OptiReference:
    """The LTI problem of one coupling pattern as an ``Opti`` with IPOPT (built once).

    Args:
        spec: The vehicle's a-priori knowledge.
        model: Its LTI model.
        p: Terminal penalty.
        pattern: Leader terms.
    """

    def __init__(
        self, spec: AgentSpec, model: LTIModel, p: np.ndarray, pattern: tuple[LeaderTerm, ...]
    ) -> None:
        import casadi as ca

        stepper = model.make_stepper(spec.dt)
        ad, bd = ca.DM(stepper.ad), ca.DM(stepper.bd)
        n, m, nh = model.n, model.m, spec.horizon_steps
        opti = ca.Opti()
        x = opti.variable(n, nh + 1)
        u = opti.variable(m, nh)
        rows = len(pattern)
        self.x0 = opti.parameter(n)
        self.xc = opti.parameter(n)
        self.refs = [opti.parameter(n, nh + 1) for _ in range(rows)]
        self.off = [opti.parameter(n) for _ in range(rows)]
        self.lxc = [opti.parameter(n) for _ in range(rows)]
        self.y0 = [opti.parameter(n) for _ in range(rows)]
        tails_x: list[Any] = []
        tails_u: list[Any] = []
        cv = ca.DM(np.stack([model.planar_velocity(e) for e in np.eye(n)], axis=1))

        def speed_bound(state: Any) -> None:
            if np.isfinite(model.speed_max):  # the exact ‖v‖ ≤ v_max (the QP uses a polygon)
                v = cv @ state
                opti.subject_to(ca.sumsqr(v) <= model.speed_max**2)

        opti.subject_to(x[:, 0] == self.x0)
        for h in range(nh):
            opti.subject_to(x[:, h + 1] == ad @ x[:, h] + bd @ u[:, h])
            opti.subject_to(opti.bounded(model.u_min, u[:, h], model.u_max))
            speed_bound(x[:, h + 1])
        for row, term in enumerate(pattern):
            if term.tail:
                y = opti.variable(n, term.tail + 1)
                v = opti.variable(m, term.tail)
                opti.subject_to(y[:, 0] == self.y0[row])
                for s in range(term.tail):
                    opti.subject_to(y[:, s + 1] == ad @ y[:, s] + bd @ v[:, s])
                    opti.subject_to(opti.bounded(model.u_min, v[:, s], model.u_max))
                    speed_bound(y[:, s + 1])
            else:
                y, v = None, None
            tails_x.append(y)
            tails_u.append(v)
        cost: Any = 0
        for blk in cost_blocks(spec, p, pattern):
            w = ca.DM(blk.weight)
            if blk.kind == "own_x":
                e = x[:, blk.index] - self.xc
            elif blk.kind == "own_u":
                e = u[:, blk.index]
            elif blk.kind == "couple_ref":
                e = x[:, blk.index] - self.refs[blk.row][:, blk.index] - self.off[blk.row]
            elif blk.kind == "couple_tail":
                e = x[:, blk.index] - tails_x[blk.row][:, blk.tail_index] - self.off[blk.row]
            elif blk.kind == "tail_x":
                e = tails_x[blk.row][:, blk.index] - self.lxc[blk.row]
            else:
                e = tails_u[blk.row][:, blk.index]
            cost = cost + e.T @ w @ e
        opti.minimize(cost)
        opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "sb": "yes"})
        self.opti, self._x, self._u = opti, x, u

    def solve(
        self,
        x0: np.ndarray,
        xc: np.ndarray,
        refs: np.ndarray,
        offsets: np.ndarray,
        leader_xc: np.ndarray,
        y0: np.ndarray,
    ) -> tuple[np.ndarray, bool]:
        """Set the parameters and solve; returns the own inputs (N, m) and the success flag."""
        o = self.opti
        o.set_value(self.x0, x0)
        o.set_value(self.xc, xc)
        for row in range(len(self.refs)):
            o.set_value(self.refs[row], np.nan_to_num(refs[row], nan=0.0).T)
            o.set_value(self.off[row], offsets[row])
            o.set_value(self.lxc[row], leader_xc[row])
            o.set_value(self.y0[row], y0[row])
        try:
            sol = o.solve()
        except RuntimeError:
            return np.full((self._u.shape[1], self._u.shape[0]), np.nan), False
        return np.asarray(sol.value(self._u)).reshape(self._u.shape).T, True
