"""The pure functions of ``benchmarks/bench_realdata.py`` and its detection helpers (``benchmarks/_realdata.py``).

The jackknife is checked on a linear-Gaussian model, where the analytic standard error is known; the board
renumbering on simulated stations; the readers on small files; the detection on one real image of each
kind when the benchmark's data folder is present (skipped otherwise).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import _realdata as rd
import bench_realdata as bench

from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import simulation


def test_jackknife_equals_the_analytic_standard_error_of_least_squares() -> None:
    """y = A theta + e, e ~ N(0, s^2 I): the delete-one jackknife of the least-squares estimate matches
    ``s^2 inv(A^T A)``. With n = 400 a jackknife sigma is uncertain by about 1/sqrt(2 n) = 3.5 %; the
    margin is 12 % per parameter and 8 % for the blocks' sqrt-traces (seed fixed)."""
    rng = np.random.default_rng(7)
    n, s = 400, 0.3
    A = rng.normal(size=(n, 6)) * np.array([1.0, 2.0, 0.5, 1.0, 3.0, 1.5])
    y = A @ rng.normal(size=6) + s * rng.normal(size=n)
    full = np.linalg.lstsq(A, y, rcond=None)[0]
    keep = np.ones(n, dtype=bool)
    d = np.zeros((n, 6))
    for i in range(n):
        keep[i] = False
        d[i] = np.linalg.lstsq(A[keep], y[keep], rcond=None)[0] - full
        keep[i] = True
    jk = bench.jackknife_covariance(d)
    exact = s**2 * np.linalg.inv(A.T @ A)
    ratio = np.sqrt(np.diag(jk) / np.diag(exact))
    assert np.all(np.abs(ratio - 1.0) < 0.12), ratio
    for a, b in zip(bench.block_sigmas(jk), bench.block_sigmas(exact)):
        assert abs(a / b - 1.0) < 0.08
    # A common offset of the rows cancels.
    assert np.allclose(bench.jackknife_covariance(d + 5.0), jk)


def test_jackknife_needs_two_rows() -> None:
    with pytest.raises(ValueError, match="n >= 2"):
        bench.jackknife_covariance(np.zeros((1, 6)))


def test_block_sigmas_and_ratio_range() -> None:
    C = np.diag([1.0, 4.0, 4.0, 9.0, 16.0, 0.0])
    assert bench.block_sigmas(C) == pytest.approx((3.0, 5.0))
    assert bench.ratio_ok(0.7) and bench.ratio_ok(1.3) and not bench.ratio_ok(0.69) and not bench.ratio_ok(1.31)
    assert bench.jackknife_relative_error(9) == pytest.approx(0.25)


def test_random_halves_partition_and_repeat() -> None:
    halves = bench.random_halves(19, 5, seed=3)
    assert len(halves) == 5
    for a, b in halves:
        assert (len(a), len(b)) == (9, 10)
        assert sorted(np.r_[a, b].tolist()) == list(range(19))
    again = bench.random_halves(19, 5, seed=3)
    assert all(np.array_equal(a, c) for (a, _), (c, _) in zip(halves, again))


def test_leave_one_out_of_the_default_is_small_on_noise_free_stations() -> None:
    d = simulation.simulate(0, 0)
    full, deltas = bench.leave_one_out(bench.ghe_estimator(), d.base_T_tcp[:6], d.cam_T_target[:6], "eye_in_hand")
    assert deltas.shape == (6, 6)
    assert np.abs(deltas).max() < 1e-6
    rot, tra = pose_difference(full.hand_eye, d.tcp_T_cam)
    assert rot < 1e-6 and tra < 1e-6


def test_opencv_eye_to_hand_through_inverted_robot_poses() -> None:
    pytest.importorskip("cv2")
    from gtsam_handeye.geometry.poses import se3_inv

    d = simulation.simulate(1, 0)
    # The same loop read eye-to-hand: the tcp carries "the target" X, the fixed "camera" sees it.
    # base_T_tcp[i] X = Z fixed_T_mounted[i] with fixed_T_mounted = cam_T_target (eye-to-hand).
    cam_T_target = se3_inv(d.cam_T_target)  # eye-in-hand's fixed_T_mounted, used as an eye-to-hand reading
    est = bench.opencv_estimator("cv_PARK")(d.base_T_tcp, cam_T_target, "eye_to_hand")
    rot, tra = pose_difference(est.hand_eye, d.tcp_T_cam)
    assert rot < 1e-6 and tra < 1e-6


