"""The bandwidth-allocation reproduction (Figs. 7.7–7.11) runs end to end (short here)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "reproduce_bandwidth.py"


def _run(tmp_path: Path, *args: str) -> tuple[list[dict[str, str]], list[dict[str, str]], str]:
    env = {**os.environ, "MPLBACKEND": "Agg", "OPENBLAS_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--out", str(tmp_path)],
        check=True, capture_output=True, text=True, env=env, timeout=900,
    )  # fmt: skip
    assert (tmp_path / "bandwidth_3_allocation.png").stat().st_size > 20_000
    with (tmp_path / "bandwidth_3_history.csv").open() as fh:
        history = list(csv.DictReader(fh))
    with (tmp_path / "bandwidth_3_sweep.csv").open() as fh:
        sweep = list(csv.DictReader(fh))
    return history, sweep, proc.stdout


def _check(history: list[dict[str, str]], sweep: list[dict[str, str]]) -> None:
    for row in history:
        assert (int(row["equal_sigma31"]), int(row["equal_sigma32"])) == (4, 4)  # eq. 7.40
        s31, s32 = int(row["mismatch_sigma31"]), int(row["mismatch_sigma32"])
        assert 1000 / s31 + 1000 / s32 <= 500 + 1e-9  # eq. 7.37 with K = 1000, B = 500, δ = 1
        for name in ("equal", "mismatch"):  # the network adds 0-2 steps of jitter
            for j in ("31", "32"):
                extra = int(row[f"{name}_d{j}"]) - int(row[f"{name}_sigma{j}"])
                assert 0 <= extra <= 2
    for r in sweep:
        assert float(r["equal_sum"]) > 0 and float(r["mismatch_sum"]) > 0
        assert r["alloc_projected"] == "0"


def test_short_reproduction_writes_csv_and_png(tmp_path: Path) -> None:
    history, sweep, out = _run(tmp_path, "--sweep", "2", "--duration", "12", "--seed", "4")
    assert len(history) == 12 and len(sweep) == 2
    _check(history, sweep)
    assert "thesis 1736.6 vs 1537.0" in out


@pytest.mark.slow
def test_full_reproduction(tmp_path: Path) -> None:
    history, sweep, _ = _run(tmp_path, "--sweep", "50")
    assert len(history) == 60 and len(sweep) == 50
    _check(history, sweep)
    imp = [float(r["improvement_pct"]) for r in sweep]
    # Alg. 7.1 reallocates somewhere in the sweep and does not lose on average
    assert any(float(r["reallocations"]) > 0 for r in sweep)
    assert sum(imp) / len(imp) > -1.0
