"""Starting a real-time SITL + autopilot pair on loopback for tests, and always stopping both."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator
from contextlib import ExitStack, contextmanager
from pathlib import Path

from sitl.procrun import stop_process


@contextmanager
def realtime_pair(
    tmp_path: Path,
    gcs_port: int,
    sitl_port: int,
    autopilot_vehicle_port: int,
    duration_s: float,
    mavlink: str | None = None,
) -> Iterator[dict[str, subprocess.Popen[bytes]]]:
    """SITL listening on `sitl_port`, autopilot sending to `autopilot_vehicle_port` (the same port, or a relay's)
    and to the GCS on `gcs_port` (or on the `--mavlink` connection string `mavlink`, e.g. a serial device); both
    in real time, paper scenario, neutral ballast. stderr goes to tmp_path."""
    cmds = {
        "sitl": [sys.executable, "-m", "sitl.vehicle_sim", "--link", f"udpin:127.0.0.1:{sitl_port}", "--realtime"],
        "autopilot": [sys.executable, "-m", "autopilot.cli", "--mavlink", mavlink or f"udp:{gcs_port}", "--realtime"],
    }
    cmds["sitl"] += ["--scenario", "paper", "--duration", f"{duration_s}", "--log", str(tmp_path / "truth.csv")]
    cmds["autopilot"] += ["--vehicle", f"udpout:127.0.0.1:{autopilot_vehicle_port}", "--ballast-n", "0"]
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
