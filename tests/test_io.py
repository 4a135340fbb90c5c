"""Pose file reading and writing (gtsam_handeye.files): round trips, user-facing errors, pairing, atomic writes."""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np
import pytest
import yaml

from gtsam_handeye.files import (
    InputError,
    OutputError,
    PoseTable,
    atomic,
    pair_by_stamp,
    read_poses,
    samples,
    write_poses,
    write_visp,
)
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, quat_xyzw_to_matrix, se3, so3_exp
from gtsam_handeye.paper.sample_data import load_sample

SAMPLE = load_sample()
POSES = SAMPLE.base_T_tcp
STAMPS = 100.0 + 0.25 * np.arange(len(POSES))


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_text(text)
    return p


# ---------------------------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------------------------

STAMPED = ["csv-quat-xyzw", "csv-quat-wxyz", "csv-rotvec", "json-matrices", "yaml-matrices", "tum"]
EXT = {"csv-quat-xyzw": ".csv", "csv-quat-wxyz": ".csv", "csv-rotvec": ".csv", "json-matrices": ".json",
       "yaml-matrices": ".yaml", "tum": ".tum", "npy": ".npy"}


@pytest.mark.parametrize("fmt", STAMPED)
def test_round_trip_with_stamps(tmp_path, fmt):
    path = tmp_path / f"poses{EXT[fmt]}"
    assert write_poses(path, POSES, STAMPS, fmt=fmt) == fmt
    t = read_poses(path)
    assert isinstance(t, PoseTable)
    assert t.format == fmt and t.path == str(path) and len(t) == len(POSES)
    np.testing.assert_allclose(t.poses, POSES, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.stamps, STAMPS)
    assert len(t.rows) == len(POSES)


@pytest.mark.parametrize("fmt", ["csv-quat-xyzw", "csv-rotvec", "json-matrices", "yaml-matrices", "npy"])
def test_round_trip_without_stamps(tmp_path, fmt):
    path = tmp_path / f"poses{EXT[fmt]}"
    write_poses(path, POSES, fmt=fmt)
    t = read_poses(path)
    assert t.format == fmt and t.stamps is None
    np.testing.assert_allclose(t.poses, POSES, rtol=0, atol=1e-12)


def test_matrix_formats_are_exact(tmp_path):
    for name in ("p.json", "p.yaml", "p.yml", "p.npy"):
        write_poses(tmp_path / name, POSES)
        np.testing.assert_array_equal(read_poses(tmp_path / name).poses, POSES)


def test_format_from_extension(tmp_path):
    for name, fmt in (("a.csv", "csv-quat-xyzw"), ("a.json", "json-matrices"), ("a.yml", "yaml-matrices"),
                      ("a.npy", "npy"), ("a.txt", "tum")):
        write_poses(tmp_path / name, POSES, STAMPS if fmt not in ("npy",) else None)
        assert read_poses(tmp_path / name).format == fmt


def test_csv_rows_are_line_numbers(tmp_path):
    p = tmp_path / "p.csv"
    write_poses(p, POSES[:3], STAMPS[:3])
    assert read_poses(p).rows == (2, 3, 4)
    header, *rows = p.read_text().splitlines()
    p.write_text("\n".join(["# robot poses", "", header, "", "  ", rows[0], "# skipped", rows[1], rows[2]]) + "\n")
    assert read_poses(p).rows == (6, 8, 9)


def test_visp_round_trip_and_natural_order(tmp_path):
    poses = np.concatenate([POSES, POSES[:4]])  # 22 stations: pose_fPe_10 must not sort before pose_fPe_2
    files = write_visp(tmp_path, poses, "pose_fPe")
    assert [f.name for f in files[:3]] == ["pose_fPe_1.yaml", "pose_fPe_2.yaml", "pose_fPe_3.yaml"]
    for source in (str(tmp_path / "pose_fPe_*.yaml"), tmp_path):
        t = read_poses(source)
        assert t.format == "visp" and t.stamps is None
        assert t.rows == tuple(range(1, 23))
        np.testing.assert_allclose(t.poses, poses, rtol=0, atol=1e-12)
    one = read_poses(tmp_path / "pose_fPe_10.yaml")  # a single ViSP file: one station
    assert one.format == "visp" and one.rows == (10,)
    np.testing.assert_allclose(one.poses[0], poses[9], atol=1e-12)


