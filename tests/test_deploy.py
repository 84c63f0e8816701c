"""Deployment files: systemd units verified by systemd-analyze, Zenoh configs, compose and container files."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

from tests.support.deploy import DEPLOY, UNITS, directives

VENV_BIN = Path(sys.executable).parent


@pytest.mark.parametrize("name", UNITS)
def test_unit_directives(name: str) -> None:
    d = directives(name)
    expected = {
        "Restart": ["on-failure"],
        "DynamicUser": ["yes"],
        "NoNewPrivileges": ["yes"],
        "ProtectSystem": ["strict"],
        "ProtectHome": ["yes"],
        "PrivateTmp": ["yes"],
        "StateDirectory": ["remus"],
        "LogsDirectory": ["remus"],
        "CapabilityBoundingSet": [""],
        "SystemCallArchitectures": ["native"],
    }
    for key, value in expected.items():
        assert d.get(key) == value, key
    assert "@system-service" in d["SystemCallFilter"]
    assert "MemoryDenyWriteExecute" not in d  # numba's JIT needs W+X pages
    families = set(d["RestrictAddressFamilies"][0].split())
    assert {"AF_INET", "AF_INET6", "AF_UNIX"} <= families <= {"AF_INET", "AF_INET6", "AF_UNIX", "AF_NETLINK"}
    assert any("NUMBA_CACHE_DIR=/var/lib/remus/" in e for e in d["Environment"])


def test_autopilot_unit_uses_watchdog_and_env_file() -> None:
    d = directives("remus-autopilot.service")
    assert d["Type"] == ["notify"] and d["WatchdogSec"] and d["NotifyAccess"] == ["main"]
    assert d["EnvironmentFile"] == ["/etc/remus/autopilot.env"]
    assert "AF_NETLINK" not in d["RestrictAddressFamilies"][0]
    exec_start = d["ExecStart"][0]
    for var in ("${AUTOPILOT_MAVLINK}", "${AUTOPILOT_VEHICLE}", "${AUTOPILOT_VEHICLE_FILE}", "$AUTOPILOT_ARGS"):
        assert var in exec_start
    env = (DEPLOY / "systemd" / "autopilot.env.example").read_text()
    for key in ("AUTOPILOT_MAVLINK", "AUTOPILOT_VEHICLE", "AUTOPILOT_VEHICLE_FILE", "AUTOPILOT_SIGNING_KEY"):
        assert re.search(rf"^{key}=", env, re.M), key
    assert re.search(r"^AUTOPILOT_ARGS=.*--realtime", env, re.M)


def test_example_env_arguments_parse() -> None:
    """The example env file's values are accepted by the autopilot's own argument parser."""
    from autopilot.cli import build_parser

    env = dict(
        line.split("=", 1)
        for line in (DEPLOY / "systemd" / "autopilot.env.example").read_text().splitlines()
        if line and not line.startswith("#")
    )
    argv = ["--mavlink", env["AUTOPILOT_MAVLINK"], "--vehicle", env["AUTOPILOT_VEHICLE"]]
    argv += ["--vehicle-file", env["AUTOPILOT_VEHICLE_FILE"], *env["AUTOPILOT_ARGS"].split()]
    args = build_parser().parse_args(argv)
    assert args.realtime and args.controller == "lpv-mpc"


def test_zenoh_configs_load() -> None:
    import zenoh

    peer = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "peer.json5"))
    assert peer.get_json("mode") == '"peer"'
    assert peer.get_json("scouting/multicast/enabled") == "false"
    assert "0.0.0.0" not in peer.get_json("listen/endpoints") and "tcp/" in peer.get_json("listen/endpoints")
    client = zenoh.Config.from_file(str(DEPLOY / "zenoh" / "client.json5"))
    assert client.get_json("mode") == '"client"'
    assert client.get_json("connect/endpoints") == '["tcp/127.0.0.1:7447"]'
    assert client.get_json("scouting/multicast/enabled") == "false"


def test_compose_file() -> None:
    text = (DEPLOY / "compose.yaml").read_text()
    if importlib.util.find_spec("yaml") is not None:
        import yaml

        doc = yaml.safe_load(text)
        services = doc["services"]
        assert set(services) == {"sitl", "autopilot", "zenoh-router"}
        assert services["zenoh-router"]["image"].startswith("eclipse/zenoh")
        assert services["sitl"]["build"]["dockerfile"] == "deploy/Containerfile"
        assert services["sitl"]["entrypoint"] == ["sitl", "vehicle"]
        assert services["autopilot"]["entrypoint"] == ["autopilot"]
        for s in services.values():
            assert list(s["networks"]) == ["remus"]
        assert doc["networks"]["remus"]["driver"] == "bridge"
        sitl_ip = services["sitl"]["networks"]["remus"]["ipv4_address"]
        assert f"zenoh:tcp/{sitl_ip}:7447" in services["autopilot"]["command"]
    else:  # structure check without a YAML parser
        for service in ("sitl", "autopilot", "zenoh-router"):
            assert re.search(rf"^  {service}:$", text, re.M), service
        assert re.search(r"^networks:\n  remus:", text, re.M)
        assert "image: eclipse/zenoh" in text


def test_containerfile() -> None:
    text = (DEPLOY / "Containerfile").read_text()
    assert re.search(r"^FROM python:3\.11-slim", text, re.M)
    assert "-c constraints.txt" in text
    user = re.findall(r"^USER (\S+)", text, re.M)
    assert user and user[-1] not in ("root", "0")
    assert re.search(r"^ENTRYPOINT \[\"autopilot\"\]", text, re.M)


def test_readme_covers_operations() -> None:
    text = (DEPLOY / "README.md").read_text().lower()
    for topic in ("install", "journalctl", "logrotate", "update", "roll back", "watchdog"):
        assert topic in text, topic


def test_compose_waits_for_a_healthy_sitl() -> None:
    yaml = pytest.importorskip("yaml")
    services = yaml.safe_load((DEPLOY / "compose.yaml").read_text())["services"]
    assert services["sitl"]["healthcheck"]["test"][0] == "CMD"
    for name in ("autopilot", "zenoh-router"):
        assert services[name]["depends_on"] == {"sitl": {"condition": "service_healthy"}}
