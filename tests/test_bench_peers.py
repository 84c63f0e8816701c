"""`autopilot bench --peers`: every installed peer and every project backend solves the replayed QPs, and the
rows have the issue's schema (figures are printed by the benchmark, never asserted)."""

from __future__ import annotations

import json

import pytest

from autopilot.bench import main_bench
from autopilot.bench_peers import PEERS, available_peers, bench_peers, format_peers


@pytest.fixture(scope="module")
def rows() -> list[dict[str, object]]:
    return bench_peers(horizons=(10,), ticks=8)


def test_every_solver_agrees_with_the_project_on_both_windows(rows: list[dict[str, object]]) -> None:
    solvers = {(r["solver"], r["project"]) for r in rows}
    assert {("gi", True), ("riccati", True), ("daqp", True)} <= solvers
    assert {(name, False) for name in available_peers()} <= solvers
    assert {r["window"] for r in rows} == {"free", "constrained"}
    for r in rows:
        assert set(r) >= {"solver", "N", "p50_us", "p99_us", "max_us", "agree", "project"}
        assert r["agree"], r
    assert "window free, N = 10" in format_peers(rows)


@pytest.mark.parametrize("peer", PEERS)
def test_each_peer_is_installed_or_skipped(peer: str) -> None:
    if peer not in available_peers():
        pytest.skip(f"{peer} not installed (optional extra `peers`)")
    rows = bench_peers(horizons=(10,), ticks=3, peers=[peer])
    assert any(r["solver"] == peer and not r["project"] and r["agree"] for r in rows)


def test_cli_prints_json_rows(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_bench(["--peers", "--json", "--horizons", "10", "--ticks", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert {r["solver"] for r in out} >= {"gi", "riccati"}