def test_visp_file_as_written_by_visp(tmp_path):
    # ViSP's own layout: optional header lines, "data: " and C++ default precision (PyYAML reads 1e-05 as text).
    R = so3_exp(np.array([0.1, -0.2, 0.3]))
    p = _write(tmp_path, "pose_cPo_1.yaml",
               "example: a header\nrows: 6\ncols: 1\ndata: \n  - [0.1]\n  - [-0.2]\n  - [1e-05]\n"
               "  - [0.1]\n  - [-0.2]\n  - [0.3]\n")
    t = read_poses(p)
    np.testing.assert_allclose(t.poses[0], se3(R, [0.1, -0.2, 1e-05]), atol=1e-15)


def test_visp_writer_refuses_stale_and_existing(tmp_path):
    write_visp(tmp_path, POSES, "pose_fPe_")
    with pytest.raises(FileExistsError, match="force=True"):
        write_visp(tmp_path, POSES, "pose_fPe")
    with pytest.raises(OutputError, match=r"holds pose_fPe_11.yaml, .* \(and 3 more\), which would be read as extra"):
        write_visp(tmp_path, POSES[:10], "pose_fPe", force=True)
    write_visp(tmp_path, POSES[::-1], "pose_fPe", force=True)
    np.testing.assert_allclose(read_poses(tmp_path).poses, POSES[::-1], atol=1e-12)
    with pytest.raises(OutputError, match="create it first"):
        write_visp(tmp_path / "missing", POSES, "pose_fPe")


def test_mm_units(tmp_path):
    mm = POSES.copy()
    mm[:, :3, 3] *= 1000.0
    for name in ("p.csv", "p.json", "p.npy", "p.tum"):
        write_poses(tmp_path / name, mm, None if name == "p.npy" else STAMPS)
        t = read_poses(tmp_path / name, units="mm")
        np.testing.assert_allclose(t.poses, POSES, rtol=0, atol=1e-12)
    write_visp(tmp_path, mm, "pose_fPe")
    np.testing.assert_allclose(read_poses(tmp_path, units="mm").poses, POSES, rtol=0, atol=1e-12)
    with pytest.raises(InputError, match="units must be"):
        read_poses(tmp_path / "p.csv", units="cm")


def _csv_lines(order: list[str], poses: np.ndarray, stamps: np.ndarray) -> str:
    lines = [" , ".join(order) + " , comment"]
    for T, s in zip(poses, stamps):
        q = matrix_to_quat_xyzw(T[:3, :3])
        v = {"time": s, "tx": T[0, 3], "ty": T[1, 3], "tz": T[2, 3], "qx": q[0], "qy": q[1], "qz": q[2], "qw": q[3]}
        lines.append(", ".join(repr(float(v[c])) for c in order) + ", station ok")
    return "\n".join(lines) + "\n"


def test_csv_qw_first_any_order_aliases_and_spaces(tmp_path):
    order = ["QW", "qx", "qy", "qz", "tx", "ty", "tz", "time"]
    p = _write(tmp_path, "qw_first.csv", _csv_lines([c.lower() for c in order], POSES, STAMPS).replace("qw", "QW", 1))
    t = read_poses(p)
    assert t.format == "csv-quat-wxyz"
    np.testing.assert_allclose(t.poses, POSES, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(t.stamps, STAMPS)
    p = _write(tmp_path, "mixed.csv", _csv_lines(["qz", "tx", "qx", "ty", "qw", "tz", "qy"] + ["time"], POSES, STAMPS))
    t = read_poses(p)
    assert t.format == "csv-quat-xyzw"
    np.testing.assert_allclose(t.poses, POSES, rtol=0, atol=1e-12)


def test_csv_rotation_vector_any_angle(tmp_path):
    w = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [0.0, 0.0, np.pi], [4.0, 0.0, 0.0], [1.0, 2.0, 3.0]])
    text = "x,y,z,rx,ry,rz\n" + "".join(f"0.1,0.2,0.3,{float(a)!r},{float(b)!r},{float(c)!r}\n" for a, b, c in w)
    t = read_poses(_write(tmp_path, "rv.csv", text))
    assert t.format == "csv-rotvec" and t.stamps is None
    for T, wi in zip(t.poses, w):
        np.testing.assert_allclose(T, se3(so3_exp(wi), [0.1, 0.2, 0.3]), atol=1e-15)


