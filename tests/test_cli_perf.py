"""``drhc-bench perf``: part selection, JSON shape and errors (speed targets live in the output)."""

from __future__ import annotations

import json

import pytest

from drhc_env.cli import main

FAST = ["--seconds", "0.05", "--repeats", "1", "--sizes", "6", "--json"]


def test_perf_env_json(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["perf", "--only", "env", *FAST]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"machine", "env_throughput"}
    thr = out["env_throughput"]
    assert thr["env_agent_steps_per_s"]["crossing_6"] > 0
    assert thr["target_ratio"] == 10.0
    if thr["mpe2_simple_spread_6_agent_steps_per_s"] is not None:
        ratio = thr["ratio_vs_mpe2"]["crossing_6"]
        assert thr["target_met"] == (ratio >= 10.0)


def test_perf_runs_only_the_named_plugin(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["perf", "--only", "diagnosis", "--quick", *FAST]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"machine", "diagnosis"}


def test_perf_rejects_unknown_parts(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["perf", "--only", "env,nope", *FAST]) == 2
    err = capsys.readouterr().err
    assert "unknown part(s) ['nope']" in err and "solvers" in err


def test_tube_overhead_benchmark_reports_controller_and_wall_overheads() -> None:
    from controllers.tube_benchmark import TARGET_OVERHEAD, tube_benchmark

    out = tube_benchmark()
    base, tube = out["delayed_drhc"], out["tube_drhc"]
    for run in (base, tube):
        assert run["controller_s"] > run["build_s"] > 0  # clones of the shared problems
        # every problem was built in the untimed episodes: the timing is the steady cost
        assert run["build_s"] < 0.1 * run["controller_s"]
        # medians of each column (5 repeats): the difference of medians only approximately
        assert 0 < run["controller_s_without_builds"] < run["controller_s"]
        assert run["episode_wall_s"] > run["controller_s"]  # the closed loop includes the env
    assert out["overhead_controller"] == pytest.approx(
        tube["controller_s"] / base["controller_s"] - 1
    )
    assert out["overhead_episode_wall"] == pytest.approx(
        tube["episode_wall_s"] / base["episode_wall_s"] - 1
    )
    assert out["target_met"] == (out["overhead_controller"] <= TARGET_OVERHEAD)
    assert out["repeats"] == 5
    # --quick is a smoke test (one 8 s episode): it does not judge the target, and its one timed
    # episode of each controller comes after the untimed ones that built every problem
    quick = tube_benchmark(quick=True)
    assert quick["target_met"] is None
    for name in ("delayed_drhc", "tube_drhc"):
        assert quick[name]["build_s"] < 0.1 * quick[name]["controller_s"]
