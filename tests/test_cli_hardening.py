"""The command's promise under abuse: bad input or options -> exit 2, one line ``error: ...``, nothing written;
a bug -> exit 1, one line (a traceback only with GTSAM_HANDEYE_DEBUG=1); stations numbered as the files do."""

from __future__ import annotations

import errno
import json
import math
import os
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from gtsam_handeye import cli
from gtsam_handeye.files import atomic, stations
from gtsam_handeye.files import session as tool
from gtsam_handeye.files.errors import OutputError, ToolError
from gtsam_handeye.paper import montecarlo, reproduction
from gtsam_handeye.results import CalibrationResult
from helpers import run

SAMPLES = Path(__file__).resolve().parents[1] / "gtsam_handeye" / "data" / "samples"


def _permissions_apply() -> bool:
    """Whether this process is refused a file without read permission (root is not, as a rule)."""
    with tempfile.TemporaryDirectory() as d:
        (Path(d) / "probe").write_text("x")
        os.chmod(Path(d) / "probe", 0)
        return not os.access(Path(d) / "probe", os.R_OK)


def _can_create(folder: str) -> bool:
    try:
        os.close(os.open(Path(folder) / ".gtsam_handeye_probe", os.O_WRONLY | os.O_CREAT | os.O_EXCL))
    except OSError:
        return False
    os.unlink(Path(folder) / ".gtsam_handeye_probe")
    return True


ROOT = not _permissions_apply()  # root (or a process that may ignore permissions): skip the chmod tests


