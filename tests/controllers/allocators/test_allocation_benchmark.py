"""The allocation benchmark runs and is registered for ``drhc-bench perf`` (no speed asserts)."""

from __future__ import annotations

from importlib.metadata import entry_points

from controllers.allocators.benchmark import allocation_benchmark


def test_quick_benchmark_reports_both_channels():
    out = allocation_benchmark(quick=True)
    for key in ("bandwidth_3", "bandwidth_3_jitter2"):
        r = out[key]
        assert r["step_cpu_ms_without_allocator"] > 0 and r["step_cpu_ms_with_mismatch"] > 0
        assert r["ratio_cpu"] > 0 and r["ratio_wall"] > 0
    names = {ep.name for ep in entry_points(group="drhc_env.benchmarks")}
    assert "allocation" in names
