"""Parameter metadata for QGroundControl (autopilot/gcs/param_metadata.py): the shipped file is the generated one,
and it says what the parameter table enforces."""

from __future__ import annotations

import json
from pathlib import Path

from autopilot.gcs.param_metadata import SCHEMA_VERSION, render
from autopilot.manager.params import SPECS

SHIPPED = Path(__file__).resolve().parents[1] / "autopilot" / "data" / "parameters.json"


def test_shipped_metadata_is_generated_from_the_table() -> None:
    assert SHIPPED.read_text() == render(SPECS), "regenerate: python -m autopilot.gcs.param_metadata " + str(SHIPPED)


def test_metadata_matches_the_table() -> None:
    doc = json.loads(render(SPECS))
    assert doc["version"] == SCHEMA_VERSION
    by_name = {p["name"]: p for p in doc["parameters"]}
    assert list(by_name) == [s.name for s in SPECS]
    for s in SPECS:
        p = by_name[s.name]
        assert p["type"] == ("Int32" if s.integer else "Float")
        assert p["min"] == s.lo and p["max"] == s.hi and p["default"] == s.default
        assert p["shortDesc"] and p["group"]
