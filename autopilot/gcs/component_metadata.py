"""Component metadata as QGroundControl fetches it (MAVLink "Component Metadata Protocol"): the GCS asks for
COMPONENT_METADATA (MAV_CMD_REQUEST_MESSAGE 397), which names the *general* metadata file by an `mftp://` URI and
its CRC; it downloads that file over MAVLink FTP and from its `metadataTypes` the parameter metadata file.

Served files (read-only, in memory, built once at start):
- `general.json` (COMP_METADATA_TYPE_GENERAL, schema version 1): vendor, model, firmware version, and one
  metadata type, COMP_METADATA_TYPE_PARAMETER → `mftp:///parameters.json` with its CRC;
- `parameters.json`: autopilot/data/parameters.json, already in QGC's parameter schema (version 1), generated
  from the parameter table by `python -m autopilot.gcs.param_metadata`.

The CRCs are MAVLink's CRC-32 (reflected 0xEDB88320, initial 0, no final xor: PX4's generator and QGC's
`QGC::crc32`); QGC uses them to cache a file it has already downloaded.
"""

from __future__ import annotations

import json
import zlib
from dataclasses import dataclass
from importlib import resources

from messages import mav
from messages.mav import Message

COMP_METADATA_TYPE_GENERAL, COMP_METADATA_TYPE_PARAMETER = 0, 1
GENERAL_FILE, PARAMETER_FILE = "general.json", "parameters.json"
URI_PREFIX = "mftp:///"  # the autopilot component's own FTP server, absolute path
VENDOR, MODEL = "REMUS 100 autopilot", "LPV-MPC"


def mavlink_crc32(data: bytes) -> int:
    """MAVLink's CRC-32 of `data` (zlib's polynomial without its initial and final inversion)."""
    return zlib.crc32(data, 0xFFFFFFFF) ^ 0xFFFFFFFF


def parameter_file() -> bytes:
    """The shipped parameter metadata (QGC parameter schema), byte for byte."""
    return (resources.files("autopilot") / "data" / PARAMETER_FILE).read_bytes()


def general_file(parameters: bytes, firmware_version: str) -> bytes:
    """The general metadata document naming the parameter file at `mftp:///parameters.json` with its CRC."""
    doc = {
        "version": 1,
        "vendorName": VENDOR,
        "modelName": MODEL,
        "firmwareVersion": firmware_version,
        "metadataTypes": [
            {
                "type": COMP_METADATA_TYPE_PARAMETER,
                "uri": URI_PREFIX + PARAMETER_FILE,
                "fileCrc": mavlink_crc32(parameters),
            }
        ],
    }
    return (json.dumps(doc, indent=2) + "\n").encode()


@dataclass(frozen=True)
class ComponentMetadata:
    """The files the FTP server serves and the COMPONENT_METADATA that points at them."""

    files: dict[str, bytes]

    @classmethod
    def build(cls, firmware_version: str) -> ComponentMetadata:
        parameters = parameter_file()
        return cls({GENERAL_FILE: general_file(parameters, firmware_version), PARAMETER_FILE: parameters})

    @property
    def general_crc(self) -> int:
        return mavlink_crc32(self.files[GENERAL_FILE])

    def message(self, time_boot_ms: int) -> Message:
        return mav.message(
            "COMPONENT_METADATA",
            time_boot_ms=time_boot_ms & 0xFFFFFFFF,
            file_crc=self.general_crc,
            uri=URI_PREFIX + GENERAL_FILE,
        )
