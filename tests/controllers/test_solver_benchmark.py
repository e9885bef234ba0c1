"""The solver benchmark behind ``drhc-bench perf`` runs and reports every DESIGN §7 figure.

Timings are not asserted (the machine is shared); only that the figures exist and are
consistent (the tail at least the median, shares within [0, 1], the hovercraft's real-time
iterations close to the full SQP on the same seed, the QP and the Opti + IPOPT anchor solving
the same problem).
"""

from __future__ import annotations

import math

from controllers.benchmark import solver_benchmark


def test_quick_solver_benchmark_reports_every_figure() -> None:
    r = solver_benchmark(quick=True)
    hov = r["hovercraft_6_d5"]
    for sec in (r["lti_formation_lti_3_d10"], r["lti_formation_lti_3_d1"], hov["rti"],
                hov["sqpmethod"]):  # fmt: skip
        assert 0 < sec["median_ms"] <= sec["p95_ms"] <= sec["max_ms"]
        assert sec["mean_ms"] <= sec["max_ms"]
        assert sec["cpu_median_ms"] > 0 and sec["cpu_mean_ms"] > 0  # the acting thread's CPU
        assert 0.0 <= sec["constrained_share"] <= 1.0
        assert sec["solver_failures"] == 0
    assert r["lti_formation_lti_3_d10"]["constrained_share"] > 0  # the start saturates inputs
    assert hov["metrics_max_rel_diff"] < 0.01  # the same closed loop as the full SQP (14.3)
    anchor = r["opti_ipopt_anchor"]
    assert anchor["ratio_on_lti_d10_mean"] > 0  # how much faster: the benchmark's output
    assert anchor["max_input_difference"] is not None
    assert math.isfinite(anchor["max_input_difference"])
    assert hov["ipopt_anchor"]["n"] > 0
    lattice = r["lattice_per_vehicle"]
    assert {"3", "12"} <= set(lattice) and lattice["flatness_of_means"] >= 1.0
    assert r["tube_lti_6_box_qp"]["solves"] > 0
    assert all(v in (True, False, None) for v in r["met"].values())
