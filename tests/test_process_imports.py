"""The autopilot process imports only what it uses (issue 16): no scipy.stats or scipy.ndimage (filterpy's other
subpackages), no peer QP solver, no CasADi, no zenoh on MAVLink links, no pymavlink.mavutil for UDP links."""

from __future__ import annotations

import subprocess
import sys

from scipy.stats import chi2

from autopilot.estimation.ekf import chi2_quantile
from autopilot.estimation.filterpy_ekf import ExtendedKalmanFilter

_UNUSED = ("scipy.stats", "scipy.ndimage", "osqp", "daqp", "casadi", "sitl", "zenoh", "pymavlink.mavutil")


def test_the_autopilot_process_does_not_import_what_its_default_configuration_does_not_use() -> None:
    code = (
        "import sys; from autopilot.cli import build_parser; from autopilot.app import Autopilot; "
        f"print(' '.join(m for m in {_UNUSED!r} if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == []


def test_chi2_quantile_is_scipy_stats_chi2_ppf() -> None:
    for p in (0.5, 0.9, 0.99, 0.999, 0.9999, 0.99999):
        for dof in range(1, 7):
            assert chi2_quantile(p, dof) == float(chi2.ppf(p, dof))


def test_the_ekf_class_is_filterpy_s_own_and_its_log_likelihood_still_works() -> None:
    import filterpy.kalman
    import numpy as np

    assert ExtendedKalmanFilter is filterpy.kalman.ExtendedKalmanFilter
    ekf = ExtendedKalmanFilter(dim_x=2, dim_z=1)
    ekf.update(np.array([0.5]), lambda x: np.array([[1.0, 0.0]]), lambda x: x[:1])
    assert np.isfinite(ekf.log_likelihood)  # through the lazily imported filterpy.stats.logpdf


def test_a_process_on_udp_links_loads_neither_zenoh_nor_mavutil() -> None:
    """The links the default deployment opens (GCS udpout, vehicle udpout) as autopilot.cli opens them."""
    code = (
        "import sys; from autopilot.links.vehicle import open_vehicle_link; from messages import mav; "
        "g = mav.Connection('udpout:127.0.0.1:9', 1, 1); "
        "v = open_vehicle_link('udpout:127.0.0.1:9', 'autopilot', 'remus', (1, 1)); v.close(); g.close(); "
        "print(' '.join(m for m in ('zenoh', 'pymavlink.mavutil') if m in sys.modules))"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert done.stdout.split() == []
