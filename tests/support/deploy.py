"""The deployment files under deploy/, as the deployment tests read them."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
DEPLOY = ROOT / "deploy"
UNITS = ("remus-autopilot.service", "remus-sitl.service")


def directives(name: str) -> dict[str, list[str]]:
    """The `Key=value` lines of systemd unit `name` (comments and section headers aside), values per key."""
    d: dict[str, list[str]] = {}
    for line in (DEPLOY / "systemd" / name).read_text().splitlines():
        if line and not line.startswith(("#", "[")):
            key, _, value = line.partition("=")
            d.setdefault(key, []).append(value)
    return d
