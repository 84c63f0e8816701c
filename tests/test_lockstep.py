"""The SITL's lockstep state machine without sockets: HELLO, step k answered by step k's command only, holding
for an armed start, counting bad commands, the real-time hold, and determinism."""

from __future__ import annotations

import math

import numpy as np

from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message
from sitl.frames import DT_USEC
from sitl.lockstep import Lockstep, SimConfig
from sitl.scenario import load_scenario
from sitl.sensors import SensorSettings


def sim(n_steps: int = 5, wait_armed: bool = False) -> Lockstep:
    sc = load_scenario("paper")
    cfg = SimConfig(
        vehicle=load_vehicle(None),
        x0=np.array(sc.x0, dtype=float),
        current_ned=None,
        n_steps=n_steps,
        sensors=SensorSettings(),
        seed=3,
        wait_armed=wait_armed,
    )
    return Lockstep(cfg)


def actuator(k: int, stern: float = 0.0, thrust: float = 5.0, armed: int = 1) -> Message:
    return mav.message(
        "REMUS_ACTUATOR",
        time_usec=k * DT_USEC,
        step=k,
        stern_rad=stern,
        rudder_rad=0.0,
        thrust_n=thrust,
        armed=armed,
    )


def kinds(msgs: list[Message]) -> list[str]:
    return [mav.msg_type(m) for m in msgs]


def test_hello_prepares_step_0_and_each_answer_advances_one_step() -> None:
    s = sim()
    assert not s.started and s.frames == []
    ack = s.on_hello()
    assert ack.command == mav.REMUS_SIM_COMMAND_HELLO_ACK and s.started
    assert kinds(s.frames)[0] == "ATTITUDE" and kinds(s.frames)[-1] == "HIL_STATE_QUATERNION"
    assert all(getattr(m, "time_usec", 0) == 0 for m in s.frames)
    row = s.on_actuator(actuator(0), wall_s=1.0)
    assert row is not None and row[0] == 0.0 and row[3] is True
    assert s.k == 1 and s.frames[-1].time_usec == DT_USEC
    assert s.on_actuator(actuator(0), wall_s=1.1) is None and s.stats.duplicates == 1  # answered already
    assert s.on_actuator(actuator(3), wall_s=1.2) is None and s.stats.invalid == 1  # from the future
    for k in range(1, 5):
        assert s.on_actuator(actuator(k), wall_s=1.0 + k) is not None
    assert s.done and s.stats.steps == 5 and s.stats.speedup() == (5 - 1) * 0.01 / 4.0
    assert s.control(mav.REMUS_SIM_COMMAND_STOP).step == 5


def test_wait_armed_holds_step_0_until_an_armed_answer() -> None:
    s = sim(wait_armed=True)
    s.on_hello()
    assert s.on_actuator(actuator(0, armed=0), wall_s=0.0) is None and s.k == 0
    assert s.on_actuator(actuator(0), wall_s=0.0) is not None and s.k == 1


def test_bad_commands_are_counted_and_a_non_finite_one_is_flown_as_neutral() -> None:
    s = sim()
    s.on_hello()
    row = s.on_actuator(actuator(0, stern=math.nan), wall_s=0.0)
    assert row is not None and row[3] is False and np.all(row[2] == 0.0)  # disarmed, neutral command
    assert (s.stats.nonfinite_cmds, s.stats.invalid) == (1, 1)
    s.on_actuator(actuator(1, stern=1.0), wall_s=0.0)  # 57 deg of stern plane: beyond the fin limit
    assert s.stats.out_of_limit_cmds == 1


def test_real_time_holds_the_newest_command_and_counts_late_ones() -> None:
    s = sim()
    s.on_hello()
    assert s.hold(actuator(0, thrust=7.0))
    s.advance(s.held_command, True, wall_s=0.0)
    assert not s.hold(actuator(0, thrust=1.0))  # late: counted, not taken
    assert s.stats.late == 1 and s.held_command[2] == 7.0
    s.hold(actuator(1, armed=0))
    assert np.all(s.held_command == 0.0)  # disarmed: neutral


def test_same_seed_and_commands_give_the_same_rows() -> None:
    rows = []
    for _ in range(2):
        s = sim(n_steps=20)
        s.on_hello()
        rows.append([s.on_actuator(actuator(k, stern=0.01 * k), wall_s=0.0) for k in range(20)])
    for a, b in zip(*rows, strict=True):
        assert a is not None and b is not None
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[4], b[4])
