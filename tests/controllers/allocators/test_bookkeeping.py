"""Alg. 7.1 step 3.a: the per-follower delay book."""

from __future__ import annotations

import numpy as np

from controllers.allocators.bookkeeping import DelayBook


def test_thesis_example():
    # δ = 0.5 s: sends at 0.5, 1.0, 1.5, 2.0 s (steps 1-4) with delays {4, 1, 2, 3} steps;
    # at t_5 = 2.5 s the follower uses the plan of 1.5 s (step 3): d_ij = 2.
    book = DelayBook(1)
    for step, d in zip((1, 2, 3, 4), (4, 1, 2, 3), strict=True):
        book.record(step, np.array([d]))
        book.remember_plan(step, np.full((3, 1), float(step)))
    assert book.ages(5) == [2]
    # the plans of steps 1 and 2 can never be held again: forgotten
    assert sorted(book.plans) == [3, 4]
    assert [s for s, _ in book.sent[0]] == [3, 4]


def test_nothing_held_before_the_first_arrival_and_per_follower_delays():
    book = DelayBook(2)
    book.record(0, np.array([1, 3]))
    assert book.held_step(0) == [None, None]
    assert book.ages(1) == [1, None]
    book.record(1, np.array([1, 1]))
    assert book.ages(2) == [1, 1]  # follower 2: steps 0 and 1 both arrive at 2, newest wins
    assert book.ages(5) == [4, 4]  # nothing new sent: the plans age


def test_memory_stays_bounded_on_a_dead_link():
    book = DelayBook(1, capacity=8)
    for k in range(100):
        book.record(k, np.array([10_000]))
        book.remember_plan(k, np.zeros((2, 1)))
        assert book.held_step(k) == [None]
    assert len(book.sent[0]) == 8
    assert len(book.plans) <= 9
