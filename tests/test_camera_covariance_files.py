"""Camera covariance files: the formats round-trip, bad files are refused in one line, the CLI uses them."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import gtsam
import numpy as np
import pytest

from gtsam_handeye.files import InputError, PoseTable, pair_by_stamp, read_poses, write_poses
from gtsam_handeye.files import session as tool
from gtsam_handeye.files.covariances import (
    COVARIANCE_FORMATS,
    covariances_per_pose,
    invert_covariances,
    read_covariances,
    station_covariances,
    write_covariances,
)
from gtsam_handeye.geometry.poses import adjoint, pose_difference, se3, se3_inv, so3_exp
from gtsam_handeye.paper import geometries as geo
from gtsam_handeye.paper import noise_cases as nc
from gtsam_handeye.paper.sample_data import load_sample
from helpers import run

SAMPLES = Path(__file__).resolve().parents[1] / "gtsam_handeye" / "data" / "samples"


def random_covariances(rng: np.random.Generator, n: int) -> np.ndarray:
    """(n, 6, 6) full, well-conditioned covariances of PnP size: ~0.05 deg and ~0.3 mm, correlated."""
    std = np.concatenate([np.full(3, np.deg2rad(0.05)), np.full(3, 3e-4)])
    out = []
    for _ in range(n):
        A = rng.normal(size=(6, 6))
        corr = A @ A.T + 6 * np.eye(6)
        d = 1.0 / np.sqrt(np.diag(corr))
        C = (std * d)[:, None] * corr * (std * d)[None, :]
        out.append(0.5 * (C + C.T))  # exactly symmetric (the CSV holds the upper triangle only)
    return np.array(out)


def diagonal(rng: np.random.Generator, n: int) -> np.ndarray:
    std = np.concatenate([rng.uniform(1e-4, 1e-3, (n, 3)), rng.uniform(1e-4, 1e-3, (n, 3))], axis=1)
    return np.array([np.diag(s**2) for s in std])


def camera_table(poses: np.ndarray, stamps: np.ndarray | None = None, path: str = "camera.csv") -> PoseTable:
    rows = tuple(range(2, len(poses) + 2))  # CSV line numbers after a header
    return PoseTable(poses, stamps, rows, path, "csv-quat-xyzw")


# --- the formats --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("name, fmt, with_stamps", [
    ("c.csv", "csv-upper", False), ("c.csv", "csv-upper", True), ("c.json", "json-covariances", False),
    ("c.json", "json-covariances", True), ("c.yaml", "yaml-covariances", True), ("c.yml", "yaml-covariances", False),
    ("c.npy", "npy-covariances", False),
])
def test_full_covariances_round_trip_exactly(tmp_path: Path, name: str, fmt: str, with_stamps: bool) -> None:
    covs = random_covariances(np.random.default_rng(1), 5)
    stamps = np.array([0.5, 1.25, 2.0, 3.0e-7, 4.0]) if with_stamps else None
    assert write_covariances(tmp_path / name, covs, stamps) == fmt
    table = read_covariances(tmp_path / name)
    assert table.format == fmt and len(table) == 5
    assert np.array_equal(table.covariances, covs)
    assert (table.stamps is None) == (stamps is None)
    if stamps is not None:
        assert np.array_equal(table.stamps, stamps)


@pytest.mark.parametrize("with_stamps", [False, True])
def test_standard_deviations_round_trip(tmp_path: Path, with_stamps: bool) -> None:
    covs = diagonal(np.random.default_rng(2), 4)
    stamps = np.arange(4.0) if with_stamps else None
    assert write_covariances(tmp_path / "s.csv", covs, stamps, fmt="csv-std") == "csv-std"
    table = read_covariances(tmp_path / "s.csv")
    assert table.format == "csv-std" and table.rows == (2, 3, 4, 5)
    np.testing.assert_allclose(table.covariances, covs, rtol=1e-15, atol=0)  # std = sqrt(var) and back
    with pytest.raises(ValueError, match="not diagonal"):
        write_covariances(tmp_path / "full.csv", random_covariances(np.random.default_rng(0), 2), fmt="csv-std")


def test_hand_written_csv_files(tmp_path: Path) -> None:
    (tmp_path / "std.csv").write_text(
        "# from the PnP\nname, STD_TZ,std_ty,std_tx,std_rz,std_ry,std_rx, stamp\n"
        "a, 0.003, 0.002, 0.001, 3e-4, 2e-4, 1e-4, 7.5\n\nb,1,1,1,1,1,1,8\n")
    table = read_covariances(tmp_path / "std.csv")
    np.testing.assert_allclose(table.covariances[0], np.diag(np.array([1e-4, 2e-4, 3e-4, 1e-3, 2e-3, 3e-3]) ** 2))
    assert table.rows == (3, 5) and np.array_equal(table.stamps, [7.5, 8.0])
    C = random_covariances(np.random.default_rng(3), 1)[0]
    upper = {f"c{i + 1}{j + 1}": C[i, j] for i in range(6) for j in range(i, 6)}
    names = list(upper)[::-1]  # any column order
    (tmp_path / "up.csv").write_text(",".join(names) + "\n" + ",".join(repr(float(upper[n])) for n in names) + "\n")
    assert np.array_equal(read_covariances(tmp_path / "up.csv").covariances[0], C)


def test_millimetres_scale_the_translation_rows_and_columns(tmp_path: Path) -> None:
    C_m = random_covariances(np.random.default_rng(4), 3)
    D = np.diag([1.0, 1.0, 1.0, 1e3, 1e3, 1e3])
    write_covariances(tmp_path / "mm.npy", D @ C_m @ D)  # the same covariances, translation in mm
    np.testing.assert_allclose(read_covariances(tmp_path / "mm.npy", units="mm").covariances, C_m, rtol=1e-12)
    (tmp_path / "mm.csv").write_text("std_rx,std_ry,std_rz,std_tx,std_ty,std_tz\n0.001,0.001,0.001,0.2,0.2,0.8\n")
    np.testing.assert_allclose(np.diag(read_covariances(tmp_path / "mm.csv", units="mm").covariances[0]),
                               np.array([1e-3, 1e-3, 1e-3, 2e-4, 2e-4, 8e-4]) ** 2, rtol=1e-12)


# --- matching to the camera poses and to the paired stations -------------------------------------------------


def test_matched_by_stamp_in_any_order_and_selected_by_the_pairing(tmp_path: Path) -> None:
    s = load_sample()
    n = len(s.cam_T_target)
    covs = random_covariances(np.random.default_rng(5), n)
    cam_stamps = 4.0 * np.arange(n) + 0.003
    order = np.random.default_rng(6).permutation(n)
    write_covariances(tmp_path / "c.csv", covs[order], cam_stamps[order])
    camera = camera_table(s.cam_T_target, cam_stamps)
    per_pose = covariances_per_pose(read_covariances(tmp_path / "c.csv"), camera)
    assert np.array_equal(per_pose, covs)
    # The robot misses stations 3 and 10: the pairing keeps the others, and so do the covariances.
    keep = np.array([k for k in range(n) if k not in (3, 10)])
    robot = PoseTable(s.base_T_tcp[keep], cam_stamps[keep] - 0.003, tuple(range(2, len(keep) + 2)), "r.csv", "tum")
    _, C, report = pair_by_stamp(robot, camera)
    assert report["unpaired_camera"] == [camera.rows[3], camera.rows[10]]
    picked = station_covariances(per_pose, camera, report["camera_rows"])
    assert np.array_equal(picked, covs[keep]) and np.array_equal(C, s.cam_T_target[keep])


def test_load_stations_pairs_the_covariances_with_the_camera_rows(files: Path) -> None:
    lines = (files / "in/camera.csv").read_text().splitlines()
    (files / "in/camera_17.csv").write_text("\n".join(lines[:5] + lines[6:]) + "\n")  # station 4 (line 6) dropped
    camera = read_poses(files / "in/camera.csv")
    covs = random_covariances(np.random.default_rng(7), len(camera))
    write_covariances(files / "in/cov.csv", covs, camera.stamps)  # all 18: one is for a pose no longer there
    with pytest.raises(tool.ToolError, match=r"cov.csv:6: stamp 16.003 s matches no pose"):
        tool.load_stations(str(files / "in/robot.csv"), str(files / "in/camera_17.csv"),
                           camera_covariances_path=str(files / "in/cov.csv"))
    st = tool.load_stations(str(files / "in/robot.tum"), str(files / "in/camera.csv"),
                            camera_covariances_path=str(files / "in/cov.csv"))
    assert st.camera_covariances is not None and np.array_equal(st.camera_covariances, covs)


def test_inverse_pose_covariance_is_the_adjoint_map() -> None:
    """inv(Exp(f) @ P) = Exp(-Ad(inv(P)) f) @ inv(P) exactly, so the covariance maps with Ad(inv(P))."""
    rng = np.random.default_rng(8)
    P = se3(so3_exp(rng.normal(size=3)), rng.normal(size=3) * 0.4)  # target_T_cam
    A = adjoint(se3_inv(P))
    for _ in range(5):
        f = rng.normal(size=6) * 0.05
        measured_inverse = se3_inv(gtsam.Pose3.Expmap(f).matrix() @ P)
        e = gtsam.Pose3.Logmap(gtsam.Pose3(measured_inverse @ P))  # measured_inverse = Exp(e) @ inv(P)
        np.testing.assert_allclose(e, -A @ f, atol=1e-12)
    C = random_covariances(rng, 1)
    np.testing.assert_allclose(invert_covariances(P[None], C)[0], A @ C[0] @ A.T, rtol=1e-12, atol=1e-20)


def test_camera_inverse_gives_the_same_calibration(files: Path) -> None:
    """target_T_cam poses with their (target-axes) covariances calibrate as cam_T_target with camera-axes ones."""
    s = load_sample()
    covs = random_covariances(np.random.default_rng(9), len(s.cam_T_target))
    P = se3_inv(s.cam_T_target)
    covs_file = adjoint(P) @ covs @ np.swapaxes(adjoint(P), 1, 2)  # the same errors, in the target axes
    write_poses(files / "in/target_T_cam.npy", P)
    write_covariances(files / "in/cov_cam.npy", covs)
    write_covariances(files / "in/cov_target.npy", covs_file)
    direct, _, _ = tool.calibrate_files(str(files / "in/robot.npy"), str(files / "in/camera.json"),
                                        camera_covariances_path=str(files / "in/cov_cam.npy"))
    inverse, _, st = tool.calibrate_files(str(files / "in/robot.npy"), str(files / "in/target_T_cam.npy"),
                                          camera_inverse=True, camera_covariances_path=str(files / "in/cov_target.npy"))
    np.testing.assert_allclose(st.camera_covariances, covs, rtol=1e-9, atol=1e-20)
    np.testing.assert_allclose(inverse["hand_eye"]["matrix"], direct["hand_eye"]["matrix"], atol=1e-9)
    assert inverse["inputs"]["camera_covariances"]["transformed_to_cam_T_target"] is True


# --- the command: recorded in the result, bad input refused -------------------------------------------------


def test_cli_records_the_file_in_the_result(files: Path, capsys) -> None:
    camera = read_poses(files / "in/camera.csv")
    write_covariances(files / "in/cov.csv", diagonal(np.random.default_rng(10), len(camera)), camera.stamps,
                      fmt="csv-std")
    out = files / "out/result.json"
    code, stdout, _ = run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "-o", str(out),
                           "--camera-covariances", str(files / "in/cov.csv"), "-q"], capsys)
    assert code == 0 and "camera covariances: " in stdout
    inputs = json.loads(out.read_text())["inputs"]
    assert inputs["camera_covariances"] == {"path": str(files / "in/cov.csv"), "format": "csv-std",
                                            "covariances": 18, "matched": "stamp",
                                            "transformed_to_cam_T_target": False}
    code, stdout, _ = run(["calibrate", str(files / "in/robot.csv"), str(files / "in/camera.csv"), "--json"], capsys)
    assert code == 0 and json.loads(stdout)["inputs"]["camera_covariances"] is None


def _bad_files(d: Path) -> dict[str, tuple[str, str | None, str, list[str]]]:
    """name -> (covariance file, row needle, message needle, extra options); the camera file is camera.json."""
    rng = np.random.default_rng(11)
    good = random_covariances(rng, 18)
    write_covariances(d / "count.npy", good[:17])
    asym = good.copy()
    asym[4, 0, 3] *= 1.001
    (d / "asym.json").write_text(json.dumps({"covariances": asym.tolist()}))
    not_pd = good.copy()
    not_pd[6] = np.diag([1e-6, 1e-6, -1e-8, 1e-8, 1e-8, 1e-8])
    np.save(d / "not_pd.npy", not_pd)
    rank = good.copy()
    rank[2] = np.outer(np.ones(6), np.ones(6)) * 1e-6
    np.save(d / "rank.npy", rank)
    write_covariances(d / "upper.csv", good)
    lines = (d / "upper.csv").read_text().splitlines()
    lines[3] = ",".join(lines[3].split(",")[:-1] + ["nan"])
    (d / "nan.csv").write_text("\n".join(lines) + "\n")
    inf = good.tolist()
    inf[8][5][5] = "inf"
    (d / "inf.yaml").write_text(json.dumps({"covariances": inf}))  # JSON is YAML
    std = ["std_rx,std_ry,std_rz,std_tx,std_ty,std_tz"] + ["0.001,0.001,0.001,0.0002,0.0002,0.0008"] * 18
    (d / "negative.csv").write_text("\n".join(std[:9] + ["0.001,-0.001,0.001,0.0002,0.0002,0.0008"] + std[10:]) + "\n")
    (d / "zero.csv").write_text("\n".join(std[:5] + ["0.001,0.001,0.001,0,0.0002,0.0008"] + std[6:]) + "\n")
    (d / "header.csv").write_text("rx,ry,rz,tx,ty,tz\n" + "\n".join(std[1:]) + "\n")
    (d / "stamped.csv").write_text("stamp," + std[0] + "\n" + "\n".join(f"{k}.0,{r}" for k, r in enumerate(std[1:]))
                                   + "\n")
    return {
        "wrong count": ("count.npy", None, "17 covariances for the 18 poses", []),
        "not symmetric": ("asym.json", ":5:", "not symmetric", []),
        "not positive definite": ("not_pd.npy", ":7:", "not positive definite", []),
        "singular": ("rank.npy", ":3:", "not positive definite", []),
        "NaN": ("nan.csv", ":4:", "not finite", []),
        "inf": ("inf.yaml", ":9:", "NaN or inf", []),
        "negative std": ("negative.csv", ":10:", "std_ry = -0.001 is not positive", []),
        "zero std": ("zero.csv", ":6:", "std_tx = 0 is not positive", []),
        "no covariance columns": ("header.csv", ":1:", "no covariance columns", []),
        "stamps but camera without": ("stamped.csv", None, "has none", []),
        "missing file": ("missing.csv", None, "does not exist", []),
        "unknown extension": ("cov.txt", None, "unknown covariance file type", []),
        "AX=XB": ("count.npy", None, "AX=ZB formulation only: pass --formulation AX=ZB", ["--formulation", "AX=XB"]),
        "paper noise": ("count.npy", None, "--noise auto", ["--noise", "paper"]),
    }


@pytest.mark.parametrize("case", ["wrong count", "not symmetric", "not positive definite", "singular", "NaN", "inf",
                                  "negative std", "zero std", "no covariance columns", "stamps but camera without",
                                  "missing file", "unknown extension", "AX=XB", "paper noise"])
def test_bad_covariance_files_are_refused(files: Path, capsys, case: str) -> None:
    (files / "in/cov.txt").write_text("1 2 3\n")
    name, row, needle, extra = _bad_files(files / "in")[case]
    out, png = files / "out/result.json", files / "out/report.png"
    code, stdout, stderr = run(["calibrate", str(files / "in/robot.npy"), str(files / "in/camera.json"), "-o",
                                str(out), "--report", str(png), "--camera-covariances", str(files / "in" / name),
                                *extra], capsys)
    lines = stderr.strip().splitlines()
    assert code == 2 and stdout == "" and "Traceback" not in stderr
    assert len(lines) == 1 and lines[0].startswith(f"error: {files / 'in' / name}"), stderr
    assert needle in lines[0], lines[0]
    if row:
        assert lines[0].startswith(f"error: {files / 'in' / name}{row} "), lines[0]
    assert lines[0].count(": ") >= 2  # 'error: FILE[:ROW]: what is wrong: what to do'
    assert list((files / "out").iterdir()) == []  # nothing written


def test_library_errors_are_input_errors(tmp_path: Path) -> None:
    (tmp_path / "e.json").write_text('{"poses": []}')
    with pytest.raises(InputError, match=r"e.json: the JSON object has keys 'poses' but no 'covariances'"):
        read_covariances(tmp_path / "e.json")
    with pytest.raises(InputError, match="units must be"):
        read_covariances(tmp_path / "e.json", units="cm")
    assert set(COVARIANCE_FORMATS) == {"csv-std", "csv-upper", "json-covariances", "yaml-covariances",
                                       "npy-covariances"}


# --- end to end: the covariances make the calibration more accurate ------------------------------------------

#: Fixed seeds of the end-to-end comparison.
SEEDS = (0, 1, 2, 3)
#: The mean hand-eye error with the covariance file must be at most this fraction of the error without.
MARGIN = 0.8


def _heteroscedastic_camera_dominant(truth: geo.Truth, rng: np.random.Generator) -> nc.NoisyDataset:
    """``camera_dominant`` with the camera covariance scaled per station by a factor in [1, 100] (std 1-10x).

    Real PnP covariances differ per image (distance, blur, view angle); with one covariance for every
    station the tool's own per-axis camera model already fits them, and a file adds little.
    """
    base = nc.CASES["camera_dominant"]
    scale = rng.uniform(1.0, 10.0, truth.n) ** 2
    return nc.simulate_measurements(truth, dataclasses.replace(base, cov_cam=scale[:, None, None] * base.cov_cam), rng)


def test_covariance_file_makes_the_cli_calibration_closer_to_the_truth(tmp_path: Path, capsys) -> None:
    errors = []
    for seed in SEEDS:
        rng = np.random.default_rng(seed)
        truth = geo.cap_geometry(rng)
        data = _heteroscedastic_camera_dominant(truth, rng)
        d = tmp_path / f"seed{seed}"
        d.mkdir()
        write_poses(d / "robot.csv", data.base_T_tcp)
        write_poses(d / "camera.csv", data.cam_T_target)
        write_covariances(d / "cov.csv", data.camera_covariances, fmt="csv-std")
        row = []
        for extra in ([], ["--camera-covariances", str(d / "cov.csv")]):
            code, stdout, stderr = run(["calibrate", str(d / "robot.csv"), str(d / "camera.csv"), "--json", "-q",
                                        *extra], capsys)
            assert code == 0, stderr
            rot, tra = pose_difference(np.array(json.loads(stdout)["hand_eye"]["matrix"]), truth.tcp_T_mounted)
            row += [np.rad2deg(rot), tra * 1e3]
        errors.append(row)
    e = np.mean(errors, axis=0)  # [rot without, tra without, rot with, tra with] in deg and mm
    print(f"mean hand-eye error without the file {e[0]:.4f} deg {e[1]:.4f} mm, with {e[2]:.4f} deg {e[3]:.4f} mm")
    assert e[2] < MARGIN * e[0], e
    assert e[3] < MARGIN * e[1], e
