"""Benchmarks of the process pair (issue 4 §7); prints figures, `--json` for a JSON object.

1. Lockstep speed: the paper scenario through the real SITL and autopilot processes (LPV-MPC, noise on), for
   each vehicle link: simulated seconds per wall second, of the closed loop (from the SITL's first step to its
   last, as the SITL measures it) and end to end (from arming, seen by the ground station, to the SITL's exit).
   With two CPUs the children are pinned and busy-poll (run_processes' default); --no-busy-poll measures without.
2. Real-time latency: this script stands in for the vehicle (plant, sensors, the wire order of the SITL) and
   paces steps at 100 Hz of wall time against a real autopilot process; the latency of a step is the wall time
   from sending its HIL_SENSOR to receiving the REMUS_ACTUATOR that answers its time_usec (p50/p99/max).

    .venv/bin/python scripts/bench_links.py [--seconds 20] [--json] [--no-busy-poll]
"""

from __future__ import annotations

import argparse
import json
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.control.factory import Kind
from autopilot.links.vehicle import open_vehicle_link
from autopilot.model.plant_jit import JitPlant
from autopilot.model.vehicle import load_vehicle
from messages import mav
from sitl.frames import step_frames
from sitl.procrun import free_port, run_processes, stop_process
from sitl.scenario import load_scenario
from sitl.sensors import SensorSuite
from sitl.setpoints import command, setpoint


def lockstep_speed(link: str, seconds: float, busy_poll: bool | None = None) -> dict[str, float]:
    scenario = load_scenario("paper")
    with tempfile.TemporaryDirectory() as d:
        res = run_processes(scenario, Kind.LPV_MPC, Path(d), vehicle_link=link, duration_s=seconds, busy_poll=busy_poll)  # type: ignore[arg-type]
    loop = res.sitl_stats
    return {
        "sim_s": seconds,
        "wall_s": res.wall_s,
        "speedup": seconds / res.wall_s,
        "loop_wall_s": loop.get("stepping_wall_s", 0.0),
        "loop_speedup": loop.get("speedup", 0.0),
    }


def realtime_latency(link: str, seconds: float) -> dict[str, float]:
    veh = load_vehicle().with_ballast(0.0)
    plant, sensors = JitPlant(veh), SensorSuite(seed=1)
    gcs_port = free_port()
    if link == "zenoh":
        spec = f"zenoh:tcp/127.0.0.1:{free_port(socket.SOCK_STREAM)}"
        ap_spec = spec
    else:
        port = free_port()
        spec, ap_spec = f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"
    vehicle = open_vehicle_link(spec, "sitl", "1", (1, 25))
    gcs = mav.Connection(f"udpin:127.0.0.1:{gcs_port}", 255, 190)
    cmd = [sys.executable, "-m", "autopilot.cli", "--mavlink", f"udpout:127.0.0.1:{gcs_port}", "--vehicle", ap_spec]
    cmd += ["--realtime", "--ballast-n", "0"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    lat: list[float] = []
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:  # handshake: wait for HELLO
            msgs = vehicle.poll(0.05)
            if any(mav.msg_type(m) == "REMUS_SIM_CONTROL" and m.command == mav.REMUS_SIM_COMMAND_HELLO for m in msgs):
                vehicle.send(mav.message("REMUS_SIM_CONTROL", time_usec=0, step=0, command=1, seq=0))
                break
        x = np.zeros(12)
        x[0] = 1.5
        U = np.array([0.0, 0.0, 3.86])
        n = round(seconds / 0.01)
        sent: dict[int, float] = {}
        t0 = time.monotonic()
        for k in range(n):
            if k == 50:
                gcs.send(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0))
            if k % 10 == 0:
                gcs.send(setpoint(0.0, 0.02, k * 10))
                gcs.poll(0.0)
            frames = step_frames(k, x, sensors.sample(k * 0.01, x))
            for f in frames:
                vehicle.send(f)
                if mav.msg_type(f) == "HIL_SENSOR":
                    sent[k * 10_000] = time.perf_counter()
            while time.monotonic() < t0 + (k + 1) * 0.01:
                for m in vehicle.poll(0.001):
                    if mav.msg_type(m) == "REMUS_ACTUATOR" and int(m.time_usec) in sent:
                        lat.append(time.perf_counter() - sent.pop(int(m.time_usec)))
                        U = np.array([m.stern_rad, m.rudder_rad, m.thrust_n], dtype=float)
            x = plant.rk4_step(x, np.nan_to_num(U), 0.01)
    finally:
        stop_process(proc)
        vehicle.close()
        gcs.close()
    a = np.array(lat[100:]) * 1e6
    return {
        "samples": len(a),
        "p50_us": float(np.percentile(a, 50)),
        "p99_us": float(np.percentile(a, 99)),
        "max_us": float(a.max()),
    }


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per measurement")
    p.add_argument("--json", action="store_true")
    p.add_argument(
        "--no-busy-poll",
        action="store_true",
        help="lockstep without pinning and busy polling (run_processes(busy_poll=False)), for comparison",
    )
    args = p.parse_args()
    out: dict[str, dict[str, dict[str, float]]] = {"lockstep": {}, "realtime_latency": {}}
    for link in ("mavlink", "zenoh"):
        out["lockstep"][link] = lockstep_speed(link, args.seconds, False if args.no_busy_poll else None)
        out["realtime_latency"][link] = realtime_latency(link, min(args.seconds, 10.0))
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for link, r in out["lockstep"].items():
        print(
            f"lockstep {link:<8} {r['sim_s']:.0f} s simulated: closed loop {r['loop_speedup']:.1f}x real time "
            f"({r['loop_wall_s']:.2f} s from the first step to the last); {r['speedup']:.1f}x from arming to "
            f"the SITL's exit ({r['wall_s']:.2f} s)"
        )
    for link, r in out["realtime_latency"].items():
        print(
            f"latency  {link:<8} sensor->actuator p50 {r['p50_us']:.0f} us, p99 {r['p99_us']:.0f} us, "
            f"max {r['max_us']:.0f} us ({r['samples']:.0f} steps)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
