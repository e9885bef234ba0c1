"""The Ch. 5 reproduction script runs end to end (short here; the full figures are ``slow``)."""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "scripts" / "reproduce_tubes.py"


def _run(tmp_path: Path, *args: str) -> None:
    env = {**os.environ, "MPLBACKEND": "Agg", "DRHC_ENV_CACHE": str(tmp_path / "cache")}
    subprocess.run(
        [sys.executable, str(SCRIPT), *args, "--out", str(tmp_path)],
        check=True, capture_output=True, text=True, env=env, timeout=1800,
    )  # fmt: skip


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_short_run_writes_csv_and_png(tmp_path: Path) -> None:
    _run(tmp_path, "--only", "fig5_8,fig5_14,fig5_15", "--duration", "7")
    for name in ("fig5_8", "fig5_14", "fig5_15"):
        assert (tmp_path / f"{name}.png").stat().st_size > 10_000
    rows = _rows(tmp_path / "fig5_14.csv")
    assert len(rows) == 400 and all(float(r["ellipse_level"]) <= 1 + 1e-9 for r in rows)
    fig58 = _rows(tmp_path / "fig5_8.csv")
    assert {r["run"] for r in fig58} == {"Alg. 5.3 tube_drhc", "Alg. 2.2 drhc"}
    assert "d_1_2" in fig58[0]  # neighbour pairs of eq. 5.32


@pytest.mark.slow
def test_full_figures(tmp_path: Path) -> None:
    _run(tmp_path)
    for name in ("fig5_8", "fig5_13", "fig5_14", "fig5_15", "fig5_17"):
        assert (tmp_path / f"{name}.csv").stat().st_size > 0
    rows = _rows(tmp_path / "fig5_17.csv")
    ca = [r for r in rows if r["run"].startswith("Alg. 5.4")]
    assert min(float(v) for r in ca for k, v in r.items() if k.startswith("d_")) > 1.0
