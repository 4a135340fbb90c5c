"""The convention check refuses a reading that another fits much better; large data sets stay fast.

* A wrong convention (a file holding the inverse poses) is refused with exit status 2, one line naming the
  option to change relative to the user's own options and both fits, and nothing written; with
  ``--accept-convention`` it is a warning. The rule: 5x better in rotation OR translation.
* The checks are O(N): the rotation spread (exact, no comparison of every pair), the convention check
  (a bounded subset of stations) and the report (no patch per station, bounded labels).
* The report's panels are labelled (a) to (e), each once.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from gtsam_handeye import calibrate
from gtsam_handeye.files import ToolError, report, write_poses
from gtsam_handeye.files import diagnostics as dg
from gtsam_handeye.files.session import calibrate_files
from gtsam_handeye.geometry.poses import pose_difference, se3, se3_inv, so3_exp, so3_log
from gtsam_handeye.paper import geometries, noise_cases, simulation
from helpers import run

GAUSSIAN = noise_cases.CASES["robot_isotropic"]


def paper_data(seed: int, setup: str = "eye_in_hand") -> noise_cases.NoisyDataset:
    """The paper's 18 stations (or their eye-to-hand counterpart) with Gaussian robot noise."""
    rng = np.random.default_rng(seed)
    truth = geometries.paper_geometry(rng) if setup == "eye_in_hand" else geometries.paper_geometry_eye_to_hand(rng)
    return noise_cases.simulate_measurements(truth, GAUSSIAN, rng)


def tilt_data(seed: int, n: int = 20) -> noise_cases.NoisyDataset:
    """Eye-in-hand stations looking down at the target, tilted about the camera's x and y axes only.

    The robot's rotations then lie in a plane of rotation vectors, where the inverted robot poses fit the
    rotations as well as the right ones: only the translations tell the readings apart (the user's case).
    """
    rng = np.random.default_rng(seed)
    tcp_T_cam = simulation.random_hand_eye(rng, 0.10)
    base_T_target = simulation.random_hand_eye(rng, 0.60)
    down = np.diag([1.0, -1.0, -1.0])
    stations = []
    for _ in range(n):
        rotation = down @ so3_exp(np.r_[np.deg2rad(rng.uniform(-30.0, 30.0, 2)), 0.0])
        aim = np.r_[rng.uniform(-0.05, 0.05, 2), 0.0]
        stations.append(se3(rotation, aim - 0.5 * rotation[:, 2]))
    truth = geometries.truth_from_stations("tilt", "eye_in_hand", tcp_T_cam, base_T_target,
                                           se3_inv(np.array(stations)))
    return noise_cases.simulate_measurements(truth, GAUSSIAN, rng)


@pytest.fixture()
def tilt_files(tmp_path: Path) -> tuple[Path, Path, noise_cases.NoisyDataset]:
    """The tilt stations written with the robot file holding tcp_T_base (the user forgot --robot-inverse)."""
    d = tilt_data(3)
    robot, camera = tmp_path / "tcp_T_base.csv", tmp_path / "camera.csv"
    write_poses(robot, se3_inv(d.base_T_tcp))
    write_poses(camera, d.cam_T_target)
    (tmp_path / "out").mkdir()
    return robot, camera, d


# --- the rule ---------------------------------------------------------------------------------------------


def test_the_rule_is_five_times_better_in_rotation_or_translation() -> None:
    assert dg.CONVENTION_FACTOR == 5.0
    d = tilt_data(3)
    check = dg.check_convention(se3_inv(d.base_T_tcp), d.cam_T_target, "AX=ZB", "eye_in_hand")
    given, inverted = np.array(check.fits["as given"]), np.array(check.fits["robot inverted"])
    # The user's case: the rotations fit either reading (a 3x gain in both, the old rule, is not there) ...
    assert given[0] / inverted[0] < 3.0
    # ... the translations fit one much better.
    assert given[1] / inverted[1] > dg.CONVENTION_FACTOR
    assert check.suspicious and "robot inverted" in check.better
    assert "pass `robot_inverse=True`" in check.message


