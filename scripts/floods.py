"""Input floods against the real-time pair (a script, not a test): does the control loop come first?

    .venv/bin/python scripts/floods.py [--seconds 15] [--only none,fuzz,params,setpoints] [--sender-nice 10] [--json]

For each attack (tests/support/floods.py: fuzz at 2 000/s, MPC_N PARAM_SETs at 2 000/s, setpoints at 10 kHz,
none) the SITL (real time, --debug-events) and the autopilot are started afresh, the vehicle is armed and flown on
a nominal setpoint (10 Hz, as a ground station), then the attack runs for --seconds.

The fraction counts every real-time step from the autopilot's HELLO to the SITL's exit (start-up, the 5 s of
nominal flight before the attack and the attack itself), so compare each attack with the baseline.

Printed per attack: the fraction of SITL steps with a fresh command (target >= 99 %), the actuator timeouts,
the estimator failsafes and fin-fault alarms announced (target 0), the frames actually sent, and the CPU seconds
the autopilot, the SITL and the sender spent during the whole run. The sender shares the two cores with the
pair: `--sender-nice N` runs its thread at a lower priority, so that a starved loop means the autopilot's own
cost, not the attacker's.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: the floods live in tests.support
from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint
from tests.support.floods import ATTACKS, Flood, cpu_seconds, flood, fly_nominal, sitl_counts
from tests.support.gcs import RawGcs, try_arm
from tests.support.procs import realtime_pair


def niced_flood(gcs: RawGcs, kind: str, seconds: float, seed: int, nice: int) -> Flood:
    """`flood` from a thread of its own, `nice` added to that thread alone (Linux niceness is per thread): the
    pair started from the main thread keeps the caller's priority."""
    result: list[Flood] = []

    def send() -> None:
        if nice:
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), os.getpriority(os.PRIO_PROCESS, 0) + nice)
        result.append(flood(gcs, kind, seconds, seed))

    sender = threading.Thread(target=send, name="flood")
    sender.start()
    sender.join()
    return result[0]


def run_attack(kind: str, seconds: float, seed: int, nice: int, out: Path) -> dict[str, Any]:
    out = out / kind
    out.mkdir()
    gcs_port, sitl_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    try:
        with realtime_pair(out, gcs_port, sitl_port, sitl_port, seconds + 90, sitl_args=["--debug-events"]) as procs:
            if gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 60.0) is None:
                return {"attack": kind, "error": "autopilot did not come up"}
            gcs.send(setpoint(0.0, 0.0))
            if not try_arm(gcs, 60.0):
                return {"attack": kind, "error": "autopilot did not arm"}
            gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0))
            fly_nominal(gcs, 5.0)  # speed up, controller engaged
            gcs.texts.clear()
            sent = niced_flood(gcs, kind, seconds, seed, nice)
            gcs.poll(0.5)
            texts = list(gcs.texts)
            alive = procs["autopilot"].poll() is None
            cpu = {name: cpu_seconds(p.pid) for name, p in procs.items()}
            for p in procs.values():
                stop_process(p)
            counts = sitl_counts((out / "sitl.err").read_text())
    finally:
        gcs.close()
    if counts is None:
        return {"attack": kind, "error": "no SITL summary"}
    return {
        "attack": kind,
        "frames_sent": sent.frames_sent,
        "rate_achieved_hz": sent.rate_hz,
        "seconds": sent.seconds,
        "autopilot_alive": alive,
        "sitl_steps": counts.steps,
        "steps_without_fresh_command": counts.missed,
        "fresh_fraction": counts.fresh_fraction,
        "actuator_timeouts": counts.actuator_timeouts,
        "estimator_failsafes": sum("failsafe: estimator" in t for t in texts),
        "fin_fault_alarms": sum("not responding" in t for t in texts),
        "gcs_dropped_announced": any("GCS input over budget" in t for t in texts),
        "cpu_s": {**cpu, "sender": sent.sender_cpu_s},
        "statustexts": sorted(set(texts))[:20],
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--seconds", type=float, default=15.0, help="length of each attack (s, wall)")
    p.add_argument("--only", default=",".join(ATTACKS), help="comma-separated attacks (none: baseline)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--sender-nice", type=int, default=0, help="niceness added to the sending thread only")
    p.add_argument("--json", action="store_true", help="print one JSON list instead of the table")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.only.split(","):
            t0 = time.monotonic()
            rows.append(run_attack(kind, args.seconds, args.seed, args.sender_nice, Path(tmp)))
            rows[-1]["wall_s"] = time.monotonic() - t0
            if not args.json:
                _print_row(kind, rows[-1])
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all("error" not in r for r in rows) else 1


def _print_row(kind: str, r: dict[str, Any]) -> None:
    if "error" in r:
        print(f"{kind}: ERROR {r['error']}", flush=True)
        return
    cpu = r["cpu_s"]
    print(
        f"{kind:<10} {r['frames_sent']:>7} frames ({r['rate_achieved_hz']:.0f}/s): "
        f"{100 * r['fresh_fraction']:.2f} % of {r['sitl_steps']} steps fresh ({r['wall_s']:.1f} s wall), "
        f"{r['actuator_timeouts']} actuator timeouts, {r['estimator_failsafes']} estimator failsafes, "
        f"{r['fin_fault_alarms']} fin alarms, dropped {r['gcs_dropped_announced']}, alive {r['autopilot_alive']}; "
        f"CPU s autopilot {cpu['autopilot']:.1f} sitl {cpu['sitl']:.1f} sender {cpu['sender']:.1f}",
        flush=True,
    )


if __name__ == "__main__":
    sys.exit(main())
