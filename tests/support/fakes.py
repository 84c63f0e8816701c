"""The autopilot core in-process on fake links: what the core sends is encoded (so unencodable output fails)
and kept in `sent`; nothing arrives unless a test hands it to `on_gcs` / `on_vehicle`."""

from __future__ import annotations

from autopilot.app import AppConfig, Autopilot
from autopilot.control.factory import Kind, params_check
from autopilot.manager.params import ParamTable
from autopilot.model.vehicle import load_vehicle
from messages import mav
from messages.mav import Message


class FakeGcs:
    """Stands in for mav.Connection: encodes what the autopilot sends (so unencodable output would fail)."""

    def __init__(self) -> None:
        self.codec = mav.Codec(1, 1)
        self.sent: list[Message] = []

    def send(self, m: Message) -> None:
        self.codec.encode(m)
        self.sent.append(m)

    def send_many(self, msgs: list[Message]) -> None:
        for m in msgs:
            self.send(m)

    def poll(self, _timeout_s: float = 0.0) -> list[Message]:
        return []


class FakeLink(FakeGcs):
    """Stands in for the vehicle link: as FakeGcs, with no peer liveliness to report."""

    def peer_alive(self) -> bool | None:
        return None

    def close(self) -> None:
        pass


def make_core(kind: Kind = Kind.LPV_MPC) -> tuple[Autopilot, FakeGcs, FakeLink]:
    """A fresh autopilot core (default vehicle, `kind` controller) on fake links, and those links."""
    vehicle = load_vehicle(None)
    gcs, link = FakeGcs(), FakeLink()
    app = Autopilot(AppConfig(vehicle=vehicle, params=ParamTable(kind, params_check(vehicle))), gcs, link)  # type: ignore[arg-type]
    return app, gcs, link


def from_gcs(m: Message) -> Message:
    """m as the autopilot receives it from the GCS 255/190 (encoded and decoded: source ids set)."""
    (out,) = mav.Codec(1, 1).decode(mav.Codec(255, 190).encode(m))
    return out


def sensor_step(k: int, u_m_s: float = 1.2) -> list[Message]:
    """Step k's sensor frames (ATTITUDE, REMUS_DVL, HIL_SENSOR) of a vehicle going straight at `u_m_s`, level."""
    t = k * 10_000
    att = mav.message(
        "ATTITUDE", time_boot_ms=t // 1000, roll=0.0, pitch=0.0, yaw=0.1, rollspeed=0.0, pitchspeed=0.0, yawspeed=0.0
    )
    dvl = mav.message("REMUS_DVL", time_usec=t, vx=u_m_s, vy=0.0, vz=0.0, fom=0.01, valid=1)
    hil = mav.message(
        "HIL_SENSOR",
        time_usec=t,
        xacc=0.0, yacc=0.0, zacc=0.0, xgyro=0.0, ygyro=0.0, zgyro=0.0, xmag=0.0, ymag=0.0, zmag=0.0,
        abs_pressure=1013.25 + 5.0, diff_pressure=0.0, pressure_alt=0.0, temperature=0.0, fields_updated=0x238, id=0,
    )  # fmt: skip
    return [att, dvl, hil]


def feed_step(app: Autopilot, k: int, u_m_s: float = 1.2) -> None:
    """Deliver step k's sensor frames (`sensor_step`) to the core, as the vehicle link would."""
    for m in sensor_step(k, u_m_s):
        app.on_vehicle(m)
