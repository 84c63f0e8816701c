"""Deployment files checked by other programs: systemd-analyze verify and security on the units, bash -n on the
install script."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.support.deploy import DEPLOY, UNITS, directives

VENV_BIN = Path(sys.executable).parent


def _systemd_analyze() -> str:
    """systemd-analyze, installed with apt-get when missing (CI runs as root on Debian): never a skip."""
    found = shutil.which("systemd-analyze")
    if found:
        return found
    if os.geteuid() != 0 or shutil.which("apt-get") is None:
        pytest.fail("systemd-analyze is missing and cannot be installed here (needs root and apt-get)")
    env = dict(os.environ, DEBIAN_FRONTEND="noninteractive")
    install = ["apt-get", "install", "-y", "-q", "--no-install-recommends", "systemd"]
    if subprocess.run(install, env=env, capture_output=True, check=False).returncode != 0:
        subprocess.run(["apt-get", "update", "-q"], env=env, capture_output=True, check=True)
        subprocess.run(install, env=env, capture_output=True, check=True)
    found = shutil.which("systemd-analyze")
    assert found, "apt-get install systemd did not provide systemd-analyze"
    return found


def _unit_copies(tmp: Path) -> list[Path]:
    """The units with ExecStart and EnvironmentFile pointing at files that exist here."""
    (tmp / "autopilot.env").write_text((DEPLOY / "systemd" / "autopilot.env.example").read_text())
    (tmp / "sitl.env").write_text((DEPLOY / "systemd" / "sitl.env.example").read_text())
    out = []
    for name in UNITS:
        text = (DEPLOY / "systemd" / name).read_text()
        assert "/opt/remus/current/bin/" in text
        text = text.replace("/opt/remus/current/bin/", f"{VENV_BIN}/").replace("/etc/remus/", f"{tmp}/")
        path = tmp / name
        path.write_text(text)
        out.append(path)
    return out


def test_units_pass_systemd_analyze_verify(tmp_path: Path) -> None:
    assert (VENV_BIN / "autopilot").exists() and (VENV_BIN / "sitl").exists()
    units = _unit_copies(tmp_path)
    r = subprocess.run(
        [_systemd_analyze(), "verify", *map(str, units)], capture_output=True, text=True, check=False, timeout=60
    )
    assert r.returncode == 0, r.stderr
    assert r.stderr.strip() == "", r.stderr  # unknown keys and bad values are only warnings: none allowed


def test_units_are_hardened(tmp_path: Path) -> None:
    analyze = _systemd_analyze()
    for unit in _unit_copies(tmp_path):
        r = subprocess.run(
            [analyze, "security", "--offline=yes", str(unit)], capture_output=True, text=True, check=False, timeout=60
        )
        m = re.search(r"Overall exposure level for \S+: (\d+\.\d+)", r.stdout + r.stderr)
        assert m, r.stdout + r.stderr
        assert float(m.group(1)) <= 2.5, f"{unit.name}: exposure {m.group(1)}"


def test_install_script_is_valid_bash() -> None:
    script = DEPLOY / "systemd" / "install.sh"
    assert os.access(script, os.X_OK)
    subprocess.run(["bash", "-n", str(script)], check=True, timeout=30)
    text = script.read_text()
    assert '-c "$REPO/constraints.txt"' in text and "systemctl enable" in text


def test_signing_key_is_wired_end_to_end(tmp_path: Path) -> None:
    """The env file names the key file, the unit loads /etc/remus/signing.key as a credential and passes it,
    and install.sh's key step creates a mode-600 passphrase file the autopilot accepts (and keeps an existing one)."""
    from autopilot.links.signing import load_signing_key

    d = directives("remus-autopilot.service")
    assert d["LoadCredential"] == ["signing.key:/etc/remus/signing.key"]
    assert "--signing-key ${AUTOPILOT_SIGNING_KEY}" in d["ExecStart"][0]
    env = (DEPLOY / "systemd" / "autopilot.env.example").read_text()
    assert re.search(r"^AUTOPILOT_SIGNING_KEY=/run/credentials/remus-autopilot\.service/signing\.key$", env, re.M)
    script = (DEPLOY / "systemd" / "install.sh").read_text()
    m = re.search(
        r"^if \[\[ ! -e /etc/remus/signing\.key \]\].*?^chmod 0600 /etc/remus/signing\.key$", script, re.M | re.S
    )
    assert m, "install.sh has no signing-key step"
    step = m.group(0).replace("/etc/remus/", f"{tmp_path}/")
    keys = []
    for _ in range(2):  # the second run keeps the key
        subprocess.run(["bash", "-euo", "pipefail", "-c", step], check=True, capture_output=True, timeout=30)
        keys.append((tmp_path / "signing.key").read_bytes())
    key_file = tmp_path / "signing.key"
    assert keys[0] == keys[1]
    assert key_file.stat().st_mode & 0o777 == 0o600
    assert len(load_signing_key(key_file)) == 32


def test_container_healthcheck_judges_the_health_file(tmp_path: Path) -> None:
    """The image's HEALTHCHECK command, run here: healthy while the file is fresh, not when stale or missing."""
    import json

    text = (DEPLOY / "Containerfile").read_text()
    assert re.search(r"^\s+REMUS_HEALTH_FILE=/var/lib/remus/alive", text, re.M)
    m = re.search(r"^HEALTHCHECK .*\\\n\s+CMD (\[.*\])$", text, re.M)
    assert m, "no HEALTHCHECK"
    cmd = json.loads(m.group(1))
    health = tmp_path / "alive"
    env = dict(os.environ, REMUS_HEALTH_FILE=str(health))

    def run() -> int:
        return subprocess.run(cmd, env=env, check=False, timeout=30).returncode

    assert run() == 1
    health.touch()
    assert run() == 0
    old = health.stat().st_mtime - 30
    os.utime(health, (old, old))
    assert run() == 1
