"""``drhc-bench run --allocator`` with the real plug-ins (the JSON gains allocator and delays)."""

from __future__ import annotations

import json

import pytest

from drhc_env.cli import main


@pytest.mark.parametrize("allocator", ["equal", "mismatch"])
def test_run_with_allocator_reports_it(capsys: pytest.CaptureFixture[str], allocator: str) -> None:
    code = main(["run", "bandwidth_3", "-c", "delayed_drhc", "--duration", "8",
                 "--allocator", allocator, "--json"])  # fmt: skip
    out, err = capsys.readouterr()
    assert code == 0, err
    data = json.loads(out)
    assert data["allocator"] == allocator
    assert data["link_delay_min"] >= 3 and data["link_delay_max"] <= 8
    assert data["bandwidth_used_max"] <= 500.0 + 1e-9
    assert data["messages"]["alloc_projected"] == 0
    assert data["alloc_ms_median"] >= 0


def test_unknown_allocator_lists_the_registered_ones(capsys: pytest.CaptureFixture[str]) -> None:
    code = main(["run", "bandwidth_3", "-c", "delayed_drhc", "--allocator", "fair"])
    _, err = capsys.readouterr()
    assert code == 2
    assert "unknown allocator 'fair'" in err and "equal, mismatch" in err
