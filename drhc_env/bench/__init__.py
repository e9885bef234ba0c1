"""Benchmarks behind ``drhc-bench perf``."""
