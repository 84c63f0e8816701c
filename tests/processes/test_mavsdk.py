"""The real third-party client: MAVSDK 4 (the C++ library behind ctypes, installed by the `gcs` extra) connects to
the real autopilot + `sitl vehicle` pair on loopback and does what an operator's script does with it: telemetry,
the parameter protocol (float and int), arm, speed, mode, disarm, and the component metadata downloaded over
MAVLink FTP (MAVSDK's ftp plugin, plain and burst reads). Answers must be what MAVSDK expects, so that an
unmodified MAVSDK program flies the vehicle.

One pair and one MAVSDK instance serve the whole module (starting them costs seconds); the tests run in file
order and each leaves the vehicle disarmed."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mavsdk
import pytest
from mavsdk.plugins.action.action import Action, ActionError
from mavsdk.plugins.ftp.ftp import Ftp, FtpResult
from mavsdk.plugins.info.info import Info
from mavsdk.plugins.manual_control.manual_control import ManualControl
from mavsdk.plugins.param.param import Param, ParamError
from mavsdk.plugins.telemetry.telemetry import Telemetry

from autopilot.control.mpc import PRODUCT_MPC
from autopilot.gcs.component_metadata import GENERAL_FILE, PARAMETER_FILE, ComponentMetadata
from autopilot.gcs.streams import VERSION
from autopilot.manager.params import SPECS
from messages import mav
from sitl.procrun import free_port
from tests.support.procs import realtime_pair


@dataclass
class Rig:
    """One MAVSDK System connected to the autopilot, with the plugins the tests use."""

    system: Any
    action: Any
    param: Any
    telemetry: Any
    info: Any
    manual: Any


def _wait_ready(port: int, timeout_s: float = 60.0) -> None:
    """Until the autopilot says its vehicle link is up (JIT warm, SITL stepping), listening where MAVSDK will.

    MAVSDK drops a system whose heartbeats stop for 3 s, and the autopilot is busy compiling before that, so the
    client connects only once the pair is serving."""
    with mav.Connection(f"udpin:127.0.0.1:{port}", 255, 191) as probe:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for m in probe.poll(0.1):
                if mav.msg_type(m) == "STATUSTEXT" and "vehicle link up" in str(m.text):
                    return
    raise TimeoutError("the autopilot never reported its vehicle link up")


@pytest.fixture(scope="module")
def rig(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Rig]:
    tmp_path: Path = tmp_path_factory.mktemp("mavsdk")
    gcs_port, veh_port = free_port(), free_port()
    with realtime_pair(tmp_path, gcs_port, veh_port, veh_port, 600.0):
        _wait_ready(gcs_port)
        sdk = mavsdk.Mavsdk(mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION))
        try:
            assert sdk.add_any_connection(f"udpin://127.0.0.1:{gcs_port}") == mavsdk.ConnectionResult.SUCCESS
            system = sdk.first_autopilot(30.0)
            assert system is not None, "MAVSDK saw no autopilot"
            yield Rig(system, Action(system), Param(system), Telemetry(system), Info(system), ManualControl(system))
        finally:
            sdk.destroy()


def _first(plugin: Any, stream: str, pred: Callable[[Any], bool] = lambda _v: True, timeout_s: float = 10.0) -> Any:
    """The first value of `plugin`'s subscription `stream` that satisfies `pred` (MAVSDK calls back from its
    own thread); unsubscribes before returning."""
    got: list[Any] = []
    event = threading.Event()

    def on_value(value: Any, _user_data: Any) -> None:
        if not got and pred(value):
            got.append(value)
            event.set()

    handle = getattr(plugin, f"subscribe_{stream}")(on_value)
    try:
        assert event.wait(timeout_s), f"no {stream} value as expected within {timeout_s} s"
    finally:
        getattr(plugin, f"unsubscribe_{stream}")(handle)
    return got[0]


def test_connects_and_reads_telemetry(rig: Rig) -> None:
    assert rig.system.has_autopilot()
    att = _first(rig.telemetry, "attitude_euler")
    assert abs(att.pitch_deg) < 90.0 and -180.0 <= att.yaw_deg <= 360.0
    assert _first(rig.telemetry, "armed") is False
    pv = _first(rig.telemetry, "position_velocity_ned")
    assert pv.position.down_m > -1.0  # NED: down is depth, the vehicle starts at the surface or below


def test_lists_every_parameter(rig: Rig) -> None:
    params = rig.param.get_all_params()
    names = {p.name for p in params.float_params} | {p.name for p in params.int_params}
    assert names == {s.name for s in SPECS}


def test_reads_and_sets_a_float_parameter(rig: Rig) -> None:
    rig.param.set_param_float("MPC_Q_U", 12.5)
    assert rig.param.get_param_float("MPC_Q_U") == pytest.approx(12.5)


def test_refused_float_value_is_answered_not_ignored(rig: Rig) -> None:
    before = rig.param.get_param_float("FS_SP_TIMEOUT")
    with pytest.raises(ParamError):
        rig.param.set_param_float("FS_SP_TIMEOUT", 1e9)  # out of range
    assert rig.param.get_param_float("FS_SP_TIMEOUT") == before


def test_reads_and_sets_an_int_parameter(rig: Rig) -> None:
    assert rig.param.get_param_int("MPC_N") == PRODUCT_MPC["horizon"]
    rig.param.set_param_int("MPC_N", 12)
    assert rig.param.get_param_int("MPC_N") == 12
    rig.param.set_param_int("MPC_N", PRODUCT_MPC["horizon"])


def test_unknown_parameter_is_answered(rig: Rig) -> None:
    with pytest.raises(ParamError) as e:
        rig.param.get_param_float("NO_SUCH_PARAM")
    assert "TIMEOUT" not in str(e.value)


def test_reads_the_version(rig: Rig) -> None:
    version = rig.info.get_version()
    assert (version.flight_sw_major, version.flight_sw_minor) >= (0, 1)


def test_arms_sets_speed_changes_mode_and_disarms(rig: Rig) -> None:
    for attempt in range(20):  # the vehicle link may still be settling on a loaded machine
        try:
            rig.action.arm()
            break
        except ActionError:
            if attempt == 19:
                raise
            time.sleep(0.25)
    try:
        _first(rig.telemetry, "armed", lambda armed: armed is True)
        rig.action.set_current_speed(1.2)
        rig.manual.set_manual_control_input(0.6, 0.0, 0.5, 0.0)  # MAVSDK wants input first (z 0.5: centred)
        rig.manual.start_altitude_control()  # MAVSDK's altitude control: main mode 2, ArduSub's ALT_HOLD
        with pytest.raises(ActionError) as e:
            rig.action.hold()  # main mode 4 with a sub-mode: not implemented, so DENIED (never ACCEPTED idly)
        assert "COMMAND_DENIED" in str(e.value)
    finally:
        with contextlib.suppress(ActionError):
            rig.action.disarm()
    _first(rig.telemetry, "armed", lambda armed: armed is False)


def _download(ftp: Any, remote: str, local_dir: Path, use_burst: bool, timeout_s: float = 30.0) -> bytes:
    """`remote` downloaded by MAVSDK's FTP client into `local_dir`; its bytes."""
    done: list[FtpResult] = []
    event = threading.Event()

    def on_progress(result: FtpResult, _data: Any, _user_data: Any) -> None:
        if result != FtpResult.NEXT:
            done.append(result)
            event.set()

    ftp.download_async(remote, str(local_dir), use_burst, on_progress)
    assert event.wait(timeout_s), f"download of {remote} did not finish within {timeout_s} s"
    assert done == [FtpResult.SUCCESS]
    return (local_dir / Path(remote).name).read_bytes()


@pytest.mark.parametrize("use_burst", [False, True], ids=["read", "burst"])
def test_downloads_the_component_metadata_over_ftp(rig: Rig, tmp_path: Path, use_burst: bool) -> None:
    expected = ComponentMetadata.build(".".join(map(str, VERSION))).files
    ftp = Ftp(rig.system)
    general = _download(ftp, f"/{GENERAL_FILE}", tmp_path, use_burst)
    assert general == expected[GENERAL_FILE]
    (entry,) = json.loads(general)["metadataTypes"]
    parameters = _download(ftp, entry["uri"].removeprefix("mftp://"), tmp_path, use_burst)
    assert parameters == expected[PARAMETER_FILE]
    assert {p["name"] for p in json.loads(parameters)["parameters"]} == {s.name for s in SPECS}
