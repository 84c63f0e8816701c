"""What the `autopilot` process costs in real time at 100 Hz (issue 16): CPU per step, RSS, start to first heartbeat.

    python scripts/process_cost.py [--seconds 10] [--no-cold] [--json FILE]

Starts a real `sitl vehicle --realtime` (the paper scenario, 100 Hz) and a real `autopilot --realtime` on
loopback (free ports); this process is the ground station. Measured from /proc (Linux):

- CPU per step: the autopilot's CPU time (all its threads, /proc/PID/task/*/schedstat, ns) over a window of
  `--seconds` wall time, divided by the vehicle steps in it (100 a second), and as a share of one core. First
  disarmed (nothing sent but the GCS heartbeat), then armed with live setpoints at 50 Hz (DO_CHANGE_SPEED once,
  SET_ATTITUDE_TARGET), as the real-time process tests fly it. Each window starts 2 s after the previous event.
- RSS: steady (VmRSS at the end of the armed window) and peak (VmHWM).
- Start: wall time from spawning the autopilot (alone) to its first HEARTBEAT on the GCS link (the boot
  HEARTBEAT, sent before the JIT warm-up) and to its first answer to a command (the loop serving), with an empty
  private NUMBA_CACHE_DIR (cold: every kernel compiled) and twice more with the cache it wrote (warm, the least
  of two); --no-cold: warm only, on the environment's numba cache. Bytecode (.pyc) is written and read as for an
  installed package, whatever PYTHONDONTWRITEBYTECODE says.
- Import: `import autopilot.cli` alone in a fresh interpreter (wall time and peak RSS).

Prints a table; `--json FILE` also writes the figures (read by scripts/perf_report.py for docs/performance.md).
The load average is printed beside the figures: on a loaded machine the per-step figures grow.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from messages import mav  # noqa: E402
from sitl.procrun import child_env, free_port, stop_process  # noqa: E402
from sitl.setpoints import GCS_COMPID, GCS_SYSID, command, setpoint  # noqa: E402

STEP_S = 0.01
"""The real-time vehicle's step (100 Hz): steps in a window = its wall time / STEP_S."""
SETTLE_S = 2.0
SPEED_M_S = 1.5
START_TIMEOUT_S = 600.0
"""A cold start compiles every kernel: minutes on a loaded machine."""


@dataclass
class Window:
    """The autopilot's CPU over one wall-time window."""

    wall_s: float
    cpu_s: float

    @property
    def core_pct(self) -> float:
        return 100.0 * self.cpu_s / self.wall_s

    @property
    def us_per_step(self) -> float:
        return 1e6 * self.cpu_s / (self.wall_s / STEP_S)


@dataclass
class Cost:
    """Every figure the script measures (the --json file)."""

    disarmed_core_pct: float
    disarmed_us_per_step: float
    armed_core_pct: float
    armed_us_per_step: float
    rss_steady_mb: float
    rss_peak_mb: float
    warm_heartbeat_s: float
    """Spawn to the first HEARTBEAT, warm numba cache (the boot HEARTBEAT: before the JIT warm-up)."""
    warm_ready_s: float
    """Spawn to the first answer to a command, warm cache: the loop serving."""
    cold_heartbeat_s: float | None
    cold_ready_s: float | None
    import_s: float
    import_rss_mb: float
    window_s: float
    armed: bool
    """The armed window really was armed (the HEARTBEAT said so)."""
    load: str


def cpu_s(pid: int) -> float:
    """CPU time (s) of every thread of `pid` so far, from schedstat (ns; /proc/PID/stat has 10 ms ticks)."""
    total = 0
    for task in Path(f"/proc/{pid}/task").iterdir():
        try:
            total += int((task / "schedstat").read_text().split()[0])
        except (OSError, ValueError, IndexError):
            continue  # a thread that ended meanwhile
    return total * 1e-9


