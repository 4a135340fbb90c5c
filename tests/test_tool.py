"""``gtsam-handeye calibrate`` / ``verify`` on files: results, reports, bad input refused, nothing lost."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from gtsam_handeye import cli
from gtsam_handeye.files import write_poses
from gtsam_handeye.geometry.poses import pose_difference, se3_inv
from gtsam_handeye.paper.sample_data import load_sample
from helpers import run

SAMPLES = Path(__file__).resolve().parents[1] / "gtsam_handeye" / "data" / "samples"


def _lines(path: Path) -> list[str]:
    return path.read_text().splitlines()


def _edit(path: Path, line: int, new: str) -> None:
    """Replace line ``line`` (1-based) of a text file."""
    lines = _lines(path)
    lines[line - 1] = new
    path.write_text("\n".join(lines) + "\n")


# --- the shipped samples calibrate to the truth they were made from -------------------------------------


@pytest.mark.parametrize("robot, camera", [
    ("robot.csv", "camera.csv"), ("robot.tum", "camera.json"), ("robot.npy", "camera.json"),
    ("visp/pose_fPe_*.yaml", "visp/pose_cPo_*.yaml"), ("visp", "visp"),
])
def test_samples_calibrate_to_the_truth(files: Path, capsys, robot: str, camera: str) -> None:
    if robot == "visp":  # a folder holds both series: name the files by pattern instead
        robot, camera = "visp/pose_fPe_*.yaml", "visp/pose_cPo_*.yaml"
    out = files / "out" / "result.json"
    code, stdout, _ = run(["calibrate", str(files / "in" / robot), str(files / "in" / camera), "-o", str(out), "-q"],
                          capsys)
    assert code == 0, stdout
    result = json.loads(out.read_text())
    truth = load_sample()
    X = np.array(result["hand_eye"]["matrix"])
    rot, tra = pose_difference(X, truth.tcp_T_cam)
    std = result["hand_eye"]["std"]
    # Within 4 of the reported 1-sigma (norm over the three axes) of the known truth.
    assert np.rad2deg(rot) < 4 * np.linalg.norm(std["rotation_deg"])
    assert tra * 1e3 < 4 * np.linalg.norm(std["translation_mm"])
    assert result["inputs"]["stations"] == 18 and len(result["residuals"]) == 18
    assert result["warnings"] == []
    for key in ("matrix", "translation_m", "quaternion_xyzw", "rpy_deg", "std", "covariance"):
        assert key in result["hand_eye"] and key in result["robot_world"]
    assert {"sigma_rot_deg", "sigma_tra_mm"} <= set(result["robot_noise"])
    assert {"theta_deg", "o_tra_mm", "outlier", "robot_row", "camera_row"} <= set(result["residuals"][0])
    assert result["weighting_history"] and result["options"]["formulation"] == "AX=ZB"


def test_stamps_are_paired_and_reported(files: Path, capsys) -> None:
    code, out, _ = run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "--json", "-q"], capsys)
    payload = json.loads(out)
    assert code == 0
    assert payload["inputs"]["pairing"]["mode"] == "nearest" and payload["inputs"]["pairing"]["paired"] == 18
    assert payload["inputs"]["pairing"]["max_dt_s"] == pytest.approx(0.003, abs=1e-9)


def test_yaml_output_and_report_png(files: Path, capsys) -> None:
    out, png = files / "out/result.yaml", files / "out/report.png"
    code, stdout, _ = run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "-o", str(out),
                           "--report", str(png), "-q"], capsys)
    assert code == 0 and f"wrote {out}" in stdout and f"wrote {png}" in stdout
    import yaml

    assert yaml.safe_load(out.read_text())["hand_eye"]["name"] == "tcp_T_cam"
    data = png.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000
    assert sorted(p.name for p in (files / "out").iterdir()) == ["report.png", "result.yaml"]  # no temp files left


def test_verify_reports_the_table_one_statistics(files: Path, capsys) -> None:
    out = files / "out/result.json"
    assert run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "-o", str(out), "-q",
                "--noise", "paper"], capsys)[0] == 0
    code, stdout, _ = run(["verify", str(out), str(files / "in/robot.tum"), str(files / "in/camera.json"), "--json"],
                          capsys)
    v = json.loads(stdout)
    assert code == 0 and v["stations"] == 18 and len(v["worst"]) == 5
    # Verified on its own calibration data the RMS errors are the estimated sigmas (Sec. III-D).
    assert v["ratio_to_calibration"]["theta"] == pytest.approx(1.0, rel=0.01)
    assert v["worst"][0]["theta_deg"] + 0 >= 0



def test_demo_json_is_a_result_file_that_verify_reads(files: Path, capsys) -> None:
    """One result schema: what ``demo --json`` prints, ``verify`` reads (the demo's data are the samples)."""
    code, stdout, _ = run(["demo", "--json", "--noise", "paper"], capsys)
    assert code == 0
    (files / "out/demo.json").write_text(stdout)
    code, stdout, _ = run(["verify", str(files / "out/demo.json"), str(files / "in/robot.csv"),
                           str(files / "in/camera.csv"), "--json"], capsys)
    v = json.loads(stdout)
    assert code == 0 and v["stations"] == 18
    assert v["ratio_to_calibration"]["theta"] == pytest.approx(1.0, rel=0.01)


def test_verify_refuses_a_file_of_another_schema(files: Path, capsys) -> None:
    (files / "out/other.json").write_text(json.dumps({"poses": []}))
    code, stdout, stderr = run(["verify", str(files / "out/other.json"), str(files / "in/robot.csv"),
                                str(files / "in/camera.csv")], capsys)
    assert code == 2 and stdout == "" and "not a calibration result" in stderr


# --- bad input: exit status 2, one line 'error: ...' naming file and row, nothing written -----------------


def _bad_cases(files: Path) -> dict:
    d = files / "in"
    (d / "empty.csv").write_text("")
    (d / "header_only.csv").write_text("stamp,x,y,z,qx,qy,qz,qw\n")
    shutil.copy(d / "robot.csv", d / "cells.csv")
    _edit(d / "cells.csv", 5, "16.0,0.1,0.2")
    shutil.copy(d / "robot.csv", d / "text.csv")
    _edit(d / "text.csv", 6, "20.0,0.1,abc,0.3,0,0,0,1")
    shutil.copy(d / "robot.csv", d / "nan.csv")
    _edit(d / "nan.csv", 7, "24.0,0.1,nan,0.3,0,0,0,1")
    shutil.copy(d / "robot.csv", d / "quat.csv")
    _edit(d / "quat.csv", 8, "28.0,0.1,0.2,0.3,0.5,0.5,0.5,0.9")
    short = _lines(d / "camera.csv")[:-1]
    (d / "camera_17.csv").write_text("\n".join(short).replace(".003,", ".5,") + "\n")  # stamps no longer pair
    (d / "robot_2.csv").write_text("\n".join(_lines(d / "robot.csv")[:3]) + "\n")
    (d / "camera_2.csv").write_text("\n".join(_lines(d / "camera.csv")[:3]) + "\n")
    return {
        "missing file": (["missing.csv", "camera.csv"], "missing.csv", None),
        "empty file": (["empty.csv", "camera.csv"], "empty.csv", None),
        "no data rows": (["header_only.csv", "camera.csv"], "header_only.csv", None),
        "unreadable row": (["cells.csv", "camera.csv"], "cells.csv", ":5:"),
        "non-numeric cell": (["text.csv", "camera.csv"], "text.csv", ":6:"),
        "NaN": (["nan.csv", "camera.csv"], "nan.csv", ":7:"),
        "quaternion not unit": (["quat.csv", "camera.csv"], "quat.csv", ":8:"),
        "rows do not pair": (["robot.csv", "camera_17.csv"], "camera_17.csv", None),
        "fewer than 3 stations": (["robot_2.csv", "camera_2.csv"], "robot_2.csv", None),
    }


@pytest.mark.parametrize("case", ["missing file", "empty file", "no data rows", "unreadable row", "non-numeric cell",
                                  "NaN", "quaternion not unit", "rows do not pair", "fewer than 3 stations"])
def test_bad_input_is_refused(files: Path, capsys, case: str) -> None:
    (robot, camera), name, row = _bad_cases(files)[case]
    out, png = files / "out/result.json", files / "out/report.png"
    code, stdout, stderr = run(["calibrate", str(files / "in" / robot), str(files / "in" / camera),
                                "-o", str(out), "--report", str(png)], capsys)
    assert code == 2
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and name in lines[0], stderr
    if row:
        assert row in lines[0]
    assert "Traceback" not in stderr and stdout == ""
    assert list((files / "out").iterdir()) == []  # nothing written


def test_rotations_about_one_axis_are_refused(files: Path, capsys) -> None:
    truth = load_sample()
    angles = np.linspace(0.0, 2.0, 8)
    from gtsam_handeye.geometry.poses import se3, so3_exp

    B = np.array([truth.base_T_tcp[0] @ se3(so3_exp([0, 0, a]), [0.02 * a, 0, 0]) for a in angles])
    C = se3_inv(se3_inv(truth.base_T_target) @ B @ truth.tcp_T_cam)
    write_poses(files / "in/one_axis_robot.npy", B)
    write_poses(files / "in/one_axis_camera.npy", C)
    code, _, stderr = run(["calibrate", str(files / "in/one_axis_robot.npy"), str(files / "in/one_axis_camera.npy"),
                           "-o", str(files / "out/r.json")], capsys)
    assert code == 2 and stderr.startswith("error: ") and "one axis" in stderr and "one_axis_robot.npy" in stderr
    assert len(stderr.strip().splitlines()) == 1 and list((files / "out").iterdir()) == []


def test_missing_output_folder_is_refused_before_any_work(files: Path, capsys) -> None:
    code, _, stderr = run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"),
                           "-o", str(files / "nowhere/result.json")], capsys)
    assert code == 2 and "does not exist" in stderr and "nowhere" in stderr
    assert not (files / "nowhere").exists()


