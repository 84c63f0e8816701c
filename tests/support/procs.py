"""Starting a real-time SITL + autopilot pair on loopback for tests, and always stopping both."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator, Sequence
from contextlib import ExitStack, contextmanager
from pathlib import Path

from sitl.procrun import stop_process


@contextmanager
def reaped(proc: subprocess.Popen[bytes]) -> Iterator[subprocess.Popen[bytes]]:
    """`proc`, killed and reaped on leaving the block if it is still running (also when the block fails)."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()


@contextmanager
def realtime_pair(
    tmp_path: Path,
    gcs_port: int,
    sitl_port: int,
    autopilot_vehicle_port: int,
    duration_s: float,
    mavlink: str | None = None,
    scenario: str = "paper",
    realtime: bool = True,
    sitl_args: Sequence[str] = (),
    autopilot_args: Sequence[str] = (),
) -> Iterator[dict[str, subprocess.Popen[bytes]]]:
    """SITL listening on `sitl_port`, autopilot sending to `autopilot_vehicle_port` (the same port, or a relay's)
    and to the GCS on `gcs_port` (or on the `--mavlink` connection string `mavlink`, e.g. a serial device); both
    in real time, the SITL from `scenario` (name or TOML file; default paper), neutral ballast. stderr goes to
    tmp_path. `realtime=False`: lockstep instead (the SITL holds at its first step until armed, then waits for
    every actuator command; the autopilot's telemetry is paced in vehicle time), independent of the machine's
    load. `sitl_args` and `autopilot_args` go at the end of each command line."""
    pace = ["--realtime"] if realtime else []
    cmds = {
        "sitl": [sys.executable, "-m", "sitl.vehicle_sim", "--link", f"udpin:127.0.0.1:{sitl_port}", *pace],
        "autopilot": [sys.executable, "-m", "autopilot.cli", "--mavlink", mavlink or f"udp:{gcs_port}", *pace],
    }
    if not realtime:
        cmds["sitl"] += ["--wait-armed"]
        cmds["autopilot"] += ["--telemetry-clock", "vehicle"]
    cmds["sitl"] += ["--scenario", scenario, "--duration", f"{duration_s}", "--log", str(tmp_path / "truth.csv")]
    cmds["autopilot"] += ["--vehicle", f"udpout:127.0.0.1:{autopilot_vehicle_port}", "--ballast-n", "0"]
    cmds["sitl"] += sitl_args
    cmds["autopilot"] += autopilot_args
    procs: dict[str, subprocess.Popen[bytes]] = {}
    with ExitStack() as files:
        try:
            for name, cmd in cmds.items():
                err = files.enter_context((tmp_path / f"{name}.err").open("wb"))
                procs[name] = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
            yield procs
        finally:
            for p in procs.values():
                stop_process(p)
