"""StreamSchedule's quiet window (issue 16: telemetry_due returns at once between due times) changes no answer."""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st

from autopilot.gcs.streams import StreamSchedule

# Steps of the caller's clock (s): mostly forward by a loop pass, sometimes a jump back (a vehicle restart).
_STEPS = st.lists(st.one_of(st.floats(0.0, 0.05), st.floats(-30.0, 0.0), st.floats(0.0, 3.0)), max_size=300)


@given(_STEPS, st.lists(st.tuples(st.integers(0, 299), st.sampled_from([0.0, -1.0, 5e3, 2e5, 1e6]))))
@settings(max_examples=60, deadline=None)
def test_quiet_window_gives_the_same_streams_as_asking_every_slot(steps: list[float], changes: list) -> None:
    fast, slow = StreamSchedule(), StreamSchedule()
    names = [n for n in ("ATTITUDE", "SYS_STATUS", "REMUS_MPC_STATUS") if n in fast]
    when = dict(changes)
    now = 100.0
    for i, step in enumerate(steps):
        now = max(now + step, 0.0)
        if i in when:
            for s in (fast, slow):
                s.set_interval(names[i % len(names)], when[i])
        slow._quiet_from = float("inf")  # the reference asks every slot every time
        assert fast.telemetry_due(now) == slow.telemetry_due(now)