def test_tum_comments_and_blank_lines(tmp_path):
    q = matrix_to_quat_xyzw(POSES[0][:3, :3])
    line = " ".join(repr(float(v)) for v in [1.5, *POSES[0][:3, 3], *q])
    t = read_poses(_write(tmp_path, "t.txt", f"# TUM\n\n{line}\n   \n{line}  # \n".replace("  # ", "")))
    assert t.rows == (3, 5) and t.format == "tum"
    np.testing.assert_allclose(t.poses[1], POSES[0], atol=1e-12)


def test_json_object_with_stamps_and_plain_list(tmp_path):
    doc = {"poses": POSES[:3].tolist(), "stamps": [1, 2, 3], "robot": "ur5"}
    t = read_poses(_write(tmp_path, "a.json", json.dumps(doc)))
    np.testing.assert_array_equal(t.stamps, [1.0, 2.0, 3.0])
    t = read_poses(_write(tmp_path, "b.yaml", yaml.safe_dump(POSES[:3].tolist())))
    np.testing.assert_array_equal(t.poses, POSES[:3])


# ---------------------------------------------------------------------------------------------------------------
# bad input: InputError with path, row and a hint
# ---------------------------------------------------------------------------------------------------------------

Q = "0.0,0.0,0.0,1.0"
GOOD = f"x,y,z,qx,qy,qz,qw\n0.1,0.2,0.3,{Q}\n"
I4 = np.eye(4).tolist()

