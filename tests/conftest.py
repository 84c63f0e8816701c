"""Shared test settings and fixtures (test doubles and rigs are in tests/support/)."""

from __future__ import annotations

import os
import socket
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

from messages import mav
from sitl.campaign import CampaignSpec, SerialExecutor, finalize, load_spec, load_table, run_campaign
from tests.support import free_port
from tests.support.campaigns import small_spec

# Processes the tests start get one BLAS thread, as the deployment's units and run_processes give them.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

# Timing is never asserted in tests (benchmarks measure it); numba compiles on first call.
settings.register_profile("project", deadline=None)
settings.load_profile("project")


@pytest.fixture
def udp_pair(tmp_path: Path) -> Iterator[tuple[mav.Connection, mav.Connection]]:
    """(gcs listening on udpin, autopilot sending with udpout and a tlog in tmp_path); both closed whatever
    happens."""
    port = free_port()
    gcs = mav.Connection(f"udpin:127.0.0.1:{port}", 255, 190)
    try:
        autopilot = mav.Connection(f"udpout:127.0.0.1:{port}", 1, 1, tlog_path=tmp_path / "ap.tlog")
        try:
            yield gcs, autopilot
        finally:
            autopilot.close()
    finally:
        gcs.close()


@pytest.fixture
def systemd_socket(tmp_path: Path) -> Iterator[tuple[socket.socket, str]]:
    """A bound AF_UNIX datagram socket standing in for systemd's NOTIFY_SOCKET, and its path."""
    path = str(tmp_path / "notify.sock")
    s = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    s.bind(path)
    s.settimeout(5.0)
    try:
        yield s, path
    finally:
        s.close()


@pytest.fixture(scope="module")
def spec_and_reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[CampaignSpec, dict[str, np.ndarray]]:
    """An uninterrupted campaign run serially in this process: the reference table."""
    tmp = tmp_path_factory.mktemp("campaign")
    spec = load_spec(small_spec(tmp))
    assert spec.runs == 4 and spec.scenarios[0].duration_s == 5.0
    outcome = run_campaign(spec, tmp / "serial", SerialExecutor())
    assert outcome.complete and outcome.ran_now == 8
    finalize(spec, tmp / "serial", figures=False)
    return spec, load_table(tmp / "serial" / "results.npz")
