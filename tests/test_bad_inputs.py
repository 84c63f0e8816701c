"""Every bad input to the command lines is one line on stderr and exit status 2, naming the argument, file or
field (issue 15). Parse and file errors run the CLI's main in this process; errors that need a link to open
(ports in use, refused connections) run the real process, since the shells block SIGTERM before opening links."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest

from autopilot.cli import main as autopilot_main
from sitl.campaign import main_campaign
from sitl.cli import main as sitl_main
from sitl.gcs import main_gcs
from sitl.vehicle_sim import main_vehicle

Main = Callable[[list[str]], int]

NOT_UTF8 = b'name = "x"\n# \xff\xfe caf\xe9\n'
GOOD_SCENARIO = 'name = "s"\nduration_s = 1.0\n[reference.u_m_s]\noffset = 1.0\n'


def one_error_line(main: Main, argv: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """Run main(argv); assert exit status 2 and exactly one stderr line, and return it."""
    try:
        rc = main(argv)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert rc == 2, err
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


@pytest.fixture
def files(tmp_path: Path) -> dict[str, str]:
    """Paths of bad files, by name."""
    (tmp_path / "not_utf8.toml").write_bytes(NOT_UTF8)
    (tmp_path / "not_toml.toml").write_text("this is = = not toml\n")
    (tmp_path / "good.toml").write_text(GOOD_SCENARIO)
    nominal = (Path(__file__).parent.parent / "autopilot" / "data" / "remus100.toml").read_text()
    assert "mass_kg = 30.48" in nominal
    (tmp_path / "bad_vehicle.toml").write_text(nominal.replace("mass_kg = 30.48", "mass_kg = -3.0"))
    (tmp_path / "bad_vehicle_ref.toml").write_text(f'{GOOD_SCENARIO}[vehicle]\nfile = "{tmp_path / "nosuch.toml"}"\n')
    campaign = 'name = "c"\nseed = 1\nruns = 1\nscenarios = ["bad_vehicle_ref.toml"]\n'
    (tmp_path / "campaign.toml").write_text(campaign)
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "a_dir").mkdir()
    return {
        "missing": str(tmp_path / "nosuch.toml"),
        "not_utf8": str(tmp_path / "not_utf8.toml"),
        "not_toml": str(tmp_path / "not_toml.toml"),
        "good": str(tmp_path / "good.toml"),
        "bad_vehicle": str(tmp_path / "bad_vehicle.toml"),
        "bad_vehicle_ref": str(tmp_path / "bad_vehicle_ref.toml"),
        "campaign_bad_vehicle": str(tmp_path / "campaign.toml"),
        "dir": str(tmp_path / "a_dir"),
        "file": str(tmp_path / "a_file"),
        "no_parent": str(tmp_path / "nosuch" / "out.csv"),
        "under_file": str(tmp_path / "a_file" / "out.csv"),
        "read_only": "/proc/version",  # refused even to root (chmod is not)
        "tmp": str(tmp_path),
    }


AUTOPILOT_ARGS = [
    (["--mavlink", "bogus"], "--mavlink"),
    (["--mavlink", "udp:notaport"], "--mavlink"),
    (["--mavlink", "udp:99999"], "--mavlink"),
    (["--mavlink", "udpout:"], "--mavlink"),
    (["--mavlink", "zenoh:tcp/127.0.0.1:7447"], "--mavlink"),
    (["--vehicle", "bogus:thing"], "--vehicle"),
    (["--vehicle", "zenoh:notanendpoint"], "--vehicle"),
    (["--vehicle", "zenoh:tcp/127.0.0.1:0"], "--vehicle"),
    (["--vehicle", "udpout:127.0.0.1"], "--vehicle"),
    (["--vehicle", "/dev/nosuch-serial"], "--vehicle"),
    (["--vehicle-id", "a/b"], "--vehicle-id"),
    (["--sysid", "300"], "--sysid"),
    (["--sysid", "0"], "--sysid"),
    (["--sysid", "one"], "--sysid"),
    (["--ballast-n", "nan"], "--ballast-n"),
    (["--ballast-n", "1e300"], "--ballast-n"),
    (["--debug-vehicle-listen", "nowhere"], "--debug-vehicle-listen"),
    (["--controller", "nmpc"], "--controller"),
]


VEHICLE_ARGS = [
    (["--duration", "nan"], "--duration"),
    (["--duration", "-5"], "--duration"),
    (["--duration", "0"], "--duration"),
    (["--duration", "1e300"], "--duration"),
    (["--noise-scale", "nan"], "--noise-scale"),
    (["--noise-scale", "-1"], "--noise-scale"),
    (["--dvl-outage", "5", "2"], "--dvl-outage"),
    (["--dvl-outage", "nan", "2"], "--dvl-outage"),
    (["--scenario", "nosuch"], "nosuch"),
    (["--seed", "-1"], "--seed"),
    (["--resend-s", "0"], "--resend-s"),
    (["--stuck-fin", "rudder:nan:0"], "--stuck-fin"),
    (["--link", "bogus"], "--link"),
    (["--link", "udpin:127.0.0.1:70000"], "--link"),
    (["--vehicle-id", "*"], "--vehicle-id"),
]


SITL_ARGS = [
    (["run", "--scenario", "{not_utf8}"], "not UTF-8"),
    (["run", "--scenario", "nosuch"], "nosuch"),
    (["run", "--scenario", "{good}", "--out", "{file}"], "a_file"),
    (["run", "--scenario", "{good}", "--out", "{under_file}"], "a_file"),
    (["run", "--scenario", "{good}", "--out", "/proc/nosuch-dir"], "/proc/nosuch-dir"),
    (["run", "--noise-scale", "nan"], "--noise-scale"),
    (["run", "--noise-scale", "-1"], "--noise-scale"),
    (["run", "--controller", "lqr"], "--controller"),
    (["validate", "--vehicle", "{not_utf8}"], "not UTF-8"),
    # issue 12: the plant a run flies (--plant-file), the vehicle file a scenario names, through each command
    (["run", "--in-process", "--scenario", "{good}", "--plant-file", "{missing}"], "nosuch.toml: cannot read"),
    (["run", "--in-process", "--scenario", "{good}", "--plant-file", "{not_utf8}"], "not UTF-8"),
    (["run", "--in-process", "--scenario", "{good}", "--plant-file", "{bad_vehicle}"], "mass.mass_kg"),
    (["run", "--scenario", "{good}", "--plant-file", "{bad_vehicle}"], "bad_vehicle.toml: mass.mass_kg"),
    (["run", "--in-process", "--scenario", "{bad_vehicle_ref}"], "bad_vehicle_ref.toml: vehicle.file: "),
    (["evaluate", "--plant-file", "{bad_vehicle}"], "bad_vehicle.toml: mass.mass_kg"),
    (["evaluate", "--plant-file", "{dir}"], "a_dir"),
    (["evaluate", "--scenarios", "{bad_vehicle_ref}"], "bad_vehicle_ref.toml: vehicle.file: "),
    (["evaluate", "--scenarios", "{not_toml}"], "not valid TOML"),
    (["nosuch"], "nosuch"),
]


GCS_ARGS = [
    (["--connect", "bogus"], "--connect"),
    (["--connect", "udpin:127.0.0.1:notaport"], "--connect"),
    (["--speed", "nan"], "--speed"),
    (["--rates", "1", "inf"], "--rates"),
    (["--timeout", "0"], "--timeout"),
    (["--duration", "-1"], "--duration"),
    (["--tlog", "{dir}"], "--tlog"),
    (["--param-set", "MPC_N", "nan"], "--param-set"),
    (["--scenario", "{not_utf8}"], "not UTF-8"),
]


CAMPAIGN_ARGS = [
    (["{missing}"], "nosuch.toml"),
    (["{not_utf8}"], "not UTF-8"),
    (["{good}", "--workers", "-1"], "--workers"),
    (["{good}", "--runs", "0"], "--runs"),
    (["{campaign_bad_vehicle}"], "campaign.toml: scenarios[0]: "),  # ... bad_vehicle_ref.toml: vehicle.file: ...
]


MAINS: dict[str, Main] = {
    "autopilot": autopilot_main,
    "sitl vehicle": main_vehicle,
    "sitl": sitl_main,
    "sitl gcs": main_gcs,
    "sitl campaign": main_campaign,
}
"""The command lines whose bad arguments and files are tabled here, by the name their errors start with."""
ERROR_START = {name: f"{name}: error:" for name in ("autopilot", "sitl vehicle", "sitl gcs")}
"""How each one's error line starts; for `sitl` and `sitl campaign` only their name is checked."""
BAD_ARGS = [("autopilot", argv, needle) for argv, needle in AUTOPILOT_ARGS]
BAD_ARGS += [("sitl vehicle", argv, needle) for argv, needle in VEHICLE_ARGS]
BAD_ARGS += [("sitl", argv, needle) for argv, needle in SITL_ARGS]
BAD_ARGS += [("sitl gcs", argv, needle) for argv, needle in GCS_ARGS]
BAD_ARGS += [("sitl campaign", argv, needle) for argv, needle in CAMPAIGN_ARGS]


