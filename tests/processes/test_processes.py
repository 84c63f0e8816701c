"""The autopilot and the SITL as real processes on loopback: lockstep over both vehicle links, determinism, the
GCS protocol (heartbeat, parameters, commands, setpoints, failsafe) and clean shutdown."""

from __future__ import annotations

import math
import signal
import subprocess
import time
from collections import deque
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest

from autopilot.control.factory import Kind
from autopilot.manager.params import SPECS
from messages import mav
from messages.mav import Message
from sitl.procrun import free_port, run_processes
from sitl.scenario import load_scenario
from sitl.setpoints import command, setpoint
from tests.support.gcs import arm_retrying
from tests.support.messages import is_msg
from tests.support.procs import realtime_pair as start_realtime_pair

Q_REF, R_REF = math.radians(2.0), math.radians(-3.0)

SCENARIO = f"""
name = "constant-rates"
description = "constant pitch and yaw rate at 1.2 m/s"
duration_s = 5.0
seed = 7
[initial]
u_m_s = 1.2
[vehicle]
ballast_n = 0.0
[reference.u_m_s]
offset = 1.2
[reference.q_deg_s]
offset = {math.degrees(Q_REF)}
[reference.r_deg_s]
offset = {math.degrees(R_REF)}
"""


@pytest.fixture
def scenario_file(tmp_path: Path) -> Path:
    p = tmp_path / "constant.toml"
    p.write_text(SCENARIO)
    return p


def _tail_mean(values: np.ndarray, seconds: float) -> float:
    return float(np.mean(values[-int(seconds / 0.01) :]))


@pytest.mark.parametrize("link", ["mavlink", "zenoh"])
def test_lockstep_run_tracks_rate_setpoints(link: str, scenario_file: Path, tmp_path: Path) -> None:
    sc = load_scenario(str(scenario_file))
    r = run_processes(sc, Kind.LPV_MPC, tmp_path / link, link, duration_s=5.0)  # type: ignore[arg-type]
    assert r.returncodes == {"sitl": 0, "autopilot": 0}
    assert r.log.k == 500
    assert "armed" in r.statustexts
    q, rr = r.log.states[:, 4], r.log.states[:, 5]
    assert _tail_mean(q, 1.5) == pytest.approx(Q_REF, abs=math.radians(0.5))
    assert _tail_mean(rr, 1.5) == pytest.approx(R_REF, abs=math.radians(0.5))
    assert (tmp_path / link / "telemetry.tlog").stat().st_size > 0
    # The SITL's own account of the run (--stats-json): every step taken once, no bad command, and the stepping
    # speed is the simulated time over the wall time between the first step and the last (within arming to exit,
    # as the ground station saw them; 0.1 s for the ACK racing the SITL's first step on a busy machine).
    st = r.sitl_stats
    assert st["steps"] == 500 and st["nonfinite_cmds"] == 0 and st["out_of_limit_cmds"] == 0
    assert 0.0 < st["stepping_wall_s"] <= r.wall_s + 0.1
    assert st["speedup"] == pytest.approx(499 * 0.01 / st["stepping_wall_s"])


def test_lockstep_runs_with_the_same_seed_are_byte_identical(scenario_file: Path, tmp_path: Path) -> None:
    sc = load_scenario(str(scenario_file))
    a = run_processes(sc, Kind.LPV_MPC, tmp_path / "a", duration_s=2.0)
    b = run_processes(sc, Kind.LPV_MPC, tmp_path / "b", duration_s=2.0)
    assert a.truth_csv is not None and b.truth_csv is not None
    data = a.truth_csv.read_bytes()
    assert len(data.splitlines()) == 201
    assert data == b.truth_csv.read_bytes()


# ---------------------------------------------------------------------------------------------- GCS protocol
class Gcs:
    """A test ground station on messages.mav.Connection (no pymavlink API in the test)."""

    def __init__(self, port: int) -> None:
        self.conn = mav.Connection(f"udpin:127.0.0.1:{port}", 255, 190)
        self.texts: list[str] = []
        self.last_attitude: Message | None = None
        self.pending: deque[Message] = deque()

    def send(self, m: Message) -> None:
        self.conn.send(m)

    def wait(
        self, pred: Callable[[Message], bool], timeout_s: float = 10.0, tick: Callable[[], None] | None = None
    ) -> Message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if tick is not None:
                tick()
            if not self.pending:
                self.pending.extend(self.conn.poll(0.02))
            while self.pending:
                m = self.pending.popleft()
                kind = mav.msg_type(m)
                if kind == "STATUSTEXT":
                    self.texts.append(str(m.text))
                elif kind == "ATTITUDE":
                    self.last_attitude = m
                if mav.source(m) == (1, 1) and pred(m):
                    return m
        raise TimeoutError("no matching message")

    def wait_text(self, part: str, timeout_s: float = 10.0, tick: Callable[[], None] | None = None) -> None:
        """Until a STATUSTEXT containing `part` has been seen (also one consumed by an earlier wait); then forget
        the texts seen so far."""
        if not any(part in t for t in self.texts):
            self.wait(lambda m: mav.msg_type(m) == "STATUSTEXT" and part in str(m.text), timeout_s, tick)
        self.texts.clear()

    def close(self) -> None:
        self.conn.close()


