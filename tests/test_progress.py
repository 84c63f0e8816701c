"""The progress bar: in place on a terminal, a line per tenth off a terminal when asked, silent otherwise."""

from __future__ import annotations

import io

from sitl.progress import ProgressBar


class _Tty(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_on_a_terminal_the_bar_is_redrawn_in_place_and_ended_by_close() -> None:
    out = _Tty()
    bar = ProgressBar("pid", 200, stream=out)
    for k in range(0, 200, 50):
        bar.update(k)
    bar.close()
    text = out.getvalue()
    assert text.count("\r") == 4 and text.endswith("\n") and text.count("\n") == 1
    assert "pid        [############             ]  50%" in text


def test_off_a_terminal_it_is_silent_unless_asked_then_one_line_per_tenth() -> None:
    quiet = io.StringIO()
    bar = ProgressBar("pid", 100, stream=quiet)
    for _ in range(100):
        bar.advance()
    bar.close()
    assert quiet.getvalue() == ""
    log = io.StringIO()
    bar = ProgressBar("campaign", 20, rate_unit="runs", off_tty=True, stream=log)
    for _ in range(20):
        bar.advance()
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 11 and lines[-1].startswith("campaign   [#########################] 100% 20/20")
    assert lines[-1].endswith("left") and "runs/min" in lines[-1]


def test_a_disabled_or_empty_bar_writes_nothing() -> None:
    for bar in (ProgressBar("x", 10, enabled=False, stream=_Tty()), ProgressBar("x", 0, stream=_Tty())):
        bar.advance()
        bar.close()
        assert isinstance(bar.stream, io.StringIO) and bar.stream.getvalue() == ""
