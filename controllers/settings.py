"""Settings of the DRHC controllers (validated: unknown keys and wrong types raise)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

TAILS = ("estimate", "zero_input", "hold_last", "as_current", "none")


@dataclass(frozen=True)
class DRHCSettings:
    """How a DRHC controller treats its leaders' plans and solves its problem.

    Attributes:
        tail: ``"estimate"`` — the tail of each delayed plan is estimated with extra decision
            variables (eqs. 4.3–4.5, Alg. 4.1); ``"zero_input"`` — the tail is the plan's end
            propagated with u = 0 (the thesis's "without tail cost"); ``"hold_last"`` — each
            leader stays at the last state it broadcast (refs [121–123]); ``"as_current"`` — the
            newest plan is used as if it were one step old (Alg. 2.2); ``"none"`` — no coupling
            (S = 0, non-cooperative).
        terminal: ``"scenario"`` uses the scenario's P (the Lyapunov P if it gives none);
            ``"lyapunov"`` always uses the P of Lemma 6.1.
        solver: ``"auto"`` (QP for LTI models, NLP otherwise), ``"qp"``, ``"nlp"``.
        nlp_solver: How nonlinear models are solved: ``"rti"`` (Gauss–Newton iterations from
            the shifted previous plan, :mod:`controllers.gauss_newton`, with the full SQP as
            the fallback), ``"sqpmethod"`` (CasADi's SQP, exact Hessian) or ``"ipopt"``.
        speed_sides: Sides of the inscribed polygon that replaces ‖v‖ ≤ v_max in QPs.
        max_tail: Longest tail (steps) estimated; older plans are aged to this (bounded size).
        fail_every: Testing hook — declare every n-th solve failed (0: never).
        oracle_diagnosis: Switch modes on the ground-truth ``fault_flags`` instead of the
            vehicle's own diagnosis (``diagnosed_faults``, Ch. 3): leaders outside V_F^i are
            taken as delay-free (d = 1, eq. 4.2), those in V_F^i with their measured delay.
            Without a diagnoser in the scenario and without this option every leader is
            taken with its measured delay (no switch).
        use_target_plan: Track the target's trajectory over the horizon when the observation
            carries it (``target_plan``: scenarios with ``targets.knowledge = "trajectory"``);
            ``False`` (or a scenario without it) holds the current target over the horizon, as
            eq. 2.32 is written.
        terminal_set: Impose the terminal constraint x(t_k + T) ∈ X_f (eqs. 2.10c / 2.34c /
            4.5e) with the ellipsoid of Lemma 2.1 / 6.1, Ω = {x : (x − x^c)′P(x − x^c) ≤ α}:
            P of eq. 6.10 (the Lyapunov P, whatever ``terminal`` says for the cost) and α the
            largest level with K Ω ⊂ U and Ω ⊂ X (:mod:`controllers.terminal_set`). The QP
            back-end imposes a polytope inside Ω (``terminal_polytope``), the NLP back-end Ω
            itself. An infeasible problem is a counted fallback (eq. 6.8a). Needs an LTI
            linearization that is stabilizable (Assumption 6.1) and a nonlinear model is not
            supported (α needs Chen & Allgöwer's nonlinearity bound). Default off.
        terminal_tails: With ``terminal_set``, also put the last state of each estimated tail
            in its leader's terminal set X_f^j (the second line of eq. 4.5e), taken as the own
            Ω centred on the leader's target x^{c,j} (i does not know j's P^j). ``False``
            imposes the own line only. Default on.
        terminal_polytope: The QP's inner approximation of Ω: ``"ternary"`` (3ⁿ − 1 faces,
            every direction with entries in {−1, 0, 1} after whitening by P; 69 % of Ω's volume
            for n = 4), ``"octagon"`` (2n² faces, 38 %) or ``"box"`` (2n faces, 20 %).
    """

    tail: Literal["estimate", "zero_input", "hold_last", "as_current", "none"] = "estimate"
    terminal: Literal["scenario", "lyapunov"] = "scenario"
    solver: Literal["auto", "qp", "nlp"] = "auto"
    nlp_solver: Literal["rti", "sqpmethod", "ipopt"] = "rti"
    speed_sides: int = 16
    max_tail: int = 64
    fail_every: int = 0
    oracle_diagnosis: bool = False
    use_target_plan: bool = True
    terminal_set: bool = False
    terminal_tails: bool = True
    terminal_polytope: Literal["ternary", "octagon", "box"] = "ternary"

    def __post_init__(self) -> None:
        if self.speed_sides < 3:
            raise ValueError(f"speed_sides must be >= 3, got {self.speed_sides}")
        if self.max_tail < 1:
            raise ValueError(f"max_tail must be >= 1, got {self.max_tail}")
        if self.fail_every < 0:
            raise ValueError(f"fail_every must be >= 0, got {self.fail_every}")