@pytest.fixture()
def no_calibration(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """Record whether the calibration ran (it must not, when an output is refused up front)."""
    calls: list[int] = []
    real = tool.run  # the pipeline the session calls

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(tool, "run", spy)
    return calls


def one_error(code: int, out: str, err: str, status: int = 2) -> str:
    """Assert the promise (status, one ``error:`` line, no traceback, nothing on stdout); return the line."""
    lines = err.strip().splitlines()
    assert code == status, err
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "Traceback" not in err and out == ""
    return lines[0]


def usage_error(args: list[str], capsys: pytest.CaptureFixture[str]) -> str:
    """The one line of an option refused by the argument parser (it exits with status 2)."""
    with pytest.raises(SystemExit) as info:
        cli.main(args)
    cap = capsys.readouterr()
    return one_error(int(str(info.value.code)), cap.out, cap.err)


def calibrate_args(files: Path, *extra: str) -> list[str]:
    return ["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "-q", *extra]


def listing(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


# --- 1. unreadable inputs -------------------------------------------------------------------------------


@pytest.mark.skipif(ROOT, reason="this user reads files whatever their permissions")
@pytest.mark.parametrize("robot", ["visp", "visp/pose_fPe_*.yaml", "robot.npy"])
def test_unreadable_input_is_one_line(files: Path, capsys, robot: str) -> None:
    denied = files / "in" / robot.split("/", maxsplit=1)[0]
    denied.chmod(0)
    try:
        line = one_error(*run(["calibrate", str(files / "in" / robot), str(files / "in/camera.json"), "-q"], capsys))
    finally:
        denied.chmod(0o755)
    assert denied.name in line and "permission" in line.lower()


def test_input_without_read_permission_is_refused_before_reading(files: Path, capsys, monkeypatch) -> None:
    """As any user (root too): a folder the system says is unreadable is named, with what to do."""
    visp = files / "in/visp"
    real = os.access
    monkeypatch.setattr(os, "access", lambda p, mode, **kw: False if Path(p) == visp else real(p, mode, **kw))
    line = one_error(*run(["calibrate", str(visp), str(files / "in/camera.csv"), "-q"], capsys))
    assert str(visp) in line and "permission" in line and "chmod" in line


def test_system_error_while_reading_is_one_line(files: Path, capsys, monkeypatch) -> None:
    """A reader's OSError (a disk error, a permission lost meanwhile) names the file, no traceback."""
    camera = str(files / "in/camera.csv")
    real = stations.read_poses

    def read(path, units="m"):
        if str(path) == camera:
            raise PermissionError(errno.EACCES, "Permission denied", camera)
        return real(path, units)

    monkeypatch.setattr(stations, "read_poses", read)  # what the session's reader calls
    line = one_error(*run(calibrate_args(files), capsys))
    assert "camera.csv" in line and "Permission denied" in line


def test_input_name_too_long_is_one_line(files: Path, capsys) -> None:
    long = files / "in" / ("r" * 300 + ".csv")
    line = one_error(*run(["calibrate", str(long), str(files / "in/camera.csv"), "-q"], capsys))
    assert "too long" in line and "cannot read" in line


# --- 1./2. outputs are checked before the calibration runs ----------------------------------------------


OUTPUT_CASES = {  # extra options, what the one line must say
    "name over 255 bytes": (["-o", "out/" + "r" * 260 + ".json"], ["265 bytes", "255", "shorter name"]),
    "-o a folder": (["-o", "out"], ["folder", "file name"]),
    "--report a folder": (["--report", "out"], ["folder", "file name"]),
    "--report a folder, --force": (["--report", "out", "--force"], ["folder", "file name"]),
    "unknown result type": (["-o", "out/result.txt"], [".txt", ".json"]),
    "same file twice": (["-o", "out/same.json", "--report", "out/same.json"], ["same file", "-o", "--report"]),
    "same file, other spelling": (["-o", "out/same.json", "--report", "out/../out/same.json", "--force"],
                                  ["same file"]),
    "an input file": (["--report", "in/camera.csv", "--force"], ["names an input file"]),
}


@pytest.mark.parametrize("case", list(OUTPUT_CASES))
def test_outputs_are_refused_before_the_calibration(files: Path, capsys, no_calibration, case: str) -> None:
    options, needles = OUTPUT_CASES[case]
    extra = [str(files / o) if o.startswith(("out", "in/")) else o for o in options]
    line = one_error(*run(calibrate_args(files, *extra), capsys))
    assert all(n in line for n in needles), line
    assert no_calibration == [] and listing(files / "out") == []


def test_output_name_near_the_limit_is_written(files: Path, capsys) -> None:
    """A name the file system takes (its temporary file's longer name is cut to fit)."""
    out = files / "out" / ("r" * 250 + ".json")
    code, stdout, _ = run(calibrate_args(files, "-o", str(out)), capsys)
    assert code == 0 and listing(files / "out") == [out.name]


@pytest.mark.skipif(ROOT, reason="this user writes into read-only folders")
def test_read_only_output_folder(files: Path, capsys, no_calibration) -> None:
    ro = files / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        line = one_error(*run(calibrate_args(files, "--report", str(ro / "report.png")), capsys))
        assert "ro" in line and "write" in line
    finally:
        ro.chmod(0o755)
    assert no_calibration == [] and listing(ro) == []


def test_unwritable_output_folder_is_found_before_the_calibration(files: Path, capsys, no_calibration,
                                                                   monkeypatch) -> None:
    """As any user: a folder in which no file can be created (simulated) is refused before any work."""
    real = os.open
    out_dir = str(files / "out")

    def deny(path, flags, *args, **kwargs):
        if str(path).startswith(out_dir) and flags & os.O_CREAT:
            raise PermissionError(errno.EACCES, "Permission denied", str(path))
        return real(path, flags, *args, **kwargs)

    monkeypatch.setattr(os, "open", deny)
    line = one_error(*run(calibrate_args(files, "-o", str(files / "out/r.json")), capsys))
    assert "out/r.json" in line and "Permission denied" in line and "write" in line
    assert no_calibration == [] and listing(files / "out") == []


@pytest.mark.skipif(not Path("/sys").is_dir() or _can_create("/sys"), reason="no read-only /sys")
def test_read_only_system_folder(capsys, files: Path, no_calibration) -> None:
    """/sys refuses new files even to root: a real read-only folder for every user."""
    line = one_error(*run(calibrate_args(files, "-o", "/sys/gtsam_handeye_result.json"), capsys))
    assert "/sys" in line and "write" in line and no_calibration == []


@pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes")
def test_pipe_as_output_is_refused_even_with_force(files: Path, capsys, no_calibration) -> None:
    """Not a regular file (a pipe here; a device such as /dev/null likewise): never replaced, even with --force."""
    pipe = files / "out/pipe.png"
    os.mkfifo(pipe)
    line = one_error(*run(calibrate_args(files, "--report", str(pipe), "--force"), capsys))
    assert "regular file" in line and no_calibration == []
    assert pipe.is_fifo() and listing(files / "out") == ["pipe.png"]


# --- 2. all outputs or none -----------------------------------------------------------------------------


def test_failing_report_leaves_no_result_behind(files: Path, capsys, monkeypatch) -> None:
    from gtsam_handeye.files import report

    def full(path, *args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(report, "write_report", full)
    line = one_error(*run(calibrate_args(files, "-o", str(files / "out/r.json"), "--report",
                                         str(files / "out/report.png")), capsys))
    assert "No space left" in line and "nothing was written" in line
    assert listing(files / "out") == []


@pytest.mark.parametrize("fail_at", ["write 0", "write 1", "move 0", "move 1"])
@pytest.mark.parametrize("existing", [False, True])
def test_write_all_is_all_or_nothing(tmp_path: Path, monkeypatch, fail_at: str, existing: bool) -> None:
    """Whichever write or move fails, the folder is as before: new files removed, replaced ones restored."""
    paths = [tmp_path / "a.json", tmp_path / "b.png"]
    if existing:
        for p in paths:
            p.write_text(f"old {p.name}")
    before = {p.name: p.read_text() for p in tmp_path.iterdir()}
    moves = []
    real = os.replace

    def replace(src, dst):
        moves.append(dst)
        if fail_at == f"move {len(moves) - 1}":
            raise OSError(errno.EIO, "Input/output error", str(dst))
        return real(src, dst)

    def writer(k: int):
        def write(tmp: Path) -> None:
            if fail_at == f"write {k}":
                raise OSError(errno.ENOSPC, "No space left on device", str(tmp))
            tmp.write_text(f"new {k}")
        return write

    monkeypatch.setattr(atomic.os, "replace", replace)
    with pytest.raises(OSError):
        atomic.write_all([(p, writer(k)) for k, p in enumerate(paths)], force=True)
    assert {p.name: p.read_text() for p in tmp_path.iterdir()} == before


def test_write_all_refuses_the_same_path_twice_and_existing_files(tmp_path: Path) -> None:
    p = tmp_path / "a.json"
    with pytest.raises(OutputError, match="given twice"):
        atomic.write_all([(p, lambda t: None), (tmp_path / "." / "a.json", lambda t: None)], force=False)
    p.write_text("old")
    with pytest.raises(FileExistsError):
        atomic.write_all([(tmp_path / "new.json", lambda t: t.write_text("x")), (p, lambda t: None)], force=False)
    assert listing(tmp_path) == ["a.json"] and p.read_text() == "old"


# --- 1. option values -----------------------------------------------------------------------------------


@pytest.mark.parametrize("value", ["-1", "0", "nan", "inf", "-inf", "abc"])
def test_tolerance_must_be_positive_and_finite(files: Path, capsys, value: str) -> None:
    line = usage_error(calibrate_args(files, "--json", f"--tolerance={value}", "-o", str(files / "out/r.json")), capsys)
    assert "--tolerance" in line and line.endswith("see gtsam-handeye calibrate --help")
    assert listing(files / "out") == []


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_tolerance_type_accepts_exactly_the_positive_finite(value: float) -> None:
    import argparse

    if math.isfinite(value) and value > 0:
        assert cli._positive_seconds(repr(value)) == value
    else:
        with pytest.raises(argparse.ArgumentTypeError, match="positive, finite"):
            cli._positive_seconds(repr(value))


def test_library_tolerance_is_checked_by_the_session(files: Path) -> None:
    for bad in (float("nan"), float("inf"), -1.0, 0.0):
        with pytest.raises(ToolError, match="tolerance_s=..."):
            tool.load_stations(str(files / "in/robot.csv"), str(files / "in/camera.csv"), tolerance_s=bad)


# --- 1. verify: malformed result files ------------------------------------------------------------------


def _result_file(files: Path, capsys) -> dict:
    out = files / "out/r.json"
    assert run(calibrate_args(files, "-o", str(out), "--noise", "paper"), capsys)[0] == 0
    return json.loads(out.read_text())


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.update(setup="eye_on_hand"), "setup"),
    (lambda d: d.update(setup=None), "setup"),
    (lambda d: d.update(formulation="AX=YB"), "formulation"),
    (lambda d: d["robot_noise"].update(sigma_rot_rad=0.0), "robot_noise.sigma_rot_rad"),
    (lambda d: d["robot_noise"].update(sigma_tra_m=-1e-3), "robot_noise.sigma_tra_m"),
    (lambda d: d["robot_noise"].update(sigma_tra_m="0.001"), "robot_noise.sigma_tra_m"),
    (lambda d: d["robot_noise"].update(sigma_rot_rad=True), "robot_noise.sigma_rot_rad"),
    (lambda d: d["residuals"][2].update(theta_rad="x"), "residuals[2].theta_rad"),
    (lambda d: d["hand_eye"].update(matrix=[["a"] * 4] * 4), "hand_eye.matrix"),
])
def test_verify_names_the_bad_field(files: Path, capsys, edit, field: str) -> None:
    data = _result_file(files, capsys)
    edit(data)
    bad = files / "out/bad.json"
    bad.write_text(json.dumps(data))
    line = one_error(*run(["verify", str(bad), str(files / "in/robot.csv"), str(files / "in/camera.csv")], capsys))
    assert "bad.json" in line and field in line and "recalibrate" in line
    with pytest.raises(ValueError, match=r"calibration result: .*recalibrate"):
        CalibrationResult.from_dict(data)


# --- 1. paper: options checked before any work ----------------------------------------------------------

PAPER_QUICK = ["--trials", "1", "--ratios", "0", "--workers", "1", "--no-opencv", "-q"]


@pytest.mark.parametrize("options, needles", [
    (["--out", "file.txt"], ["--out", "not a folder"]),
    (["--out", "p", "--json", "missing/p.json"], ["--json", "does not exist"]),
    (["--out", "p", "--json", "."], ["--json", "folder"]),
    (["--out", "p" * 300], ["--out", "shorter name"]),
])
def test_paper_outputs_are_checked_before_any_work(tmp_path: Path, capsys, monkeypatch, options, needles) -> None:
    monkeypatch.chdir(tmp_path)
    Path("file.txt").write_text("x")
    line = one_error(*run(["paper", *options, *PAPER_QUICK], capsys))
    assert all(n in line for n in needles) and listing(tmp_path) == ["file.txt"]


@pytest.mark.parametrize("option, value", [("--workers", "-2"), ("--workers", "0"), ("--trials", "0"),
                                           ("--ratios", "-1"), ("--trials", "many")])
def test_paper_counts(tmp_path: Path, capsys, option: str, value: str) -> None:
    line = usage_error(["paper", "--out", str(tmp_path / "p"), *PAPER_QUICK, option, value], capsys)
    assert option in line and "see gtsam-handeye paper --help" in line and not (tmp_path / "p").exists()


def test_paper_library_checks(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="workers"):
        montecarlo.run_monte_carlo(trials=1, workers=0, progress=None)
    for kwargs, name in (({"workers": -2}, "workers"), ({"trials": 0}, "trials"), ({"ratios": -1}, "ratios")):
        args = {"trials": 1, "ratios": 0, "out": tmp_path / "p", **kwargs}
        with pytest.raises(ValueError, match=f"`{name}="):
            reproduction.run_paper(**args, progress=None, log=lambda _m: None)
    assert not (tmp_path / "p").exists()


# --- 3. argparse errors in the one-line form ------------------------------------------------------------


@pytest.mark.parametrize("args, command", [
    (["calibrate", "r.csv", "c.csv", "--formulation", "XX"], "calibrate"),
    (["calibrate", "r.csv"], "calibrate"),
    (["calibrate", "r.csv", "c.csv", "--no-such-option"], "calibrate"),
    (["verify", "r.json", "r.csv", "c.csv", "--units", "inch"], "verify"),
    (["demo", "--robust", "l1"], "demo"),
    ([], None),
    (["frobnicate"], None),
])
def test_argparse_errors_are_one_line(capsys, args: list[str], command: str | None) -> None:
    line = usage_error(args, capsys)
    prog = "gtsam-handeye" + (f" {command}" if command else "")
    assert line.endswith(f": see {prog} --help") and "usage:" not in line


def test_help_documents_exit_status_and_debug(capsys) -> None:
    for args in (["--help"], ["calibrate", "--help"]):
        with pytest.raises(SystemExit) as info:
            cli.main(args)
        assert info.value.code == 0
        text = capsys.readouterr().out
        assert "GTSAM_HANDEYE_DEBUG=1" in text and "exit status" in text


# --- 4. absurd numbers: what is wrong, and no numpy warnings -------------------------------------------


@pytest.mark.parametrize("file, value, units", [("robot.csv", "1e200", "m"), ("camera.csv", "-1e308", "m"),
                                                ("robot.csv", "1e10", "mm")])
def test_huge_translation_is_named_without_numpy_warnings(files: Path, file: str, value: str, units: str) -> None:
    lines = (files / "in" / file).read_text().splitlines()
    lines[4] = ",".join(c if k != 2 else value for k, c in enumerate(lines[4].split(",")))  # line 5, column y
    (files / "in" / file).write_text("\n".join(lines) + "\n")
    done = subprocess.run([sys.executable, "-W", "default", "-m", "gtsam_handeye.cli", *calibrate_args(files),
                           "--units", units, "-o", str(files / "out/r.json")], capture_output=True, text=True)
    line = one_error(done.returncode, done.stdout, done.stderr)
    assert f"{file}:5: " in line and f"{abs(float(value)) / (1e3 if units == 'mm' else 1):.3g} m" in line
    assert "not a pose in metres" in line and "Warning" not in done.stderr
    assert listing(files / "out") == []


def test_numpy_warnings_are_silenced_inside_a_command(capsys, monkeypatch) -> None:
    def noisy(args) -> int:
        np.array([1e308]) * 10.0
        np.log(np.zeros(1))
        return 0

    monkeypatch.setattr(cli, "demo", noisy)
    for debug in ("0", "1"):  # silenced, but shown when debugging
        monkeypatch.setenv("GTSAM_HANDEYE_DEBUG", debug)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert cli.main(["demo"]) == 0
        assert bool([w for w in caught if issubclass(w.category, RuntimeWarning)]) == (debug == "1")


# --- 5. internal errors ---------------------------------------------------------------------------------


def test_internal_error_is_one_line_and_exit_1(files: Path, capsys, monkeypatch) -> None:
    def bug(*args, **kwargs):
        raise KeyError("hand_eye\nsecond line")

    monkeypatch.delenv("GTSAM_HANDEYE_DEBUG", raising=False)
    monkeypatch.setattr(tool, "calibrate_files", bug)
    line = one_error(*run(calibrate_args(files, "-o", str(files / "out/r.json")), capsys), status=1)
    assert line.startswith("error: internal error: KeyError: ") and "second line" in line
    assert "please report this" in line and "GTSAM_HANDEYE_DEBUG=1" in line
    assert listing(files / "out") == []
    monkeypatch.setenv("GTSAM_HANDEYE_DEBUG", "1")
    with pytest.raises(KeyError):
        cli.main(calibrate_args(files))


def test_internal_error_from_the_console_has_no_traceback(files: Path) -> None:
    """From the console (a bug simulated in the command): one line and exit 1; the traceback only when debugging."""
    code = ("import sys; from gtsam_handeye import cli; from gtsam_handeye.files import session;"
            "session.verify_files = lambda *a, **k: 1 / 0; sys.exit(cli.main(sys.argv[1:]))")
    for debug in ("", "1"):
        done = subprocess.run([sys.executable, "-c", code, "verify", "r.json", "r.csv", "c.csv"], text=True,
                              capture_output=True, env={**os.environ, "GTSAM_HANDEYE_DEBUG": debug})
        if debug:
            assert done.returncode == 1 and "Traceback" in done.stderr
        else:
            assert "ZeroDivisionError" in one_error(done.returncode, done.stdout, done.stderr, status=1)


# --- 6. stations numbered as the files number them ------------------------------------------------------


def test_calibrate_text_numbers_stations_from_one_with_their_rows(files: Path, capsys) -> None:
    code, out, _ = run(calibrate_args(files), capsys)
    assert code == 0
    # robot.csv and camera.csv: a header line, then one station per line
    assert "station 1 (robot row 2, camera row 2)" in out and "station 18 (robot row 19, camera row 19)" in out
    assert "station 0 " not in out and "(rows " not in out
    rows = json.loads(run(calibrate_args(files, "--json"), capsys)[1])["residuals"]
    assert rows[2]["station"] == 2 and rows[2]["robot_row"] == 4 and rows[2]["camera_row"] == 4
    code, out, _ = run(calibrate_args(files, "--formulation", "AX=XB"), capsys)
    assert code == 0 and "motion 1-2 (robot rows 2, 3; camera rows 2, 3)" in out


def test_verify_text_numbers_stations_from_one(files: Path, capsys) -> None:
    _result_file(files, capsys)
    args = ["verify", str(files / "out/r.json"), str(files / "in/robot.csv"), str(files / "in/camera.csv")]
    worst = json.loads(run(args + ["--json"], capsys)[1])["worst"][0]
    code, out, _ = run(args, capsys)
    assert code == 0
    assert (f"station {worst['station'] + 1} (robot row {worst['robot_row']}, camera row {worst['camera_row']})"
            in out)


def test_library_station_index_in_an_error_is_named_as_the_files_do(files: Path, capsys, monkeypatch) -> None:
    def refuse(*args, **kwargs):
        raise ValueError("camera_covariances of station 2 is not positive definite: give a covariance matrix")

    monkeypatch.setattr(tool, "run", refuse)  # the pipeline the session calls
    line = one_error(*run(calibrate_args(files), capsys))
    assert "station 3 (robot row 4, camera row 4) is not positive definite" in line
