"""The SITL's own protections (sitl/guards.py): the real-time actuator timeout, and one autopilot per vehicle.

The simulator runs in this process on a scripted link that answers each published step as an autopilot would
(or stops answering), so the behaviour is asserted per step, not per wall-clock second."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pytest

from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message
from sitl.frames import DT_USEC
from sitl.guards import ActuatorTimeout, SessionGuard
from sitl.lockstep import SimConfig
from sitl.sensors import SensorSettings
from sitl.truth_log import TruthLog
from sitl.vehicle_sim import VehicleSim

THRUST_N = 8.0


@dataclass
class Autopilot:
    """One scripted autopilot session: HELLO first, then a command answering every step up to `last_step`."""

    session: int
    thrust_n: float
    last_step: int = 10**9
    hello_sent: bool = False

    def answer(self, k: int) -> list[Message]:
        if not self.hello_sent:
            self.hello_sent = True
            return [
                mav.message(
                    "REMUS_SIM_CONTROL",
                    time_usec=0,
                    step=0,
                    command=mav.REMUS_SIM_COMMAND_HELLO,
                    seq=0,
                    session=self.session,
                )
            ]
        if k > self.last_step:
            return []
        return [
            mav.message(
                "REMUS_ACTUATOR",
                time_usec=k * DT_USEC,
                step=k,
                stern_rad=0.0,
                rudder_rad=0.0,
                thrust_n=self.thrust_n,
                armed=1,
                session=self.session,
            )
        ]


@dataclass
class ScriptedLink:
    """A vehicle link whose peers are scripted autopilots answering the newest step published."""

    autopilots: list[Autopilot]
    published: int = -1
    _pending: list[Message] = field(default_factory=list)

    def send(self, msg: Message) -> None:
        if mav.msg_type(msg) == "REMUS_SIM_CONTROL":
            self._answer()

    def send_many(self, msgs: Sequence[Message]) -> None:
        self.published += 1
        self._answer()

    def _answer(self) -> None:
        for ap in self.autopilots:
            self._pending.extend(ap.answer(max(self.published, 0)))

    def poll(self, timeout_s: float, spin_s: float = 0.0) -> list[Message]:
        if not self._pending:
            self._answer()  # the first HELLOs
        out, self._pending = self._pending, []
        return out

    def peer_alive(self) -> bool | None:
        return None

    def close(self) -> None:
        pass


def simulate(autopilots: list[Autopilot], n_steps: int, realtime: bool) -> VehicleSim:
    cfg = SimConfig(
        vehicle=load_vehicle(),
        x0=np.zeros(12),
        current_ned=None,
        n_steps=n_steps,
        sensors=SensorSettings(noise_scale=0.0),
        seed=0,
        realtime=realtime,
    )
    sim = VehicleSim(cfg, ScriptedLink(autopilots), TruthLog(None))
    sim.run(lambda: False)
    return sim


def test_timeout_counts_steps_without_a_fresh_command() -> None:
    t = ActuatorTimeout(timeout_s=0.05, dt_s=0.01)
    assert not t.neutral(100)  # nothing was ever commanded: nothing to time out
    t.fresh(0)
    assert [t.neutral(k) for k in range(1, 8)] == [False] * 4 + [True] * 3
    assert (t.timeouts, t.neutral_steps) == (1, 3)
    t.fresh(8)
    assert not t.neutral(9) and t.neutral(13) and t.timeouts == 2


def test_session_guard_refuses_a_second_live_session_and_lets_a_restart_take_over() -> None:
    g = SessionGuard(live_s=1.0)
    assert g.admit(7, hello=True, wall_s=0.0)
    assert g.admit(7, hello=False, wall_s=0.5)
    assert not g.admit(9, hello=True, wall_s=0.6)  # another autopilot while 7 answers
    assert not g.admit(9, hello=False, wall_s=0.7)
    assert g.take_reports() == [9] and g.take_reports() == []
    assert g.refused_frames == 2
    assert g.admit(11, hello=True, wall_s=2.0)  # 7 silent for 1.5 s: a restarted autopilot takes over
    assert g.owner == 11 and g.takeovers == 1
    assert not g.admit(7, hello=False, wall_s=2.1)  # the old session, resumed, is now the stranger


@pytest.mark.parametrize("realtime", [False, True])
def test_only_the_first_autopilot_session_commands_the_vehicle(
    realtime: bool, capsys: pytest.CaptureFixture[str]
) -> None:
    owner, intruder = Autopilot(0x1111, THRUST_N), Autopilot(0x2222, -THRUST_N)
    sim = simulate([owner, intruder], 40, realtime)
    assert sim.sim.k == 40
    assert sim.sim.state.actuators[2] > 0.5 * THRUST_N  # the owner's thrust, never the intruder's
    assert sim.stats.foreign_frames >= 40
    lines = [ln for ln in capsys.readouterr().err.splitlines() if "second autopilot" in ln]
    assert len(lines) == 1 and "0x00002222" in lines[0] and "0x00001111" in lines[0]


def test_realtime_actuators_go_neutral_when_the_commands_stop() -> None:
    ap = Autopilot(0x1111, THRUST_N, last_step=30)
    sim = simulate([ap], 100, realtime=True)
    timeout_steps = round(sim.cfg.actuator_timeout_s / 0.01)
    assert sim.stats.actuator_timeouts == 1
    last = sim.sim.timeout.fresh_k
    assert last is not None and 28 <= last <= 31  # the step the last command arrived in
    assert sim.stats.timeout_steps == 100 - last - timeout_steps  # neutral from the timeout to the end
    assert abs(sim.sim.state.actuators[2]) < 0.5  # thrust decayed toward zero (the model's lag, no jump)


def test_realtime_actuators_hold_a_command_for_less_than_the_timeout() -> None:
    ap = Autopilot(0x1111, THRUST_N, last_step=30)
    sim = simulate([ap], 31 + round(0.9 * 0.25 / 0.01), realtime=True)
    assert sim.stats.actuator_timeouts == 0
    assert sim.sim.state.actuators[2] > 0.5 * THRUST_N
