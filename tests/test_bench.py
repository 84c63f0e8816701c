"""`autopilot bench --compare`: the JSON schema, and the hot-loop discipline of LpvMpc.step (memory, structure).

Nothing here asserts wall-clock time: the benchmark prints figures, the tests check what it prints and the
properties of the hot path that do not depend on the machine.
"""

from __future__ import annotations

import gc
import importlib.util
import json
import sys
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np
import pytest

from autopilot.bench import GcPauses, main_bench, tick_allocations, tick_stats, window_stats, with_windows
from autopilot.control.factory import Kind, mpc_settings
from autopilot.control.mpc import Backend, LpvMpc
from autopilot.model.lpv import RemusLpv
from autopilot.model.state import TRACKED
from autopilot.model.vehicle import Vehicle, load_vehicle
from autopilot.replay import (
    BENCH_MPC,
    WINDOW_NAMES,
    ClosedLoop,
    Window,
    choose_windows,
    closed_loop,
    load_scenario,
    scenario_controller,
)

ROOT = Path(__file__).resolve().parent.parent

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
            "cpu",
            "rmse",
            "windows",
        }
        assert set(r["cpu"]) == {"p50_us", "p99_us", "max_us"}
        assert 0.0 < r["cpu"]["p50_us"] <= r["cpu"]["p99_us"] <= r["cpu"]["max_us"]
        assert r["windows"] == {}  # the windows lie beyond the first 2 s
        assert isinstance(r["N"], int) and isinstance(r["deadline_misses"], int)
        assert r["N"] == (10 if r["controller"] != "pid" else 0)
        assert 0.0 < r["p50_us"] <= r["p99_us"] <= r["p999_us"] <= r["max_us"]
        assert set(r["rmse"]) == {"u", "q", "r"}
        assert all(isinstance(v, float) and np.isfinite(v) and v >= 0.0 for v in r["rmse"].values())


BENCH_KEYS = {
    "window",
    "t0_s",
    "backend",
    "N",
    "repeats",
    "ticks",
    "active_fraction",
    "p50_us",
    "p99_us",
    "max_us",
    "p50_active_us",
    "p99_active_us",
    "build_p50_us",
    "solve_p50_us",
    "solve_p99_active_us",
    "failures",
    "iterations",
    "rescues",
}


