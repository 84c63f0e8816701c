"""The evaluation set and `sitl evaluate`: scenarios kept apart from tuning, no overrides, one table."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from sitl.evaluate import EVALUATION, REPRODUCTION, TUNING, Row, format_table
from sitl.scenario import builtin_names, load_scenario


def test_evaluation_tuning_and_reproduction_are_disjoint_built_ins() -> None:
    names = set(builtin_names())
    assert set(EVALUATION) <= names and set(TUNING) <= names and set(REPRODUCTION) <= names
    assert not set(EVALUATION) & set(TUNING) and not set(REPRODUCTION) & (set(EVALUATION) | set(TUNING))
    assert "paper" in EVALUATION and len(EVALUATION) >= 5


def test_no_evaluation_scenario_carries_controller_overrides() -> None:
    for name in EVALUATION:
        assert load_scenario(name).controller == {}, name


def test_evaluation_set_spans_currents_ballast_and_speeds() -> None:
    scs = [load_scenario(n) for n in EVALUATION]
    currents = [math.hypot(*s.current_ned_m_s[:2]) for s in scs]
    directions = {
        round(math.degrees(math.atan2(s.current_ned_m_s[1], s.current_ned_m_s[0])))
        for s in scs
        if any(s.current_ned_m_s)
    }
    ballasts = [s.ballast_n or 0.0 for s in scs]
    t = np.arange(0.0, 80.0, 0.1)
    speeds = np.concatenate([s.references(t[t < s.duration_s])[:, 0] for s in scs])
    assert min(currents) == 0.0 and max(currents) >= 0.3 - 1e-3 and len(directions) >= 3
    assert min(ballasts) <= -5.0 and max(ballasts) >= 5.0
    assert speeds.min() <= 0.8 and speeds.max() >= 2.2


def test_table1_reproduction_is_the_paper_scenario_with_table1_weights() -> None:
    paper, t1 = load_scenario("paper"), load_scenario("paper_table1")
    same = ("duration_s", "seed", "u_ref", "q_ref", "r_ref", "x0", "current_ned_m_s", "ballast_n")
    assert all(getattr(paper, f) == getattr(t1, f) for f in same)
    mpc = t1.controller["mpc"]
    assert (mpc["horizon"], mpc["Q"], mpc["S"], mpc["R"]) == (10, [0.1, 2.0, 0.2], [5.0, 10.0, 1.0], [0.1, 0.1, 0.1])
    assert np.allclose(mpc["du_max"], [math.radians(1.6), math.radians(1.6), 0.48])


def test_table_counts_the_targets_met() -> None:
    good = Row("a", "in-process", "nominal", (0.01, 0.02), (0.1, 0.2), (0.1, 0.2), (10.0, 20.0), (0, 0), (0, 0))
    bad = dataclasses.replace(good, scenario="b", rmse_q_deg_s=(0.2, 0.2), fin_travel_deg=(30.0, 20.0))
    assert good.met() == {"u": True, "q": True, "r": True, "travel": True}
    assert bad.met() == {"u": True, "q": False, "r": True, "travel": False}
    text = format_table([good, bad])
    assert "q 1/2" in text and "travel 1/2" in text and "all four: 1/2" in text
