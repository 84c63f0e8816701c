"""The paper scenario as data, its closed loop on the autopilot's own plant model, and the benchmarks' windows.

`autopilot bench` replays ticks of the paper scenario. The autopilot never imports the simulator, so the
scenario is stored evaluated (``autopilot/data/paper_scenario.npz``, written by
``scripts/gen_paper_scenario.py`` from ``sitl/scenarios/paper.toml``): the reference in force at every 10 ms tick
(the hold of its timed profile, what sitl's runner gives its controllers), the initial state, the current, the
ballast and the scenario's controller overrides. The closed loop here is the
one `sitl run --in-process` runs (true state fed back, the vehicle advanced by autopilot.model.plant.Plant),
so it reproduces the simulator's trajectory; tests/test_bench.py checks both against sitl.

Windows: stretches of WINDOW_S of that closed loop, chosen by the fraction of ticks with at least one active
constraint row (``choose_windows``): "free" has the fewest (none in the paper scenario), "constrained" the
most. A scenario change moves the windows with it.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from autopilot.control.base import Array, Disturbance, Supervisor
from autopilot.control.factory import Kind, build_controller
from autopilot.model.plant import Plant
from autopilot.model.state import NX
from autopilot.model.vehicle import Vehicle, load_vehicle

DATA_PATH = Path(__file__).parent / "data" / "paper_scenario.npz"
WINDOW_S = 5.0
"""Length of a replay window (s)."""
LEAD_S = 0.5
"""Untimed ticks replayed before a window (s): the controller's plan settles from the logged command."""
STRIDE_S = 0.5
"""Spacing of the candidate window starts (s)."""
WINDOW_NAMES = ("free", "constrained")


@dataclass(frozen=True)
class ScenarioData:
    """The paper scenario, evaluated: what a closed-loop run needs, nothing of how it was specified."""

    name: str
    dt_s: float
    """Controller period and plant step (s)."""
    refs: Array
    """(n, 3) references [u m/s, q rad/s, r rad/s] in force at t = k·dt_s (sitl.setpoints.held_references)."""
    x0: Array
    """(12,) initial plant state (SI, rad)."""
    current_ned_m_s: Array
    """(3,) constant ocean current (m/s, NED)."""
    ballast_n: float | None
    """W − B override of the vehicle file (N), or None."""
    controller: dict[str, Any]
    """The scenario's controller overrides (as in the TOML's [controller] table)."""

    @property
    def vehicle(self) -> Vehicle:
        """The nominal vehicle file with the scenario's ballast (plant and controller model alike)."""
        v = load_vehicle(None)
        return v.with_ballast(self.ballast_n) if self.ballast_n is not None else v


def save_scenario(path: Path, data: ScenarioData) -> None:
    """Write ``data`` as a compressed npz (plain arrays and one JSON string: no pickles)."""
    meta = {"name": data.name, "dt_s": data.dt_s, "ballast_n": data.ballast_n, "controller": data.controller}
    np.savez_compressed(
        path,
        refs=data.refs,
        x0=data.x0,
        current_ned_m_s=data.current_ned_m_s,
        meta=np.array(json.dumps(meta, sort_keys=True)),
    )


def load_scenario(path: Path = DATA_PATH) -> ScenarioData:
    """The stored scenario (default: the paper's)."""
    with np.load(path, allow_pickle=False) as z:
        meta = json.loads(str(z["meta"]))
        return ScenarioData(
            name=meta["name"],
            dt_s=float(meta["dt_s"]),
            refs=z["refs"].astype(np.float64),
            x0=z["x0"].astype(np.float64),
            current_ned_m_s=z["current_ned_m_s"].astype(np.float64),
            ballast_n=None if meta["ballast_n"] is None else float(meta["ballast_n"]),
            controller=meta["controller"],
        )


@dataclass
class ClosedLoop:
    """One closed-loop run, one row per tick k (state and reference before the tick, its command after)."""

    states: Array
    """(n, 12) plant state fed to the controller."""
    refs: Array
    """(n, 3) reference of the tick."""
    inputs: Array
    """(n, 3) command the tick applied."""
    active: NDArray[np.int64]
    """(n,) active constraint rows reported by the tick."""
    tick_us: Array
    """(n,) wall time of the controller step (µs)."""
    dt_s: float
    u0: Array = field(default_factory=lambda: np.zeros(3))
    """(3,) the command in force before the first tick."""
    actual: Array = field(default_factory=lambda: np.zeros((0, 3)))
    """(n, 3) the plant's actual actuator positions before the tick [stern rad, rudder rad, thrust N]."""
    tick_cpu_us: Array = field(default_factory=lambda: np.zeros(0))
    """(n,) CPU time of the controller step on this thread (µs): what preemption by other jobs does not add."""