def test_bench_json_has_both_windows_and_the_active_figures(capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--json", "--horizons", "10", "--backends", "gi", "daqp", "--repeats", "2", "--ticks", "40"]
    assert main_bench(argv) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [(r["window"], r["backend"]) for r in rows] == [(w, b) for w in WINDOW_NAMES for b in ("gi", "daqp")]
    for r in rows:
        assert set(r) == BENCH_KEYS
        assert (r["N"], r["repeats"], r["ticks"], r["failures"], r["rescues"]) == (10, 2, 40, 0, 0)
        assert 0.0 < r["p50_us"] <= r["p99_us"] <= r["max_us"]
        assert sum(r["iterations"].values()) == 40 and all(int(k) >= 0 for k in r["iterations"])
        if r["window"] == "free":
            assert r["active_fraction"] == 0.0 and r["p50_active_us"] is None and r["p99_active_us"] is None
        else:
            assert r["active_fraction"] > 0.2
            assert 0.0 < r["p50_active_us"] <= r["p99_active_us"] <= r["max_us"]
    # GI and DAQP find the same optimum, so the same ticks have active rows.
    assert rows[2]["active_fraction"] == rows[3]["active_fraction"]


def test_bench_text_names_the_windows(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_bench(["--horizons", "5", "--backends", "analytic", "--repeats", "1", "--ticks", "10"]) == 0
    out = capsys.readouterr().out
    assert "window free (" in out and "window constrained (" in out and "p99 act" in out


def test_window_stats_over_the_active_ticks() -> None:
    s = window_stats(np.array([10.0, 20.0, 30.0, 40.0]), np.array([False, True, False, True]))
    assert s["active_fraction"] == 0.5 and s["p50_active_us"] == 30.0 and s["ticks"] == 4
    none = window_stats(np.array([10.0, 20.0]), np.array([False, False]))
    assert none["active_fraction"] == 0.0 and none["p50_active_us"] is None and none["p99_active_us"] is None


def test_choose_windows_by_active_fraction() -> None:
    active = np.zeros(1000, dtype=bool)
    active[600:700] = True
    active[640:660] = False
    refs = np.zeros((1000, 3))
    refs[300:400, 0] = np.linspace(0.0, 1.0, 100)  # the only motion: the free window should include it
    refs[400:, 0] = 1.0
    w = choose_windows(active, refs, length=100, stride=50, lead=50)
    assert w["constrained"] in (600, 650) and w["free"] == 300
    with pytest.raises(ValueError, match="no window"):
        choose_windows(active[:120], refs[:120], length=100, stride=50, lead=50)


def test_with_windows_takes_each_window_s_ticks_of_the_run() -> None:
    n = 300
    run = ClosedLoop(
        np.zeros((n, 12)), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n, np.int64), np.arange(n) * 1.0, 0.01
    )
    run.active[200:] = 2
    w = [
        Window("free", 0.5, 10, np.zeros((110, 9)), np.zeros((110, 3)), np.zeros(3), 0.0),
        Window("constrained", 2.0, 10, np.zeros((110, 9)), np.zeros((110, 3)), np.zeros(3), 1.0),
        Window("late", 2.5, 10, np.zeros((110, 9)), np.zeros((110, 3)), np.zeros(3), 1.0),  # beyond the run
    ]
    (row,) = with_windows([{"run": run}], w, 0.01)
    assert set(row["windows"]) == {"free", "constrained"}
    assert row["windows"]["free"]["max_us"] == 149.0 and row["windows"]["free"]["active_fraction"] == 0.0
    assert row["windows"]["constrained"]["p50_active_us"] == pytest.approx(249.5)


# -- the stored scenario and the autopilot's own closed loop (autopilot.replay) ---------------------------------


def test_stored_scenario_agrees_with_the_sitl_scenario() -> None:
    """Regenerating autopilot/data/paper_scenario.npz from sitl/scenarios/paper.toml gives the stored data."""
    spec = importlib.util.spec_from_file_location("gen_paper_scenario", ROOT / "scripts" / "gen_paper_scenario.py")
    assert spec is not None and spec.loader is not None
    gen = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(gen)
    from sitl.scenario import load_scenario as load_sitl_scenario

    fresh, stored = gen.evaluate(load_sitl_scenario("paper")), load_scenario()
    np.testing.assert_allclose(stored.refs, fresh.refs, rtol=0.0, atol=1e-12)
    np.testing.assert_allclose(stored.x0, fresh.x0, rtol=0.0, atol=1e-12)
    np.testing.assert_array_equal(stored.current_ned_m_s, fresh.current_ned_m_s)
    assert (stored.name, stored.dt_s, stored.ballast_n, stored.controller) == (
        fresh.name,
        fresh.dt_s,
        fresh.ballast_n,
        fresh.controller,
    )


def test_closed_loop_reproduces_the_sitl_runner() -> None:
    """The bench's closed loop on the stored scenario is sitl run --in-process's, within rounding."""
    import dataclasses

    from autopilot.control.factory import build_controller
    from sitl.runner import run_in_process, scenario_vehicle
    from sitl.scenario import load_scenario as load_sitl_scenario

    data = load_scenario()
    ours = closed_loop(data, scenario_controller(data, Kind.LPV_MPC), ticks=300)
    # The runner previews the references no further than its scenario's end: cut 1 s (≥ any horizon's preview)
    # after the 300 ticks compared, as the replay's preview runs on into the stored scenario.
    sc = dataclasses.replace(load_sitl_scenario("paper"), duration_s=4.0)
    ctrl = build_controller(Kind.LPV_MPC, scenario_vehicle(sc), {"mpc": dict(BENCH_MPC)})
    theirs = run_in_process(sc, Kind.LPV_MPC, controller=ctrl, progress=False)
    np.testing.assert_array_equal(ours.u0, theirs.log.u_initial)
    np.testing.assert_allclose(ours.states, theirs.log.states[:300], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ours.inputs, theirs.log.inputs[:300], rtol=1e-9, atol=1e-12)
    np.testing.assert_array_equal(ours.active, theirs.log.active[:300])


def test_compare_text_names_the_run_and_the_targets(capsys: pytest.CaptureFixture[str]) -> None:
    assert main_bench(["--compare", "--duration", "0.5"]) == 0
    out = capsys.readouterr().out
    assert "0.5 s (50 ticks" in out and "thread CPU time per tick" in out
    if HAS_CASADI:
        assert "lpv-mpc/daqp: p50 " in out and "cpu p99 " in out and "rmse r" in out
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
    net, peak = tick_allocations(lambda k: mpc.step(x[k], ref[k]), range(100), range(100, 1100))
    assert net < 2048, f"net {net:.0f} B per tick"
    assert peak < 64 * 1024, f"transient peak {peak} B"  # one tick's temporaries, not a log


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


@pytest.mark.parametrize("backend", [b for b in Backend if b is not Backend.AUTO])  # AUTO switches by N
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


def test_the_replay_predicts_the_thrust_lag_when_the_settings_do(vehicle: Vehicle) -> None:
    """With MpcSettings.thrust_lag the bench replays the model the product flies (10 states, the actual thrust
    from the plant): replaying a lag-aware closed loop gives back its commands (up to the observer's bias,
    which the replay rebuilds from zero), and bench_one solves every tick."""
    from autopilot.bench import bench_one
    from autopilot.control.factory import lpv_model
    from autopilot.replay import BENCH_MPC, replay_windows

    data = load_scenario()
    lag = {"thrust_lag": True}
    run = closed_loop(data, scenario_controller(data, Kind.LPV_MPC, lag))
    np.testing.assert_array_equal(run.actual[0], run.u0)
    for w in replay_windows(data, run):
        s = mpc_settings(data.vehicle, {**BENCH_MPC, **lag})
        mpc = LpvMpc(lpv_model(data.vehicle, s), s, TRACKED)
        assert mpc.nx == 10
        states = w.model_states(mpc.nx)
        k0 = round(w.t0_s / data.dt_s) - w.lead
        np.testing.assert_array_equal(states[:, 9], run.actual[k0 : k0 + len(states), 2])
        mpc.reset(w.u_prev)
        got = np.array([mpc.step(states[k], w.refs[k]).u for k in range(len(states))])
        np.testing.assert_allclose(got, run.inputs[k0 : k0 + len(states)], rtol=0.0, atol=5e-4)
        assert bench_one(data.vehicle, w, lag, repeats=1, ticks=20)["failures"] == 0
    with pytest.raises(ValueError, match="does not fit"):
        w.model_states(12)
