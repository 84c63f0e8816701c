"""A closed loop through real processes: the SITL vehicle and the autopilot as subprocesses, this process the GCS.

`run_processes` picks free loopback ports, starts `python -m sitl.vehicle_sim` and `python -m autopilot.cli`,
sets the scenario's controller parameters, arms the autopilot over MAVLink and plays the scenario's references.
In lockstep the SITL holds at step 0 until the autopilot is armed (--wait-armed), the autopilot paces its
telemetry in vehicle time, and the references go out as REMUS_TIMED_SETPOINTs on the vehicle clock, 2 s ahead of
it (paced by ATTITUDE.time_boot_ms), so a run is repeatable byte for byte whatever the speed-up. In real time
they go out as live setpoints (DO_CHANGE_SPEED for speed, SET_ATTITUDE_TARGET for the rates, 50 Hz). It returns
the SITL truth log as a RunLog (states, scenario references, the autopilot's commands; solver timing forward-
filled from REMUS_MPC_STATUS). Both processes are always stopped (SIGTERM, again after 5 s, SIGKILL after 10 s).
"""

from __future__ import annotations

import csv
import json
import math
import os
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Literal

import numpy as np

from autopilot.control.base import Mode, Status
from autopilot.control.factory import Kind, limits_of
from autopilot.model.actuators import trim_position
from autopilot.model.state import U
from autopilot.model.vehicle import Vehicle, load_vehicle
from autopilot.runlog import read_run_log
from messages import mav
from sitl.lockstep import DT_S
from sitl.log import RunLog
from sitl.runner import RunResult, scenario_vehicle
from sitl.scenario import Scenario
from sitl.setpoints import (
    GCS_COMPID,
    GCS_SYSID,
    SETPOINT_PERIOD_S,
    SetpointPlayer,
    command,
    scenario_references,
)
from sitl.truth_log import APPLIED_COLUMNS, CMD_COLUMNS, STATE_COLUMNS

STOP_GRACE_S = 5.0


def child_env() -> dict[str, str]:
    """The children's environment: this one with one BLAS thread (tiny matrices; worker threads started at
    import spin after each product and could take the SIGTERM that autopilot/shutdown.py keeps for the loop)."""
    return {**os.environ, "OPENBLAS_NUM_THREADS": "1"}


BUSY_POLL_US = 2000
"""Lockstep busy polling: each child spins up to this long on its vehicle link before sleeping (--spin-us)."""


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    """A port the OS just handed out on 127.0.0.1 (UDP by default, SOCK_STREAM for TCP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@dataclass
class ProcRunResult(RunResult):
    """RunResult of a run through processes, plus what the GCS saw."""

    wall_s: float = 0.0
    """Wall time from arming to the SITL's exit (s)."""
    sitl_stats: dict[str, float] = field(default_factory=dict)
    """The SITL's --stats-json: its counters (steps, resends, duplicates, ...), `stepping_wall_s` (wall time from
    its first step to its last) and `speedup` (simulated over wall time between them); empty if it wrote none."""
    statustexts: list[str] = field(default_factory=list)
    returncodes: dict[str, int | None] = field(default_factory=dict)
    truth_csv: Path | None = None


def stop_process(proc: subprocess.Popen[bytes], grace_s: float = STOP_GRACE_S) -> int | None:
    """SIGTERM, wait up to grace_s; SIGTERM once more and wait again; then SIGKILL. Returns the return code.

    The second SIGTERM: a process with a zenoh session has been seen, rarely and only under heavy CPU load, to
    keep running after the first (its Python handler never ran; cause not found). A process that exits on the
    second one still shuts down cleanly (exit code 0, session closed)."""
    for _ in range(2):
        if proc.poll() is not None:
            return proc.returncode
        proc.terminate()
        try:
            return proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            continue
    proc.kill()
    proc.wait()
    return proc.returncode


def busy_poll_cpus(realtime: bool, busy_poll: bool | None = None) -> tuple[int, int] | None:
    """The CPUs (SITL, autopilot) the two children busy-poll on (--spin-cpu), or None: not busy polling.

    Only in lockstep and only with at least two CPUs allowed to this process (`busy_poll` None: decide so;
    False: never; True: if possible). Each spinning child needs a core of its own: three spinners on two
    cores, or a spinner sharing its core with its peer, is far slower than sleeping."""
    if realtime or busy_poll is False:
        return None
    cpus = sorted(os.sched_getaffinity(0))
    return (cpus[0], cpus[1]) if len(cpus) >= 2 and _cpu_quota() > 2.0 else None