def status_mb(pid: int, key: str) -> float:
    """A /proc/PID/status memory field (VmRSS, VmHWM) in MB."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 1024.0
    raise KeyError(key)


def load_average() -> str:
    return " ".join(f"{v:.2f}" for v in os.getloadavg())


class Gcs:
    """The ground station: listens where the autopilot sends (udpout), heartbeats at 1 Hz once it heard the
    autopilot, and until the first COMMAND_ACK probes it with a REQUEST_MESSAGE(HEARTBEAT) every 50 ms (the
    answer says the loop is serving: the boot HEARTBEAT goes out before the JIT warm-up)."""

    def __init__(self, port: int) -> None:
        self.conn = mav.Connection(f"udpin:127.0.0.1:{port}", GCS_SYSID, GCS_COMPID)
        self.heartbeat_at: float | None = None
        self.ready_at: float | None = None
        self.armed = False
        self.texts: list[str] = []
        self._beat = self._probe = 0.0

    def pump(self, seconds: float, also: Callable[[float], None] | None = None) -> None:
        """Serve the link for `seconds` of wall time; `also(now)` runs each pass (e.g. the setpoints)."""
        end = time.monotonic() + seconds
        while (now := time.monotonic()) < end:
            if self.heartbeat_at is not None:
                if now - self._beat >= 1.0:
                    self._beat = now
                    self.conn.send(_gcs_heartbeat())
                if self.ready_at is None and now - self._probe >= 0.05:
                    self._probe = now
                    self.conn.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("HEARTBEAT"))))
            if also is not None:
                also(now)
            for m in self.conn.poll(min(0.01, max(end - now, 0.0))):
                self._on(m)

    def _on(self, m: mav.Message) -> None:
        if mav.source(m) != (1, 1):
            return
        kind = mav.msg_type(m)
        if kind == "STATUSTEXT":
            self.texts.append(str(m.text))
        elif kind == "COMMAND_ACK" and self.ready_at is None:
            self.ready_at = time.monotonic()
        elif kind == "HEARTBEAT":
            if self.heartbeat_at is None:
                self.heartbeat_at = time.monotonic()
            self.armed = bool(m.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_ready(self, procs: list[subprocess.Popen[bytes]], out: Path) -> None:
        t0 = time.monotonic()
        while self.ready_at is None:
            if any(p.poll() is not None for p in procs):
                raise RuntimeError(f"a process exited early: see {out}")
            if time.monotonic() - t0 > START_TIMEOUT_S:
                raise TimeoutError("the autopilot never answered")
            self.pump(0.02)

    def close(self) -> None:
        self.conn.close()


def _gcs_heartbeat() -> mav.Message:
    return mav.message(
        "HEARTBEAT",
        type=mav.MAV_TYPE_GCS,
        autopilot=mav.MAV_AUTOPILOT_INVALID,
        base_mode=0,
        custom_mode=0,
        system_status=0,
        mavlink_version=3,
    )


def autopilot_cmd(gcs_port: int, vehicle_port: int) -> list[str]:
    return [
        *(sys.executable, "-m", "autopilot.cli", "--mavlink", f"udpout:127.0.0.1:{gcs_port}"),
        *("--vehicle", f"udpout:127.0.0.1:{vehicle_port}", "--realtime", "--ballast-n", "0"),
    ]


def sitl_cmd(port: int, duration_s: float) -> list[str]:
    return [
        *(sys.executable, "-m", "sitl.vehicle_sim", "--link", f"udpin:127.0.0.1:{port}", "--realtime"),
        *("--scenario", "paper", "--duration", f"{duration_s:.0f}"),
    ]


def env_for(cache_dir: Path | None) -> dict[str, str]:
    """The children's environment with a private numba cache (None: the environment's); bytecode is written (and
    read) as in an installed package: without .pyc files every start recompiles every module (~1 s for the
    generated dialect alone)."""
    env = child_env() if cache_dir is None else {**child_env(), "NUMBA_CACHE_DIR": str(cache_dir)}
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def spawn(cmd: list[str], cache_dir: Path | None, err: Path) -> subprocess.Popen[bytes]:
    env = env_for(cache_dir)
    with err.open("wb") as f:
        return subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=f)


def start_time(cache_dir: Path | None, out: Path, tag: str) -> tuple[float, float]:
    """Wall times (s) from spawning an autopilot (no vehicle behind it) to its first HEARTBEAT on the GCS link
    and to its first answer (the loop serving, after the JIT warm-up)."""
    gcs_port = free_port()
    gcs = Gcs(gcs_port)
    t0 = time.monotonic()
    proc = spawn(autopilot_cmd(gcs_port, free_port()), cache_dir, out / f"autopilot_{tag}.err")
    try:
        gcs.wait_ready([proc], out)
        assert gcs.heartbeat_at is not None and gcs.ready_at is not None
        return gcs.heartbeat_at - t0, gcs.ready_at - t0
    finally:
        stop_process(proc)
        gcs.close()


def measure_window(pid: int, gcs: Gcs, seconds: float, also: Callable[[float], None] | None = None) -> Window:
    c0, w0 = cpu_s(pid), time.monotonic()
    gcs.pump(seconds, also)
    return Window(time.monotonic() - w0, cpu_s(pid) - c0)


def closed_loop(cache_dir: Path | None, out: Path, seconds: float) -> tuple[Window, Window, float, float, bool]:
    """The disarmed and armed windows of a real-time pair, then (steady RSS, peak RSS, armed)."""
    gcs_port, port = free_port(), free_port()
    gcs = Gcs(gcs_port)
    sitl = spawn(sitl_cmd(port, 120.0 + 4 * seconds), cache_dir, out / "sitl.err")
    ap = spawn(autopilot_cmd(gcs_port, port), cache_dir, out / "autopilot.err")
    try:
        gcs.wait_ready([ap, sitl], out)
        gcs.pump(SETTLE_S)
        disarmed = measure_window(ap.pid, gcs, seconds)
        gcs.conn.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, SPEED_M_S, -1.0))
        gcs.conn.send(setpoint(0.0, 0.0))
        arm_deadline = time.monotonic() + 30.0
        while not gcs.armed and time.monotonic() < arm_deadline:
            gcs.conn.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            gcs.pump(0.5)
        player = _Setpoints(gcs)
        gcs.pump(SETTLE_S, player)
        armed = measure_window(ap.pid, gcs, seconds, player)
        if not gcs.armed:
            print("not armed; the autopilot said:", *gcs.texts[-8:], sep="\n  ", file=sys.stderr)
        return disarmed, armed, status_mb(ap.pid, "VmRSS"), status_mb(ap.pid, "VmHWM"), gcs.armed
    finally:
        for p in (ap, sitl):
            stop_process(p)
        gcs.close()


class _Setpoints:
    """Live setpoints at 50 Hz: a slow yaw-rate sine, as an operator's stick would send."""

    def __init__(self, gcs: Gcs) -> None:
        self.gcs, self.next = gcs, 0.0

    def __call__(self, now: float) -> None:
        if now >= self.next:
            self.next = now + 0.02
            self.gcs.conn.send(setpoint(0.0, 0.02 if int(now / 5.0) % 2 else -0.02))


