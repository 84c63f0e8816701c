"""Faults survived, with real processes on loopback: GCS link loss, DVL outage, injected QP failures and deadline
overruns, a SITL restart and an autopilot restart (kill -9) mid-run, a lossy/duplicating/reordering lockstep link,
20 % loss in real time, a stuck rudder, and logs that lose at most the last second when a process is killed
(kill -9) or stalls."""

from __future__ import annotations

import csv
import math
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from autopilot.estimation.fins import FIN_RESIDUAL_LIMIT_RAD_S
from autopilot.estimation.readiness import CONVERGE_WINDOW_S
from autopilot.model.vehicle import load_vehicle
from autopilot.runlog import read_run_log
from messages import mav
from messages.mav import Message
from sitl.procrun import free_port, stop_process
from sitl.setpoints import setpoint
from tests.support.gcs import RawGcs, arm

Q_REF, R_REF = math.radians(2.0), math.radians(-3.0)
FS_ESTIMATOR_BIT = 4
"""The estimator failsafe in the run log's `failsafes` column."""
FIN_TRAVEL_RAD = load_vehicle(None).limits.fin_max_rad
MISMATCHED = Path(__file__).resolve().parents[2] / "sitl" / "plants" / "remus100_coeff20.toml"
"""The +-20 % vehicle (issue 12's model mismatch)."""

FAULTS = "tests.support.solver_faults"
"""The autopilot launcher with QP faults injected (test doubles stay out of the product)."""


