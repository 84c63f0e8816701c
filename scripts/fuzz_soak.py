"""Long fuzz of a running autopilot (a script, not a test): the SITL in real time, the autopilot between it and a
hostile ground station, >= 100 000 fuzzed frames on the GCS port and (a third as many) on the vehicle link.

    .venv/bin/python scripts/fuzz_soak.py [--frames 100000] [--rate 2000] [--seed 1] [--out DIR]

Prints progress, then the outcome: autopilot alive and answering, its SYS_STATUS error counters, the SITL's count
of non-finite / out-of-limit actuator commands received (both must be 0). Exit status 0 when all holds.
"""

from __future__ import annotations

import argparse
import re
import sys
import tempfile
import time
from contextlib import closing
from pathlib import Path

from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: test doubles live in tests.support
from tests.support.fuzz import GCS_FOCUS, VEHICLE_FOCUS, Fuzzer
from tests.support.gcs import RawGcs, try_arm
from tests.support.procs import realtime_pair
from tests.support.relay import UdpRelay

SITL_COUNTS = re.compile(r"(\d+) steps.* (\d+) non-finite commands, (\d+) out-of-limit commands")


def run(frames: int, rate_hz: float, seed: int, out: Path) -> int:
    gcs_port, sitl_port = free_port(), free_port()
    gcs, relay = RawGcs(gcs_port), UdpRelay(sitl_port)
    duration = frames / rate_hz + 120
    with closing(gcs), closing(relay), realtime_pair(out, gcs_port, sitl_port, relay.port, duration) as procs:
        if gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0) is None or not try_arm(gcs):
            print("autopilot did not come up / arm", file=sys.stderr)
            return 1
        gcs_fuzz, veh_fuzz = Fuzzer(seed, GCS_FOCUS), Fuzzer(seed + 1, VEHICLE_FOCUS)
        start = time.monotonic()
        sent = sent_veh = 0
        next_sp = next_report = 0.0
        while sent < frames:
            gcs.send_raw(gcs_fuzz.frame())
            sent += 1
            if sent % 3 == 0:
                relay.inject(veh_fuzz.frame())
                sent_veh += 1
            now = time.monotonic()
            if now >= next_sp:
                next_sp = now + 0.1
                gcs.send(setpoint(0.02, -0.03))
                gcs.poll(0.0)
                if procs["autopilot"].poll() is not None:
                    print(f"autopilot DIED after {sent} frames", file=sys.stderr)
                    return 1
            if now >= next_report:
                next_report = now + 10.0
                print(f"{now - start:7.1f} s: {sent} GCS + {sent_veh} vehicle frames", flush=True)
            lag = start + sent / rate_hz - time.monotonic()
            if lag > 0:
                time.sleep(lag)
        gcs.send(command(mav.MAV_CMD_REQUEST_MESSAGE, float(mav.msg_id("SYS_STATUS"))))
        status = gcs.wait(lambda m: mav.msg_type(m) == "SYS_STATUS", 5.0)
        alive = procs["autopilot"].poll() is None and status is not None
        for p in procs.values():
            stop_process(p)
        found = SITL_COUNTS.search((out / "sitl.err").read_text())
        print(f"frames: {sent} GCS ({dict(gcs_fuzz.counts)}), {sent_veh} vehicle ({dict(veh_fuzz.counts)})")
        if status is not None:
            print(
                f"autopilot SYS_STATUS: errors_comm {status.errors_comm} (malformed frames, saturates at 65535), "
                f"signing {status.errors_count1}, rejected inputs {status.errors_count2}, "
                f"bad sensor frames {status.errors_count3}, guarded actuator commands {status.errors_count4}"
            )
        print(f"autopilot alive and answering: {alive}")
        if found is None:
            print("no SITL summary", file=sys.stderr)
            return 1
        steps, nonfinite, out_of_limit = (int(g) for g in found.groups())
        print(f"sitl: {steps} steps, {nonfinite} non-finite and {out_of_limit} out-of-limit commands received")
        return 0 if alive and nonfinite == 0 and out_of_limit == 0 else 1


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--frames", type=int, default=100_000)
    p.add_argument("--rate", type=float, default=2000.0, help="GCS frames per second")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--out", type=Path, default=None, help="directory for the process logs (default: a temp dir)")
    args = p.parse_args()
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        return run(args.frames, args.rate, args.seed, args.out)
    with tempfile.TemporaryDirectory() as tmp:
        return run(args.frames, args.rate, args.seed, Path(tmp))


if __name__ == "__main__":
    sys.exit(main())