def import_cost(cache_dir: Path | None) -> tuple[float, float]:
    """(wall s, peak RSS MB) of `import autopilot.cli` in a fresh interpreter."""
    code = (
        "import time, resource; t = time.perf_counter(); import autopilot.cli; "
        "print(time.perf_counter() - t, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024)"
    )
    env = env_for(cache_dir)
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, check=True)
    wall, rss = done.stdout.split()
    return float(wall), float(rss)


def measure(seconds: float, cold: bool, out: Path) -> Cost:
    with tempfile.TemporaryDirectory(prefix="numba-cache-") as cache:
        cache_dir = Path(cache) if cold else None  # --no-cold: the environment's cache, as it is
        cold_s = start_time(cache_dir, out, "cold") if cold else None  # fills the private cache
        warm = [start_time(cache_dir, out, f"warm{i}") for i in range(2)]
        import_s, import_mb = min(import_cost(cache_dir) for _ in range(2))
        disarmed, armed, rss, hwm, was_armed = closed_loop(cache_dir, out, seconds)
    return Cost(
        disarmed_core_pct=disarmed.core_pct,
        disarmed_us_per_step=disarmed.us_per_step,
        armed_core_pct=armed.core_pct,
        armed_us_per_step=armed.us_per_step,
        rss_steady_mb=rss,
        rss_peak_mb=hwm,
        warm_heartbeat_s=min(w[0] for w in warm),
        warm_ready_s=min(w[1] for w in warm),
        cold_heartbeat_s=None if cold_s is None else cold_s[0],
        cold_ready_s=None if cold_s is None else cold_s[1],
        import_s=import_s,
        import_rss_mb=import_mb,
        window_s=seconds,
        armed=was_armed,
        load=load_average(),
    )


def table(c: Cost) -> str:
    def cold(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f} s cold"

    rows = [
        ("CPU disarmed", f"{c.disarmed_core_pct:.1f} % of a core", f"{c.disarmed_us_per_step:.0f} us/step"),
        (
            "CPU armed" + ("" if c.armed else " (NOT ARMED)"),
            f"{c.armed_core_pct:.1f} % of a core",
            f"{c.armed_us_per_step:.0f} us/step",
        ),
        ("RSS", f"{c.rss_steady_mb:.0f} MB steady", f"{c.rss_peak_mb:.0f} MB peak"),
        ("first HEARTBEAT", f"{c.warm_heartbeat_s:.2f} s warm", cold(c.cold_heartbeat_s)),
        ("serving (first answer)", f"{c.warm_ready_s:.2f} s warm", cold(c.cold_ready_s)),
        ("import autopilot.cli", f"{c.import_s:.2f} s", f"{c.import_rss_mb:.0f} MB"),
    ]
    lines = [f"autopilot process cost, real time 100 Hz, {c.window_s:.0f} s windows (load {c.load})"]
    lines += [f"  {a:<22} {b:>20}  {d:>16}" for a, b, d in rows]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--seconds", type=float, default=10.0, help="length of each CPU window (default 10 s)")
    p.add_argument(
        "--no-cold",
        action="store_true",
        help="no cold start: use the environment's numba cache as it is (a cold one makes the first warm start cold)",
    )
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures to FILE")
    p.add_argument("--out", type=Path, default=None, help="directory for the children's stderr (default: temp)")
    args = p.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="process-cost-") as tmp:
        out = args.out or Path(tmp)
        out.mkdir(parents=True, exist_ok=True)
        cost = measure(args.seconds, not args.no_cold, out)
    print(table(cost))
    if args.json is not None:
        args.json.write_text(json.dumps(asdict(cost), indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
