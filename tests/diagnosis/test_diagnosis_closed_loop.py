"""The fault-tolerant loop: controllers switch modes on the diagnosed V_F^i (eq. 4.2)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import drhc_env
from drhc_env.cli import main

pytest.importorskip("casadi")

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "compare_diagnosis.py"
RECOVERING = [{"vehicle": 2, "start": 3.0, "end": 6.0, "kind": "duplex", "delay": 8}]


def _run(oracle, **overrides):
    env = drhc_env.parallel_env("tube_lti_6", duration=overrides.pop("duration", 9.0), **overrides)
    return drhc_env.rollout(env, "delayed_drhc", seed=0, oracle_diagnosis=oracle)


def test_diagnosed_switching_completes_next_to_the_oracle(record_property):
    """A fault that starts and ends: diagnosed and oracle switching, side by side."""
    diagnosed, oracle = _run(False, faults=RECOVERING), _run(True, faults=RECOVERING)
    for r in (diagnosed, oracle):
        m = r.metrics
        assert r.states.shape[0] == 91 and not m["diverged"]
        assert math.isfinite(m["formation_error_mean"]) and m["formation_error_mean"] > 0
        assert m["diagnosis_latency_mean"] == pytest.approx(0.1)
        assert m["diagnosis_false_positives"] == 0 and m["diagnosis_false_negatives"] == 0
    # The two differ only where the diagnosis and the truth disagree: at recovery the oracle
    # declares vehicle 2 healthy while its last plan is still 8 steps old.
    assert diagnosed.metrics["formation_error_mean"] != oracle.metrics["formation_error_mean"]
    record_property("formation_error_mean_diagnosed", diagnosed.metrics["formation_error_mean"])
    record_property("formation_error_mean_oracle", oracle.metrics["formation_error_mean"])


def test_compare_script_reports_both_runs_side_by_side():
    args = [sys.executable, str(SCRIPT), "tube_lti_6", "--duration", "7", "--fault", "2@3:8",
            "--end", "5", "--json"]  # fmt: skip
    out = subprocess.run(args, check=True, capture_output=True, text=True, timeout=600).stdout
    runs = json.loads(out)
    assert sorted(runs) == ["diagnosed", "no diagnosis", "oracle"]
    for label in ("diagnosed", "oracle"):
        assert math.isfinite(runs[label]["formation_error_mean"])
        assert runs[label]["diagnosis_false_negatives"] == 0
    assert "diagnosis_latency_mean" not in runs["no diagnosis"]


def test_lockstep_fault_gives_the_same_run_as_before():
    """Fixed-delay duplex fault (the thesis's §5.3.5 setup): diagnosis flags exactly the aged
    plans, so diagnosed, oracle and diagnosis-off runs coincide."""
    a = _run(False, duration=7.0)
    b = _run(True, duration=7.0)
    c = _run(False, duration=7.0, diagnosis__mode="off")
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.states, c.states)


def _obs(ages, diagnosed=None, truth=None):
    """A hand-made observation of a vehicle with two leaders, both holding 4-step-old plans."""
    spec = drhc_env.parallel_env("formation_lti_3").agent_spec("vehicle_1")
    n, h = 4, spec.horizon_steps + 1
    t = np.linspace(0, 1, h)[:, None]
    obs = {
        "state": np.zeros(n),
        "target": np.array([5.0, 0, 5.0, 0]),
        "leader_plans": np.stack([t * [1.0, 0, 0, 0], t * [0, 0, 1.0, 0]])
        + np.array([3.0, 0, -3, 0]),
        "leader_ages": np.asarray(ages, dtype=float),
        "leader_offsets": spec.leader_offsets,
        "leader_targets": np.zeros((2, n)),
        "leader_mask": np.ones(2),
        "follower_delays": np.ones(2),
        "ack_ages": np.full(2, 2.0),
        "fault_flags": np.asarray([0.0, *(truth or [0, 0])]),
        "time": np.zeros(1),
    }
    if diagnosed is not None:
        obs["diagnosed_faults"] = np.asarray([0.0, *diagnosed])
    return spec, obs


def _u(name, obs, spec, **settings):
    c = drhc_env.make_controller(name, spec, **settings)
    return c.act(obs)["u"]


def test_switch_follows_the_diagnosis_not_the_truth():
    spec, plain = _obs([4, 4])
    u_delayed = _u("delayed_drhc", plain, spec)  # no diagnoser: every leader by its age
    u_free = _u("drhc", plain, spec)  # delay-free: newest plan as if one step old
    assert not np.allclose(u_delayed, u_free)
    _, healthy = _obs([4, 4], diagnosed=[0, 0], truth=[1, 1])
    np.testing.assert_allclose(_u("delayed_drhc", healthy, spec), u_free)
    np.testing.assert_allclose(_u("delayed_drhc", healthy, spec, oracle_diagnosis=True), u_delayed)
    _, faulty = _obs([4, 4], diagnosed=[1, 1], truth=[0, 0])
    np.testing.assert_allclose(_u("delayed_drhc", faulty, spec), u_delayed)
    np.testing.assert_allclose(_u("delayed_drhc", faulty, spec, oracle_diagnosis=True), u_free)
    _, mixed = _obs([4, 4], diagnosed=[1, 0])
    u_mixed = _u("delayed_drhc", mixed, spec)
    assert not np.allclose(u_mixed, u_free) and not np.allclose(u_mixed, u_delayed)
    c = drhc_env.make_controller("delayed_drhc", spec)
    assert c.faulty_leaders(plain) is None
    np.testing.assert_array_equal(c.faulty_leaders(mixed), [True, False])


def test_run_json_and_table_report_the_diagnosis(capsys):
    args = ["run", "tube_lti_6", "-c", "delayed_drhc", "--duration", "6", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["diagnosis_latency_mean"] == pytest.approx(0.1)
    assert out["diagnosis_false_positives"] == 0 and out["diagnosis_false_negatives"] == 0
    args = ["run", "tube_lti_6", "-c", "delayed_drhc", "-c", "drhc", "--duration", "6",
            "--set", "delayed_drhc.oracle_diagnosis=true"]  # fmt: skip
    assert main(args) == 0
    table = capsys.readouterr().out
    assert "diagnosis_false_positives" in table and "diagnosis_latency_mean" in table


def test_run_diagnosis_option_and_graph_error(capsys):
    args = ["run", "formation_lti_3", "-c", "delayed_drhc", "--diagnosis", "undirected",
            "--fault", "2@1:6", "--duration", "3", "--json"]  # fmt: skip
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["diagnosis_latency_max"] == pytest.approx(0.1)
    args = ["run", "hovercraft_6", "-c", "delayed_drhc", "--diagnosis", "directed"]
    assert main(args) == 2
    assert "N_l >= 2 fails for vehicle(s) 1 (N_l = 1)" in capsys.readouterr().err
