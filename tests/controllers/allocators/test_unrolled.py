"""The unrolled Problem 7.1 (Alg. 7.1 steps 3.b–3.c) against a straightforward reference."""

from __future__ import annotations

import struct

import numpy as np
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import drhc_env
from controllers.allocators.mismatch import MismatchAllocator, first_within_tie
from controllers.allocators.problem71 import Problem71
from controllers.allocators.unrolled import (
    build_totals,
    loewner_nondecreasing,
    minimal_choices,
)


def test_bandwidth_3_evaluates_only_the_minimal_choices():
    al = MismatchAllocator()
    al.reset(drhc_env.parallel_env("bandwidth_3").agent_spec("vehicle_1"))
    assert loewner_nondecreasing(al._w)  # W(σ) grows with σ here
    assert al._unrolled is not None
    assert al._kept_delays == [(4, 4), (3, 6), (6, 3)]  # of the 31 feasible choices
    assert minimal_choices([(4, 4), (4, 5), (3, 6), (3, 7)]) == [0, 2]


def _reference(w, candidates, choices, mean, p, olds):
    """Eq. 7.34 and Theorem 7.1 as written: every choice's Σ_j ε̄_j′W(σ_j)ε̄_j, then the tie rule."""
    n = w.shape[1]
    p = np.asarray(p)
    costs = []
    for o in olds:
        e = p - np.asarray(o)  # ε(t_k), ε(t_{k+1})
        eps = 0.5 * (e[:n] + e[n:] if mean else e[n:] - e[:n])
        costs.append([eps @ w[s - candidates.start] @ eps for s in candidates])
    totals = [sum(costs[j][c[j] - candidates.start] for j in range(len(c))) for c in choices]
    return first_within_tie(totals)


@settings(deadline=None, max_examples=80)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(1, 4),
    n_f=st.integers(1, 3),
    monotone=st.booleans(),
    mean=st.booleans(),
    kind=st.sampled_from(["random", "same", "zero", "one_zero", "integers"]),
    last=st.integers(0, 6),
)
def test_unrolled_choice_equals_the_reference(seed, n, n_f, monotone, mean, kind, last):
    rng = np.random.default_rng(seed)
    candidates = range(int(rng.integers(1, 4)), 7)
    m = len(candidates)
    g = rng.normal(size=(m, n, n))
    w = g @ g.transpose(0, 2, 1)  # positive semi-definite, in no order
    if monotone:  # W(σ) = Σ_{s ≤ σ} G_s G_s′: Loewner non-decreasing
        w = np.cumsum(w, axis=0)
    if rng.random() < 0.5:  # the plane's structure: two equal blocks, zeros elsewhere
        w = np.kron(np.eye(2), w[:, : (n + 1) // 2, : (n + 1) // 2].mean(0, keepdims=True))
        w = w * np.arange(1, m + 1)[:, None, None] if monotone else w * rng.random((m, 1, 1))
        n = w.shape[1]
    band = float(rng.uniform(250.0, 1000.0)) * n_f  # from one feasible choice to all of them
    problem = Problem71(candidates, np.full(n_f, 1000.0), 1.0, band)
    built = build_totals(w, candidates, problem.choices, mean, last)
    assume(built is not None)  # (else too large to unroll: the allocator uses NumPy)
    assert built is not None
    rows = max(last, 1) + 1
    plan = rng.normal(size=(rows, n))
    olds = [rng.normal(size=(rows, n)) for _ in range(n_f)]
    if kind == "same":
        olds = [olds[0]] * n_f
    elif kind == "zero":
        olds = [plan] * n_f
    elif kind == "one_zero":
        olds[0] = plan
    elif kind == "integers":
        plan, olds = np.round(3 * plan), [np.round(3 * o) for o in olds]
    k = 10
    held = [k - int(rng.integers(0, last + 2)) for _ in range(n_f)]

    def samples(x, h):  # the plan's samples h and h + 1, the last standing in past the end
        return tuple(x[min(h, last)].tolist() + x[min(h + 1, last)].tolist())

    p = samples(plan, 0)
    o = [samples(x, k - s) for x, s in zip(olds, held, strict=True)]
    ref = _reference(w, candidates, problem.choices, mean, p, o)
    fast = built.decide(p, *o)
    assert (fast >= 0) == (ref >= 0)
    if ref >= 0:
        assert problem.choices[built.kept[fast]] == problem.choices[ref]
    # the same from the delay book's bytes (a plan of N + 1 = last + 1 samples)
    full = [np.vstack([x, x[-1:]])[: last + 1] for x in [plan, *olds]]
    data = [x.tobytes() for x in full]
    assert built.step(data[0], k, held, data[1:]) == fast
    assert struct.calcsize(f"{n}d") * (last + 1) == len(data[0])
