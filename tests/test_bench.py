"""`autopilot bench --compare`: the JSON schema, and the hot-loop discipline of LpvMpc.step (memory, structure).

Nothing here asserts wall-clock time: the benchmark prints figures, the tests check what it prints and the
properties of the hot path that do not depend on the machine.
"""

from __future__ import annotations

import gc
import importlib.util
import json
import sys
import tracemalloc
from types import FrameType
from typing import Any

import numpy as np
import pytest

from autopilot.bench import GcPauses, main_bench, tick_stats
from autopilot.control.factory import mpc_settings
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import Vehicle, load_vehicle

HAS_CASADI = importlib.util.find_spec("casadi") is not None


@pytest.fixture(scope="module")
def vehicle() -> Vehicle:
    return load_vehicle(None).with_ballast(0.0)


def test_compare_json_schema(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_bench(["--compare", "--json", "--duration", "2"]) == 0
    captured = capsys.readouterr()
    rows = json.loads(captured.out)
    assert "2.0 s (200 ticks" in captured.err
    want = [("lpv-mpc", "gi"), ("lpv-mpc", "daqp"), ("lpv-mpc", "osqp"), ("lpv-mpc", "analytic")]
    want += [("nmpc", None)] if HAS_CASADI else []
    want += [("pid", None)]
    assert [(r["controller"], r["backend"]) for r in rows] == want
    for r in rows:
        assert set(r) == {
            "controller",
            "backend",
            "N",
            "p50_us",
            "p99_us",
            "p999_us",
            "max_us",
            "deadline_misses",
            "rmse",
        }
        assert isinstance(r["N"], int) and isinstance(r["deadline_misses"], int)
        assert r["N"] == (10 if r["controller"] != "pid" else 0)
        assert 0.0 < r["p50_us"] <= r["p99_us"] <= r["p999_us"] <= r["max_us"]
        assert set(r["rmse"]) == {"u", "q", "r"}
        assert all(isinstance(v, float) and np.isfinite(v) and v >= 0.0 for v in r["rmse"].values())


def test_compare_text_names_the_run_and_the_targets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_bench(["--compare", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "0.5 s (50 ticks" in out
    if HAS_CASADI:
        assert "lpv-mpc/daqp: p50 " in out and "rmse r" in out
    else:
        assert "no NMPC row" in out


def test_compare_with_the_collector_frozen(capsys: pytest.CaptureFixture[str]) -> None:
    gc_was = gc.isenabled()
    assert main_bench(["--compare", "--duration", "0.3", "--gc", "freeze"]) == 0
    assert "garbage collector: freeze" in capsys.readouterr().out
    assert gc.get_freeze_count() == 0 and gc.isenabled() == gc_was


def test_tick_stats_counts_deadline_misses() -> None:
    s = tick_stats(np.array([50.0, 60.0, 20_000.0, 10_000.0]))
    assert s["deadline_misses"] == 1 and s["max_us"] == 20_000.0


def test_gc_pauses_records_a_collection() -> None:
    with GcPauses() as pauses:
        gc.collect()
    summary = pauses.summary()
    assert summary["count"] >= 1 and summary["gen2"]["count"] >= 1
    assert gc.callbacks.count(pauses._callback) == 0


def _mpc(vehicle: Vehicle, horizon: int, backend: Backend = Backend.DAQP) -> LpvMpc:
    # Observer off: _inputs' states are synthetic, not a trajectory of the vehicle, so the disturbance observer
    # would read them as large biases and drive the QP into its limits (OSQP then stops early at some N).
    settings = mpc_settings(vehicle, {"horizon": horizon, "backend": backend, "observer_tau_s": None})
    mpc = LpvMpc(RemusLpv(vehicle), settings, TRACKED)
    mpc.reset(np.array([0.0, 0.0, 4.0]))
    return mpc


def _inputs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """States near a 1.5 m/s run and references that move, so that constraints come and go."""
    t = np.arange(n) * 0.01
    x = np.zeros((n, 9))
    x[:, 0] = 1.5 + 0.1 * np.sin(t)
    x[:, 4] = 0.02 * np.sin(3 * t)
    x[:, 5] = 0.03 * np.cos(2 * t)
    ref = np.stack([1.6 + 0.2 * np.sin(0.5 * t), 0.05 * np.sin(t), -0.07 * np.cos(t)], axis=1)
    return x, ref


@pytest.mark.parametrize("backend", list(Backend))
def test_step_allocates_nothing_large_per_tick(vehicle: Vehicle, backend: Backend) -> None:
    mpc = _mpc(vehicle, 10, backend)
    x, ref = _inputs(1100)
    for k in range(100):  # compile, set up the solver workspace
        mpc.step(x[k], ref[k])
    gc.collect()
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for k in range(100, 1100):
            mpc.step(x[k], ref[k])
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert (after - before) / 1000 < 2048, f"net {(after - before) / 1000:.0f} B per tick"
    assert peak - before < 64 * 1024, f"transient peak {peak - before} B"  # one tick's temporaries, not a log


def _lines_executed(mpc: LpvMpc, x: np.ndarray, ref: np.ndarray) -> int:
    count = 0

    def tracer(frame: FrameType, event: str, arg: Any) -> Any:
        nonlocal count
        if event == "line":
            count += 1
        return tracer

    sys.settrace(tracer)
    try:
        mpc.step(x, ref)
    finally:
        sys.settrace(None)
    return count


@pytest.mark.parametrize("backend", list(Backend))
def test_no_python_loop_over_the_horizon(vehicle: Vehicle, backend: Backend) -> None:
    """The Python lines one tick executes do not depend on N: every loop over the horizon is compiled code."""
    x, ref = _inputs(40)
    counts = []
    for horizon in (5, 10, 40):
        mpc = _mpc(vehicle, horizon, backend)
        for k in range(30):
            mpc.step(x[k], ref[k])
        counts.append(_lines_executed(mpc, x[30], ref[30]))
    assert counts[0] == counts[1] == counts[2], counts
