"""A small robustness campaign for tests, and the comparison of two result tables."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from sitl.campaign import is_timing

EXAMPLE = Path(__file__).resolve().parents[2] / "sitl" / "campaigns" / "mismatch20.toml"


def small_spec(tmp: Path) -> Path:
    """The example spec cut to 4 draws of a 5 s scenario (x 2 controllers = 8 runs)."""
    text = EXAMPLE.read_text().replace("runs = 40 ", "runs = 4 ").replace("# duration_s = 30.0", "duration_s = 5.0")
    path = tmp / "small.toml"
    path.write_text(text)
    return path


def assert_same_results(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    """Bitwise-identical columns, timing columns aside."""
    assert [k for k in a if not is_timing(k)] == [k for k in b if not is_timing(k)]
    for k in a:
        if not is_timing(k):
            assert a[k].dtype == b[k].dtype and a[k].tobytes() == b[k].tobytes(), k