def test_right_data_pass_the_check(setup_name: str) -> None:
    for seed in range(3):
        d = paper_data(seed, setup_name)
        for formulation in ("AX=ZB", "AX=XB"):
            for n in (4, 18):
                check = dg.check_convention(d.base_T_tcp[:n], d.cam_T_target[:n], formulation, setup_name)
                assert not check.suspicious, (seed, formulation, n, check.fits)
                assert set(check.fits) == {"as given", "robot inverted", "camera inverted", "both inverted"}


# --- the command line: refused, nothing written; accepted with the flag -----------------------------------


def test_forgotten_robot_inverse_is_refused_and_nothing_is_written(tilt_files, capsys) -> None:
    robot, camera, _ = tilt_files
    out, png = robot.parent / "out/result.json", robot.parent / "out/report.png"
    code, stdout, err = run(["calibrate", str(robot), str(camera), "-o", str(out), "--report", str(png)], capsys)
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), err
    assert "pass --robot-inverse" in err and "--accept-convention" in err
    assert err.count(" deg / ") >= 2 and "as given" in err  # the better fit and the fit as given
    assert "`" not in err  # library options rewritten as flags
    assert not out.exists() and not png.exists() and list((robot.parent / "out").iterdir()) == []


def test_the_flag_the_message_names_gives_the_truth(tilt_files, capsys) -> None:
    robot, camera, d = tilt_files
    out = robot.parent / "out/result.json"
    code, _, err = run(["calibrate", str(robot), str(camera), "--robot-inverse", "-o", str(out), "-q"], capsys)
    payload = json.loads(out.read_text())
    assert code == 0 and "fit much better" not in err
    assert not any("fit much better" in w for w in payload["warnings"])
    rot, tra = pose_difference(np.array(payload["hand_eye"]["matrix"]), d.truth.tcp_T_mounted)
    assert np.rad2deg(rot) < 0.5 and tra < 5e-3


def test_accept_convention_keeps_the_poses_with_a_warning(tilt_files, capsys) -> None:
    robot, camera, _ = tilt_files
    out = robot.parent / "out/result.json"
    code, _, err = run(["calibrate", str(robot), str(camera), "--accept-convention", "-o", str(out), "-q"], capsys)
    assert code == 0 and out.is_file()
    assert "warning: " in err and "pass --robot-inverse" in err
    payload = json.loads(out.read_text())
    assert any("fit much better" in w and "--robot-inverse" in w for w in payload["warnings"])
    fits = payload["convention_check"]
    assert fits["robot inverted"][1] * dg.CONVENTION_FACTOR < fits["as given"][1]


def test_a_wrong_camera_inverse_says_drop_it(tmp_path: Path, capsys) -> None:
    d = paper_data(0)
    write_poses(tmp_path / "robot.csv", d.base_T_tcp)
    write_poses(tmp_path / "camera.csv", d.cam_T_target)  # cam_T_target: right as it is
    args = ["calibrate", str(tmp_path / "robot.csv"), str(tmp_path / "camera.csv"), "-q"]
    code, _, err = run(args + ["--camera-inverse"], capsys)
    assert code == 2 and "drop --camera-inverse" in err and "pass --camera-inverse" not in err
    code, _, err = run(args, capsys)
    assert code == 0 and "fit much better" not in err


def test_a_wrong_robot_inverse_says_drop_it_eye_to_hand(tmp_path: Path, capsys) -> None:
    d = paper_data(1, "eye_to_hand")
    write_poses(tmp_path / "robot.npy", d.base_T_tcp)
    write_poses(tmp_path / "camera.npy", d.cam_T_target)
    args = ["calibrate", str(tmp_path / "robot.npy"), str(tmp_path / "camera.npy"), "--setup", "eye_to_hand", "-q"]
    code, _, err = run(args + ["--robot-inverse"], capsys)
    assert code == 2 and "drop --robot-inverse" in err
    assert "--setup eye_in_hand" in err  # a camera inversion is also the other set-up
    assert run(args, capsys)[0] == 0