def _value(pv: Message) -> float:
    """PARAM_VALUE's value (integer parameters are INT32, bytewise)."""
    return mav.param_from_wire(pv.param_value, pv.param_type)


@pytest.fixture
def realtime_pair(tmp_path: Path) -> Iterator[tuple[Gcs, dict[str, subprocess.Popen[bytes]]]]:
    gcs_port, veh_port = free_port(), free_port()
    gcs = Gcs(gcs_port)
    try:
        with start_realtime_pair(tmp_path, gcs_port, veh_port, veh_port, 60.0) as procs:
            yield gcs, procs
    finally:
        gcs.close()


def test_gcs_protocol_setpoints_failsafe_and_sigterm(
    realtime_pair: tuple[Gcs, dict[str, subprocess.Popen[bytes]]],
) -> None:
    gcs, procs = realtime_pair
    hb = gcs.wait(is_msg("HEARTBEAT"), timeout_s=30.0)
    assert hb.type == mav.MAV_TYPE_SUBMARINE and hb.autopilot == mav.MAV_AUTOPILOT_GENERIC

    # The estimator reports its covariance: ODOMETRY with finite, non-negative variances on the diagonals.
    odo = gcs.wait(is_msg("ODOMETRY"), timeout_s=10.0)
    for cov in (odo.pose_covariance, odo.velocity_covariance):
        diag = [cov[i] for i in (0, 6, 11, 15, 18, 20)]  # the 6x6 diagonal in the 21-entry upper triangle
        assert all(math.isfinite(v) for v in cov[:21])
        assert all(v >= 0.0 for v in diag)
    assert odo.frame_id == mav.MAV_FRAME_LOCAL_NED and odo.child_frame_id == mav.MAV_FRAME_BODY_FRD

    # Parameter list: complete, every name present.
    gcs.send(mav.message("PARAM_REQUEST_LIST", target_system=1, target_component=1))
    seen: dict[str, float] = {}
    while len(seen) < len(SPECS):
        pv = gcs.wait(is_msg("PARAM_VALUE"))
        integer = next(s.integer for s in SPECS if s.name == str(pv.param_id))
        assert pv.param_count == len(SPECS)
        assert pv.param_type == (mav.MAV_PARAM_TYPE_INT32 if integer else mav.MAV_PARAM_TYPE_REAL32)
        seen[str(pv.param_id)] = mav.param_from_wire(pv.param_value, pv.param_type)
    assert set(seen) == {s.name for s in SPECS}

    # PARAM_SET applied and read back; out of range refused with the old value and a STATUSTEXT.
    gcs.send(
        mav.message("PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=12.0, param_type=9)
    )
    assert _value(gcs.wait(is_msg("PARAM_VALUE", param_id="MPC_N"))) == 12.0
    gcs.send(mav.message("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id="MPC_N", param_index=-1))
    assert _value(gcs.wait(is_msg("PARAM_VALUE", param_id="MPC_N"))) == 12.0
    gcs.send(
        mav.message("PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=500.0, param_type=9)
    )
    assert _value(gcs.wait(is_msg("PARAM_VALUE", param_id="MPC_N"))) == 12.0
    gcs.wait_text("out of range")

    # Unknown command: UNSUPPORTED.
    gcs.send(command(31000, 1.0))
    assert gcs.wait(is_msg("COMMAND_ACK", command=31000)).result == mav.MAV_RESULT_UNSUPPORTED

    # Arm (retry while the vehicle link comes up), then track a pitch-rate setpoint.
    q_ref = math.radians(3.0)

    def stream() -> None:
        now = time.monotonic()
        if now - state["sent"] >= 0.1:
            state["sent"] = now
            gcs.send(setpoint(q_ref, 0.0))

    state = {"sent": 0.0}
    arm_retrying(gcs, 40)  # retried until the vehicle link is up
    q_est: list[float] = []
    t_end = time.monotonic() + 6.0

    def collect() -> None:
        stream()
        if gcs.last_attitude is not None and time.monotonic() > t_end - 1.5:
            q_est.append(float(gcs.last_attitude.pitchspeed))

    with pytest.raises(TimeoutError):
        gcs.wait(lambda m: False, timeout_s=6.0, tick=collect)
    assert np.mean(q_est) == pytest.approx(q_ref, abs=math.radians(0.7))

    # Setpoint timeout (1 s): fires, then clears on the next setpoint.
    gcs.texts.clear()
    gcs.wait_text("setpoint timeout", timeout_s=5.0)
    gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT" and m.system_status == mav.MAV_STATE_CRITICAL, timeout_s=3.0)
    gcs.wait_text("failsafe cleared", timeout_s=5.0, tick=stream)

    # SIGTERM: both exit 0 within 5 s.
    for p in procs.values():
        p.send_signal(signal.SIGTERM)
    for p in procs.values():
        assert p.wait(5.0) == 0