@pytest.mark.parametrize(("prog", "argv", "needle"), BAD_ARGS, ids=[f"{p}: {' '.join(a)}" for p, a, _ in BAD_ARGS])
def test_bad_argument(
    prog: str, argv: list[str], needle: str, files: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    """`{name}` in an argument is the path of that bad file (the `files` fixture)."""
    line = one_error_line(MAINS[prog], [a.format(**files) for a in argv], capsys)
    assert line.startswith(ERROR_START.get(prog, prog)) and needle in line


BAD_FILES = [
    ("autopilot", "--vehicle-file", "missing", "nosuch.toml"),
    ("autopilot", "--vehicle-file", "not_utf8", "not UTF-8"),
    ("autopilot", "--vehicle-file", "not_toml", "not_toml.toml"),
    ("autopilot", "--vehicle-file", "dir", "a_dir"),
    ("autopilot", "--log", "dir", "--log"),
    ("autopilot", "--log", "no_parent", "--log"),
    ("autopilot", "--log", "under_file", "--log"),
    ("autopilot", "--log", "read_only", "--log"),
    ("autopilot", "--signing-key", "missing", "nosuch.toml"),
    ("sitl vehicle", "--vehicle-file", "missing", "nosuch.toml"),
    ("sitl vehicle", "--vehicle-file", "not_utf8", "not UTF-8"),
    ("sitl vehicle", "--scenario", "not_utf8", "not UTF-8"),
    ("sitl vehicle", "--scenario", "not_toml", "not valid TOML"),
    ("sitl vehicle", "--log", "dir", "--log"),
    ("sitl vehicle", "--log", "read_only", "--log"),
    ("sitl vehicle", "--stats-json", "dir", "--stats-json"),
    ("sitl vehicle", "--stats-json", "no_parent", "--stats-json"),
    ("sitl vehicle", "--stats-json", "read_only", "--stats-json"),
]


@pytest.mark.parametrize(("prog", "arg", "which", "needle"), BAD_FILES)
def test_bad_file(
    prog: str, arg: str, which: str, needle: str, files: dict[str, str], capsys: pytest.CaptureFixture[str]
) -> None:
    line = one_error_line(MAINS[prog], [arg, files[which]], capsys)
    assert needle in line


SCENARIO_FIELDS = [
    ("duration_s = 1e300", "duration_s"),
    ("duration_s = 1e9", "duration_s"),
    ("duration_s = 0.001", "duration_s"),
    ("duration_s = nan", "duration_s"),
    ("[initial]\nu_m_s = 1e200", "initial.u_m_s"),
    ("[initial]\ntheta_deg = 90", "initial.theta_deg"),
    ("[initial]\ndepth_m = -5", "initial.depth_m"),
    ("[current]\nnorth_m_s = 1e6", "current.north_m_s"),
    ("[vehicle]\nballast_n = 1e9", "vehicle.ballast_n"),
    ("[reference.q_deg_s]\noffset = 1e6", "reference.q_deg_s"),
    ("[[reference.r_deg_s.steps]]\nt_s = 1.0\namplitude = 1e6", "reference.r_deg_s"),
    ("[controller.mpc]\nhorizon = -3", "controller.mpc.horizon"),
    ("[controller.mpc]\nhorizon = 100000", "controller.mpc.horizon"),
    ("[controller.mpc]\nhorizon = 2.5", "controller.mpc.horizon"),
    ("[controller.mpc]\nunknown_key = 1", "controller.mpc"),
    ('[controller.mpc]\nbackend = "nosuch"', "controller.mpc"),
    ("[controller.pid]\nq = { kp = nan }", "controller.pid"),
    ("[controller.pid]\nq = { kq = 1.0 }", "controller.pid"),
    ("[controller]\nlqr = {}", "controller.lqr"),
    ("[controller]\nengage_speed_m_s = -1", "controller.engage_speed_m_s"),
]


def _scenario_text(field: str) -> str:
    """GOOD_SCENARIO with one field set (top-level keys replace the good one; tables are appended)."""
    if field.startswith("duration_s"):
        return GOOD_SCENARIO.replace("duration_s = 1.0", field)
    return f"{GOOD_SCENARIO}{field}\n"


@pytest.mark.parametrize(("field", "needle"), SCENARIO_FIELDS, ids=[f for f, _ in SCENARIO_FIELDS])
def test_sitl_run_bad_scenario_field(
    field: str, needle: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(_scenario_text(field))
    line = one_error_line(sitl_main, ["run", "--in-process", "--scenario", str(path), "--out", str(tmp_path)], capsys)
    assert line.startswith("sitl: error:") and f"bad.toml: {needle}" in line