def test_axxb_is_checked_too(tmp_path: Path, capsys) -> None:
    d = paper_data(2)
    write_poses(tmp_path / "tcp_T_base.csv", se3_inv(d.base_T_tcp))
    write_poses(tmp_path / "camera.csv", d.cam_T_target)
    code, _, err = run(["calibrate", str(tmp_path / "tcp_T_base.csv"), str(tmp_path / "camera.csv"),
                        "--formulation", "AX=XB", "-q"], capsys)
    assert code == 2 and "--robot-inverse" in err


def test_exit_status_two_from_the_console(tilt_files) -> None:
    robot, camera, _ = tilt_files
    done = subprocess.run([sys.executable, "-m", "gtsam_handeye.cli", "calibrate", str(robot), str(camera)],
                          capture_output=True, text=True)
    assert done.returncode == 2 and done.stderr.startswith("error: ") and "Traceback" not in done.stderr


def test_library_refuses_unless_accepted(tilt_files) -> None:
    robot, camera, _ = tilt_files
    with pytest.raises(ToolError, match=r"pass `robot_inverse=True`.*`accept_convention=True`"):
        calibrate_files(str(robot), str(camera))
    payload, _, _ = calibrate_files(str(robot), str(camera), accept_convention=True)
    assert any("`robot_inverse=True`" in w for w in payload["warnings"])
    payload, _, _ = calibrate_files(str(robot), str(camera), robot_inverse=True)
    assert not any("fit much better" in w for w in payload["warnings"])


# --- the rotation spread: exact, without every pair ---------------------------------------------------------


def _largest_by_pairs(R: np.ndarray) -> float:
    """The old check: every pair."""
    n = len(R)
    return max(float(np.rad2deg(np.linalg.norm(so3_log(R[i].T @ R[j])))) for i in range(n) for j in range(i + 1, n))


def _rotations(rng: np.random.Generator, n: int, spread_deg: float, shell: bool = False) -> np.ndarray:
    """``n`` rotations within ``spread_deg`` of a random one (on the shell of that ball with ``shell``)."""
    centre = so3_exp(rng.normal(size=3))
    w = rng.normal(size=(n, 3))
    w /= np.linalg.norm(w, axis=1, keepdims=True)
    w *= np.deg2rad(spread_deg) * (1.0 if shell else rng.uniform(size=(n, 1)) ** (1 / 3))
    return np.array([centre @ so3_exp(v) for v in w])


@pytest.mark.parametrize("n, spread, shell", [(2, 5.0, False), (3, 3.0, False), (40, 6.0, False), (300, 7.0, False),
                                              (300, 7.0, True), (700, 4.0, False), (120, 40.0, False),
                                              (600, 9.0, True)])
def test_largest_rotation_is_that_of_every_pair(n: int, spread: float, shell: bool) -> None:
    rng = np.random.default_rng(n)
    R = _rotations(rng, n, spread, shell)
    brute = _largest_by_pairs(R)
    fast = dg.largest_rotation_below(R, dg.SMALL_ROTATION_DEG)
    if brute >= dg.SMALL_ROTATION_DEG:
        assert fast is None
    else:
        assert fast == pytest.approx(brute, abs=1e-9)
    assert dg.largest_rotation_below(R, brute + 1e-6) == pytest.approx(brute, abs=1e-9)
    assert dg.largest_rotation_below(R, brute - 1e-6) is None


def test_small_rotation_warning_unchanged_on_small_data() -> None:
    rng = np.random.default_rng(5)
    R = _rotations(rng, 12, 5.0)
    B = np.array([se3(r, rng.normal(size=3)) for r in R])
    (warning,) = [w for w in dg.data_warnings(B) if "largest rotation" in w]
    assert f"is {_largest_by_pairs(R):.1f} deg" in warning