class Rig:
    """SITL + autopilot processes and a RawGcs on free loopback ports; `close()` stops everything."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.gcs_port, self.sitl_port = free_port(), free_port()
        self.gcs = RawGcs(self.gcs_port)
        self.procs: dict[str, subprocess.Popen[bytes]] = {}
        self.truth = tmp / "truth.csv"
        self.ap_log = tmp / "autopilot.csv"

    def start_sitl(self, *args: str, name: str = "sitl") -> None:
        cmd = [sys.executable, "-m", "sitl.vehicle_sim", "--link", f"udpin:127.0.0.1:{self.sitl_port}"]
        cmd += ["--scenario", "paper", "--log", str(self.truth), *args]
        self._start(name, cmd)

    def start_autopilot(self, *args: str, module: str = "autopilot.cli") -> None:
        """`module`: autopilot.cli, or tests.support.solver_faults (the autopilot with QP faults injected)."""
        cmd = [sys.executable, "-m", module, "--mavlink", f"udp:{self.gcs_port}", "--ballast-n", "0"]
        cmd += ["--vehicle", f"udpout:127.0.0.1:{self.sitl_port}", "--log", str(self.ap_log), *args]
        self._start("autopilot", cmd)

    def _start(self, name: str, cmd: list[str]) -> None:
        with (self.tmp / f"{name}.err").open("ab") as err:
            self.procs[name] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)

    def stderr(self, name: str) -> str:
        return (self.tmp / f"{name}.err").read_text()

    def arm(self, timeout_s: float = 30.0) -> None:
        arm(self.gcs, timeout_s)

    def stream(self, seconds: float, q: float = Q_REF, r: float = R_REF, until: str | None = None) -> list[Message]:
        """Send rate setpoints at 10 Hz (wall) for `seconds` (or until a STATUSTEXT containing `until`)."""
        seen: list[Message] = []
        end = time.monotonic() + seconds
        next_sp = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_sp:
                next_sp = time.monotonic() + 0.1
                self.gcs.send(setpoint(q, r))
            seen.extend(self.gcs.poll(0.02))
            if until is not None and any(until in t for t in self.gcs.texts):
                break
        return seen

    def wait_exit(self, name: str, timeout_s: float) -> int:
        return self.procs[name].wait(timeout_s)

    def close(self) -> None:
        for p in self.procs.values():
            stop_process(p)
        self.gcs.close()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    r = Rig(tmp_path)
    try:
        yield r
    finally:
        r.close()


def _truth(path: Path) -> dict[str, np.ndarray]:
    """The SITL truth log; a partial last line (a process killed mid-write) is dropped."""
    text = path.read_text()
    complete = text[: text.rfind("\n") + 1]
    rows = list(csv.DictReader(complete.splitlines()))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _play_lockstep(rig: Rig, timeout_s: float) -> list[Message]:
    """Arm, then send the setpoints once per 0.1 s of vehicle time (ATTITUDE) until the SITL exits; returns what
    the autopilot sent."""
    rig.arm()
    next_t = 0.0
    deadline = time.monotonic() + timeout_s
    seen: list[Message] = []
    while rig.procs["sitl"].poll() is None:
        assert time.monotonic() < deadline, "lockstep run did not finish"
        for m in rig.gcs.poll(0.02):
            seen.append(m)
            if mav.msg_type(m) == "ATTITUDE" and int(m.time_boot_ms) / 1000 >= next_t:
                next_t = int(m.time_boot_ms) / 1000 + 0.1
                rig.gcs.send(setpoint(Q_REF, R_REF))
        if next_t == 0.0:
            rig.gcs.send(setpoint(Q_REF, R_REF))
    return seen


# ------------------------------------------------------------------------------------------------ faults
def test_gcs_link_loss_engages_the_setpoint_failsafe_then_control_resumes(rig: Rig) -> None:
    rig.start_sitl("--realtime", "--duration", "60")
    rig.start_autopilot("--realtime")
    rig.arm()
    rig.stream(2.0)
    rig.gcs.texts.clear()
    t_lost = time.monotonic()
    assert rig.gcs.wait_text("setpoint timeout", timeout_s=4.0)  # silence: no setpoints, no heartbeats
    engaged_after = time.monotonic() - t_lost
    rig.stream(3.0, until="failsafe cleared")
    assert rig.gcs.wait_text("failsafe cleared", timeout_s=0.1)
    # Control resumed: the pitch and yaw rates come back to the setpoints.
    rates = [(m.pitchspeed, m.yawspeed) for m in rig.stream(2.0) if mav.msg_type(m) == "ATTITUDE"][-10:]
    assert np.mean([q for q, _ in rates]) == pytest.approx(Q_REF, abs=math.radians(0.8))
    assert np.mean([r for _, r in rates]) == pytest.approx(R_REF, abs=math.radians(0.8))
    # FS_SP_TIMEOUT 1 s of vehicle time, counted from the last setpoint, which stream() sent up to one setpoint
    # period (0.1 s) before t_lost: 0.8 s is the earliest it may fire (0.89 s was seen, a race, not an early fire).
    assert 0.8 <= engaged_after <= 3.0


def test_dvl_outage_keeps_control_and_the_ekf_converges_after(rig: Rig) -> None:
    rig.start_sitl("--wait-armed", "--duration", "10", "--dvl-outage", "2", "6")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    _play_lockstep(rig, timeout_s=60.0)
    assert not any("not responding" in t for t in rig.gcs.texts)  # no false fin alarm
    truth, est = _truth(rig.truth), read_run_log(rig.ap_log)
    n = min(len(truth["t_s"]), len(est["t_s"]))
    err_u = np.abs(est["est_u"][:n] - truth["u"][:n])
    t = truth["t_s"][:n]
    during = (t > 3) & (t < 6)
    after = t > 8
    assert np.max(np.abs(np.degrees(truth["phi"][:n]))) < 20  # stayed controlled throughout
    assert np.mean(np.abs(truth["r"][:n][t > 4] - R_REF)) < math.radians(1.0)
    assert np.mean(err_u[after]) < 0.05  # converged once the DVL is back
    print(
        f"DVL outage 2-6 s: |u_est - u| mean {np.mean(err_u[during]):.3f} m/s during, {np.mean(err_u[after]):.3f} after"
    )


def _fly_with_solver_faults(
    rig: Rig, duration_s: float, *faults: str
) -> tuple[list[Message], dict[str, np.ndarray], dict[str, np.ndarray], np.ndarray]:
    """A lockstep flight of `duration_s` with tests.support.solver_faults injecting `faults` (its options): what
    the GCS saw, the SITL truth, the autopilot's run log and the mask of its LPV-MPC ticks."""
    rig.start_sitl("--wait-armed", "--duration", f"{duration_s:g}")
    rig.start_autopilot("--telemetry-clock", "vehicle", *faults, module=FAULTS)
    seen = _play_lockstep(rig, timeout_s=60.0)
    truth, log = _truth(rig.truth), read_run_log(rig.ap_log)
    return seen, truth, log, log["mode"] == mav.REMUS_CONTROLLER_LPV_MPC


