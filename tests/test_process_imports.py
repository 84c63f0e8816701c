"""The autopilot process imports only what it uses (issue 16): no scipy.stats, no peer QP solver, no CasADi."""

from __future__ import annotations

import subprocess
import sys

from scipy.stats import chi2

from autopilot.estimation.ekf import chi2_quantile
from autopilot.estimation.filterpy_ekf import ExtendedKalmanFilter

_UNUSED = ("scipy.stats", "osqp", "daqp", "casadi", "sitl")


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
