"""MAVLink 2 signing keys and the rules both ends apply (no I/O but reading the key file)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from messages import mav

SIGNING_ALLOW_UNSIGNED = frozenset({mav.msg_id("HEARTBEAT"), mav.msg_id("RADIO_STATUS")})
"""With a signing key, the only messages accepted unsigned on the GCS link (MAVProxy's default plus HEARTBEAT, so
an unkeyed GCS still sees the vehicle and the vehicle sees it): no command, setpoint or parameter write."""
GCS_LINK_ID, VEHICLE_LINK_ID = 0, 1
"""MAVLink 2 signing link ids of the ground-station and the vehicle link."""
MIN_PASSPHRASE_CHARS = 8


class SigningKeyError(ValueError):
    """A signing key file refused: missing, unreadable, readable by group/others, or too short."""


def load_signing_key(path: str | Path) -> bytes:
    """The 32-byte MAVLink 2 signing key in file `path`.

    A file of exactly 32 bytes is the raw key. Anything else is a passphrase: the first line (UTF-8, line end
    stripped, at least MIN_PASSPHRASE_CHARS characters) hashed with SHA-256, which is what MAVProxy's
    `signing setup <passphrase>` does. The file must not be accessible by group or others (mode & 0o077 == 0).
    Raises SigningKeyError naming the file."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        if mode & 0o077:
            raise SigningKeyError(
                f"signing key file {p} is accessible by group/others (mode {mode & 0o777:03o}): chmod 600 {p}"
            )
        data = p.read_bytes()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: {exc.strerror or exc}") from exc
    if len(data) == 32:
        return data
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise SigningKeyError(f"signing key file {p}: neither 32 raw bytes nor a UTF-8 passphrase line") from exc
    phrase = lines[0] if lines else ""
    if len(phrase) < MIN_PASSPHRASE_CHARS:
        raise SigningKeyError(
            f"signing key file {p}: too short ({len(data)} bytes): need 32 raw bytes or a passphrase of at "
            f"least {MIN_PASSPHRASE_CHARS} characters"
        )
    return hashlib.sha256(phrase.encode("utf-8")).digest()