def _assert_tracks(truth: dict[str, np.ndarray], when: np.ndarray) -> None:
    """Pitch and yaw rate within 1 deg/s of Q_REF and R_REF on average over the rows `when`."""
    assert np.mean(np.abs(truth["q"][when] - Q_REF)) < math.radians(1.0)
    assert np.mean(np.abs(truth["r"][when] - R_REF)) < math.radians(1.0)


def test_injected_qp_failures_are_counted_and_the_vehicle_stays_controlled(rig: Rig) -> None:
    seen, truth, log, mpc = _fly_with_solver_faults(rig, 8.0, "--solver-failure-every", "4")
    fallbacks = int(np.sum(log["fallback"][mpc]))
    assert fallbacks >= 0.2 * np.sum(mpc)  # every 4th solve fails
    reported = [int(m.fallback_count) for m in seen if mav.msg_type(m) == "REMUS_MPC_STATUS"]
    assert reported and max(reported) >= 0.9 * fallbacks  # counted in REMUS_MPC_STATUS (10 Hz samples)
    _assert_tracks(truth, truth["t_s"] > 4)
    print(f"QP failures injected: {fallbacks} fallbacks in {int(np.sum(mpc))} MPC ticks")


def test_sitl_restart_is_noticed_and_control_resumes(rig: Rig) -> None:
    rig.start_sitl("--realtime", "--duration", "60")
    rig.start_autopilot("--realtime")
    rig.arm()
    rig.stream(1.0)
    stop_process(rig.procs["sitl"])
    rig.gcs.texts.clear()
    rig.stream(5.0, until="vehicle link lost")
    assert rig.gcs.wait_text("vehicle link lost", timeout_s=0.1)
    rig.truth.rename(rig.tmp / "truth-before.csv")
    rig.start_sitl("--realtime", "--duration", "60", name="sitl2")
    rig.stream(6.0, until="vehicle link up")
    assert rig.gcs.wait_text("vehicle link up", timeout_s=0.1)
    rig.stream(1.5)
    after = _truth(rig.truth)
    armed = after["armed"] == 1
    assert np.sum(armed) > 50  # the new vehicle is commanded, armed, with no manual action
    assert after["cmd_thrust_n"][armed].max() > 0.3  # the speed loop is driving it again


def test_lockstep_survives_loss_duplicates_and_reordering(rig: Rig) -> None:
    n = 60
    rig.start_sitl("--wait-armed", "--duration", f"{n * 0.01}", "--link-faults", "0.2,0.1,0.1,7", "--resend-s", "0.1")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    _play_lockstep(rig, timeout_s=60.0)
    assert rig.wait_exit("sitl", 5.0) == 0
    truth = _truth(rig.truth)
    # Never stepped twice nor skipped: exactly one row per step, consecutive times.
    assert len(truth["t_s"]) == n
    assert np.allclose(np.diff(truth["t_s"]), 0.01)
    log = read_run_log(rig.ap_log)
    assert np.all(np.diff(log["t_s"]) > 0)  # the autopilot stepped each vehicle time once
    summary = rig.stderr("sitl")
    assert " 0 non-finite commands, 0 out-of-limit" in summary
    print(f"lossy lockstep: {summary.strip()}")


def test_a_stuck_rudder_is_detected_and_reported(rig: Rig) -> None:
    rig.start_sitl("--wait-armed", "--duration", "6", "--stuck-fin", "rudder:5:2.5")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    _play_lockstep(rig, timeout_s=60.0)
    assert any("rudder not responding" in t for t in rig.gcs.texts), rig.gcs.texts
    assert not any("stern plane not responding" in t for t in rig.gcs.texts)
    log = read_run_log(rig.ap_log)
    over = log["t_s"][np.abs(log["res_r"]) > 0.015]
    assert over.size and over[0] > 2.5
    print(f"stuck rudder at 2.5 s: residual over the limit from {over[0]:.2f} s, reported 1 s later")


