"""The ground-station options of the real `autopilot` process (no vehicle needed: telemetry runs on the wall clock):

- `--origin LAT,LON`: GLOBAL_POSITION_INT and HOME_POSITION at the origin (the EKF starts at the NED origin);
  without it neither exists (REQUEST_MESSAGE answered UNSUPPORTED, never silence);
- `--param-file FILE`: a changed parameter survives a restart; a bad file is refused at start with the reason.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command
from tests.support.gcs import RawGcs
from tests.support.messages import is_msg

LAT, LON = 43.0731, -70.7108


def _cmd(gcs_port: int, *extra: str) -> list[str]:
    veh = f"udpout:127.0.0.1:{free_port()}"  # nobody there: the autopilot waits for a vehicle, serving the GCS
    return [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udp:{gcs_port}", "--vehicle", veh, *extra]


@contextmanager
def autopilot(tmp_path: Path, *extra: str) -> Iterator[RawGcs]:
    port = free_port()
    gcs = RawGcs(port)
    with (tmp_path / "autopilot.err").open("ab") as err:
        proc = subprocess.Popen(_cmd(port, *extra), stdout=subprocess.DEVNULL, stderr=err)
    try:
        assert gcs.wait(is_msg("HEARTBEAT"), 90.0) is not None, (tmp_path / "autopilot.err").read_text()
        yield gcs
    finally:
        stop_process(proc)
        gcs.close()


def test_origin_gives_global_position_and_home(tmp_path: Path) -> None:
    with autopilot(tmp_path, "--origin", f"{LAT},{LON}") as gcs:
        pos = gcs.wait(is_msg("GLOBAL_POSITION_INT"), 10.0)
        assert pos is not None
        assert (pos.lat, pos.lon) == (round(LAT * 1e7), round(LON * 1e7))
        assert pos.relative_alt == 0  # at the surface
        gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("HOME_POSITION"))))
        home = gcs.wait(is_msg("HOME_POSITION"), 10.0)
        assert home is not None
        assert (home.latitude, home.longitude) == (round(LAT * 1e7), round(LON * 1e7))


def test_without_origin_no_position_is_invented(tmp_path: Path) -> None:
    with autopilot(tmp_path) as gcs:
        gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("GLOBAL_POSITION_INT"))))
        ack = gcs.wait(is_msg("COMMAND_ACK", command=mav.MAV_CMD_REQUEST_MESSAGE), 10.0)
        assert ack is not None and ack.result == mav.MAV_RESULT_UNSUPPORTED
        assert gcs.wait(is_msg("GLOBAL_POSITION_INT"), 1.5) is None


def _read(gcs: RawGcs, name: str) -> float:
    gcs.send(mav.message("PARAM_REQUEST_READ", target_system=1, target_component=1, param_id=name, param_index=-1))
    value = gcs.wait(lambda m: mav.msg_type(m) == "PARAM_VALUE" and str(m.param_id) == name, 10.0)
    assert value is not None
    return float(value.param_value)


def test_param_file_persists_across_a_restart(tmp_path: Path) -> None:
    path = tmp_path / "autopilot.parm"
    with autopilot(tmp_path, "--param-file", str(path)) as gcs:
        assert _read(gcs, "FS_SPEED") == 1.0
        gcs.send(
            mav.message(
                "PARAM_SET", target_system=1, target_component=1, param_id="FS_SPEED", param_value=1.5, param_type=9
            )
        )
        assert gcs.wait(lambda m: mav.msg_type(m) == "PARAM_VALUE" and m.param_value == 1.5, 10.0) is not None
    assert "FS_SPEED 1.5\n" in path.read_text()
    with autopilot(tmp_path, "--param-file", str(path)) as gcs:
        assert _read(gcs, "FS_SPEED") == 1.5


def test_a_bad_param_file_is_refused_with_the_reason(tmp_path: Path) -> None:
    path = tmp_path / "autopilot.parm"
    path.write_text("FS_SPEED 1.5\nFS_SP_TIMEOUT 900\n")
    done = subprocess.run(_cmd(free_port(), "--param-file", str(path)), capture_output=True, timeout=120)
    assert done.returncode == 2
    lines = done.stderr.decode().strip().splitlines()
    assert len(lines) == 1 and "FS_SP_TIMEOUT" in lines[0] and "out of range" in lines[0], lines
    assert path.read_text() == "FS_SPEED 1.5\nFS_SP_TIMEOUT 900\n"  # never rewritten
