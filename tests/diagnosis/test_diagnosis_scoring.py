"""Detection latency, false positives and false negatives from a diagnosis record."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drhc_env.diagnosis.scoring import DiagnosisRecord, false_alarms
from drhc_env.network import FaultEvent


def record(ident_rows, truth_rows, events, dt=0.5):
    rec = DiagnosisRecord(len(ident_rows[0]), tuple(events), dt)
    for k, (i, t) in enumerate(zip(ident_rows, truth_rows, strict=True)):
        rec.add(k, np.array(i, dtype=bool), np.array(t, dtype=bool))
    return rec


def test_only_changes_are_stored_and_dense_restores_them():
    rows = [[0, 0]] * 3 + [[1, 0]] * 4 + [[0, 0]] * 3
    rec = record(rows, [[0, 0]] * 10, [])
    assert rec.steps == [0, 3, 7]
    ident, truth = rec.dense()
    np.testing.assert_array_equal(ident, np.array(rows, dtype=bool))
    assert not truth.any()


def test_latency_false_negative_and_unscored_events():
    # vehicle 0 fails at t = 1.0 s (step 2), identified at step 4: latency 2 steps = 1.0 s;
    # vehicle 1 fails at step 3 and is never identified: a false negative;
    # vehicle 2 fails at step 9 of 10: too short to be scored.
    ident = [[0, 0, 0]] * 4 + [[1, 0, 0]] * 6
    truth = [[0, 0, 0]] * 2 + [[1, 0, 0]] + [[1, 1, 0]] * 6 + [[1, 1, 1]]
    events = [FaultEvent(0, 1.0), FaultEvent(1, 1.5), FaultEvent(2, 4.5)]
    m = record(ident, truth, events).metrics()
    assert m["diagnosis_latency_mean"] == pytest.approx(1.0)
    assert m["diagnosis_latency_max"] == pytest.approx(1.0)
    assert m["diagnosis_false_negatives"] == 1
    assert m["diagnosis_false_positives"] == 0


def test_false_alarms_count_runs_away_from_faults():
    truth = np.zeros((12, 1), dtype=bool)
    truth[3:6] = True  # a real fault on steps 3..5
    ident = np.zeros_like(truth)
    ident[4:7] = True  # detected, lingers one step after recovery: not an alarm
    ident[9:11] = True  # alarm 1
    ident[0] = True  # alarm 2
    assert false_alarms(ident, truth) == 2
    assert false_alarms(np.zeros_like(truth), truth) == 0


def test_no_events_no_latency():
    m = record([[0]] * 5, [[0]] * 5, []).metrics()
    assert math.isnan(m["diagnosis_latency_mean"])
    assert m["diagnosis_false_positives"] == 0 and m["diagnosis_false_negatives"] == 0