def test_the_fin_monitor_is_quiet_on_a_mismatched_plant_and_still_sees_a_jam_there(rig: Rig) -> None:
    # The +-20 % vehicle (every hydrodynamic coefficient off) against the autopilot's nominal model; a rudder
    # jammed at +5 deg from 7 s: quiet for the 5 s the monitor listens before it, then reported.
    rig.start_sitl("--wait-armed", "--duration", "11", "--vehicle-file", str(MISMATCHED), "--stuck-fin", "rudder:5:7")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    _play_lockstep(rig, timeout_s=90.0)
    assert not any("stern plane not responding" in t for t in rig.gcs.texts), rig.gcs.texts
    assert any("rudder not responding" in t for t in rig.gcs.texts), rig.gcs.texts
    log = read_run_log(rig.ap_log)
    before = log["t_s"] < 7.0
    res_q, res_r = np.max(np.abs(log["res_q"][before])), np.max(np.abs(log["res_r"][before]))
    limit_q, limit_r = FIN_RESIDUAL_LIMIT_RAD_S
    assert res_q < limit_q and res_r < limit_r  # quiet before the jam
    over = log["t_s"][np.abs(log["res_r"]) > limit_r]
    assert over.size and over[0] > 7.0
    print(
        f"+-20 % plant: filtered residual q {res_q:.4f} (limit {limit_q}), r {res_r:.4f} (limit {limit_r}) rad/s "
        f"before the jam; rudder jam at 7 s over the limit from {over[0]:.2f} s"
    )


def test_injected_deadline_overruns_are_counted_and_the_vehicle_stays_controlled(rig: Rig) -> None:
    seen, truth, log, mpc = _fly_with_solver_faults(rig, 6.0, "--deadline-overrun-every", "3")
    overruns = int(np.sum(log["solver_status"][mpc] == mav.REMUS_SOLVER_STATUS_DEADLINE_OVERRUN))
    fallbacks = int(np.sum(log["fallback"][mpc]))
    assert overruns >= 0.3 * np.sum(mpc)  # every 3rd solve is slower than its 2 ms budget
    assert fallbacks >= overruns  # each overrun is a fallback
    status = [m for m in seen if mav.msg_type(m) == "REMUS_MPC_STATUS"]
    reported = [int(m.solver_status) for m in status]
    assert reported.count(mav.REMUS_SOLVER_STATUS_DEADLINE_OVERRUN) > 0  # reported as DEADLINE_OVERRUN (3)
    assert max(int(m.fallback_count) for m in status) >= 0.9 * fallbacks  # counted in REMUS_MPC_STATUS
    _assert_tracks(truth, truth["t_s"] > 3)
    print(
        f"deadline overruns injected: {overruns} overruns, {fallbacks} fallbacks in {int(np.sum(mpc))} MPC ticks; "
        f"{reported.count(mav.REMUS_SOLVER_STATUS_DEADLINE_OVERRUN)} of {len(status)} REMUS_MPC_STATUS say overrun"
    )


def _play_until(rig: Rig, t_end_s: float, seen: list[Message], timeout_s: float = 30.0) -> float:
    """Setpoints once per 0.1 s of vehicle time (ATTITUDE) until vehicle time t_end_s; returns the time reached."""
    t_s, next_t = 0.0, 0.0
    deadline = time.monotonic() + timeout_s
    while t_s < t_end_s:
        assert time.monotonic() < deadline, f"vehicle time stuck at {t_s:.2f} s"
        assert rig.procs["sitl"].poll() is None
        for m in rig.gcs.poll(0.02):
            seen.append(m)
            if mav.msg_type(m) == "ATTITUDE" and mav.source(m) == (1, 1):
                t_s = max(t_s, int(m.time_boot_ms) / 1000)
                if t_s >= next_t:
                    next_t = t_s + 0.1
                    rig.gcs.send(setpoint(Q_REF, R_REF))
    return t_s


