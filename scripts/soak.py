"""Soak run (a script, not a test): a lockstep SITL + autopilot for hours of simulated time with sensor noise,
random setpoint changes and a continuous fuzz of the autopilot's GCS port, printing memory (RSS) over time,
deadline misses and tracking metrics.

    .venv/bin/python scripts/soak.py --sim-hours 2 [--fuzz-rate 200] [--seed 1] [--out DIR]
    .venv/bin/python scripts/soak.py --sim-hours 0.01          # smoke test (36 s of vehicle time)

The fuzz comes from other (sysid, compid)s than the GCS that armed (so the owner rule rejects its commands and
the tracking metrics stay meaningful); `--fuzz-as-owner` sends half of it as the owner instead (then it may disarm
or re-tune the vehicle: the script re-arms, and the metrics mean less). Exit status 0 when both processes stayed
up and the SITL received no non-finite or out-of-limit actuator command.
"""

from __future__ import annotations

import argparse
import csv
import math
import random
import re
import sys
import tempfile
import time
from contextlib import closing
from pathlib import Path

import numpy as np

from autopilot.runlog import read_run_log
from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: test doubles live in tests.support
from tests.support.fuzz import GCS_FOCUS, Fuzzer
from tests.support.gcs import RawGcs, try_arm
from tests.support.procs import realtime_pair

SITL_COUNTS = re.compile(r"(\d+) steps.* (\d+) non-finite commands, (\d+) out-of-limit commands")
CHANGE_EVERY_S = 20.0
"""A new yaw rate (uniform in +-RATE_MAX_DEG_S) and speed every CHANGE_EVERY_S of vehicle time, with a pitch-rate
pulse of +-PITCH_PULSE_DEG_S for PITCH_PULSE_S (alternating sign, so the pitch angle stays bounded)."""
SETTLE_S = 4.0
STARTUP_S = 20.0
RATE_MAX_DEG_S = 3.0
PITCH_PULSE_DEG_S = 2.0
PITCH_PULSE_S = 4.0
PITCH_HOLD_GAIN = 0.3
"""Between pulses the script keeps the vehicle level, as a mission layer above the rate autopilot would:
q_ref = -PITCH_HOLD_GAIN * pitch, clipped to +-PITCH_PULSE_DEG_S."""


def rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    except OSError:
        pass
    return math.nan


def _armed(m: object) -> bool:
    return bool(getattr(m, "base_mode", 0) & mav.MAV_MODE_FLAG_SAFETY_ARMED)


def tracking(truth_csv: Path, ap_log: Path) -> dict[str, float]:
    """RMS tracking errors of u, q, r over the settled parts (SETTLE_S after each reference change excluded)."""
    text = truth_csv.read_text()
    rows = list(csv.DictReader(text[: text.rfind("\n") + 1].splitlines()))  # without a partial last line
    tk = np.array([round(float(r["t_s"]) * 100) for r in rows])
    truth = {c: np.array([float(r[c]) for r in rows]) for c in ("u", "q", "r")}
    log = read_run_log(ap_log)
    lk = np.round(log["t_s"] * 100).astype(int)
    common, it, il = np.intersect1d(tk, lk, return_indices=True)
    refs = np.stack([log["ref_u"][il], log["ref_q"][il], log["ref_r"][il]], axis=1)
    steps = np.abs(np.diff(refs, axis=0)) > np.array([0.01, math.radians(0.5), math.radians(0.1)])
    changed = np.r_[True, np.any(steps, axis=1)]  # setpoint steps (not the slow pitch-hold drift)
    t = common * 0.01
    last_change = np.maximum.accumulate(np.where(changed, t, -np.inf))
    settled = (t - last_change >= SETTLE_S) & (log["armed"][il] == 1) & (t >= STARTUP_S)
    out = {"settled_s": float(np.sum(settled) * 0.01)}
    for i, c in enumerate(("u", "q", "r")):
        e = truth[c][it][settled] - refs[settled, i]
        out[f"rms_{c}"] = float(np.sqrt(np.mean(e**2))) if e.size else math.nan
    out["deadline_misses"] = float(np.sum(log["solver_status"] == 3))
    out["fallbacks"] = float(np.sum(log["fallback"]))
    out["ticks"] = float(log["t_s"].size)
    return out


