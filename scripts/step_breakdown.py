"""Where the autopilot's real-time step goes (issue 16): an in-process replay of the loop's per-step work, timed
function by function.

    python scripts/step_breakdown.py [--armed] [--steps 2000] [--gap-ms 9 [--spin]] [--json FILE]

The SITL's own state machine (sitl.lockstep, the paper scenario with sensor noise, real-time hold) and the
autopilot's loop body run in one process without sockets: each step the vehicle's frames are encoded as one
datagram, decoded by the autopilot's codec and answered (`Autopilot.on_vehicle`), the GCS intake and the
housekeeping run (a fake wall clock at 100 Hz: telemetry at its rates), and the REMUS_ACTUATOR goes back to the
vehicle. `--armed`: after 3 s DO_CHANGE_SPEED, arming and live setpoints at 50 Hz (as scripts/process_cost.py).
Only the autopilot side is timed: the whole pass (p10, p50) and the functions below, each as calls per step x
its median call (µs a step; nested: a caller includes its callees). Wall-clock timers: on a loaded machine every
figure grows, so compare two trees run alternately. What it leaves out: the sockets (select, recvfrom, sendto)
and the passes without input, which scripts/process_cost.py measures in the real process.

Back to back (the default) the replay runs with warm caches, which the real loop never has: it works ~1 ms of
every 10 ms and waits the rest. `--gap-ms 9` waits that long between steps (asleep; `--spin`: busy on this core),
so that the pass costs what it costs in the process (docs/process_cost.md: on this VM a pass grows ~2-3x with the
gap, asleep or spun, so the cause is what evicts the caches meanwhile, not the core's idle state).
"""

from __future__ import annotations

import argparse
import collections
import importlib
import json
import os
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from autopilot.app import AppConfig, Autopilot  # noqa: E402
from autopilot.control.factory import Kind, params_check  # noqa: E402
from autopilot.manager.params import ParamTable  # noqa: E402
from autopilot.model.vehicle import load_vehicle  # noqa: E402
from messages import mav  # noqa: E402
from sitl.lockstep import Lockstep, SimConfig  # noqa: E402
from sitl.scenario import load_scenario  # noqa: E402
from sitl.sensors import SensorSettings  # noqa: E402
from sitl.setpoints import command, setpoint  # noqa: E402

TIMED = (
    ("autopilot.app", "Autopilot.on_vehicle"),
    ("autopilot.manager.core", "VehicleCore.on_sensor_step"),
    ("autopilot.manager.core", "VehicleCore._estimate"),
    ("autopilot.estimation.sensor_step", "EstimatorFrontEnd.estimate"),
    ("autopilot.estimation.ekf", "Estimator.predict"),
    ("autopilot.estimation.ekf", "Estimator.update"),
    ("autopilot.estimation.filterpy_ekf", "ExtendedKalmanFilter.update"),
    ("autopilot.estimation.ekf", "Estimator.prepare_predict"),
    ("autopilot.estimation.filterpy_ekf", "ExtendedKalmanFilter.predict"),
    ("autopilot.manager.core", "VehicleCore.prepare_next_step"),
    ("autopilot.estimation.readiness", "Convergence.observe"),
    ("autopilot.manager.core", "VehicleCore.guard"),
    ("autopilot.control.base", "Supervisor.step"),
    ("autopilot.app", "Autopilot.housekeeping"),
    ("autopilot.gcs.protocol", "GroundStation.send_streams"),
    ("autopilot.gcs.protocol", "GroundStation.on_message"),
    ("autopilot.gcs.intake", "GcsIntake.serve"),
)
"""(module, Class.method) timed; properties are not (a wrapper would replace the property)."""


class _Sink:
    """A link without a socket: keeps each datagram the autopilot sends."""

    def __init__(self) -> None:
        self.codec = mav.Codec(1, 1)
        self.out: list[bytes] = []

    def send(self, m: mav.Message) -> None:
        self.out.append(self.codec.encode(m))

    def send_many(self, msgs: list[mav.Message]) -> None:
        self.out.append(b"".join(self.codec.encode(m) for m in msgs))

    def poll_budget(self, max_reads: int) -> tuple[list[mav.Message], bool]:
        return [], False

    def discard(self, max_reads: int) -> int:
        return 0

    def peer_alive(self) -> bool | None:
        return None


def _timed(times: dict[str, list[float]]) -> None:
    for module, qual in TIMED:
        owner: Any = importlib.import_module(module)
        cls, attr = qual.split(".")
        owner = getattr(owner, cls)
        f = getattr(owner, attr)

        def wrapper(*a: Any, _f: Callable[..., Any] = f, _q: str = qual, **k: Any) -> Any:
            t = time.perf_counter()
            try:
                return _f(*a, **k)
            finally:
                times[_q].append(time.perf_counter() - t)

        setattr(owner, attr, wrapper)


def measure(armed: bool, steps: int, gap_s: float = 0.0, spin: bool = False) -> dict[str, Any]:
    times: dict[str, list[float]] = collections.defaultdict(list)
    _timed(times)
    clock = [1000.0]
    monotonic = time.monotonic
    time.monotonic = lambda: clock[0]  # the loop's wall clock, at 100 Hz of replay
    try:
        return _replay(armed, steps, times, clock, gap_s, spin)
    finally:
        time.monotonic = monotonic


