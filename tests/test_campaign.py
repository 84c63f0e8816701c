"""Robustness campaigns: reproducible draws, executor-independent results, resume, spec errors."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from sitl.campaign import (
    RESULTS_JSONL,
    CampaignSpec,
    CampaignSpecError,
    SerialExecutor,
    Stability,
    draw,
    finalize,
    load_spec,
    load_table,
    main_campaign,
    parse_spec,
    perturbed_plant,
    run_campaign,
    steady_rate_error,
    verdict,
)
from tests.support.campaigns import EXAMPLE, assert_same_results, small_spec


def test_example_spec_parses() -> None:
    spec = load_spec(EXAMPLE)
    assert spec.runs == 40 and spec.controllers == ("lpv-mpc", "pid")
    assert len(spec.perturb.hydro) == 44 and all(h == 0.2 for _, h in spec.perturb.hydro)
    assert spec.perturb.current_max_m_s == 0.3


def test_draw_is_a_pure_function_of_seed_and_index() -> None:
    spec = load_spec(EXAMPLE)
    assert draw(spec.perturb, spec.seed, 7) == draw(spec.perturb, spec.seed, 7)
    assert draw(spec.perturb, spec.seed, 7) != draw(spec.perturb, spec.seed, 8)
    d = draw(spec.perturb, spec.seed, 3)
    assert all(0.8 <= k <= 1.2 for _, k in d.hydro)
    assert 0.0 <= d.current_speed_m_s <= 0.3
    nominal = spec.scenarios[0]
    assert nominal.duration_s == 80.0
    from autopilot.model.vehicle import load_vehicle

    v = load_vehicle(None)
    p = perturbed_plant(v, d)
    assert p.hydro.X_uu == v.hydro.X_uu * dict(d.hydro)["X_uu"]
    assert p.mass.weight_n - p.mass.buoyancy_n == pytest.approx(v.mass.weight_n - v.mass.buoyancy_n)


def test_resume_redoes_nothing_and_loses_nothing(
    spec_and_reference: tuple[CampaignSpec, dict[str, np.ndarray]], tmp_path: Path
) -> None:
    spec, reference = spec_and_reference
    first = run_campaign(spec, tmp_path, SerialExecutor(), max_runs=3)
    assert (first.done, first.ran_now, first.complete) == (3, 3, False)
    jsonl = tmp_path / RESULTS_JSONL
    with jsonl.open("a") as f:
        f.write('{"key": "0/9/pid", "scen')  # killed in the middle of writing a line
    second = run_campaign(spec, tmp_path, SerialExecutor())
    assert (second.done, second.ran_now, second.complete) == (8, 5, True)
    keys = [json.loads(line)["key"] for line in jsonl.read_text().splitlines()]
    assert len(keys) == len(set(keys)) == 8  # each run exactly once, the torn line gone
    third = run_campaign(spec, tmp_path, SerialExecutor())
    assert third.ran_now == 0 and third.complete
    finalize(spec, tmp_path, figures=False)
    assert_same_results(reference, load_table(tmp_path / "results.npz"))


def test_cli_writes_summary_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_path = small_spec(tmp_path)
    text = spec_path.read_text().replace("runs = 4 ", "runs = 1 ")
    spec_path.write_text(text)
    out = tmp_path / "out"
    assert main_campaign([str(spec_path), "--out", str(out), "--workers", "0", "--quiet"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["controllers"]) == {"lpv-mpc", "pid"}
    for name in ("results.npz", "results.csv", "fig_rmse_box.png", "fig_worst_lpv-mpc.png", "fig_worst_pid.png"):
        assert (out / name).stat().st_size > 0, name
    # a different spec into the same directory is refused
    spec_path.write_text(text.replace("seed = 20240607", "seed = 1"))
    assert main_campaign([str(spec_path), "--out", str(out), "--workers", "0", "--quiet"]) == 2
    assert "different spec" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("edit", "field"),
    [
        (("runs = 40", 'runs = "many"'), "runs"),
        (("default = 0.20", "default = 1.5"), "perturb.hydro.default"),
        (("[perturb.current]", "[perturb.current]\ndirection = 3"), "perturb.current.direction"),
        (('controllers = ["lpv-mpc", "pid"]', 'controllers = ["lqr"]'), "controllers[0]"),
        (("level = [0.0, 1.0]", "level = [1.0, 0.0]"), "perturb.noise.level"),
        (("max_abs_theta_deg = 60.0", "max_abs_theta = 60.0"), "stability.max_abs_theta"),
        (('scenarios = ["paper"]', 'scenarios = ["no-such-scenario"]'), "scenarios[0]"),
        (("# duration_s = 30.0", "duration_s = 0.0"), "duration_s"),  # zero-length runs: every one an exception
        (("max_m_s = 0.3", "max_m_s = 1e300"), "perturb.current.max_m_s"),
        (("theta_deg = 3.0", "theta_deg = 1e6"), "perturb.initial.theta_deg"),
        (("steady_window_s = 1.0", "steady_window_s = 0.0"), "stability.steady_window_s"),
        (("steady_window_s = 1.0", "steady_window_s = 5.0"), "stability.steady_window_s"),
    ],
)
def test_invalid_spec_names_file_and_field(
    edit: tuple[str, str], field: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    text = EXAMPLE.read_text()
    assert edit[0] in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(edit[0], edit[1]))
    with pytest.raises(CampaignSpecError) as info:
        load_spec(bad)
    assert info.value.path == str(bad) and info.value.field_name == field
    assert main_campaign([str(bad), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and field in err
    assert not (tmp_path / "out").exists()


def test_missing_field_and_bad_toml() -> None:
    with pytest.raises(CampaignSpecError, match=r"x\.toml: seed: missing field"):
        parse_spec('name = "a"\nruns = 1\n', "x.toml")
    with pytest.raises(CampaignSpecError, match="not valid TOML"):
        parse_spec("name = ", "x.toml")
    spec = parse_spec('name = "a"\nruns = 1\nseed = 0\n', "x.toml")
    assert dataclasses.asdict(spec.perturb)["hydro"] == ()


def test_stability_catches_a_steady_rate_offset_under_the_rmse_bounds() -> None:
    """A run holding 1.5 deg/s of yaw-rate offset for 8 s is not stable, though its RMSE is within bounds."""
    dt, n = 0.01, 3000
    t = np.arange(n) * dt
    refs = np.zeros((n, 3))
    refs[:, 2] = np.where(t >= 10.0, np.radians(4.0), 0.0)
    states = np.zeros((n, 12))
    states[:, 5] = refs[:, 2] - np.where((t >= 12.0) & (t < 20.0), np.radians(1.5), 0.0)
    states[:, 5] += np.where((t >= 10.0) & (t < 11.0), -np.radians(4.0), 0.0)  # a transient: never steady
    metrics = {"channels": {c: {"rmse": 0.0} for c in "uqr"}}
    s = Stability()
    assert np.degrees(steady_rate_error(refs, states, dt, s)) == pytest.approx(1.5)
    v = verdict(states, metrics, s, refs, dt)
    assert not v["s.stable"] and v["s.reason"] == "steady rate offset"
    states[:, 5] = refs[:, 2] + np.where((t >= 10.0) & (t < 11.0), -np.radians(4.0), 0.0)  # transient only
    assert verdict(states, metrics, s, refs, dt)["s.stable"]


def _turn(rate_deg_s: float) -> str:
    """A 14 s campaign scenario: 1 m/s, a yaw-rate ramp to rate_deg_s held for 11 s."""
    return (
        'name = "turn"\nduration_s = 14.0\n[initial]\nu_m_s = 1.0\n[vehicle]\nballast_n = 0.0\n'
        f"[reference.u_m_s]\noffset = 1.0\n[reference.r_deg_s]\nramps = [{{ t0_s = 1.0, t1_s = 3.0, amplitude = "
        f"{rate_deg_s} }}]\n"
    )


@pytest.mark.parametrize(("rate_deg_s", "stable"), [(9.0, True), (11.0, False)])
def test_a_real_run_holding_a_rate_offset_is_judged_unstable(tmp_path: Path, rate_deg_s: float, stable: bool) -> None:
    """A whole campaign run through run_job on the actuator-model plant: at 1 m/s the rudder's 13.6 deg hold
    about 9.5 deg/s of yaw rate, so an 11 deg/s demand leaves a constant ~1.5 deg/s yaw-rate error for 9 s while
    the RMSE (~1.5 deg/s) stays inside the 3 deg/s bound: the steady-offset test must fail it; 9 deg/s is held."""
    from sitl.campaign.runs import jobs_of, run_job

    (tmp_path / "turn.toml").write_text(_turn(rate_deg_s))
    spec = parse_spec(
        'name = "t"\nseed = 1\nruns = 1\ncontrollers = ["pid"]\nscenarios = ["turn.toml"]\n', str(tmp_path / "c.toml")
    )
    (job,) = jobs_of(spec)
    row = run_job(job)
    assert row["error"] == "" and np.degrees(row["m.channels.r.rmse"]) < spec.stability.rmse_r_max_deg_s
    assert row["s.stable"] is stable
    if not stable:
        assert row["s.reason"] == "steady rate offset" and row["s.steady_rate_error_deg_s"] > 1.2