def test_autopilot_restart_is_noticed_and_resumes_disarmed_until_rearmed(rig: Rig) -> None:
    rig.start_sitl("--wait-armed", "--duration", "60", "--debug-events")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    rig.arm()
    seen: list[Message] = []
    t_kill = _play_until(rig, 3.0, seen)
    rig.procs["autopilot"].send_signal(signal.SIGKILL)  # mid-run, mid-step: no goodbye
    rig.procs["autopilot"].wait(5.0)
    time.sleep(1.2)  # the SITL waits for the answer and resends the step (0.5 s)
    rig.gcs.texts.clear()
    rig.start_autopilot("--telemetry-clock", "vehicle")  # the same ports, no manual action on the SITL
    beat = rig.gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0)
    assert beat is not None and not beat.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED  # a restart starts disarmed
    assert rig.gcs.wait_text("vehicle link up", timeout_s=30.0)
    # Disarmed: neutral commands, the SITL keeps stepping; the new EKF converges (pre-arm: 1 s) meanwhile.
    t_up = _play_until(rig, t_kill + 1.0 + CONVERGE_WINDOW_S, seen)
    rig.arm()
    _play_until(rig, t_up + 6.0, seen)  # the vehicle coasted 1 s longer (pre-arm): a longer speed-up
    assert stop_process(rig.procs["sitl"]) == 0
    err = rig.stderr("sitl")
    hellos = [(int(a), int(b)) for a, b in re.findall(r"HELLO seq (\d+) at step (\d+)", err)]
    restart_steps = [k for seq, k in hellos if seq == 0 and k > 0]
    assert restart_steps, err  # the SITL saw a new autopilot (HELLO seq 0) mid-run
    k_restart = restart_steps[0]
    resends = int(m.group(1)) if (m := re.search(r"(\d+) resends", err)) else 0
    assert resends >= 1  # it waited for the dead autopilot's answer, resending
    truth = _truth(rig.truth)
    t = truth["t_s"]
    assert np.allclose(np.diff(t), 0.01)  # physics not reset: no step skipped, none repeated
    after = t >= k_restart * 0.01
    armed = truth["armed"][after]
    first_armed = int(np.argmax(armed == 1))
    neutral = np.column_stack([truth[c][after][:first_armed] for c in ("cmd_stern_rad", "cmd_rudder_rad")])
    thrust = truth["cmd_thrust_n"][after][:first_armed]
    assert first_armed > 50 and np.all(armed[:first_armed] == 0)  # disarmed until the GCS re-armed
    assert np.all(neutral == 0.0) and np.all(thrust == 0.0)  # neutral commands meanwhile
    assert np.sum(armed == 1) > 300  # armed again: the run resumed
    _assert_tracks(truth, t > t[-1] - 2.0)
    print(
        f"autopilot kill -9 at t={t_kill:.2f} s; new HELLO at step {k_restart} after {resends} resends; "
        f"{first_armed} neutral steps until re-armed; {int(np.sum(armed == 1))} armed steps after"
    )


def test_a_stopped_autopilot_notices_on_resume_and_stays_in_failsafe_until_converged(rig: Rig) -> None:
    rig.start_sitl("--realtime", "--duration", "60", "--debug-events")
    rig.start_autopilot("--realtime")
    rig.arm()
    rig.stream(4.0)  # at speed, controller engaged
    rig.gcs.texts.clear()
    rig.procs["autopilot"].send_signal(signal.SIGSTOP)
    time.sleep(3.0)
    rig.procs["autopilot"].send_signal(signal.SIGCONT)
    rig.stream(8.0)
    assert stop_process(rig.procs["autopilot"]) == 0
    texts = list(rig.gcs.texts)
    assert any("loop stalled" in t for t in texts), texts  # noticed on resume, by the wall clock
    log = read_run_log(rig.ap_log)
    truth = _truth(rig.truth)
    stall = np.flatnonzero(np.diff(log["t_s"]) > 1.0)  # the vehicle time the autopilot did not see
    assert len(stall) == 1
    t0 = log["t_s"][stall[0] + 1]  # the first step answered after the pause
    after = log["t_s"] >= t0
    failsafe = (log["failsafes"][after].astype(int) & FS_ESTIMATOR_BIT) != 0
    assert failsafe[0]  # raised at the first step after the pause
    cleared = not np.all(failsafe)  # converged again (on a loaded machine the estimate may take longer)
    held_s = 0.01 * (int(np.argmin(failsafe)) if cleared else len(failsafe))
    assert held_s >= CONVERGE_WINDOW_S  # neutral until converged (1 s of vehicle time)
    cmd = np.column_stack([log[c][after] for c in ("cmd_stern_rad", "cmd_rudder_rad")])
    assert np.all(cmd[failsafe] == 0.0)
    fin_max_deg = np.degrees(np.max(np.abs(cmd), axis=0))
    travel = 0.8 * FIN_TRAVEL_RAD
    assert not np.any((np.max(cmd, axis=0) > travel) & (np.min(cmd, axis=0) < -travel))  # no full-travel swings
    k = np.searchsorted(truth["t_s"], log["t_s"][after])
    ok = k < len(truth["t_s"])
    speed_err = np.abs(log["est_u"][after][ok] - truth["u"][k[ok]])
    first_dvl = int(np.argmax(speed_err < 0.1))  # the step re-initialised with its DVL velocity (5 Hz): <= 0.2 s
    assert speed_err[first_dvl] < 0.1 and first_dvl <= 30  # from the sensors, not from the estimate 3 s old
    flying = ~failsafe[ok]
    flying_err = f"{np.max(speed_err[flying]):.3f}" if np.any(flying) else "-"
    print(
        f"SIGSTOP 3 s: failsafe held {held_s:.2f} s of vehicle time (cleared {cleared}); max |stern|, |rudder| after "
        f"resume {fin_max_deg[0]:.1f}, {fin_max_deg[1]:.1f} deg; |u_est - u| under 0.1 m/s {0.01 * first_dvl:.2f} s "
        f"after resume (max {np.max(speed_err[: first_dvl + 1]):.3f} before), max {np.max(speed_err):.3f} after "
        f"resume, {flying_err} once the failsafe cleared"
    )