def _cpu_quota(path: Path = Path("/sys/fs/cgroup/cpu.max")) -> float:
    """CPUs' worth of time this process's cgroup (v2) may use; inf without a quota or a readable file. Two
    spinners under a 2-CPU quota would throttle everything else, the ground station included."""
    try:
        quota, period = path.read_text().split()[:2]
        return math.inf if quota == "max" else int(quota) / int(period)
    except (OSError, ValueError):
        return math.inf


def _scenario_arg(scenario: Scenario) -> str:
    return scenario.name if scenario.source.startswith("built-in") else scenario.source


def run_processes(
    scenario: Scenario,
    kind: Kind,
    out_dir: Path,
    vehicle_link: Literal["mavlink", "zenoh"] = "mavlink",
    realtime: bool = False,
    *,
    duration_s: float | None = None,
    seed: int | None = None,
    noise_scale: float = 1.0,
    timeout_s: float | None = None,
    busy_poll: bool | None = None,
    plant_file: str | None = None,
) -> ProcRunResult:
    """Run `scenario` through the SITL and autopilot processes; files land in out_dir (truth CSV, tlog, logs).

    ``plant_file``: the SITL flies this vehicle file while the autopilot keeps the scenario's (model mismatch
    through the processes); the scenario's ballast applies to both.

    Lockstep on two or more CPUs (`busy_poll` None, the default; False turns it off): the SITL and the
    autopilot busy-poll their vehicle link (`--spin-us BUSY_POLL_US`), each from its main thread alone on a CPU
    of its own (`--spin-cpu`; the threads of a Zenoh session on the other one), which takes the wake-up
    latency out of every step. This process (the ground station) never spins."""
    model = scenario_vehicle(scenario)
    plant = scenario_vehicle(scenario, load_vehicle(plant_file)) if plant_file is not None else model  # checked now
    out_dir.mkdir(parents=True, exist_ok=True)
    duration = duration_s if duration_s is not None else scenario.duration_s
    n = round(duration / DT_S)
    truth = out_dir / "sitl_truth.csv"
    stats_path = out_dir / "sitl_stats.json"
    ap_log = out_dir / "autopilot_log.csv"
    ap_log.unlink(missing_ok=True)  # the autopilot appends: a reused directory must not mix two runs
    gcs_port = free_port()
    if vehicle_link == "zenoh":
        endpoint = f"tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        sitl_link, ap_link = f"zenoh:{endpoint}", f"zenoh:{endpoint}"
    else:
        port = free_port()
        sitl_link, ap_link = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    sitl_cmd = [sys.executable, "-m", "sitl.vehicle_sim", "--link", sitl_link, "--scenario", _scenario_arg(scenario)]
    sitl_cmd += ["--duration", f"{duration}", "--noise-scale", f"{noise_scale}", "--log", str(truth)]
    sitl_cmd += ["--stats-json", str(stats_path)]
    stats_path.unlink(missing_ok=True)  # a reused directory: never report an earlier run's figures
    sitl_cmd += ["--seed", str(seed if seed is not None else scenario.seed)]
    sitl_cmd += ["--realtime"] if realtime else ["--wait-armed"]
    sitl_cmd += ["--vehicle-file", plant_file] if plant_file is not None else []
    ap_cmd = [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udpout:127.0.0.1:{gcs_port}"]
    ap_cmd += ["--vehicle", ap_link, "--controller", kind.value, "--log", str(ap_log)]
    ap_cmd += ["--telemetry-clock", "wall" if realtime else "vehicle"]
    ap_cmd += ["--realtime"] if realtime else []
    if scenario.ballast_n is not None:
        ap_cmd += ["--ballast-n", f"{scenario.ballast_n}"]
    if scenario.vehicle_file is not None:
        ap_cmd += ["--vehicle-file", scenario.vehicle_file]
    cpus = busy_poll_cpus(realtime, busy_poll)
    if cpus is not None:
        sitl_cmd += ["--spin-us", str(BUSY_POLL_US), "--spin-cpu", str(cpus[0])]
        ap_cmd += ["--spin-us", str(BUSY_POLL_US), "--spin-cpu", str(cpus[1])]
    limit = timeout_s if timeout_s is not None else 60.0 + 3.0 * duration
    procs: dict[str, subprocess.Popen[bytes]] = {}
    files: list[IO[bytes]] = []
    gcs = mav.Connection(
        f"udpin:127.0.0.1:{gcs_port}",
        GCS_SYSID,
        GCS_COMPID,
        tlog_path=out_dir / "telemetry.tlog",
        tlog_clock="wall" if realtime else "vehicle",  # lockstep: the log's time axis is the vehicle's
    )
    try:
        for name, cmd in (("sitl", sitl_cmd), ("autopilot", ap_cmd)):
            out: IO[bytes] = (out_dir / f"{name}.log").open("wb")
            files.append(out)
            procs[name] = subprocess.Popen(cmd, stdout=out, stderr=subprocess.STDOUT, env=child_env())
        player = _Player(gcs, scenario, timed=not realtime)
        wall_s = player.play(procs["sitl"], procs["autopilot"], limit)
        returncodes: dict[str, int | None] = {"sitl": procs["sitl"].poll()}
    finally:
        for p in procs.values():
            stop_process(p)
        gcs.close()
        for f in files:
            f.close()
    returncodes["autopilot"] = procs["autopilot"].returncode
    log = read_truth(truth, scenario, n, ap_log, plant)
    try:
        raw = json.loads(stats_path.read_text())
        stats = {k: v for k, v in raw.items() if isinstance(v, int | float)}
    except (OSError, ValueError, AttributeError):  # the SITL did not get to write it (killed, failed)
        stats = {}
    return ProcRunResult(
        kind.value,
        scenario,
        plant,
        limits_of(model),
        log,
        wall_s=wall_s,
        sitl_stats=stats,
        statustexts=player.statustexts,
        returncodes=returncodes,
        truth_csv=truth,
    )


_DIAG_PARAMS = {"Q": ("MPC_Q_U", "MPC_Q_Q", "MPC_Q_R"), "S": ("MPC_S_U", "MPC_S_Q", "MPC_S_R")}


def scenario_params(scenario: Scenario) -> dict[str, float]:
    """The scenario's controller overrides as autopilot parameters, set by the GCS before arming.

    Supported: [controller.mpc] horizon, preview, Q, S, R (diagonals), du_max, and engage_speed_m_s; anything else
    cannot be expressed in the parameter protocol and is refused here rather than silently dropped.
    """
    ctrl = dict(scenario.controller)
    out: dict[str, float] = {}
    if "engage_speed_m_s" in ctrl:
        out["ENGAGE_SPD"] = float(ctrl.pop("engage_speed_m_s"))
    ctrl.pop("pid", None)  # the PID gains are compiled-in defaults, not parameters
    mpc = dict(ctrl.pop("mpc", {}))
    if ctrl:
        raise ValueError(f"{scenario.source}: controller override(s) {sorted(ctrl)} have no autopilot parameter")
    if "horizon" in mpc:
        out["MPC_N"] = float(mpc.pop("horizon"))
    if "preview" in mpc:
        out["MPC_PREVIEW"] = float(bool(mpc.pop("preview")))
    for key, names in {**_DIAG_PARAMS, "R": ("MPC_R_DS", "MPC_R_DR", "MPC_R_X")}.items():
        if key in mpc:
            values = [float(v) for v in mpc.pop(key)]
            if len(values) != 3:
                raise ValueError(f"{scenario.source}: controller.mpc.{key} must be a diagonal of 3 for a process run")
            out.update(zip(names, values, strict=True))
    if "du_max" in mpc:
        ds, dr, dx = (float(v) for v in mpc.pop("du_max"))
        out.update({"LIM_DDS_DEG": math.degrees(ds), "LIM_DDR_DEG": math.degrees(dr), "LIM_DX_N": dx})
    if mpc:
        raise ValueError(f"{scenario.source}: controller.mpc setting(s) {sorted(mpc)} have no autopilot parameter")
    return out


class _Player:
    """The in-process GCS: sets the scenario's parameters, arms, then sends the references in vehicle time.

    ``timed`` (lockstep): the references go out as REMUS_TIMED_SETPOINTs on the vehicle clock, TIMED_AHEAD_S
    ahead of it, so where each takes effect does not depend on how fast this process runs; otherwise (real
    time) as live setpoints (DO_CHANGE_SPEED, SET_ATTITUDE_TARGET) when ATTITUDE says their time has come.
    """

    def __init__(self, gcs: mav.Connection, scenario: Scenario, *, timed: bool = False) -> None:
        self.gcs, self.scenario, self.timed = gcs, scenario, timed
        self.player = SetpointPlayer(scenario_references(scenario), scenario if timed else None)
        self.params = scenario_params(scenario)
        self._confirmed: set[str] = set()
        self.statustexts: list[str] = []
        self.mpc_status: list[tuple[int, int, int, int]] = []  # (time_usec, solve_us, status, controller)
        self.armed = False

    def _send_refs(self, t_s: float) -> None:
        for m in self.player.due(t_s):
            self.gcs.send(m)

    def play(self, sitl: subprocess.Popen[bytes], autopilot: subprocess.Popen[bytes], limit_s: float) -> float:
        start = time.monotonic()
        armed_at: float | None = None
        last_try = -math.inf
        heard = False
        while sitl.poll() is None:
            now = time.monotonic()
            if autopilot.poll() is not None:
                raise RuntimeError(f"the autopilot exited early (return code {autopilot.returncode})")
            if now - start > limit_s:
                raise TimeoutError(f"process run did not finish within {limit_s:.0f} s")
            if heard and not self.armed and now - last_try >= 0.5:
                last_try = now
                pending = [k for k in self.params if k not in self._confirmed]
                for name in pending:
                    self.gcs.send(
                        mav.message(
                            "PARAM_SET",
                            target_system=1,
                            target_component=1,
                            param_id=name,
                            param_value=self.params[name],
                            param_type=mav.MAV_PARAM_TYPE_REAL32,
                        )
                    )
                if pending:
                    continue  # arm only once every parameter is confirmed
                self._send_refs(0.0)  # references in force before arming: the first armed step is deterministic
                # ATTITUDE paces the setpoints (vehicle time). Live setpoints need it at the setpoint rate; timed
                # ones are sent 2 s ahead, so its default 10 Hz keeps them ahead with a fifth of the wake-ups.
                if not self.timed:
                    self.gcs.send(command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, 30.0, SETPOINT_PERIOD_S * 1e6))
                self.gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            for m in self.gcs.poll(0.01):
                if mav.source(m) != (1, 1):
                    continue
                kind = mav.msg_type(m)
                if kind == "HEARTBEAT":
                    heard = True
                    self.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)
                    if self.armed and armed_at is None:
                        armed_at = time.monotonic()
                elif kind == "COMMAND_ACK":
                    if m.command == mav.MAV_CMD_COMPONENT_ARM_DISARM and m.result == mav.MAV_RESULT_ACCEPTED:
                        self.armed = True
                        armed_at = armed_at or time.monotonic()
                elif kind == "ATTITUDE" and self.armed:
                    self._send_refs(int(m.time_boot_ms) / 1000.0)
                elif kind == "PARAM_VALUE":
                    name = str(m.param_id)
                    if name in self.params and abs(
                        mav.param_from_wire(float(m.param_value), int(m.param_type)) - self.params[name]
                    ) <= 1e-6 * max(1.0, abs(self.params[name])):
                        self._confirmed.add(name)
                elif kind == "STATUSTEXT":
                    self.statustexts.append(str(m.text))
                elif kind == "REMUS_MPC_STATUS":
                    self.mpc_status.append((int(m.time_usec), int(m.solve_time_us), m.solver_status, m.controller))
        return time.monotonic() - (armed_at if armed_at is not None else start)