def _idle(seconds: float, spin: bool) -> None:
    """The real-time loop's wait between steps: asleep (select) or, with `spin`, busy on this core."""
    if not spin:
        time.sleep(seconds)
        return
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def _replay(
    armed: bool, steps: int, times: dict[str, list[float]], clock: list[float], gap_s: float, spin: bool
) -> dict[str, Any]:
    sc = load_scenario("paper")
    vehicle = load_vehicle(sc.vehicle_file).with_ballast(0.0)
    cfg = SimConfig(
        vehicle=vehicle,
        x0=np.array(sc.x0, dtype=float),
        current_ned=None,
        n_steps=10**9,
        sensors=SensorSettings(),
        seed=1,
        realtime=True,
    )
    sim = Lockstep(cfg)
    gcs, link = _Sink(), _Sink()
    params = ParamTable(Kind.LPV_MPC, params_check(vehicle))
    app = Autopilot(AppConfig(vehicle=vehicle, params=params, realtime=True), gcs, link)  # type: ignore[arg-type]
    app.warm_up()
    to_ap, ap_in, to_sim = mav.Codec(1, 200), mav.Codec(1, 1), mav.Codec(1, 200)
    ap_in.ignore(frozenset({mav.msg_id("HIL_STATE_QUATERNION")}))  # as autopilot.cli
    gcs_in, gcs_out = mav.Codec(1, 1), mav.Codec(255, 190)
    sim.on_hello()
    passes: list[float] = []

    def from_gcs(m: mav.Message) -> list[mav.Message]:
        return gcs_in.decode(gcs_out.encode(m))

    def one(k: int, gcs_msgs: list[mav.Message]) -> None:
        clock[0] = 1000.0 + k * 0.01
        datagram = b"".join(to_ap.encode(m) for m in sim.frames)
        t = time.perf_counter()
        msgs = ap_in.decode(datagram)
        times["Codec.decode (the vehicle's datagram)"].append(time.perf_counter() - t)
        for m in msgs:
            app.on_vehicle(m)
        for m in gcs_msgs:
            app.on_gcs(m)
        app.intake.serve()
        app.housekeeping(clock[0])
        passes.append(time.perf_counter() - t)
        for d in link.out:
            for m in to_sim.decode(d):
                if mav.msg_type(m) == "REMUS_ACTUATOR":
                    sim.hold(m)
        link.out.clear()
        gcs.out.clear()
        sim.advance(sim.realtime_command(), True, 0.0)
        sim.prepare()
        if gap_s > 0.0:
            _idle(gap_s, spin)

    def live(k: int) -> list[mav.Message]:
        return from_gcs(setpoint(0.0, 0.02 if (k // 500) % 2 else -0.02)) if armed and k % 2 == 0 else []

    for k in range(300):
        one(k, [])
    if armed:
        speed = from_gcs(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0))
        one(300, speed + from_gcs(command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)))
        if not app.core.armed:
            raise RuntimeError(f"not armed: {app.core.prearm_failure()}")
    for k in range(301, 500):
        one(k, live(k))
    times.clear()
    passes.clear()
    for k in range(500, 500 + steps):
        one(k, live(k))
    s = sorted(passes)
    parts = {
        q: {"calls_per_step": len(ts) / steps, "us_per_step": 1e6 * statistics.median(ts) * len(ts) / steps}
        for q, ts in times.items()
        if ts
    }
    return {
        "armed": app.core.armed,
        "steps": steps,
        "pass_p10_us": 1e6 * s[steps // 10],
        "pass_p50_us": 1e6 * s[steps // 2],
        "pass_mean_us": 1e6 * statistics.fmean(s),
        "gap_ms": 1e3 * gap_s,
        "gap_spin": spin,
        "parts": dict(sorted(parts.items(), key=lambda kv: -kv[1]["us_per_step"])),
    }


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0] if __doc__ else None)
    p.add_argument("--armed", action="store_true", help="armed, with live setpoints at 50 Hz")
    p.add_argument("--steps", type=int, default=2000, help="steps timed (after 5 s of replay; default 2000)")
    p.add_argument(
        "--gap-ms",
        type=float,
        default=0.0,
        help="wait this long between steps, as the real-time loop idles (default 0: back to back, warm caches)",
    )
    p.add_argument("--spin", action="store_true", help="busy-wait the --gap-ms instead of sleeping")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="also write the figures to FILE")
    args = p.parse_args(argv)
    r = measure(args.armed, args.steps, args.gap_ms / 1e3, args.spin)
    load = " ".join(f"{v:.2f}" for v in os.getloadavg())
    gap = f"{args.gap_ms:g} ms{' spun' if args.spin else ''}"
    print(f"{'armed' if r['armed'] else 'disarmed'}, {r['steps']} steps (load {load}, gap {gap}): the whole pass "
          f"p10 {r['pass_p10_us']:.0f} us, p50 {r['pass_p50_us']:.0f} us, mean {r['pass_mean_us']:.0f} us")  # fmt: skip
    for q, v in r["parts"].items():
        print(f"  {q:38s} {v['calls_per_step']:5.2f} calls/step  {v['us_per_step']:7.1f} us/step")
    if args.json is not None:
        args.json.write_text(json.dumps({**r, "load": load}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
