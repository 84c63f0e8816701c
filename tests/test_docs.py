"""The documents that name tests: docs/reliability.md's table names tests that exist, and every fault, fuzz and
signing test is in it."""

from __future__ import annotations

import re
from pathlib import Path


def test_reliability_table_names_existing_tests() -> None:
    root = Path(__file__).resolve().parents[1]
    doc = (root / "docs" / "reliability.md").read_text()
    named = re.findall(r"`(tests/[\w/]+\.py)::(\w+)`", doc)
    assert len(named) >= 20
    for path, name in named:
        source = (root / path).read_text()
        assert re.search(rf"^def {name}\(", source, re.MULTILINE), f"{path}::{name} named in docs/reliability.md"
    # And every fault/fuzz/signing test is in the table.
    for path in (
        "tests/processes/test_faults.py",
        "tests/test_fuzz.py",
        "tests/processes/test_fuzz.py",
        "tests/test_signing.py",
        "tests/processes/test_signing.py",
    ):
        for name in re.findall(r"^def (test_\w+)\(", (root / path).read_text(), re.MULTILINE):
            if name != "test_reliability_table_names_existing_tests":
                assert (path, name) in named, f"{path}::{name} missing from docs/reliability.md"
