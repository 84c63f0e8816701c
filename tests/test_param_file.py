"""Parameters persisted across restarts (autopilot/manager/param_file.py): exact round trips, atomic writes,
and a bad file refused whole with the reason."""

from __future__ import annotations

from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from autopilot.control.factory import params_check
from autopilot.manager.param_file import (
    ParamFileError,
    apply_params,
    format_params,
    load_params,
    parse_params,
    save_params,
)
from autopilot.manager.params import ParamTable
from autopilot.model.vehicle import load_vehicle

VEHICLE = load_vehicle()


def _table() -> ParamTable:
    return ParamTable(check=params_check(VEHICLE))


@given(st.floats(1e-3, 1e6), st.integers(1, 50), st.floats(0.1, 60.0))
def test_round_trip_is_exact(q_u: float, n: int, timeout: float) -> None:
    t = apply_params(_table(), [("MPC_Q_U", q_u), ("MPC_N", float(n)), ("FS_SP_TIMEOUT", timeout)])
    back = apply_params(_table(), parse_params(format_params(t)))
    assert {k: back[k] for k in back.names} == {k: t[k] for k in t.names}


def test_save_is_atomic_and_load_applies(tmp_path: Path) -> None:
    path = tmp_path / "params.parm"
    t = apply_params(_table(), [("MPC_N", 12.0)])
    save_params(path, _table())
    save_params(path, t)  # over an existing file
    assert [p.name for p in tmp_path.iterdir()] == ["params.parm"]  # no temporary left behind
    assert load_params(path, _table())["MPC_N"] == 12.0


def test_missing_file_is_the_first_boot(tmp_path: Path) -> None:
    t = _table()
    assert load_params(tmp_path / "none.parm", t) is t


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("MPC_N 12\nMPC_N 13\n", "appears twice"),
        ("MPC_N twelve\n", "not a number"),
        ("MPC_N nan\n", "not finite"),
        ("MPC_N\n", "expected 'NAME VALUE'"),
        ("NO_SUCH 1\n", "unknown parameter NO_SUCH"),
        ("MPC_N 500\n", "out of range"),
        ("MPC_N 2.5\n", "must be an integer"),
    ],
)
def test_bad_file_is_refused_whole_with_the_reason(tmp_path: Path, text: str, reason: str) -> None:
    path = tmp_path / "bad.parm"
    path.write_text("# comment\nMPC_Q_U 3.0\n" + text)
    t = _table()
    with pytest.raises(ParamFileError, match=reason) as e:
        load_params(path, t)
    assert str(path) in str(e.value)
    assert t["MPC_Q_U"] != 3.0  # nothing applied


def test_comma_separated_exports_are_read() -> None:
    assert parse_params("MPC_N,12\n\n# x\nMPC_Q_U, 2.5 # trailing\n") == [("MPC_N", 12.0), ("MPC_Q_U", 2.5)]
