"""The command line on stamped streams: ``--time-offset`` and ``--scale`` (docs/streams.md)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, pose_difference
from gtsam_handeye.paper.recordings import simulate_recording
from helpers import run

OFFSET_S = 0.05


def write_tum(path: Path, stamps: np.ndarray, poses: np.ndarray) -> None:
    """A TUM trajectory file: ``stamp tx ty tz qx qy qz qw`` per line (full precision)."""
    with path.open("w") as f:
        for t, T in zip(stamps, poses):
            q, x = matrix_to_quat_xyzw(T[:3, :3]), T[:3, 3]
            f.write(f"{t:.9f} " + " ".join(f"{v:.12f}" for v in (*x, *q)) + "\n")


@pytest.fixture(scope="module")
def recording():
    return simulate_recording(3, robot_rate=200, time_offset=OFFSET_S, jitter=2e-3, drop=0.1, scale=2.0,
                              vo_sigma_rot=np.deg2rad(0.05), vo_sigma_tra=0.2e-3,
                              robot_sigma_rot=np.deg2rad(0.02), robot_sigma_tra=0.05e-3)


@pytest.fixture
def streams(tmp_path: Path, recording) -> Path:
    write_tum(tmp_path / "robot.tum", recording.robot_stamps, recording.base_T_tcp)
    write_tum(tmp_path / "camera.tum", recording.camera_stamps, recording.cam_T_target)
    return tmp_path


def test_time_offset_and_scale_estimated_from_stamped_files(streams: Path, recording, capsys) -> None:
    out = streams / "result.json"
    code, text, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                           "estimate", "--scale", "estimate", "-o", str(out), "-q"], capsys)
    assert code == 0, err
    data = json.loads(out.read_text())
    offset, scale = data["time_offset"], data["camera_scale"]
    # Measured 50.18 +- 0.20 ms and 2.0006 +- 0.0007 on this recording: margins of 5 of its sigmas.
    assert abs(offset["offset_s"] - OFFSET_S) < 5 * offset["std_s"] + 1e-4
    assert abs(scale["scale_m_per_unit"] - 2.0) < 5 * scale["std"]
    assert data["inputs"]["pairing"]["mode"] == "time_offset"
    assert data["inputs"]["stations"] == len(recording.camera_stamps)
    assert "clock offset (camera minus robot)" in text and "camera scale" in text
    error = pose_difference(np.array(data["hand_eye"]["matrix"]), recording.tcp_T_cam)
    assert error[1] < 1e-3  # measured 0.1 mm, 1-sigma 0.1-0.16 mm per axis


def test_a_given_offset_is_kept_and_reported(streams: Path, capsys) -> None:
    out = streams / "result.json"
    code, _, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                        "0.05", "--scale", "estimate", "-o", str(out), "-q"], capsys)
    assert code == 0, err
    data = json.loads(out.read_text())
    assert data["time_offset"]["offset_s"] == OFFSET_S and data["time_offset"]["std_s"] == 0.0


def test_time_offset_needs_stamps_in_both_files(streams: Path, recording, capsys) -> None:
    plain = streams / "camera.csv"
    rows = [",".join(f"{v:.12f}" for v in T[:3, :].ravel()) for T in recording.cam_T_target]
    plain.write_text("\n".join(rows) + "\n")
    code, _, err = run(["calibrate", str(streams / "robot.tum"), str(plain), "--time-offset", "estimate", "-o",
                        str(streams / "r.json")], capsys)
    assert code == 2
    assert err.count("\n") == 1 and "stamps" in err and "camera.csv" in err
    assert not (streams / "r.json").exists()


def test_time_offset_option_is_estimate_or_seconds(streams: Path, capsys) -> None:
    from gtsam_handeye import cli

    with pytest.raises(SystemExit) as info:
        cli.main(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset", "soon"])
    err = capsys.readouterr().err
    assert info.value.code == 2 and "'estimate' or seconds" in err and err.count("\n") == 1


def test_stride_takes_every_kth_camera_frame(streams: Path, recording, capsys) -> None:
    out = streams / "result.json"
    code, _, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                        "0.05", "--scale", "estimate", "--stride", "3", "-o", str(out), "-q"], capsys)
    assert code == 0, err
    data = json.loads(out.read_text())
    n = len(recording.camera_stamps)
    assert data["inputs"]["stations"] == len(range(0, n, 3)) and data["options"]["stride"] == 3
    # the stations' camera rows are every third row of the camera file (rows counted from 1)
    assert [r["camera_row"] for r in data["residuals"][:3]] == [1, 4, 7]


def test_stamp_pairing_options_are_refused_with_a_time_offset(streams: Path, capsys) -> None:
    for extra in (["--tolerance", "0.02"], ["--interpolate"]):
        code, _, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                            "estimate", *extra, "-o", str(streams / "r.json")], capsys)
        assert code == 2 and err.count("\n") == 1, err
        assert extra[0] in err and "--time-offset" in err and "`" not in err, err


def test_max_offset_is_the_command_lines_too(streams: Path, capsys) -> None:
    """The coarse search's remedy ("a larger max_offset") is a flag; a bound below the true 50 ms is found."""
    code, _, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                        "estimate", "--scale", "estimate", "--max-offset", "0.02", "-o", str(streams / "r.json")],
                       capsys)
    assert code == 2 and "end of the searched range" in err and "--max-offset" in err, err
    code, _, err = run(["calibrate", str(streams / "robot.tum"), str(streams / "camera.tum"), "--time-offset",
                        "0.05", "--max-offset", "0.2", "-o", str(streams / "r.json")], capsys)
    assert code == 2 and "--max-offset" in err and "--time-offset estimate" in err, err