def test_resolve_flips_recovers_the_numbering(setup_name: str) -> None:
    from gtsam_handeye.geometry.poses import se3_inv

    d = simulation.simulate(2, 0)
    B = d.base_T_tcp
    C = d.cam_T_target if setup_name == "eye_in_hand" else se3_inv(d.cam_T_target)
    flip = rd.board_flip(rd.Target("chessboard", (9, 11), 0.02))
    mask = np.zeros(len(C), dtype=bool)
    mask[[1, 4, 5, 9, 12]] = True
    C_mixed = C.copy()
    C_mixed[mask] = C[mask] @ flip
    C_back, flipped = rd.resolve_flips(B, C_mixed, flip, setup_name)
    assert np.array_equal(flipped, mask)
    assert np.allclose(C_back, C)
    # A gross error in the first station's camera pose does not decide the others.
    from gtsam_handeye.geometry.poses import se3, so3_exp

    C_bad = C_mixed.copy()
    C_bad[0] = se3(so3_exp(np.array([0.0, 0.4, 0.0])), np.zeros(3)) @ C_bad[0]
    _, flipped = rd.resolve_flips(B, C_bad, flip, setup_name)
    assert np.array_equal(flipped[1:], mask[1:])


def test_symmetric_board() -> None:
    assert rd.symmetric_board(rd.Target("chessboard", (9, 11), 0.02))
    assert not rd.symmetric_board(rd.Target("chessboard", (9, 6), 0.02))
    assert not rd.symmetric_board(rd.Target("apriltag", (), 0.05))


def test_readers(tmp_path: Path) -> None:
    ros = tmp_path / "camera_info.yaml"
    ros.write_text("camera_matrix:\n  rows: 3\n  cols: 3\n  data: [600, 0, 320, 0, 601, 240, 0, 0, 1]\n"
                   "distortion_model: plumb_bob\ndistortion_coefficients:\n  rows: 1\n  cols: 5\n"
                   "  data: [-0.1, 0.02, 0.0, 0.001, 0.0]\n")
    cam = rd.read_ros_camera_info(ros)
    assert cam.K[0, 0] == 600 and cam.K[1, 2] == 240 and cam.dist[0] == -0.1 and cam.dist.shape == (5,)
    xml = tmp_path / "camera.xml"
    xml.write_text("<root><camera><model><px>607.5</px><py>607.6</py><u0>323.4</u0><v0>243.2</v0>"
                   "<kud>-0</kud></model></camera></root>")
    cam = rd.read_visp_camera_xml(xml)
    assert cam.K[0, 0] == 607.5 and cam.K[0, 2] == 323.4 and not cam.dist.any()
    xml.write_text("<root><camera><model><px>1</px><py>1</py><u0>0</u0><v0>0</v0><kud>0.1</kud></model></camera></root>")
    with pytest.raises(ValueError, match="kud"):
        rd.read_visp_camera_xml(xml)


def test_main_skips_without_data(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(["--data", str(tmp_path / "absent")]) == 0
    assert "skipped" in capsys.readouterr().out


def _data_dir() -> Path:
    data = Path(bench.parser().get_default("data"))
    if not (data / "visp_franka").is_dir():
        pytest.skip("the benchmark's real data are not present")
    return data


def test_detection_on_real_images() -> None:
    """One image of each of ViSP's sets against the poses stored beside them (computed with OpenCV alike;
    the chessboard's numbering may differ by the board's 180 deg turn)."""
    pytest.importorskip("cv2")
    data = _data_dir() / "visp_franka"
    for setup, sub in (("eye_in_hand", "data-eye-in-hand"), ("eye_to_hand", "data-eye-to-hand")):
        real = rd.load_visp(data / sub, setup)
        stored = json.loads((data / "derived" / f"{setup}_stations.json").read_text())["cam_T_target"]["xml"][0]
        det = rd.detect(real.images[0], real.target, real.intrinsics)
        assert det is not None and det.rms_px < 1.0
        candidates = [det.cam_T_target]
        if real.target.kind == "chessboard":
            candidates.append(det.cam_T_target @ rd.board_flip(real.target))
        rot, tra = min(pose_difference(T, np.asarray(stored)) for T in candidates)
        assert rot < np.deg2rad(0.2) and tra < 1e-3, (setup, rot, tra)


def test_simulate_like_closes_the_loop_without_noise(setup_name: str) -> None:
    """Zero sigmas: the simulated stations of a geometry fit the estimate they were made from exactly."""
    from gtsam_handeye.geometry.poses import se3_inv

    d = simulation.simulate(3, 0)
    C = d.cam_T_target if setup_name == "eye_in_hand" else se3_inv(d.cam_T_target)
    full = bench.ghe_estimator()(d.base_T_tcp, C, setup_name)
    B, C_sim = bench.simulate_like(d.base_T_tcp, bench.Estimate(full.hand_eye, robot_world=full.robot_world,
                                                                sigmas=(0.0, 0.0)), setup_name,
                                   np.random.default_rng(0))
    assert np.allclose(B, d.base_T_tcp) and np.allclose(C_sim, C, atol=1e-9)
    with pytest.raises(ValueError, match="robot_world and sigmas"):
        bench.simulate_like(d.base_T_tcp, bench.Estimate(full.hand_eye), setup_name, np.random.default_rng(0))
