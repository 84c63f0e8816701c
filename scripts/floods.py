"""Input floods against the real-time pair (a script, not a test): does the control loop come first?

    .venv/bin/python scripts/floods.py [--seconds 15] [--only fuzz,params,setpoints] [--json]

For each attack the SITL (real time, --debug-events) and the autopilot are started afresh, the vehicle is armed
and flown on a nominal setpoint (10 Hz, as a ground station), then the attack runs for --seconds:

- fuzz: fuzzed GCS frames at 2 000/s (sitl.gcs.Fuzzer, the owner's ids spoofed);
- params: valid PARAM_SETs of MPC_N cycling 1, 2, 10, 37, 50 at 2 000/s, with the owner's ids;
- setpoints: in-envelope SET_ATTITUDE_TARGETs at 10 kHz (the sender's best effort on this machine);
- none: no attack, the baseline of the same run length.

The fraction counts every real-time step from the autopilot's HELLO to the SITL's exit (start-up, the 5 s of
nominal flight before the attack and the attack itself), so compare each attack with the baseline.

Printed per attack: the fraction of SITL steps with a fresh command (target >= 99 %), the actuator timeouts,
the estimator failsafes and fin-fault alarms announced (target 0), and the frames actually sent. Figures depend
on the machine's load (the sender shares the CPUs): run the attacks side by side and compare ratios.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from subprocess import Popen
from typing import Any

from messages import mav
from messages.mav import Message
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command, setpoint

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the checkout: test doubles live in tests.support
from tests.support.fuzz import GCS_FOCUS, Fuzzer
from tests.support.gcs import RawGcs, try_arm
from tests.support.procs import realtime_pair

DEBUG_COUNTS = re.compile(r"(\d+) hellos, (\d+) steps without a fresh command")
SITL_COUNTS = re.compile(r"sitl: (\d+) steps.* (\d+) actuator timeouts")
HORIZONS = (1.0, 2.0, 10.0, 37.0, 50.0)


def _param(value: float) -> Message:
    return mav.message(
        "PARAM_SET", target_system=1, target_component=1, param_id="MPC_N", param_value=value, param_type=9
    )


def attack_frames(kind: str, seed: int) -> tuple[float, Callable[[int], bytes]]:
    """(rate in frames/s, frame number -> bytes) of one attack."""
    codec = mav.Codec(255, 190)  # the owner's ids (the GCS that armed): an unsigned link cannot tell
    if kind == "none":
        return 1.0, lambda _i: b""
    if kind == "fuzz":
        fz = Fuzzer(seed, GCS_FOCUS)
        return 2000.0, lambda _i: fz.frame()
    if kind == "params":
        return 2000.0, lambda i: codec.encode(_param(HORIZONS[i % len(HORIZONS)]))
    if kind == "setpoints":
        sp = [codec.encode(setpoint(math.radians(a), math.radians(-a))) for a in (-2.0, -1.0, 0.0, 1.0, 2.0)]
        return 10_000.0, lambda i: sp[i % len(sp)]
    raise ValueError(kind)


def run_attack(kind: str, seconds: float, seed: int, out: Path) -> dict[str, Any]:
    out = out / kind
    out.mkdir()
    gcs_port, sitl_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    try:
        with realtime_pair(out, gcs_port, sitl_port, sitl_port, seconds + 90, sitl_args=["--debug-events"]) as procs:
            if gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 30.0) is None:
                return {"attack": kind, "error": "autopilot did not come up"}
            gcs.send(setpoint(0.0, 0.0))
            if not try_arm(gcs, 60.0):
                return {"attack": kind, "error": "autopilot did not arm"}
            return _attack(kind, seconds, seed, gcs, procs) | _sitl_counts(out, procs)
    finally:
        gcs.close()


def _attack(kind: str, seconds: float, seed: int, gcs: RawGcs, procs: dict[str, Popen[bytes]]) -> dict[str, Any]:
    """Fly nominally for 5 s, then run the attack for `seconds`: what was sent and what the GCS was told."""
    gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0))
    settle_end = time.monotonic() + 5.0
    while time.monotonic() < settle_end:  # fly nominally first: speed up, controller engaged
        gcs.send(setpoint(0.0, 0.0))
        gcs.poll(0.1)
    gcs.texts.clear()
    rate, frame = attack_frames(kind, seed)
    start = time.monotonic()
    next_sp = 0.0
    sent = 0
    while (now := time.monotonic()) - start < seconds:
        for _ in range(50 if kind != "none" else 1):
            data = frame(sent)
            if data:
                gcs.send_raw(data)
                sent += 1
        if now >= next_sp:
            next_sp = now + 0.1
            gcs.send(setpoint(0.0, 0.0))
            gcs.poll(0.0)
        lag = start + sent / rate - time.monotonic() if kind != "none" else 0.01
        if lag > 0:
            time.sleep(lag)
    elapsed = time.monotonic() - start
    gcs.poll(0.5)
    texts = list(gcs.texts)
    return {
        "attack": kind,
        "frames_sent": sent,
        "rate_achieved_hz": sent / elapsed,
        "seconds": elapsed,
        "autopilot_alive": procs["autopilot"].poll() is None,
        "estimator_failsafes": sum("failsafe: estimator" in t for t in texts),
        "fin_fault_alarms": sum("not responding" in t for t in texts),
        "statustexts": sorted(set(texts))[:20],
    }


def _sitl_counts(out: Path, procs: dict[str, Popen[bytes]]) -> dict[str, Any]:
    """Stop both processes and read the SITL's summary: its steps, those without a fresh command, timeouts."""
    for p in procs.values():
        stop_process(p)
    err = (out / "sitl.err").read_text()
    debug, counts = DEBUG_COUNTS.search(err), SITL_COUNTS.search(err)
    if debug is None or counts is None:
        return {"error": "no SITL summary", "sitl_stderr": err[-500:]}
    steps, missed = int(counts.group(1)), int(debug.group(2))
    return {
        "sitl_steps": steps,
        "steps_without_fresh_command": missed,
        "fresh_fraction": 1.0 - missed / steps if steps else 0.0,
        "actuator_timeouts": int(counts.group(2)),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--seconds", type=float, default=15.0, help="length of each attack (s, wall)")
    p.add_argument("--only", default="none,fuzz,params,setpoints", help="comma-separated attacks (none: baseline)")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print one JSON list instead of the table")
    args = p.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for kind in args.only.split(","):
            rows.append(run_attack(kind, args.seconds, args.seed, Path(tmp)))
            if not args.json:
                r = rows[-1]
                if "error" in r:
                    print(f"{kind}: ERROR {r['error']}")
                    continue
                print(
                    f"{kind:<10} {r['frames_sent']:>7} frames ({r['rate_achieved_hz']:.0f}/s): "
                    f"{100 * r['fresh_fraction']:.2f} % of {r['sitl_steps']} steps with a fresh command, "
                    f"{r['actuator_timeouts']} actuator timeouts, {r['estimator_failsafes']} estimator failsafes, "
                    f"{r['fin_fault_alarms']} fin alarms, alive {r['autopilot_alive']}",
                    flush=True,
                )
    if args.json:
        print(json.dumps(rows, indent=2))
    return 0 if all("error" not in r for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