BAD_CASES = [
    # (file name, content, row in the message, text the message must hold)
    ("empty.csv", "", None, "the file is empty"),
    ("blank.csv", "\n  \n# only a comment\n", None, "the file is empty"),
    ("header_only.csv", "x,y,z,qx,qy,qz,qw\n", None, "no data rows after the header: add one row"),
    ("no_header.csv", f"0.1,0.2,0.3,{Q}\n", 1, "holds numbers, not column names: add a header line"),
    ("cells.csv", GOOD + "0.1,0.2,0.3,0.0,0.0,1.0\n", 3, "the row has 6 cells but the header has 7 columns: fix"),
    ("decimal_comma.csv", GOOD + "0,1,0.2,0.3,0.0,0.0,0.0,1.0\n", 3, "decimal comma"),
    ("abc.csv", GOOD + "0.1,0.2,0.3,abc,0.0,0.0,1.0\n", 3,
     "cell 'abc' in column qx is not a number: fix or delete the row"),
    ("empty_cell.csv", GOOD + "0.1,,0.3,0.0,0.0,0.0,1.0\n", 3, "the cell in column y is empty: fix or delete"),
    ("nan.csv", GOOD + "\n0.1,0.2,nan,0.0,0.0,0.0,1.0\n", 4, "column z is nan (not finite): re-measure"),
    ("inf_stamp.csv", "stamp,x,y,z,qx,qy,qz,qw\ninf,0.1,0.2,0.3,0,0,0,1\n", 2, "column stamp is inf"),
    ("quat.csv", GOOD + "0.1,0.2,0.3,0.1,0.2,0.3,0.4\n", 3,
     "does not look like a unit quaternion; check the column order (qw first or last?)"),
    ("euler.csv", "x,y,z,qx,qy,qz,qw\n0.1,0.2,0.3,90,0,45,0\n", 2, "not look like a unit quaternion"),
    ("columns.csv", "x,y,z,roll,pitch,yaw\n0.1,0.2,0.3,0,0,0\n", 1,
     "missing column(s) qx, qy, qz, qw or rx, ry, rz: it has 'x', 'y', 'z', 'roll', 'pitch', 'yaw'; expected"),
    ("partial_quat.csv", "tx,ty,qx,qy,qz\n1,2,0,0,0\n", 1, "missing column(s) z, qw: it has"),
    ("semicolon.csv", "x;y;z;qx;qy;qz;qw\n0.1;0.2;0.3;0;0;0;1\n", 1, "separate the cells with commas"),
    ("both_rot.csv", "x,y,z,qx,qy,qz,qw,rx,ry,rz\n", 1, "keep one rotation"),
    ("alias_twice.csv", "x,tx,y,z,qx,qy,qz,qw\n", 1, "both x and tx: keep one"),
    ("dup.csv", "x,y,z,x,qx,qy,qz,qw\n", 1, "column x appears twice"),
    ("empty.tum", "# stamp tx ty tz qx qy qz qw\n", None, "the file is empty (or only comments)"),
    ("short.tum", "# c\n1.0 0 0 0 0 0 0 1\n2.0 0 0 0 0 0 1\n", 3, "the line has 7 values, a TUM line has 8"),
    ("commas.txt", "1.0,0,0,0,0,0,0,1\n", 1, "use spaces"),
    ("word.tum", "1.0 0 0 zero 0 0 0 1\n", 1, "cell 'zero' in column tz is not a number: fix or delete the line"),
    ("nan.tum", "1.0 0 0 0 0 0 0 1\n2.0 0 0 0 nan 0 0 1\n", 2, "column qx is nan"),
    ("quat.tum", "1.0 0 0 0 1 0 0 1\n", 1, "unit quaternion; check the column order"),
    ("empty.json", "  \n", None, "the file is empty"),
    ("list_empty.json", "[]", None, "the file is empty"),
    ("syntax.json", "[\n  [[1, 0, 0, 0],\n   [0, 1, 0 0]]\n]", 3, "not valid JSON"),
    ("keys.json", '{"matrices": []}', None, "has keys 'matrices' but no 'poses'"),
    ("poses_empty.json", '{"poses": []}', None, "'poses' is an empty list: add"),
    ("single.json", json.dumps(I4), None, "a single 4x4 matrix"),
    ("3x4.json", json.dumps([I4, I4[:3]]), 2, "pose 2 is a 3x4 matrix, expected 4x4: add the bottom row [0, 0, 0, 1]"),
    ("ragged.json", json.dumps([[[1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]), 1,
     "pose 1 is a 4-row (row lengths 3/4/4/4) matrix, expected 4x4"),
    ("flat.json", json.dumps([np.eye(4).ravel().tolist()]), 1, "nest it as 4 rows of 4 numbers"),
    ("text.json", json.dumps([[[1, 0, 0, "a"], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]), 1,
     "entry 'a' (row 1, column 4) of pose 1 is not a number"),
    ("nan.json", "[" + json.dumps(I4) + ", [[1, 0, 0, NaN], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]]", 2,
     "pose 2 contains NaN or inf: re-measure"),
    ("transposed.json", json.dumps([[[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0.1, 0.2, 0.3, 1]]]), 1,
     "bottom row [0.1, 0.2, 0.3, 1.0], expected [0, 0, 0, 1]: write homogeneous"),
    ("scaled.json", json.dumps([(np.diag([2.0, 1, 1, 1])).tolist()]), 1, "is not a rotation"),
    ("stamps.json", json.dumps({"poses": [I4, I4], "stamps": [1.0]}), None, "'stamps' has 1 entries for 2 poses"),
    ("stamp_text.json", json.dumps({"poses": [I4, I4], "stamps": [1.0, "x"]}), 2, "stamp 'x' of pose 2"),
    ("empty.yaml", "", None, "the file is empty"),
    ("syntax.yaml", "poses:\n  - [1, 2\n  - 3]\n  bad: [\n", 4, "not valid YAML"),
    ("scalar.yml", "hello\n", None, "holds a str, not poses"),
    ("3x3.yaml", yaml.safe_dump({"poses": [np.eye(3).tolist()]}), 1, "pose 1 is a 3x3 matrix, expected 4x4"),
    ("pose_fPe_3.yaml", "rows: 6\ncols: 1\ndata:\n  - [0.1]\n  - [0.2]\n  - [0.3]\n", 3,
     "but a ViSP pose vector has 'rows: 6', 'cols: 1' and 6 values"),
    ("pose_cPo_4.yaml", "rows: 6\ncols: 1\ndata: [[0], [0], [.nan], [0], [0], [0]]\n", 4, "tz is nan (not finite)"),
    ("pose_cPo_5.yaml", "rows: 6\ncols: 1\ndata: [[0], [0], [zero], [0], [0], [0]]\n", 5,
     "value 'zero' of tz is not a number"),
    ("poses.xlsx", "x", None, "unknown file type '.xlsx': supported are .csv, .json, .yaml/.yml, .npy, .tum/.txt"),
    ("poses", "x", None, "unknown file type '(no extension)'"),
    ("binary.csv", "x,y\n\udcff", 2, "not UTF-8 text"),
    ("nul.csv", GOOD + "0.1,0.2,0.3,0,0\x00,0,1\n", 3, "in column qy is not a number"),
    ("empty_pose.json", json.dumps([I4, []]), 2, "pose 2 is an empty matrix, expected 4x4"),
]


@pytest.mark.parametrize("name, text, row, needle", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_input(tmp_path, name, text, row, needle):
    p = tmp_path / name
    p.write_bytes(text.encode("utf-8", "surrogateescape"))
    with pytest.raises(InputError) as info:
        read_poses(p)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.path == str(p) and err.row == row
    msg = str(err)
    assert msg.startswith(f"{p}:{row}: " if row is not None else f"{p}: "), msg
    assert needle in msg, msg
    assert ":" in err.message, "every message says what is wrong and then what to do"


def _npy(tmp_path: Path, name: str, arr: np.ndarray, allow_pickle: bool = False) -> Path:
    p = tmp_path / name
    np.save(p, arr, allow_pickle=allow_pickle)
    return p


@pytest.mark.parametrize("arr, row, needle", [
    (np.eye(4), None, "shape (4, 4), expected (N, 4, 4) (one 4x4 matrix: save it as shape (1, 4, 4))"),
    (np.zeros((2, 3, 4)), None, "shape (2, 3, 4), expected (N, 4, 4)"),
    (np.zeros((0, 4, 4)), None, "holds no poses"),
    (np.array([np.eye(4), np.full((4, 4), np.inf)]), 2, "pose 2 contains NaN or inf"),
    (np.array(["a", "b"]), None, "dtype <U1: save a float array"),
    (np.array([{"a": 1}], dtype=object), None, "holds Python objects (pickled)"),
])
def test_bad_npy(tmp_path, arr, row, needle):
    p = _npy(tmp_path, "p.npy", arr, allow_pickle=arr.dtype == object)
    with pytest.raises(InputError) as info:
        read_poses(p)
    assert info.value.row == row and needle in str(info.value), str(info.value)
    p.write_bytes(b"not numpy")
    with pytest.raises(InputError, match="not a NumPy .npy file"):
        read_poses(p)


def test_missing_file_and_pattern(tmp_path):
    with pytest.raises(InputError) as info:
        read_poses(tmp_path / "nope.csv")
    assert str(info.value) == f"{tmp_path / 'nope.csv'}: file does not exist: check the path (relative paths start " \
                              "in the current folder)"
    with pytest.raises(InputError, match="no file matches this pattern"):
        read_poses(str(tmp_path / "pose_fPe_*.yaml"))


def test_visp_folder_errors(tmp_path):
    with pytest.raises(InputError, match="holds no ViSP pose files"):
        read_poses(tmp_path)
    write_visp(tmp_path, POSES, "pose_fPe")
    write_visp(tmp_path, SAMPLE.cam_T_target, "pose_cPo")
    with pytest.raises(InputError, match=r"several series of pose files \(pose_cPo_\*.yaml, pose_fPe_\*.yaml\): "
                                         "pass a pattern"):
        read_poses(tmp_path)
    with pytest.raises(InputError, match="several series"):
        read_poses(str(tmp_path / "pose_*.yaml"))
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(InputError, match="not ViSP pose files"):
        read_poses(str(tmp_path / "*"))
    _write(tmp_path, "pose_xPy_1.yaml", "poses: []\n")
    with pytest.raises(InputError) as info:
        read_poses(str(tmp_path / "pose_xPy_*.yaml"))
    assert info.value.path == str(tmp_path / "pose_xPy_1.yaml") and "not a ViSP pose file" in str(info.value)
    _write(tmp_path, "pose_fPe_01.yaml", (tmp_path / "pose_fPe_1.yaml").read_text())
    with pytest.raises(InputError, match="station 1 has two files"):
        read_poses(str(tmp_path / "pose_fPe_*.yaml"))


# ---------------------------------------------------------------------------------------------------------------
# pairing
# ---------------------------------------------------------------------------------------------------------------


def _table(poses, stamps=None, rows=None, fmt="csv-quat-xyzw", path="t.csv") -> PoseTable:
    rows = tuple(rows) if rows is not None else tuple(range(2, len(poses) + 2))
    return PoseTable(np.asarray(poses), None if stamps is None else np.asarray(stamps, float), rows, path, fmt)


def test_pair_nearest():
    cams = SAMPLE.cam_T_target
    robot = _table(POSES, STAMPS, path="robot.csv")
    # camera: stations 1..17 3 ms late, one frame 0.5 s away from any robot stamp, shuffled order
    cam_stamps = np.append(STAMPS[1:] + 0.003, STAMPS[-1] + 0.5)
    camera = _table(cams[:18], cam_stamps[::-1], path="camera.csv")
    b, c, rep = pair_by_stamp(robot, camera, tolerance_s=0.01)
    assert rep["mode"] == "nearest" and rep["paired"] == 17 and len(b) == len(c) == 17
    assert rep["unpaired_camera"] == [2]  # the first camera row holds the far stamp
    assert rep["max_dt_s"] == pytest.approx(0.003)
    np.testing.assert_array_equal(b, POSES[1:][::-1])
    np.testing.assert_array_equal(c, cams[1:18])
    assert rep["robot_rows"][0] == robot.rows[17] and rep["camera_rows"][0] == 3
    # shuffled robot stamps are fine too
    perm = np.random.default_rng(0).permutation(len(POSES))
    b2, _, _ = pair_by_stamp(_table(POSES[perm], STAMPS[perm]), camera, tolerance_s=0.01)
    np.testing.assert_array_equal(b2, b)


def test_pair_tolerance_too_small_explains():
    robot = _table(POSES, STAMPS, path="robot.csv")
    camera = _table(SAMPLE.cam_T_target, STAMPS + 0.003, path="camera.csv")
    with pytest.raises(InputError) as info:
        pair_by_stamp(robot, camera, tolerance_s=0.001)
    msg = str(info.value)
    assert msg.startswith("camera.csv: only 0 of 18 camera poses have a robot pose (nearest pairing with robot.csv")
    assert "at most 0.001 s apart" in msg and "larger tolerance" in msg and "same clock and seconds" in msg
    b, _, rep = pair_by_stamp(robot, camera, tolerance_s=0.003)  # exactly the tolerance: kept
    assert rep["paired"] == 18
    with pytest.raises(InputError, match="same clock"):
        pair_by_stamp(robot, _table(SAMPLE.cam_T_target, STAMPS * 1e9), tolerance_s=0.01)


def test_pair_interpolated():
    # robot turning about z at 1 rad/s and moving along x at 0.1 m/s, sampled at 1 s; camera between samples.
    t = np.arange(6.0)
    robot = _table([se3(so3_exp([0.0, 0.0, ti]), [0.1 * ti, 0.0, 0.5]) for ti in t], t)
    cam_t = np.array([-0.5, 0.0, 0.25, 2.5, 4.9, 5.0, 7.0])
    camera = _table([np.eye(4)] * len(cam_t), cam_t, rows=range(10, 17))
    b, c, rep = pair_by_stamp(robot, camera, interpolate=True)
    assert rep["mode"] == "interpolated"
    assert rep["unpaired_camera"] == [10, 11, 15, 16]  # outside or on the ends of the robot's stamp range
    assert rep["paired"] == 3 and rep["camera_rows"] == [12, 13, 14]
    assert rep["robot_rows"] == [[2, 3], [4, 5], [6, 7]]
    assert rep["max_dt_s"] == pytest.approx(0.5)
    for T, s in zip(b, [0.25, 2.5, 4.9]):
        np.testing.assert_allclose(T, se3(so3_exp([0.0, 0.0, s]), [0.1 * s, 0.0, 0.5]), atol=1e-12)
    with pytest.raises(InputError, match="strictly inside the robot stamp range"):
        pair_by_stamp(robot, _table([np.eye(4)] * 3, [0.0, 5.0, 9.0]), interpolate=True)


def test_pair_by_index():
    robot, camera = _table(POSES), _table(SAMPLE.cam_T_target, path="c.json", fmt="json-matrices")
    b, c, rep = pair_by_stamp(robot, camera)
    assert rep == {"mode": "index", "paired": 18, "unpaired_camera": [], "max_dt_s": None,
                   "camera_rows": list(camera.rows), "robot_rows": list(robot.rows), "note": None}
    np.testing.assert_array_equal(b, POSES)
    np.testing.assert_array_equal(c, SAMPLE.cam_T_target)
    _, _, rep = pair_by_stamp(_table(POSES, STAMPS), camera)  # only one file has stamps
    assert rep["mode"] == "index" and rep["note"] == "only the robot file has stamps: paired by index"


def test_pair_by_index_mismatch():
    robot = _table(POSES, path="robot.csv")
    camera = _table(SAMPLE.cam_T_target[:17], STAMPS[:17], path="camera.csv")
    with pytest.raises(InputError) as info:
        pair_by_stamp(robot, camera)
    assert str(info.value) == ("robot.csv: robot file has 18 poses, camera file (camera.csv) 17: give one pose per "
                               "station in the same order, or add a stamp column to both")
    with pytest.raises(InputError, match="at least 3 stations"):
        pair_by_stamp(_table(POSES[:2]), _table(POSES[:2]))


def test_pair_visp_station_numbers(tmp_path):
    write_visp(tmp_path, POSES[:5], "pose_fPe")
    write_visp(tmp_path, SAMPLE.cam_T_target[:6], "pose_cPo")
    (tmp_path / "pose_fPe_3.yaml").rename(tmp_path / "pose_fPe_6.yaml")
    (tmp_path / "pose_cPo_4.yaml").unlink()
    robot, camera = read_poses(str(tmp_path / "pose_fPe_*")), read_poses(str(tmp_path / "pose_cPo_*"))
    assert robot.rows == (1, 2, 4, 5, 6) and camera.rows == (1, 2, 3, 5, 6)
    with pytest.raises(InputError) as info:
        pair_by_stamp(robot, camera)
    assert info.value.row == 4 and "robot station 4 meets camera station 3" in str(info.value)


# ---------------------------------------------------------------------------------------------------------------
# writing
# ---------------------------------------------------------------------------------------------------------------


def test_atomic_write(tmp_path):
    p = tmp_path / "result.json"
    atomic.atomic_write_text(p, "one\n", force=False)
    assert p.read_text() == "one\n"
    with pytest.raises(FileExistsError, match=r"result.json exists; pass `force=True` to overwrite"):
        atomic.atomic_write_text(p, "two\n", force=False)
    assert p.read_text() == "one\n"
    atomic.atomic_write_text(p, "two\n", force=True)
    assert p.read_text() == "two\n"
    with pytest.raises(OutputError) as info:
        atomic.atomic_write_text(tmp_path / "missing" / "r.json", "x", force=True)
    assert f"folder {tmp_path / 'missing'} does not exist: create it first" in str(info.value)
    assert isinstance(info.value, ValueError)
    with pytest.raises(OutputError, match="is a folder"):
        atomic.atomic_write_text(tmp_path, "x", force=True)
    assert sorted(f.name for f in tmp_path.iterdir()) == ["result.json"]  # no temporary files left


def test_atomic_write_failure_leaves_old_file_and_no_temp(tmp_path, monkeypatch):
    p = tmp_path / "r.txt"
    p.write_text("old")

    def boom(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(atomic.os, "replace", boom)
    with pytest.raises(OSError, match="disk full"):
        atomic.atomic_write_text(p, "new", force=True)
    assert p.read_text() == "old"
    assert [f.name for f in tmp_path.iterdir()] == ["r.txt"]


def test_write_poses_refuses_and_checks(tmp_path):
    p = tmp_path / "p.csv"
    write_poses(p, POSES)
    with pytest.raises(FileExistsError, match="force=True"):
        write_poses(p, POSES)
    write_poses(p, POSES[:3], force=True)
    assert len(read_poses(p)) == 3
    with pytest.raises(OutputError, match="cannot hold stamps"):
        write_poses(tmp_path / "p.npy", POSES, STAMPS)
    with pytest.raises(OutputError, match="needs a stamp per pose"):
        write_poses(tmp_path / "p.tum", POSES)
    with pytest.raises(OutputError, match="needs the extension .csv"):
        write_poses(tmp_path / "p.json", POSES, fmt="csv-rotvec")
    with pytest.raises(OutputError, match="use write_visp"):
        write_poses(tmp_path / "p.yaml", POSES, fmt="visp")
    with pytest.raises(OutputError, match="unknown file type"):
        write_poses(tmp_path / "p.xlsx", POSES)
    with pytest.raises(OutputError, match="2 stamps for 18 poses"):
        write_poses(tmp_path / "q.csv", POSES, [1.0, 2.0])
    with pytest.raises(ValueError, match="shape"):
        write_poses(tmp_path / "q.csv", POSES[:, :3])
    assert not (tmp_path / "q.csv").exists()


def test_dump_result(tmp_path):
    payload = {"hand_eye": np.eye(4), "sigma": np.float64(0.5), "n": np.int64(3), "labels": ("a", "b"),
               "file": Path("x.csv"), "nested": {"v": np.arange(3)}}
    expected = {"hand_eye": np.eye(4).tolist(), "sigma": 0.5, "n": 3, "labels": ["a", "b"], "file": "x.csv",
                "nested": {"v": [0, 1, 2]}}
    atomic.dump_result(tmp_path / "r.json", payload, force=False)
    text = (tmp_path / "r.json").read_text()
    assert json.loads(text) == expected and text.startswith('{\n  "hand_eye"')
    atomic.dump_result(tmp_path / "r.yml", payload, force=False)
    assert yaml.safe_load((tmp_path / "r.yml").read_text()) == expected
    with pytest.raises(FileExistsError):
        atomic.dump_result(tmp_path / "r.json", payload, force=False)
    with pytest.raises(OutputError, match="use .json, .yaml or .yml"):
        atomic.dump_result(tmp_path / "r.txt", payload, force=True)


def test_errors_pickle():
    import pickle

    e = pickle.loads(pickle.dumps(InputError("a.csv", 3, "bad: fix")))
    assert str(e) == "a.csv:3: bad: fix" and e.row == 3
    assert str(pickle.loads(pickle.dumps(OutputError("o", "x: y")))) == "o: x: y"


# ---------------------------------------------------------------------------------------------------------------
# the shipped sample files
# ---------------------------------------------------------------------------------------------------------------

SAMPLES = Path(str(resources.files("gtsam_handeye").joinpath("data", "samples")))


def test_shipped_samples_read_back_as_load_sample():
    robot_stamps = samples.SAMPLE_STATION_PERIOD_S * np.arange(18)
    for name, truth, stamps in (("robot.csv", POSES, robot_stamps),
                                ("camera.csv", SAMPLE.cam_T_target, robot_stamps + samples.SAMPLE_CAMERA_DELAY_S),
                                ("robot.tum", POSES, robot_stamps),
                                ("camera.json", SAMPLE.cam_T_target, None),
                                ("robot.npy", POSES, None),
                                ("visp/pose_fPe_*.yaml", POSES, None),
                                ("visp/pose_cPo_*.yaml", SAMPLE.cam_T_target, None)):
        t = read_poses(str(SAMPLES / name))
        np.testing.assert_allclose(t.poses, truth, rtol=0, atol=1e-12, err_msg=name)
        if stamps is None:
            assert t.stamps is None
        else:
            np.testing.assert_array_equal(t.stamps, stamps)
    b, c, rep = pair_by_stamp(read_poses(SAMPLES / "robot.csv"), read_poses(SAMPLES / "camera.csv"))
    assert rep["mode"] == "nearest" and rep["paired"] == 18 and rep["max_dt_s"] == pytest.approx(0.003)
    _, _, rep = pair_by_stamp(read_poses(SAMPLES / "robot.npy"), read_poses(SAMPLES / "camera.json"))
    assert rep["mode"] == "index" and rep["paired"] == 18


def test_shipped_samples_are_current(tmp_path):
    written = samples.write_sample_files(tmp_path, SAMPLE.base_T_tcp, SAMPLE.cam_T_target)
    assert len(written) == 5 + 2 * 18
    for f in written:
        rel = f.relative_to(tmp_path)
        shipped = SAMPLES / rel
        assert shipped.is_file(), f"{rel} is not shipped: run python scripts/make_sample_files.py"
        if f.suffix == ".npy":
            np.testing.assert_array_equal(np.load(f), np.load(shipped))
        else:
            assert f.read_text() == shipped.read_text(), f"{rel} is stale: run python scripts/make_sample_files.py"
    shipped_all = {p.relative_to(SAMPLES) for p in SAMPLES.rglob("*") if p.is_file()}
    assert shipped_all == {f.relative_to(tmp_path) for f in written}


def test_quaternion_helpers_agree():
    q = matrix_to_quat_xyzw(POSES[3][:3, :3])
    np.testing.assert_allclose(quat_xyzw_to_matrix(q), POSES[3][:3, :3], atol=1e-15)