def test_rotation_spread_of_many_stations_is_quick() -> None:
    rng = np.random.default_rng(1)
    wide = np.array([so3_exp(v) for v in rng.normal(size=(20_000, 3))])
    narrow = _rotations(rng, 20_000, 5.0)  # the worst case: every rotation within the limit of the others
    start = time.perf_counter()
    assert dg.largest_rotation_below(wide, dg.SMALL_ROTATION_DEG) is None
    assert 0.0 < dg.largest_rotation_below(narrow, dg.SMALL_ROTATION_DEG) <= 10.0
    assert time.perf_counter() - start < 5.0  # the old check: 2e8 pairs, hours


def test_convention_check_calibrates_a_bounded_subset() -> None:
    truth = geometries.cap_geometry(np.random.default_rng(0), 1500)
    d = noise_cases.simulate_measurements(truth, GAUSSIAN, np.random.default_rng(1))
    start = time.perf_counter()
    right = dg.check_convention(d.base_T_tcp, d.cam_T_target, "AX=ZB", "eye_in_hand")
    wrong = dg.check_convention(se3_inv(d.base_T_tcp), d.cam_T_target, "AX=ZB", "eye_in_hand")
    assert time.perf_counter() - start < 20.0  # on all stations: about a minute
    assert right.stations == wrong.stations == dg.CONVENTION_STATIONS
    assert not right.suspicious and wrong.suspicious
    assert f"on {dg.CONVENTION_STATIONS} of 1500 stations" in wrong.message


# --- the report ---------------------------------------------------------------------------------------------


def _drawn_figure(monkeypatch, *args, **kwargs) -> Figure:
    """The figure :func:`report.write_report` saves (its ``savefig`` is recorded, then run)."""
    figures: list[Figure] = []
    save = Figure.savefig

    def record(self: Figure, *a, **k) -> None:
        figures.append(self)
        save(self, *a, **k)

    monkeypatch.setattr(Figure, "savefig", record)
    report.write_report(*args, **kwargs)
    return figures[0]


def test_report_panels_are_labelled_a_to_e_once(monkeypatch, tmp_path: Path) -> None:
    d = paper_data(0)
    result = calibrate(d.base_T_tcp, d.cam_T_target)
    fig = _drawn_figure(monkeypatch, tmp_path / "r.png", result, d.base_T_tcp, d.cam_T_target)
    labels = [ax.get_title(loc="left").split(" ")[0] for ax in fig.axes if ax.get_title(loc="left")]
    assert labels == ["(a)", "(b)", "(c)", "(d)", "(e)"]
    assert report.__doc__ is not None and report.__doc__.count("(a)") == 1


def test_report_of_many_stations_draws_no_patch_per_station(monkeypatch, tmp_path: Path) -> None:
    truth = geometries.cap_geometry(np.random.default_rng(2), 2000)
    d = noise_cases.simulate_measurements(truth, GAUSSIAN, np.random.default_rng(3))
    result = calibrate(d.base_T_tcp, d.cam_T_target)
    everything = np.ones(len(result.residuals), dtype=bool)  # every row an outlier: labels stay bounded
    start = time.perf_counter()
    fig = _drawn_figure(monkeypatch, tmp_path / "r.png", result, d.base_T_tcp, d.cam_T_target, outliers=everything)
    assert time.perf_counter() - start < 15.0  # 4,000 bars and 4,000 labels: about a minute
    assert (tmp_path / "r.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    theta, o_tra = fig.axes[0], fig.axes[1]
    for ax in (theta, o_tra):
        assert len(ax.patches) <= report.MAX_BARS
        assert len(ax.texts) <= report.MAX_OUTLIER_LABELS
    assert "of 2000 stations" in fig.axes[3].get_title(loc="left")
