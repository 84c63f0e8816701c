"""Signing keys and key files for tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

KEY = bytes(range(32))
"""A raw 32-byte MAVLink signing key."""
PASSPHRASE = "correct horse battery staple"
PASSPHRASE_KEY = hashlib.sha256(PASSPHRASE.encode()).digest()
"""The key a passphrase key file holding PASSPHRASE stands for (sha256, as MAVProxy's `signing setup`)."""


def key_file(tmp_path: Path, data: bytes, mode: int = 0o600, name: str = "key") -> Path:
    """A key file in `tmp_path` holding `data`, with permissions `mode`."""
    p = tmp_path / name
    p.write_bytes(data)
    p.chmod(mode)
    return p