def test_existing_output_is_not_overwritten_without_force(files: Path, capsys) -> None:
    out = files / "out/result.json"
    out.write_text("precious")
    args = ["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "-o", str(out), "-q"]
    code, _, stderr = run(args, capsys)
    assert code == 2 and "--force" in stderr and out.read_text() == "precious"
    code, _, _ = run(args + ["--force"], capsys)
    assert code == 0 and json.loads(out.read_text())["tool"].startswith("gtsam-handeye")


def test_exit_status_and_no_traceback_from_the_console(files: Path) -> None:
    done = subprocess.run([sys.executable, "-m", "gtsam_handeye.cli", "calibrate", str(files / "in/missing.csv"),
                           str(files / "in/camera.csv")], capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.startswith("error: ") and "Traceback" not in done.stderr


# --- warnings: stderr and the JSON ------------------------------------------------------------------------


def test_millimetres_given_as_metres_are_suspected(files: Path, capsys) -> None:
    s = load_sample()
    B = s.base_T_tcp.copy()
    B[:, :3, 3] *= 1000.0  # robot file written in mm, camera in m
    write_poses(files / "in/robot_mm.npy", B)
    code, out, err = run(["calibrate", str(files / "in/robot_mm.npy"), str(files / "in/camera.json"), "--json"],
                         capsys)
    assert code == 0
    assert "warning: " in err and "millimetres" in err and "--units mm" in err
    assert any("millimetres" in w for w in json.loads(out)["warnings"])


def test_inverted_camera_convention_is_suspected_and_the_flag_fixes_it(files: Path, capsys) -> None:
    s = load_sample()
    write_poses(files / "in/target_T_cam.npy", se3_inv(s.cam_T_target))
    args = ["calibrate", str(files / "in/robot.npy"), str(files / "in/target_T_cam.npy"), "--json"]
    code, out, err = run(args, capsys)  # refused: the inverted reading fits far better
    assert code == 2 and "--camera-inverse" in err and "--accept-convention" in err and out == ""
    code, out, err = run(args + ["--accept-convention"], capsys)  # told to proceed: a warning
    assert code == 0 and "--camera-inverse" in err
    assert any("--camera-inverse" in w for w in json.loads(out)["warnings"])
    code, out, err = run(args + ["--camera-inverse"], capsys)
    payload = json.loads(out)
    assert code == 0 and payload["warnings"] == [] and "warning" not in err
    rot, tra = pose_difference(np.array(payload["hand_eye"]["matrix"]), s.tcp_T_cam)
    assert np.rad2deg(rot) < 0.3 and tra < 1.5e-3


def test_few_stations_warn(files: Path, capsys) -> None:
    d = files / "in"
    (d / "r6.csv").write_text("\n".join(_lines(d / "robot.csv")[:7]) + "\n")
    (d / "c6.csv").write_text("\n".join(_lines(d / "camera.csv")[:7]) + "\n")
    code, _, err = run(["calibrate", str(d / "r6.csv"), str(d / "c6.csv"), "-q"], capsys)
    assert code == 0 and "only 6 stations" in err


def test_help_explains_the_conventions(capsys) -> None:
    with pytest.raises(SystemExit):
        cli.main(["calibrate", "--help"])
    text = capsys.readouterr().out
    for needle in ("base_T_tcp", "cam_T_target", "--robot-inverse", "--camera-inverse", "solvePnP", "ViSP"):
        assert needle in text


def test_progress_on_many_stations_and_quiet(files: Path, capsys) -> None:
    from gtsam_handeye.paper import simulation as sim

    s = load_sample()
    rng = np.random.default_rng(3)
    S = sim.verification_stations(rng, 300)
    B = sim.simulate_stations(rng, s.tcp_T_cam, s.base_T_target, S, 1)
    write_poses(files / "in/r300.csv", B)
    write_poses(files / "in/c300.csv", se3_inv(S))
    args = ["calibrate", str(files / "in/r300.csv"), str(files / "in/c300.csv")]
    code, _, err = run(args, capsys)
    assert code == 0 and "calibrating: weighting round" in err
    code, _, err = run(args + ["-q"], capsys)
    assert code == 0 and "calibrating" not in err