def closed_loop(data: ScenarioData, controller: Supervisor, ticks: int | None = None) -> ClosedLoop:
    """Run ``controller`` on the plant model over the scenario (or its first ``ticks``): the loop of
    sitl.runner.run_in_process without sensor noise, timing each step like it does."""
    dt = data.dt_s
    n = data.refs.shape[0] if ticks is None else min(ticks, data.refs.shape[0])
    out = ClosedLoop(np.zeros((n, NX)), data.refs[:n].copy(), np.zeros((n, 3)), np.zeros(n, np.int64), np.zeros(n), dt)
    out.actual, out.tick_cpu_us = np.zeros((n, 3)), np.zeros(n)
    plant = Plant(data.vehicle, data.current_ned_m_s)
    state = plant.initial(data.x0)
    controller.reset(state.actuators.copy())  # the command in force at t = 0: fins centred, thrust at trim
    out.u0 = state.actuators.copy()
    disturbance = Disturbance(current_ned_m_s=np.array(data.current_ned_m_s, dtype=np.float64))  # as the runner
    for k in range(n):
        c0, t0 = time.thread_time_ns(), time.perf_counter_ns()
        tick = controller.step(state.x, data.refs[k], disturbance, data.refs[k + 1 :])  # the rest as the preview
        out.tick_us[k] = (time.perf_counter_ns() - t0) / 1e3
        out.tick_cpu_us[k] = (time.thread_time_ns() - c0) / 1e3
        out.states[k], out.inputs[k], out.active[k] = state.x, tick.u, tick.active_constraints
        out.actual[k] = state.actuators
        state = plant.step(state, tick.u, dt)
    return out


BENCH_MPC: dict[str, Any] = {"horizon": 10, "preview": False}
"""What the bench's replays of the paper scenario fly under the scenario's own overrides and ``mpc``: the paper's
horizon with the reference held, as the windows, the NMPC comparison and docs/benchmarks.md's figures were
measured (the product's PRODUCT_MPC adds preview; `autopilot bench --horizons` sets N per run)."""


def scenario_controller(data: ScenarioData, kind: Kind, mpc: dict[str, Any] | None = None) -> Supervisor:
    """The controller the bench replays (BENCH_MPC, then the scenario's overrides, then ``mpc`` for the LPV-MPC)."""
    overrides = {k: dict(v) if isinstance(v, dict) else v for k, v in data.controller.items()}
    overrides["mpc"] = {**BENCH_MPC, **overrides.get("mpc", {}), **(mpc or {})}
    return build_controller(kind, data.vehicle, overrides)


# ----------------------------------------------------------------------------------------------------------
# Windows


def choose_windows(active: NDArray[np.bool_], refs: Array, length: int, stride: int, lead: int) -> dict[str, int]:
    """Start ticks of the "free" and "constrained" windows of ``length`` ticks among the starts lead, lead +
    stride, …: constrained has the largest fraction of ``active`` ticks; free the smallest, ties broken by the
    largest reference motion (Σ|Δref| per channel, normalised by the run's), so that it still manoeuvres."""
    n = active.size
    starts = np.arange(lead, n - length + 1, stride)
    if starts.size == 0:
        raise ValueError(f"a run of {n} ticks has no window of {length} after a lead of {lead}")
    frac = np.array([np.mean(active[s : s + length]) for s in starts])
    step = np.abs(np.diff(refs, axis=0))
    scale = np.maximum(step.sum(axis=0), 1e-300)
    motion = np.array([float(np.sum(step[s : s + length - 1].sum(axis=0) / scale)) for s in starts])
    free = np.lexsort((-motion, frac))[0]  # smallest fraction first, then most motion
    return {"free": int(starts[free]), "constrained": int(starts[int(np.argmax(frac))])}


@dataclass(frozen=True)
class Window:
    """A replay window: the closed loop's states and references over ``lead`` untimed then the timed ticks."""

    name: str
    """"free" or "constrained"."""
    t0_s: float
    """Time of the first timed tick (s)."""
    lead: int
    """Ticks replayed untimed before the window."""
    states: Array
    """(lead + ticks, 9) the quasi-LPV model's states (position dropped)."""
    refs: Array
    """(lead + ticks, 3)."""
    u_prev: Array
    """(3,) the closed loop's command in force before the first (lead) tick."""
    closed_loop_active_fraction: float
    """Fraction of the window's ticks with an active row in the closed loop (N = 10, scenario settings)."""
    thrust_n: Array = field(default_factory=lambda: np.zeros(0))
    """(lead + ticks,) the actual thrust before each tick (N): the 10th prediction state with the thrust lag."""

    @property
    def ticks(self) -> int:
        return int(self.states.shape[0]) - self.lead

    def model_states(self, nx: int) -> Array:
        """The states as a prediction model of ``nx`` states takes them: the 9, or with the thrust lag (nx = 10)
        the 9 and the actual thrust (what MpcController hands its LpvMpc)."""
        if nx == self.states.shape[1]:
            return self.states
        if nx == self.states.shape[1] + 1:
            return np.column_stack([self.states, self.thrust_n])
        raise ValueError(f"a window has 9 states and the thrust; a model of {nx} states does not fit")


def replay_windows(data: ScenarioData | None = None, run: ClosedLoop | None = None) -> list[Window]:
    """The free and constrained windows of the scenario's LPV-MPC closed loop (run here unless given)."""
    data = data if data is not None else load_scenario()
    if run is None:
        run = closed_loop(data, scenario_controller(data, Kind.LPV_MPC))
    length, stride, lead = (round(v / data.dt_s) for v in (WINDOW_S, STRIDE_S, LEAD_S))
    active = run.active > 0
    starts = choose_windows(active, run.refs, length, stride, lead)
    out = []
    for name in WINDOW_NAMES:
        s = starts[name]
        u_prev = run.inputs[s - lead - 1] if s - lead > 0 else run.u0
        out.append(
            Window(
                name=name,
                t0_s=s * data.dt_s,
                lead=lead,
                states=run.states[s - lead : s + length, :9].copy(),
                thrust_n=run.actual[s - lead : s + length, 2].copy(),
                refs=run.refs[s - lead : s + length].copy(),
                u_prev=np.array(u_prev, dtype=np.float64),
                closed_loop_active_fraction=float(np.mean(active[s : s + length])),
            )
        )
    return out