def read_truth(
    path: Path, scenario: Scenario, n: int, autopilot_log: Path | None = None, plant: Vehicle | None = None
) -> RunLog:
    """The SITL truth CSV as a RunLog: states, the scenario's references at t, the commands received and the
    actual actuator positions the SITL held. Mode, solver status, fallback and solve time come from the
    autopilot's own run log (``autopilot --log``), row by row on the vehicle clock; a tick the autopilot did not
    log keeps NOT_RUN and no solve time (never filled in from a neighbour or from the 10 Hz status stream)."""
    # A SITL killed mid-write leaves a cut last line: read up to the last complete one.
    text = path.read_text()
    rows = list(csv.DictReader(text[: text.rfind("\n") + 1].splitlines()))
    k = min(n, len(rows))
    log = RunLog(k, DT_S)
    model = scenario_vehicle(scenario)
    log.u_initial = trim_position(model, scenario.x0[U])  # the autopilot arms at trim thrust (its model's)
    log.actual_initial = trim_position(plant if plant is not None else model, scenario.x0[U])  # the SITL's start
    log.status[:] = Status.NOT_RUN
    log.tick_us[:] = math.nan
    log.solve_us[:] = math.nan
    if k == 0:
        return log
    t = np.array([float(r["t_s"]) for r in rows[:k]])
    log.t[:] = t
    log.states[:] = [[float(r[c]) for c in STATE_COLUMNS] for r in rows[:k]]
    log.inputs[:] = [[float(r[c]) for c in CMD_COLUMNS] for r in rows[:k]]
    log.actual[:] = [[float(r[c]) for c in APPLIED_COLUMNS] for r in rows[:k]]
    log.refs[:] = scenario.references(t)
    if autopilot_log is not None and autopilot_log.exists():
        ap = read_run_log(autopilot_log)
        i = np.rint(ap["t_s"] / DT_S).astype(np.int64)
        ok = (i >= 0) & (i < k)
        i = i[ok]
        log.mode[i] = ap["mode"][ok]
        log.status[i] = ap["solver_status"][ok]
        log.fallback[i] = ap["fallback"][ok] != 0
        ran = ap["mode"][ok] != Mode.NONE
        log.solve_us[i[ran]] = ap["solve_us"][ok][ran]
        log.tick_us[i[ran]] = ap["solve_us"][ok][ran]
    log.k = k
    return log
