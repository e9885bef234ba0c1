"""Alg. 7.1 steps 3.b–3.c for a small Problem 7.1 as one straight-line Python function.

At bandwidth_3's size (two followers, n = 4, 31 feasible choices) the arithmetic of a step is a
few dozen flops, and every NumPy call costs more than all of it. :func:`build_totals` therefore
writes, at ``reset``, one function of plain float arithmetic that takes the samples t_k, t_{k+1}
of today's plan and of the plan each follower holds, sums the bound of Theorem 7.1 of the
choices that can be optimal and returns the winner by Problem 7.1's tie rule
(:func:`~controllers.allocators.mismatch.first_within_tie`). Three exact reductions keep it
short:

- ε̄′W(σ)ε̄ is expanded over the pairs a ≤ b with a non-zero W(σ)_ab for some σ, and pairs whose
  coefficients agree for every σ are summed first (a fleet moving in the plane has two equal
  blocks: three distinct terms instead of sixteen); the factors ¼ (eq. 7.34's ½, squared) and 2
  (W_ab + W_ba) are powers of two folded into the coefficients, so nothing else is rounded.
- When W(σ) is non-decreasing in σ (W(σ + 1) − W(σ) positive semi-definite for every
  candidate), every follower's bound grows with its delay, so a choice that another feasible
  choice dominates (≥ in every delay) never costs less; it also comes later in the tie-break
  order (larger total delay). Only the minimal choices are evaluated (3 of 31 on bandwidth_3),
  and only their delays' bounds.
- The source holds the coefficients as ``repr`` of their floats, which round-trip exactly.

The result equals :meth:`Problem71.solve` on the same bounds up to the order of the sums, as the
vectorized paths do (see :meth:`~controllers.allocators.mismatch.MismatchAllocator.choice`);
``tests/controllers/allocators/test_mismatch.py`` compares them on random and tying mismatches.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from controllers.allocators.problem71 import REL_TIE

MAX_TERMS = 400
"""Largest number of products (bound terms plus totals) unrolled; larger problems use NumPy."""


@dataclass(frozen=True)
class Unrolled:
    """Problem 7.1 written out for one allocator (see :func:`build_totals`).

    Attributes:
        decide: ``decide(p, o_1, …, o_F) -> int``: p and o_j are the 2n floats of samples
            t_k, t_{k+1} (today's plan; the plan follower j holds); returns which evaluated
            choice wins (the first within the tie tolerance of the cheapest), or −1 for a
            negative or non-finite best bound.
        step: ``step(today, k, held, data) -> int``: the same, reading the samples from the
            delay book (today's plan's bytes, the step k, the send step and the bytes of the
            plan each follower holds).
        kept: Index into Problem 7.1's choices of each choice evaluated, in order.
    """

    decide: Callable[..., int]
    step: Callable[..., int]
    kept: list[int]


def loewner_nondecreasing(w: np.ndarray, rel_tol: float = 1e-12) -> bool:
    """Whether W(σ + 1) − W(σ) is positive semi-definite for every consecutive pair (7.43).

    Args:
        w: W(σ) per candidate delay, (len(σ), n, n).
        rel_tol: Eigenvalues down to −``rel_tol`` × max |W| count as zero.
    """
    if len(w) < 2:
        return True
    diff = np.diff(np.asarray(w, dtype=float), axis=0)
    scale = max(float(np.abs(w).max()), 1e-300)
    sym = 0.5 * (diff + diff.transpose(0, 2, 1))
    return bool(np.linalg.eigvalsh(sym).min() >= -rel_tol * scale)


def minimal_choices(choices: Sequence[tuple[int, ...]]) -> list[int]:
    """Indices of the choices no other choice dominates (≤ in every delay, < in one), in order."""
    out = []
    for i, c in enumerate(choices):
        if not any(d != c and all(x <= y for x, y in zip(d, c, strict=True)) for d in choices):
            out.append(i)
    return out


def bound_terms(w: np.ndarray) -> tuple[list[list[tuple[int, int]]], np.ndarray]:
    """ε̄′W(σ)ε̄ = Σ_g coef[σ, g] Σ_{(a, b) ∈ pairs_g} u_a u_b with u = 2ε̄ (eq. 7.34).

    Returns:
        The pairs (a ≤ b) of each group and coef (len(σ), groups): ¼W_aa, or ¼(W_ab + W_ba).
    """
    n = w.shape[1]
    groups: dict[tuple[float, ...], list[tuple[int, int]]] = {}
    for a in range(n):
        for b in range(a, n):
            col = w[:, a, a] if a == b else w[:, a, b] + w[:, b, a]
            if np.any(col != 0.0):
                groups.setdefault(tuple((0.25 * col).tolist()), []).append((a, b))
    coef = np.array(list(groups), dtype=float).T.reshape(len(w), len(groups))
    return list(groups.values()), coef


def build_totals(
    w: np.ndarray,
    candidates: range,
    choices: Sequence[tuple[int, ...]],
    mean: bool,
    last: int,
) -> Unrolled | None:
    """Write Problem 7.1 over the choices that can be optimal as one Python function.

    Args:
        w: W(σ) per candidate delay (Theorem 7.1), (len(candidates), n, n).
        candidates: The delays σ of ``w``'s rows.
        choices: Problem 7.1's feasible choices in tie-break order.
        mean: ε̄ = (ε(t_k) + ε(t_{k+1}))/2, else (ε(t_{k+1}) − ε(t_k))/2 (eq. 7.34).
        last: N, a plan's last sample: sample h of a plan sent at t_s predicts t_s + hδ, and
            past the end the last sample stands in.

    Returns:
        The functions, or ``None`` when the problem is too large to unroll (:data:`MAX_TERMS`).
    """
    if not choices:
        return None
    n_f, n = len(choices[0]), w.shape[1]
    keep = minimal_choices(choices) if loewner_nondecreasing(w) else list(range(len(choices)))
    pairs, coef = bound_terms(w)
    if not np.isfinite(coef).all():  # repr would write inf/nan as names: leave it to NumPy
        return None
    used = [sorted({choices[i][j] for i in keep}) for j in range(n_f)]
    if sum(map(len, used)) * max(len(pairs), 1) + len(keep) * n_f > MAX_TERMS:
        return None
    body = []  # from p0… (today's samples) and a0… (follower j's, read by line j)
    for j in range(n_f):
        body.append(f"<samples {j}>")
        for a in range(n):  # u_a = 2ε̄_a of follower j
            t0, t1 = f"(p{a} - a{a})", f"(p{n + a} - a{n + a})"
            body.append(f"u{a} = {t0} + {t1}" if mean else f"u{a} = {t1} - {t0}")
        for g, members in enumerate(pairs):
            body.append(f"q{g} = " + " + ".join(f"u{a} * u{b}" for a, b in members))
        for sigma in used[j]:
            row = coef[sigma - candidates.start]
            terms = [f"{float(c)!r} * q{g}" for g, c in enumerate(row) if c != 0.0]
            body.append(f"c{j}_{sigma} = " + (" + ".join(terms) if terms else "0.0"))
    for t, i in enumerate(keep):
        body.append(f"t{t} = " + " + ".join(f"c{j}_{choices[i][j]}" for j in range(n_f)))
    tot = [f"t{t}" for t in range(len(keep))]
    # first_within_tie, unrolled: NaN and ±inf fail both tests (the caller then solves it
    # from the table, which rejects them as Problem71 does)
    body.append(f"best = min({', '.join(tot)})" if len(tot) > 1 else "best = t0")
    body += [f"if not (best >= 0.0 and {' + '.join(tot)} < INF):", "    return -1"]
    body.append(f"bar = best * {1.0 + REL_TIE!r}")
    for t in range(len(keep) - 1):
        body += [f"if t{t} <= bar:", f"    return {t}"]
    body.append(f"return {len(keep) - 1}")
    now, old = ", ".join(f"p{i}" for i in range(2 * n)), ", ".join(f"a{i}" for i in range(2 * n))
    # decide(p, o_0, …): the samples as tuples
    src = [f"def decide({', '.join(['p'] + [f'o{j}' for j in range(n_f)])}):", f"    {now}, = p"]
    src += [f"    {old}, = o{line[9:-1]}" if line[0] == "<" else f"    {line}" for line in body]
    # step(today, k, held, data): read from the delay book's bytes (sample h at 8nh bytes)
    src += ["def step(today, k, held, data):"]
    src.append(f"    {now}, = " + ("U2(today)" if last else "U1(today) * 2"))
    for line in body:
        if line[0] != "<":
            src.append(f"    {line}")
            continue
        f = line[9:-1]  # (follower j's samples: sample h = k − its send step, or the last)
        src.append(f"    h = k - held[{f}]")
        read = f"U2(data[{f}], h * {8 * n}) if h < {last} else U1(data[{f}], {8 * n * last}) * 2"
        src.append(f"    {old}, = {read}")
    namespace: dict[str, Any] = {
        "INF": math.inf,
        "U1": struct.Struct(f"{n}d").unpack_from,
        "U2": struct.Struct(f"{2 * n}d").unpack_from,
    }
    exec(compile("\n".join(src), "<Alg. 7.1 bound totals>", "exec"), namespace)
    return Unrolled(namespace["decide"], namespace["step"], keep)
