"""The control loop comes first: a few seconds of each input flood of scripts/floods.py (fuzz, PARAM_SET of MPC_N
at 2 000/s, setpoints at 10 kHz) against a real-time pair. Behaviour with a generous margin, not the 99 % figure
(that is the script's, on a quiet machine): the SITL kept getting fresh commands, (almost) never went to its
actuator timeout, the estimator stayed healthy, and the autopilot still answers afterwards."""

from __future__ import annotations

from pathlib import Path

from messages import mav
from sitl.procrun import free_port, stop_process
from sitl.setpoints import command
from tests.support.floods import flood, fly_nominal, sitl_counts
from tests.support.gcs import RawGcs, arm
from tests.support.procs import realtime_pair

ATTACK_S = {"params": 2.0, "setpoints": 4.0, "fuzz": 2.0}
"""Seconds of each attack; the setpoints long enough for the fin monitor to alarm (2 s settle + 2 s over)."""


def test_the_loop_keeps_commanding_through_every_flood(tmp_path: Path) -> None:
    gcs_port, sitl_port = free_port(), free_port()
    gcs = RawGcs(gcs_port)
    try:
        with realtime_pair(tmp_path, gcs_port, sitl_port, sitl_port, 90.0, sitl_args=["--debug-events"]) as procs:
            arm(gcs, 60.0)
            gcs.send(command(mav.MAV_CMD_DO_CHANGE_SPEED, 1.0, 1.5, -1.0))
            fly_nominal(gcs, 2.0)
            gcs.texts.clear()
            sent = {kind: flood(gcs, kind, seconds).frames_sent for kind, seconds in ATTACK_S.items()}
            gcs.poll(0.3)
            texts = list(gcs.texts)
            beat = gcs.wait(lambda m: mav.msg_type(m) == "HEARTBEAT", 5.0)
            assert beat is not None and procs["autopilot"].poll() is None  # alive and answering
            assert stop_process(procs["sitl"]) == 0
            counts = sitl_counts((tmp_path / "sitl.err").read_text())
    finally:
        gcs.close()
    assert counts is not None
    assert all(n > 200 * ATTACK_S[kind] for kind, n in sent.items()), sent  # the attacks ran (Python senders)
    assert counts.actuator_timeouts <= 2, counts  # (almost) never 0.25 s without a fresh command
    assert counts.fresh_fraction > 0.6, counts  # generous: the 2 shared cores may be loaded many times over
    assert not any("failsafe: estimator" in t for t in texts), texts
    assert not any("not responding" in t for t in texts), texts  # no false fin alarm under the setpoint flood
    print(
        f"floods {sent} frames over {ATTACK_S} s: {100 * counts.fresh_fraction:.1f} % of {counts.steps} steps fresh, "
        f"{counts.actuator_timeouts} actuator timeouts"
    )
