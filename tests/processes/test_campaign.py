"""Robustness campaigns on worker processes: a local process pool and a local Ray instance give results
identical to the serial run's."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

from sitl.campaign import (
    CampaignSpec,
    Executor,
    PoolExecutor,
    finalize,
    load_table,
    run_campaign,
)
from tests.support.campaigns import assert_same_results


def _table_on(executor: Executor, spec: CampaignSpec, out: Path) -> dict[str, np.ndarray]:
    """The campaign run to completion on `executor` (closed whatever happens), finalized, its table."""
    try:
        assert run_campaign(spec, out, executor).complete
    finally:
        executor.close()
    finalize(spec, out, figures=False)
    return load_table(out / "results.npz")


def test_local_pool_gives_identical_results(
    spec_and_reference: tuple[CampaignSpec, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    spec, reference = spec_and_reference
    assert_same_results(reference, _table_on(PoolExecutor(2), spec, tmp_path))
    assert list(reference["run_index"]) == [0, 0, 1, 1, 2, 2, 3, 3]
    assert list(reference["controller"]) == ["lpv-mpc", "pid"] * 4


@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="optional extra `campaign` (ray) not installed")
def test_ray_gives_identical_results(
    spec_and_reference: tuple[CampaignSpec, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    from sitl.campaign import RayExecutor

    spec, reference = spec_and_reference
    assert_same_results(reference, _table_on(RayExecutor("local", 2), spec, tmp_path))
