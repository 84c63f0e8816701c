"""Flying the real autopilot + `sitl vehicle` pair with a joystick, as QGroundControl sends a gamepad to ArduSub
(MANUAL_CONTROL at 10 Hz), through the modes; and the setpoint-loss failsafe actions. What is checked is what the
operator sees: the autopilot's own telemetry (ATTITUDE, LOCAL_POSITION_NED from the EKF).

The pair runs in lockstep (the SITL waits for every command), so the flight does not depend on the machine's load;
the ground station sends its sticks or setpoints on each ATTITUDE (10 Hz of vehicle time) and times the phases in
vehicle time.

- MANUAL: a yaw stick gives a yaw rate of the stick's sign.
- DEPTH_HOLD: depth within ±0.2 m of the depth held and heading within ±1° through a speed change.
- STABILIZE: pitch within ±1° of the pitch held.

The autopilot flies its boot parameters (the tuned LPV-MPC weights). The failsafe actions are tested through the
core in tests/test_failsafe_actions.py.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from messages import mav
from messages.mav import Message
from sitl.procrun import free_port
from sitl.setpoints import command, setpoint
from tests.support.gcs import arm_retrying
from tests.support.procs import realtime_pair

pytestmark = pytest.mark.processes

SCENARIO = """
name = "joystick"
description = "at 10 m, 1.0 m/s (the default speed reference), neutral ballast"
duration_s = 600.0
seed = 3
[initial]
u_m_s = 1.0
depth_m = 10.0
[vehicle]
ballast_n = 0.0
[reference.u_m_s]
offset = 1.0
"""

MANUAL, STABILIZE, DEPTH_HOLD, GUIDED, SURFACE = 19, 0, 2, 4, 9


@dataclass
class Sample:
    t: float
    pitch: float
    yaw: float
    yawspeed: float
    depth: float


@dataclass
class Pilot:
    """A ground station with a gamepad: sends MANUAL_CONTROL at 10 Hz while waiting, records the telemetry."""

    conn: mav.Connection
    stick: tuple[int, int, int] = (0, 500, 0)
    """(x forward, z vertical 0..1000 centre 500, r yaw), MANUAL_CONTROL units."""
    sticks_on: bool = False
    setpoints_on: bool = False
    samples: list[Sample] = field(default_factory=list)
    texts: list[str] = field(default_factory=list)
    mode: int | None = None
    vehicle_s: float = 0.0
    """Vehicle time of the latest ATTITUDE (s)."""
    _depth: float = math.nan
    _pending: deque[Message] = field(default_factory=deque)

    def send(self, m: Message) -> None:
        self.conn.send(m)

    def _input(self) -> None:
        """What the pilot's gamepad (or the ground station's script) sends every 0.1 s of vehicle time."""
        if self.sticks_on:
            x, z, r = self.stick
            self.send(mav.message("MANUAL_CONTROL", target=1, x=x, y=0, z=z, r=r, buttons=0))
        if self.setpoints_on:
            self.send(setpoint(0.0, 0.0))

    def wait(self, pred: Callable[[Message], bool], timeout_s: float = 30.0) -> Message:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self._pending:
                self._pending.extend(self.conn.poll(0.02))
            while self._pending:
                m = self._pending.popleft()
                kind = mav.msg_type(m)
                if mav.source(m) != (1, 1):
                    continue
                if kind == "STATUSTEXT":
                    self.texts.append(str(m.text))
                elif kind == "HEARTBEAT":
                    self.mode = int(m.custom_mode)
                elif kind == "LOCAL_POSITION_NED":
                    self._depth = float(m.z)
                elif kind == "ATTITUDE":
                    self.vehicle_s = int(m.time_boot_ms) / 1000.0
                    self.samples.append(
                        Sample(self.vehicle_s, float(m.pitch), float(m.yaw), float(m.yawspeed), self._depth)
                    )
                    self._input()
                if pred(m):
                    return m
        raise TimeoutError("no matching message")

    def fly(self, seconds: float) -> list[Sample]:
        """Keep sending for `seconds` of vehicle time; the samples of that time."""
        start = self.vehicle_s
        self.wait(lambda m: mav.msg_type(m) == "ATTITUDE" and self.vehicle_s >= start + seconds, 30.0 + 10 * seconds)
        return [s for s in self.samples if s.t > start]

    def command(self, cmd: int, *params: float) -> int:
        self.send(command(cmd, *params))
        return int(self.wait(lambda m: mav.msg_type(m) == "COMMAND_ACK" and int(m.command) == cmd).result)

    def set_mode(self, mode: int) -> None:
        assert self.command(mav.MAV_CMD_DO_SET_MODE, float(mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(mode)) == 0
        self.wait(lambda m: mav.msg_type(m) == "HEARTBEAT" and int(m.custom_mode) == mode)

    def arm(self) -> None:
        arm_retrying(self, 80)


def _wrap_deg(a: np.ndarray) -> np.ndarray:
    return np.degrees(np.remainder(a + math.pi, 2 * math.pi) - math.pi)


@pytest.fixture
def pilot(tmp_path: Path) -> Iterator[Pilot]:
    scenario = tmp_path / "joystick.toml"
    scenario.write_text(SCENARIO)
    gcs_port, veh_port = free_port(), free_port()
    conn = mav.Connection(f"udpin:127.0.0.1:{gcs_port}", 255, 190)
    try:
        with realtime_pair(tmp_path, gcs_port, veh_port, veh_port, 600.0, scenario=str(scenario), realtime=False):
            p = Pilot(conn)
            p.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 60.0)
            yield p
    finally:
        conn.close()


def test_joystick_flies_manual_depth_hold_and_stabilize(pilot: Pilot) -> None:
    assert pilot.mode == GUIDED  # the boot mode: a ground station's setpoints, as before modes existed
    pilot.arm()
    pilot.sticks_on = True
    pilot.stick = (525, 500, 0)  # 1.0 m/s
    pilot.set_mode(MANUAL)

    # MANUAL: the yaw stick's sign is the yaw rate's sign.
    for r_stick in (600, -600):
        pilot.stick = (525, 500, r_stick)
        turn = pilot.fly(6.0)[-15:]  # the last 1.5 s
        assert math.copysign(1.0, float(np.mean([s.yawspeed for s in turn]))) == math.copysign(1.0, r_stick), (
            pilot.texts
        )
        assert abs(np.mean([s.yawspeed for s in turn])) > math.radians(1.5), pilot.texts
    pilot.stick = (525, 500, 0)
    pilot.fly(4.0)  # stop turning before holding

    # DEPTH_HOLD through a speed change 1.0 -> 1.47 m/s.
    pilot.set_mode(DEPTH_HOLD)
    entry = pilot.samples[-1]
    pilot.fly(3.0)
    held = pilot.fly(8.0)
    pilot.stick = (750, 500, 0)
    held += pilot.fly(12.0)
    depth = np.array([s.depth for s in held])
    yaw = np.array([s.yaw for s in held])
    assert np.max(np.abs(depth - entry.depth)) < 0.2, f"depth {depth.min():.2f}..{depth.max():.2f} vs {entry.depth:.2f}"
    assert np.max(np.abs(_wrap_deg(yaw - entry.yaw))) < 1.0

    # STABILIZE: the pitch at entry is held.
    pilot.set_mode(STABILIZE)
    entry = pilot.samples[-1]
    pilot.fly(3.0)
    pitch = np.array([s.pitch for s in pilot.fly(8.0)])
    assert np.max(np.abs(np.degrees(pitch - entry.pitch))) < 1.0

    assert pilot.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == mav.MAV_RESULT_ACCEPTED
