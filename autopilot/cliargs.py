"""Command-line input checks shared by the `autopilot` and `sitl` shells: every bad input is one line and exit 2.

The rule (issue 15): a bad argument, file or field never ends in a traceback. argparse types here raise
``argparse.ArgumentTypeError`` (argparse adds "argument --NAME:"), checks made after parsing raise
:class:`InputError` naming the argument, and :class:`OneLineParser` prints argparse's own errors as one line
(no usage block). Only shells import this module: it touches the file system (output paths) and nothing else.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import re
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import NoReturn


def link_open_errors() -> tuple[type[BaseException], ...]:
    """What opening a link raises for a bad address, a port in use or a refused connection: zenoh's ZError too
    once zenoh is imported (only a Zenoh link imports it, and only its opening can raise it)."""
    zenoh = sys.modules.get("zenoh")
    return (OSError, ValueError) if zenoh is None else (OSError, ValueError, zenoh.ZError)


VEHICLE_ID = re.compile(r"[A-Za-z0-9_-]+")
"""One Zenoh key chunk (the transport's own rule, checked before any session opens)."""

_HOST_PORT = ("udpin:", "udpout:", "udpbcast:", "udp:", "tcpin:", "tcp:")
_ZENOH_PROTOCOLS = ("tcp", "udp", "tls", "quic", "ws", "unixsock-stream", "serial")
_ZENOH_HOST_PORT = ("tcp", "udp", "tls", "quic", "ws")
LINK_FORMS = "udpin:HOST:PORT, udpout:HOST:PORT, udp:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, a serial device"


class InputError(ValueError):
    """A bad command-line input found after parsing; the message names the argument, file or field."""


class OneLineParser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are one line on stderr (no usage block) and exit status 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def one_line(exc: BaseException) -> str:
    """The exception's message on one line (multi-line library messages folded)."""
    text = str(exc) or type(exc).__name__
    return " ".join(text.split())


# ------------------------------------------------------------------------------------------------ numbers
def number_type(lo: float = -math.inf, hi: float = math.inf, *, lo_open: bool = False) -> Callable[[str], float]:
    """argparse type: a finite float in [lo, hi] (or (lo, hi] with ``lo_open``); NaN and inf are refused."""
    low = "-inf" if lo == -math.inf else f"{lo:g}"
    want = f"a finite number in {'(' if lo_open else '['}{low}, {hi:g}]"

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            v = math.nan
        if not math.isfinite(v) or v < lo or v > hi or (lo_open and v == lo):
            raise argparse.ArgumentTypeError(f"want {want}, got {text!r}")
        return v

    return parse


finite_float = number_type()


def int_type(lo: int, hi: int) -> Callable[[str], int]:
    """argparse type: a whole number in [lo, hi]."""

    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            n = lo - 1
        if not lo <= n <= hi:
            raise argparse.ArgumentTypeError(f"want a whole number in [{lo}, {hi}], got {text!r}")
        return n

    return parse


sysid = int_type(1, 255)
"""MAVLink system id: 1..255 (0 is the broadcast address, never a vehicle's own id)."""


def vehicle_id(text: str) -> str:
    """argparse type: the Zenoh key namespace remus/<id>, one key chunk of [A-Za-z0-9_-]."""
    if not VEHICLE_ID.fullmatch(text):
        raise argparse.ArgumentTypeError(f"want one key chunk of [A-Za-z0-9_-], got {text!r}")
    return text


# ------------------------------------------------------------------------------------------------ links
def _port(text: str, spec: str) -> None:
    try:
        port = int(text)
    except ValueError:
        port = -1
    if not 1 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{spec!r}: port {text!r} is not a number in [1, 65535]")


def zenoh_endpoint(text: str) -> str:
    """argparse type: a Zenoh locator PROTO/ADDRESS (e.g. tcp/127.0.0.1:7447), HOST:PORT checked for IP ones."""
    proto, sep, addr = text.partition("/")
    if not sep or proto not in _ZENOH_PROTOCOLS or not addr:
        raise argparse.ArgumentTypeError(
            f"want a Zenoh endpoint PROTO/ADDRESS with PROTO one of {', '.join(_ZENOH_PROTOCOLS)}, got {text!r}"
        )
    if proto in _ZENOH_HOST_PORT:
        host, colon, port = addr.partition("#")[0].rpartition(":")
        if not colon or not host:
            raise argparse.ArgumentTypeError(f"want {proto}/HOST:PORT, got {text!r}")
        _port(port, text)
    return text


def link_spec(text: str, *, zenoh_ok: bool = True, bare_udp_port: bool = False) -> str:
    """A connection string: zenoh:ENDPOINT (``zenoh_ok``), one of LINK_FORMS, or ``udp:PORT`` (``bare_udp_port``,
    the autopilot's ground-station form). Raises ArgumentTypeError naming what is wrong."""
    if text.startswith("zenoh:"):
        if not zenoh_ok:
            raise argparse.ArgumentTypeError(f"a Zenoh endpoint is not possible here, got {text!r}")
        zenoh_endpoint(text.removeprefix("zenoh:"))
        return text
    for prefix in _HOST_PORT:
        if text.startswith(prefix):
            host, colon, port = text.removeprefix(prefix).rpartition(":")
            if not colon and bare_udp_port and prefix == "udp:":
                host, port = "127.0.0.1", text.removeprefix(prefix)
            elif not colon or not host:
                raise argparse.ArgumentTypeError(f"want {prefix}HOST:PORT, got {text!r}")
            _port(port, text)
            return text
    if text.startswith("/") or re.fullmatch(r"COM\d+", text):
        device = text.partition(",")[0]
        if not os.path.exists(device):
            raise argparse.ArgumentTypeError(f"no such serial device {device!r}")
        return text
    forms = ("zenoh:ENDPOINT, " if zenoh_ok else "") + ("udp:PORT, " if bare_udp_port else "") + LINK_FORMS
    raise argparse.ArgumentTypeError(f"want one of {forms}; got {text!r}")


def vehicle_link_spec(text: str) -> str:
    """argparse type of a vehicle link (--vehicle, sitl vehicle --link): zenoh:ENDPOINT or a pymavlink string."""
    return link_spec(text)


def gcs_link_spec(text: str) -> str:
    """argparse type of a ground-station link (--mavlink): udp:PORT or a pymavlink string (no Zenoh)."""
    return link_spec(text, zenoh_ok=False, bare_udp_port=True)


def mavlink_spec(text: str) -> str:
    """argparse type of a plain pymavlink connection string (sitl gcs --connect)."""
    return link_spec(text, zenoh_ok=False)


def open_error(arg: str, spec: str, exc: BaseException) -> InputError:
    """The one-line error for a link that would not open (port in use, connection refused, unknown host)."""
    reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else one_line(exc)
    return InputError(f"{arg} {spec}: cannot open: {reason}")


# ------------------------------------------------------------------------------------------------ files
def output_file(text: str) -> Path:
    """argparse type: a file this process may create or append to (checked by opening it for append; a file
    that did not exist is removed again). Refuses a directory, a missing directory and a read-only place."""
    p = Path(text)
    if p.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a directory, want a file")
    existed = p.exists()
    try:
        with p.open("ab"):
            pass
    except OSError as exc:
        raise argparse.ArgumentTypeError(f"cannot write {text}: {exc.strerror or one_line(exc)}") from exc
    if not existed:
        with contextlib.suppress(OSError):
            p.unlink()
    return p


def output_dir(path: Path) -> Path:
    """Create ``path`` (and its parents) if needed and prove it writable; InputError when it is a file, cannot
    be created or is read-only."""
    if path.exists() and not path.is_dir():
        raise InputError(f"{path} is a file, want a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path, prefix=".write-check-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write to directory {path}: {exc.strerror or one_line(exc)}") from exc
    return path