def test_realtime_over_a_lossy_vehicle_link_degrades_gracefully(rig: Rig) -> None:
    rig.start_sitl("--realtime", "--duration", "8", "--link-faults", "0.2,0,0,11", "--debug-events")
    rig.start_autopilot("--realtime")
    rig.arm()
    end = time.monotonic() + 30.0
    while rig.procs["sitl"].poll() is None:
        assert time.monotonic() < end, "real-time run did not finish"
        rig.stream(0.5)
    assert rig.wait_exit("sitl", 5.0) == 0  # the run completed
    err = rig.stderr("sitl")
    found = re.search(r"(\d+) steps, (\d+) resends, (\d+) duplicates, (\d+) late", err)
    missed = re.search(r"(\d+) steps without a fresh command", err)
    assert found is not None and missed is not None, err
    steps, late, n_missed = int(found.group(1)), int(found.group(4)), int(missed.group(1))
    assert steps == 800
    assert " 0 non-finite commands, 0 out-of-limit" in err
    assert 0.1 * steps <= n_missed <= 0.5 * steps  # ~20 % lost (plus a few late), counted
    truth = _truth(rig.truth)
    t = truth["t_s"]
    settled = t > t[-1] - 3.0
    err_q = float(np.mean(np.abs(truth["q"][settled] - Q_REF)))
    err_r = float(np.mean(np.abs(truth["r"][settled] - R_REF)))
    assert np.all(truth["cmd_thrust_n"][settled] > 0.3)  # commanded (the truth log's armed is 1 in real time)
    assert err_q < math.radians(1.0) and err_r < math.radians(1.0)
    print(
        f"real time, 20 % loss: {steps} steps, {n_missed} without a fresh command, {late} late; "
        f"mean |q - q_ref| {math.degrees(err_q):.2f} deg/s, |r - r_ref| {math.degrees(err_r):.2f} deg/s (last 3 s)"
    )


# ------------------------------------------------------------------------------------------------ logs
def test_logs_are_flushed_within_a_second_even_while_waiting_and_survive_kill_9(rig: Rig) -> None:
    rig.start_sitl("--wait-armed", "--duration", "60")
    rig.start_autopilot("--telemetry-clock", "vehicle")
    rig.arm()
    time.sleep(1.5)
    rig.procs["autopilot"].send_signal(signal.SIGSTOP)  # the SITL now waits for an answer that never comes
    try:
        time.sleep(1.5)
        rows_waiting = rig.truth.read_text().count("\n") - 1
        rig.procs["sitl"].send_signal(signal.SIGKILL)
        rig.procs["sitl"].wait(5.0)
        assert rig.truth.read_text().count("\n") - 1 == rows_waiting > 50  # all flushed while waiting
    finally:
        rig.procs["autopilot"].send_signal(signal.SIGCONT)
    rig.procs["autopilot"].send_signal(signal.SIGKILL)
    rig.procs["autopilot"].wait(5.0)
    # The autopilot wrote one row per step it answered; the kill lost at most its last second of steps.
    steps_per_s = rows_waiting / 1.5
    kept = read_run_log(rig.ap_log)["t_s"].size
    assert kept >= rows_waiting - 1.1 * steps_per_s - 2
    # A log cut mid-line is read without its partial last line.
    with rig.ap_log.open("a") as fh:
        fh.write("12.3400,1.2,0.0")
    assert read_run_log(rig.ap_log)["t_s"].size == kept
    print(f"kill -9: truth {rows_waiting} rows all kept; autopilot log kept {kept} of ~{rows_waiting} rows")


# ------------------------------------------------------------------------------------------------ the document