def run(args: argparse.Namespace, out: Path) -> int:
    sim_s = args.sim_hours * 3600.0
    gcs_port, sitl_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    truth, ap_log = out / "truth.csv", out / "autopilot.csv"
    sitl_args, ap_args = ["--noise-scale", f"{args.noise_scale}", "--seed", str(args.seed)], ["--log", str(ap_log)]
    # Lockstep, the paper scenario, neutral ballast; the SITL's truth log is out/truth.csv.
    pair = realtime_pair(
        out, gcs_port, sitl_port, sitl_port, sim_s, realtime=False, sitl_args=sitl_args, autopilot_args=ap_args
    )
    rng = random.Random(args.seed)
    owner = (255, 190) if args.fuzz_as_owner else (200, 1)
    fuzz = Fuzzer(args.seed, GCS_FOCUS, owner=owner)
    rss: list[tuple[float, float, float, float]] = []
    with closing(gcs), pair as procs:
        if gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0) is None:
            print("no autopilot heartbeat", file=sys.stderr)
            return 1
        q = r = 0.0
        gcs.send(setpoint(q, r))
        while not try_arm(gcs, 1.0):
            if procs["sitl"].poll() is not None or procs["autopilot"].poll() is not None:
                return 1
        start = time.monotonic()
        t_vehicle = next_sp = 0.0
        next_change = CHANGE_EVERY_S
        pulse_end, pulse_sign = math.inf, 1.0
        pitch = 0.0
        q_max = math.radians(PITCH_PULSE_DEG_S)
        next_report = 0.0
        fuzzed = rearms = 0
        while procs["sitl"].poll() is None:
            if procs["autopilot"].poll() is not None:
                print("autopilot DIED", file=sys.stderr)
                return 1
            for m in gcs.poll(0.005):
                kind = mav.msg_type(m)
                if kind == "ATTITUDE" and mav.source(m) == (1, 1):
                    t_vehicle = int(m.time_boot_ms) / 1000.0
                    pitch = float(m.pitch)
                elif kind == "HEARTBEAT" and mav.source(m) == (1, 1) and not _armed(m):
                    rearms += int(try_arm(gcs, 1.0))
            if t_vehicle >= next_change:
                next_change += CHANGE_EVERY_S
                r = math.radians(rng.uniform(-RATE_MAX_DEG_S, RATE_MAX_DEG_S))
                pulse_sign = -pulse_sign
                q, pulse_end = math.radians(pulse_sign * PITCH_PULSE_DEG_S), t_vehicle + PITCH_PULSE_S
                gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, rng.uniform(1.2, 1.8), -1.0))
            if t_vehicle >= pulse_end:
                pulse_end = math.inf
            if t_vehicle >= next_sp:
                next_sp = t_vehicle + 0.1
                if pulse_end == math.inf:
                    q = min(max(-PITCH_HOLD_GAIN * pitch, -q_max), q_max)
                gcs.send(setpoint(q, r))
            wall = time.monotonic() - start
            while fuzzed < wall * args.fuzz_rate:
                gcs.send_raw(fuzz.frame())
                fuzzed += 1
            if wall >= next_report:
                next_report = wall + args.report_s
                sample = (wall, t_vehicle, rss_mb(procs["autopilot"].pid), rss_mb(procs["sitl"].pid))
                rss.append(sample)
                print(
                    f"wall {wall:8.1f} s  vehicle {t_vehicle:9.1f} s  RSS autopilot {sample[2]:6.1f} MB  "
                    f"sitl {sample[3]:6.1f} MB  fuzzed {fuzzed}",
                    flush=True,
                )
        for p in procs.values():
            stop_process(p)
        found = SITL_COUNTS.search((out / "sitl.err").read_text())
        metrics = tracking(truth, ap_log)
        wall = time.monotonic() - start
        print(f"\nsimulated {sim_s:.0f} s in {wall:.0f} s wall ({sim_s / wall:.1f}x); fuzzed {fuzzed} GCS frames")
        print(f"fuzz by kind: {dict(fuzz.counts)}; re-arms {rearms}")
        if len(rss) >= 2:
            growth = rss[-1][2] - rss[min(1, len(rss) - 1)][2]
            print(f"autopilot RSS: first {rss[0][2]:.1f} MB, last {rss[-1][2]:.1f} MB, growth {growth:+.1f} MB")
        print(
            f"ticks {metrics['ticks']:.0f}, deadline misses {metrics['deadline_misses']:.0f}, "
            f"fallbacks {metrics['fallbacks']:.0f}"
        )
        print(
            f"tracking over {metrics['settled_s']:.0f} s settled: RMS u {metrics['rms_u']:.4f} m/s, "
            f"q {math.degrees(metrics['rms_q']):.3f} deg/s, r {math.degrees(metrics['rms_r']):.3f} deg/s"
        )
        if found is None:
            print("no SITL summary", file=sys.stderr)
            return 1
        steps, nonfinite, out_of_limit = (int(g) for g in found.groups())
        print(f"sitl: {steps} steps, {nonfinite} non-finite and {out_of_limit} out-of-limit commands received")
        return 0 if nonfinite == 0 and out_of_limit == 0 else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--sim-hours", type=float, default=2.0, help="simulated time (h)")
    p.add_argument("--fuzz-rate", type=float, default=200.0, help="fuzzed GCS frames per wall second")
    p.add_argument("--fuzz-as-owner", action="store_true", help="half of the fuzz from the arming GCS's ids")
    p.add_argument("--noise-scale", type=float, default=1.0)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--report-s", type=float, default=30.0, help="wall seconds between RSS lines")
    p.add_argument("--out", type=Path, default=None, help="directory for logs (default: a temp dir)")
    args = p.parse_args()
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        return run(args, args.out)
    with tempfile.TemporaryDirectory() as tmp:
        return run(args, Path(tmp))


if __name__ == "__main__":
    sys.exit(main())
