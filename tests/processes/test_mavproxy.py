"""MAVProxy (the `gcs` extra), unmodified, against the real autopilot + `sitl vehicle` pair: the README's session
(`mavproxy.py --master=udpin:127.0.0.1:PORT`) connects, names the mode from the heartbeat, and downloads every
parameter (its FTP attempt is NAKed at once, so it falls back to the parameter protocol). What it shows for an
integer parameter is pinned too: MAVProxy decodes INT32 bytewise only from a PX4 autopilot, so MPC_N (10) shows
as the float with those bytes, 1.4e-45 * 10, printed 0.000000 (docs/ground-stations.md)."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from autopilot.manager.params import SPECS
from sitl.procrun import free_port, stop_process
from tests.support.procs import realtime_pair


class Console:
    """MAVProxy's console output, collected line by line from a reader thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._lock = threading.Lock()
        assert proc.stdout is not None
        self._thread = threading.Thread(target=self._read, args=(proc.stdout,), daemon=True)
        self._thread.start()

    def _read(self, stream: object) -> None:
        for line in stream:  # type: ignore[attr-defined]
            with self._lock:
                self.lines.append(line.rstrip("\n"))

    def close(self, proc: subprocess.Popen[str]) -> None:
        """After the process has exited: the reader sees EOF; then the pipe is closed."""
        self._thread.join(10.0)
        assert proc.stdout is not None
        proc.stdout.close()

    def wait(self, pred: Callable[[str], bool], timeout_s: float) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                hit = next((line for line in self.lines if pred(line)), None)
            if hit is not None:
                return hit
            time.sleep(0.1)
        raise TimeoutError("MAVProxy never printed the line; it printed:\n" + "\n".join(self.lines[-40:]))


def test_mavproxy_session_connects_and_downloads_every_parameter(tmp_path: Path) -> None:
    gcs_port, veh_port = free_port(), free_port()
    mavproxy = Path(sys.executable).parent / "mavproxy.py"
    cmd = [sys.executable, str(mavproxy), f"--master=udpin:127.0.0.1:{gcs_port}", "--non-interactive"]
    cmd += ["--state-basedir", str(tmp_path), "--cmd", "param fetch"]
    with realtime_pair(tmp_path, gcs_port, veh_port, veh_port, 120.0):
        proc = subprocess.Popen(
            cmd, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path
        )
        console = Console(proc)
        try:
            console.wait(lambda line: "Mode GUIDED" in line, 60.0)  # custom_mode 4 through MAVProxy's ArduSub table
            console.wait(lambda line: f"Received {len(SPECS)} parameters" in line, 60.0)
            console.wait(lambda line: "Saved" in line and "mav.parm" in line, 10.0)
            saved = next(tmp_path.rglob("mav.parm")).read_text().splitlines()  # what MAVProxy holds
            values = {name: float(v) for name, v in (line.split()[:2] for line in saved if line.strip())}
            assert values["FS_SPEED"] == 1.0
            assert values["MPC_N"] == 0.0  # 10 bytewise read as a float: MAVProxy's known limit for non-PX4
        finally:
            stop_process(proc)  # type: ignore[arg-type]
            console.close(proc)
