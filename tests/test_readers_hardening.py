"""Hardened pose readers: special files and limits, rounded rotations, and 4x4-matrix text read by content."""

from __future__ import annotations

import json
import logging
import os
import threading
from pathlib import Path

import numpy as np
import pytest

from gtsam_handeye.files import (
    EXTENSIONS,
    FORMATS,
    InputError,
    OutputError,
    PoseTable,
    pair_by_stamp,
    read_poses,
    reading,
    table,
    write_poses,
    write_visp,
)
from gtsam_handeye.files import session as tool
from gtsam_handeye.files.covariances import read_covariances
from gtsam_handeye.geometry.poses import matrix_to_quat_xyzw, se3, so3_exp
from gtsam_handeye.paper.sample_data import load_sample
from gtsam_handeye.validation import as_pose_stack

SAMPLE = load_sample()
POSES = SAMPLE.base_T_tcp
STAMPS = 100.0 + 0.25 * np.arange(len(POSES))
I4 = np.eye(4).tolist()


def _write(tmp_path: Path, name: str, text: str) -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _refused(path: Path | str, row: int | None, needle: str, **kwargs) -> InputError:
    """read_poses(path) raises exactly an InputError of one line at ``row`` holding ``needle``."""
    with pytest.raises(InputError) as info:
        read_poses(path, **kwargs)
    err = info.value
    msg = str(err)
    assert type(err) is InputError and err.row == row, msg
    assert msg.startswith(f"{path}:{row}: " if row is not None else f"{path}: "), msg
    assert needle in msg, msg
    assert "\n" not in msg and len(msg) < 600, msg
    assert ":" in err.message, "every message says what is wrong and then what to do"
    return err


def _without_hanging(func, path: Path, timeout_s: float = 5.0) -> dict:
    """Run ``func(path)`` in a thread; fail (and unblock it) if it is still waiting on the FIFO after the timeout."""
    out: dict = {}

    def run() -> None:
        try:
            out["value"] = func(path)
        except BaseException as exc:
            out["error"] = exc

    t = threading.Thread(target=run, daemon=True)
    t.start()
    t.join(timeout_s)
    if t.is_alive():
        fd = os.open(path, os.O_WRONLY | os.O_NONBLOCK)  # the blocked reader's open returns, then reads EOF
        os.close(fd)
        t.join(timeout_s)
        pytest.fail(f"{func.__name__} blocked on the named pipe {path}")
    return out


# ---------------------------------------------------------------------------------------------------------------
# special files and limits
# ---------------------------------------------------------------------------------------------------------------

fifo_only = pytest.mark.skipif(not hasattr(os, "mkfifo"), reason="no named pipes on this system")


@fifo_only
@pytest.mark.parametrize("name", ["robot.csv", "robot.json", "robot.npy", "robot.txt", "robot"])
def test_named_pipe_is_refused_without_blocking(tmp_path, name):
    p = tmp_path / name
    os.mkfifo(p)
    out = _without_hanging(read_poses, p)
    err = out.get("error")
    assert type(err) is InputError, out
    assert str(err) == f"{p}: this is a named pipe (FIFO), not a regular file: save the poses to a file and pass " \
                       "that file"


@fifo_only
def test_named_pipe_is_refused_by_the_low_level_readers(tmp_path):
    # read_text opens the file itself: without blocking, and refuses it after fstat
    p = tmp_path / "cov.csv"
    os.mkfifo(p)
    out = _without_hanging(reading.read_text, p)
    assert type(out.get("error")) is InputError and "named pipe (FIFO)" in str(out["error"]), out
    out = _without_hanging(read_covariances, p)  # refused one way or another, without blocking
    assert type(out.get("error")) is InputError, out


@fifo_only
def test_named_pipe_in_a_visp_series_is_not_read(tmp_path):
    write_visp(tmp_path, POSES[:4], "pose_fPe")
    os.mkfifo(tmp_path / "pose_fPe_5.yaml")
    for source in (tmp_path, str(tmp_path / "pose_fPe_*.yaml")):
        out = _without_hanging(read_poses, source)
        assert "value" in out and len(out["value"]) == 4, out


@pytest.mark.skipif(not os.path.exists("/dev/zero"), reason="no /dev/zero")
def test_device_is_refused(tmp_path):
    link = tmp_path / "robot.csv"
    link.symlink_to("/dev/zero")
    _refused(link, None, "this is a character device (such as /dev/zero), not a regular file")
    _refused("/dev/zero", None, "not a regular file")


def test_file_over_the_size_limit_is_refused(tmp_path, monkeypatch):
    p = tmp_path / "robot.csv"
    with open(p, "wb") as f:
        f.truncate(reading.MAX_FILE_BYTES + 1)  # sparse: nothing is written, nothing may be read
    _refused(p, None, "the file is 512.0 MiB (536870913 bytes), more than the 512 MiB a pose file may have: "
             "check that this is the right file")
    monkeypatch.setattr(reading, "MAX_FILE_BYTES", 100)
    write_poses(tmp_path / "small.json", POSES[:3])
    _refused(tmp_path / "small.json", None, "more than the 100 bytes a pose file may have")
    with pytest.raises(InputError, match="more than the 100 bytes"):
        reading.read_text(tmp_path / "small.json")  # the reader's own check, after fstat


def test_path_with_nul_character_is_refused():
    _refused("robot\x00.csv", None, "cannot read the file")


def _json_pose(entry: str, where: tuple[int, int] = (0, 3)) -> list:
    rows = [["1", "0", "0", "0"], ["0", "1", "0", "0"], ["0", "0", "1", "0"], ["0", "0", "0", "1"]]
    rows[where[0]][where[1]] = entry
    return rows


def _json_text(entry: str, where: tuple[int, int] = (0, 3)) -> str:
    m = "[" + ", ".join("[" + ", ".join(r) + "]" for r in _json_pose(entry, where)) + "]"
    return f"[{json.dumps(I4)}, {m}, {json.dumps(I4)}]"


@pytest.mark.parametrize("digits", [310, 400])
def test_integer_too_large_for_a_float(tmp_path, digits):
    big = "1" + "0" * (digits - 1)
    _refused(_write(tmp_path, "a.json", _json_text(big)), 2,
             f"entry (row 1, column 4) of pose 2 is an integer of {digits} digits, too large for a float")
    _refused(_write(tmp_path, "b.json", _json_text("-" + big, (0, 0))), 2, "integer of")
    _refused(_write(tmp_path, "c.json", json.dumps({"poses": [I4] * 3, "stamps": [0, 1]})[:-2] + f", {big}]}}"), 3,
             "the stamp of pose 3 is an integer of")
    _refused(_write(tmp_path, "d.yaml", "- " + "\n- ".join(json.dumps(m) for m in [I4, I4])
                    + f"\n- [[1, 0, 0, {big}], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n"), 3, "integer of")
    _refused(_write(tmp_path, "pose_fPe_2.yaml", f"rows: 6\ncols: 1\ndata: [[{big}], [0], [0], [0], [0], [0]]\n"), 2,
             "(an integer of")


@pytest.mark.parametrize("name", ["a.json", "a.yaml"])
def test_number_beyond_pythons_digit_limit(tmp_path, name):
    big = "7" * 4301
    text = "[\n" + json.dumps(I4) + ",\n" + json.dumps(_json_pose(big)).replace(f'"{big}"', big) + "\n]\n"
    text = text.replace('"', "")
    _refused(_write(tmp_path, name, text), 3, "has more than 4300 digits, more than Python reads")


@pytest.mark.parametrize("name, depth", [("deep.json", 100_000), ("deep.yaml", 100_000), ("obj.json", 50_000)])
def test_deeply_nested_document(tmp_path, name, depth):
    text = '{"a": ' * depth + "1" + "}" * depth if name == "obj.json" else "[" * depth + "]" * depth
    kind = "JSON" if name.endswith(".json") else "YAML"
    _refused(_write(tmp_path, name, text), None, f"the {kind} document nests lists or objects too deeply")


def test_moderately_nested_values_give_short_messages(tmp_path):
    deep = "[" * 800 + "]" * 800  # parses, and the message must not repr the whole value
    _refused(_write(tmp_path, "a.json", f"[{json.dumps(I4)}, [[{deep}, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], "
                                        "[0, 0, 0, 1]]]"), 2, "...]]]]]]] (row 1, column 1) of pose 2 is not a number")
    long_cell = "x" * 100_000
    _refused(_write(tmp_path, "b.csv", f"x,y,z,qx,qy,qz,qw\n{long_cell},0,0,0,0,0,1\n"), 2, "cell 'xxxxxx")


HUGE = 1e200
_T_HUGE = se3(np.eye(3), [0.1, HUGE, 0.0])


def _huge_files(tmp_path: Path) -> list[tuple[Path, int]]:
    poses = np.array([POSES[0], _T_HUGE, POSES[1]])
    out = []
    for name in ("p.csv", "p.json", "p.yaml", "p.npy", "p.tum", "p.dat"):
        p = tmp_path / name
        p.write_bytes(FORMATS[EXTENSIONS[p.suffix]].write(poses, None if name in ("p.npy", "p.dat") else STAMPS[:3]))
        out.append((p, {"p.csv": 3, "p.tum": 3, "p.dat": 7}.get(name, 2)))  # .dat: count, block, blank line
    return out


def test_implausibly_long_translation_names_the_row(tmp_path):
    for p, row in _huge_files(tmp_path):
        what = "the translation of pose 2" if p.suffix in (".json", ".yaml", ".npy") else "the translation"
        _refused(p, row, f"{what} is 1e+200 m long, more than 1e+06 m: these numbers are not a pose in metres")
    v = "\n  - [".join(["rows: 6\ncols: 1\ndata:", "0.1]", f"{HUGE!r}]", "0]", "0]", "0]", "0]"]) + "\n"
    _refused(_write(tmp_path, "pose_fPe_7.yaml", v), 7, "the translation is 1e+200 m long")
    # in mm, 1e8 mm = 1e5 m is still a (very long) pose; 1e10 mm is not
    p = tmp_path / "mm.csv"
    write_poses(p, np.array([se3(np.eye(3), [1e8, 0, 0])] * 3))
    assert len(read_poses(p, units="mm")) == 3
    write_poses(p, np.array([se3(np.eye(3), [1e10, 0, 0])] * 3), force=True)
    _refused(p, 2, "1e+07 m long", units="mm")


def test_implausibly_long_rotation_vector(tmp_path):
    _refused(_write(tmp_path, "r.csv", f"x,y,z,rx,ry,rz\n0,0,0,0,0,1\n0,0,0,{HUGE!r},0,0\n"), 3,
             "the rotation vector is 1e+200 rad long, more than 1e+06 rad")
    assert len(read_poses(_write(tmp_path, "ok.csv", "x,y,z,rx,ry,rz\n0,0,0,100,0,0\n"))) == 1  # any angle


def test_forged_npy_header_is_refused_without_allocating(tmp_path):
    p = tmp_path / "p.npy"
    np.save(p, np.array([np.eye(4)] * 2))
    data = p.read_bytes()
    p.write_bytes(data.replace(b"(2, 4, 4)", b"(10**12, 4, 4)".replace(b"10**12", b"999999999999")))
    _refused(p, None, "the .npy header says shape (999999999999, 4, 4) of float64")
    p.write_bytes(data[:-8])
    _refused(p, None, "truncated or damaged")


def test_interpolation_with_extreme_stamps():
    def tab(poses, stamps):
        return PoseTable(np.array(poses), np.array(stamps, float), tuple(range(1, len(poses) + 1)), "t.csv", "tum")

    robot = tab([se3(so3_exp([0, 0, z]), [z, 0, 0]) for z in (0.0, 0.2, 0.4, 0.6)], [-1.7e308, -1e308, 1e308, 1.7e308])
    camera = tab([np.eye(4)] * 3, [-1.2e308, 0.0, 9e307])
    b, _, rep = pair_by_stamp(robot, camera, interpolate=True)
    assert rep["paired"] == 3 and np.all(np.isfinite(b)) and np.isfinite(rep["max_dt_s"])
    np.testing.assert_allclose(b[1], se3(so3_exp([0, 0, 0.3]), [0.3, 0, 0]), atol=1e-12)  # halfway
    np.testing.assert_allclose(b[2][0, 3], 0.2 + 0.2 * 1.9 / 2.0, atol=1e-12)


# ---------------------------------------------------------------------------------------------------------------
# rounded rotations: repaired with a warning, refused beyond 1e-4
# ---------------------------------------------------------------------------------------------------------------


def _rounded(poses: np.ndarray, decimals: int) -> np.ndarray:
    return np.round(poses, decimals)


def _deviation(T: np.ndarray) -> np.ndarray:
    R = T[:, :3, :3]
    return np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max(axis=(1, 2))


def _matrix_text(poses: np.ndarray, fmt: str = "%.6f") -> str:
    return f"{len(poses)}\n" + "\n".join("\n".join(" ".join(fmt % v for v in r) for r in T) + "\n" for T in poses)


def _six_digit_files(tmp_path: Path) -> list[Path]:
    rounded = _rounded(POSES, 6)
    assert _deviation(rounded).max() > 1e-6  # what validation refuses: published data printed to 6 digits
    files = []
    for name in ("six.json", "six.yaml", "six.npy"):
        p = tmp_path / name
        p.write_bytes(FORMATS[EXTENSIONS[p.suffix]].write(rounded, None))
        files.append(p)
    files.append(_write(tmp_path, "six.txt", _matrix_text(POSES)))
    return files


def test_six_digit_rotations_are_repaired_with_one_warning(tmp_path, caplog):
    rounded = _rounded(POSES, 6)
    dev = _deviation(rounded)
    n_bad, worst = int((dev > table.ROUNDING_TOL).sum()), int(np.argmax(dev))
    for p in _six_digit_files(tmp_path):
        caplog.clear()
        with caplog.at_level(logging.WARNING, logger="gtsam_handeye.files"):
            t = read_poses(p)
        assert _deviation(t.poses).max() < 1e-14
        as_pose_stack(t.poses, "poses")  # validation now passes
        np.testing.assert_allclose(t.poses, POSES, atol=2e-6)
        (w,) = t.warnings
        row = t.rows[worst]
        assert w == (f"{p}: {n_bad} of {len(POSES)} rotations were not orthonormal (largest max |R^T R - I| = "
                     f"{dev[worst]:.1e}, row {row}), as in data printed with few digits: replaced each by the nearest "
                     "rotation (SVD, det +1); nothing to do unless unexpected"), w
        assert [r.getMessage() for r in caplog.records] == [w]


def test_repaired_rotation_is_the_nearest_rotation(tmp_path):
    R = so3_exp([0.3, -0.2, 1.0])
    M = R @ (np.eye(3) + np.diag([3e-5, -2e-5, 1e-5]))  # symmetric stretch: the nearest rotation is R
    t = read_poses(_write(tmp_path, "m.json", json.dumps([se3(M, [0.1, 0.2, 0.3]).tolist()])))
    np.testing.assert_allclose(t.poses[0][:3, :3], R, atol=1e-12)
    np.testing.assert_array_equal(t.poses[0][:3, 3], [0.1, 0.2, 0.3])


def test_session_accepts_six_digit_files(tmp_path):
    cam = tmp_path / "camera.json"
    cam.write_bytes(FORMATS["json-matrices"].write(_rounded(SAMPLE.cam_T_target, 6), None))
    for robot in _six_digit_files(tmp_path):
        st = tool.load_stations(str(robot), str(cam))
        assert len(st.base_T_tcp) == len(POSES)
        assert st.robot.warnings and st.camera.warnings


def test_rotations_off_beyond_the_tolerance_are_refused(tmp_path):
    rounded = _rounded(POSES, 3)
    dev = _deviation(rounded)
    k = int(np.argmax(dev > table.ROTATION_REPAIR_TOL))
    assert dev[k] > 1e-4
    p = tmp_path / "three.json"
    p.write_bytes(FORMATS["json-matrices"].write(rounded, None))
    _refused(p, k + 1, f"the rotation of pose {k + 1} is not a rotation (max |R^T R - I| = {dev[k]:.2e}, more than "
                       "0.0001 is not rounding")
    _refused(_write(tmp_path, "three.txt", _matrix_text(POSES, "%.3f")), 2 + 4 * k,
             f"the rotation of block {k + 1} at line {2 + 4 * k} is not a rotation")


def test_mirror_is_refused(tmp_path):
    _refused(_write(tmp_path, "m.json", json.dumps([np.diag([1.0, 1.0, -1.0, 1.0]).tolist()])), 1,
             "det = -1.000000 (a mirror image)")


def _tum_text(poses: np.ndarray, digits: int) -> str:
    lines = []
    for s, T in zip(STAMPS, poses):
        q = matrix_to_quat_xyzw(T[:3, :3])
        lines.append(" ".join(f"{v:.{digits}f}" for v in [s, *T[:3, 3], *q]))
    return "\n".join(lines) + "\n"


def test_rounded_quaternions_are_normalised_with_one_warning(tmp_path, caplog):
    p = _write(tmp_path, "q.tum", _tum_text(POSES, 4))
    with caplog.at_level(logging.WARNING, logger="gtsam_handeye.files"):
        t = read_poses(p)
    (w,) = t.warnings
    assert w.startswith(f"{p}: ") and f"of {len(POSES)} quaternions were not of unit norm (largest | |q| - 1 | = " in w
    assert "normalised them" in w and caplog.records[0].getMessage() == w
    np.testing.assert_allclose(t.poses[:, :3, :3], POSES[:, :3, :3], atol=3e-4)
    header = "x,y,z,qx,qy,qz,qw\n"
    t = read_poses(_write(tmp_path, "q.csv", header + "0,0,0,0,0,0,1.0005\n0,0,0,0,0,0,1\n"))
    assert len(t.warnings) == 1 and "1 of 2 quaternions" in t.warnings[0] and "row 2" in t.warnings[0]
    _refused(_write(tmp_path, "bad.csv", header + "0,0,0,0,0,0,1.01\n"), 2, "does not look like a unit quaternion")


def test_exact_files_have_no_warnings(tmp_path):
    for name in ("p.csv", "p.json", "p.yaml", "p.npy", "p.tum", "p.dat"):
        write_poses(tmp_path / name, POSES, None if name in ("p.npy", "p.dat") else STAMPS)
        t = read_poses(tmp_path / name)
        assert t.warnings == (), name
        if name not in {"p.csv", "p.tum"}:
            np.testing.assert_array_equal(t.poses, POSES)


# ---------------------------------------------------------------------------------------------------------------
# 4x4-matrix text, read by content
# ---------------------------------------------------------------------------------------------------------------


def _blocks(poses: np.ndarray, sep: str = " ") -> list[str]:
    return ["\n".join(sep.join(repr(float(v)) for v in r) for r in T) for T in poses]


def test_matrices_txt_with_count_blank_lines_and_comments(tmp_path):
    text = "# hand-eye data set, base_T_tcp\n3\n" + "\n\n".join(_blocks(POSES[:3])) + "\n"
    t = read_poses(_write(tmp_path, "robot.txt", text))
    assert t.format == "matrices-txt" and t.stamps is None and t.rows == (3, 8, 13)
    np.testing.assert_array_equal(t.poses, POSES[:3])


@pytest.mark.parametrize("name", ["robot.txt", "robot.dat", "robot", "ROBOT.DAT"])
def test_matrices_txt_without_count(tmp_path, name):
    t = read_poses(_write(tmp_path, name, "\n".join(_blocks(POSES[:4], sep=", ")) + "\n"))
    assert t.format == "matrices-txt" and t.rows == (1, 5, 9, 13)
    np.testing.assert_array_equal(t.poses, POSES[:4])
    t = read_poses(_write(tmp_path, name, "\n".join(_blocks(POSES[:4], sep="\t")) + "\n"), units="mm")
    np.testing.assert_allclose(t.poses[:, :3, 3], POSES[:4, :3, 3] / 1000, rtol=1e-15)


@pytest.mark.parametrize("name", ["traj.txt", "traj.dat", "traj"])
def test_tum_is_still_tum_by_content(tmp_path, name):
    p = tmp_path / name
    p.write_bytes(FORMATS["tum"].write(POSES, STAMPS))
    t = read_poses(p)
    assert t.format == "tum"
    np.testing.assert_array_equal(t.stamps, STAMPS)
    np.testing.assert_allclose(t.poses, POSES, atol=1e-12)


def test_matrices_txt_registered_and_written(tmp_path):
    assert FORMATS["matrices-txt"].stamps == "never" and EXTENSIONS[".dat"] == "matrices-txt"
    assert EXTENSIONS[".txt"] == "tum"
    assert write_poses(tmp_path / "a.dat", POSES) == "matrices-txt"
    assert write_poses(tmp_path / "a.txt", POSES, fmt="matrices-txt") == "matrices-txt"
    for name in ("a.dat", "a.txt"):
        text = (tmp_path / name).read_text()
        assert text.startswith(f"{len(POSES)}\n") and "\n\n" in text
        t = read_poses(tmp_path / name)
        assert t.format == "matrices-txt"
        np.testing.assert_array_equal(t.poses, POSES)
    with pytest.raises(OutputError, match="cannot hold stamps"):
        write_poses(tmp_path / "b.dat", POSES, STAMPS)


B = _blocks(POSES[:2])
BOTTOM_BAD = B[1].rsplit("\n", 1)[0] + "\n0.1 0 0 1"
MATRIX_CASES = [
    # (file name, content, row in the message, text the message must hold)
    ("last_row.txt", f"2\n{B[0]}\n{BOTTOM_BAD}\n", 9,
     "block 2 at line 6 is not a rigid transform (its last row is 0.1 0 0 1, must be 0 0 0 1): write each 4x4"),
    ("three_rows.txt", "1\n" + B[0].rsplit("\n", 1)[0] + "\n", 2,
     "block 1 at line 2 has only 3 of 4 rows (a 3x4 matrix? add the last row 0 0 0 1)"),
    ("incomplete.dat", B[0] + "\n" + B[1].split("\n")[0] + "\n", 5, "block 2 at line 5 has only 1 of 4 rows"),
    ("more.txt", f"1\n{B[0]}\n{B[1]}\n", 6, "block 2 at line 6 is beyond the 1 matrices of the count line (line 1)"),
    ("fewer.txt", f"3\n{B[0]}\n\n{B[1]}\n", 1, "the count line says 3 matrices but the file holds 2: fix the count"),
    ("zero.txt", "0\n", 1, "the count line says 0 matrices"),
    ("five.txt", f"1\n1 0 0 0 9\n{B[0]}\n", 2, "row 1 of block 1 has 5 values, a matrix row has 4: write each"),
    ("tum_after_count.txt", "2\n1.0 0 0 0 0 0 0 1\n", 2, "has 8 values, a matrix row has 4 (a TUM file?"),
    ("word.txt", f"{B[0]}\n1 0 zero 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", 5,
     "value 'zero' (row 1, column 3 of block 2) is not a number: fix the line"),
    ("nan.dat", "1 0 0 nan\n0 1 0 0\n0 0 1 0\n0 0 0 1\n", 1, "block 1 at line 1 contains NaN or inf"),
    ("other.dat", "a b c\n", None, "a .dat file is read as TUM (8 values a line"),
    ("sixteen.dat", " ".join(["0"] * 16) + "\n", None, "its first line is neither"),
    ("empty.dat", "# nothing\n", None, "its first line is neither"),
    ("notes", "hello\n", None, "unknown file type '(no extension)': supported are .csv, .json, .yaml/.yml, .npy, "
     ".tum/.txt, .dat (.txt, .dat and no extension: TUM lines or 4x4 matrices, told by content), or a folder"),
    ("short.txt", "1.0 0 0 0 0 0 1\n", 1, "the line has 7 values, a TUM line has 8"),  # .txt defaults to TUM
]


@pytest.mark.parametrize("name, text, row, needle", MATRIX_CASES, ids=[c[0] for c in MATRIX_CASES])
def test_bad_matrices_txt(tmp_path, name, text, row, needle):
    _refused(_write(tmp_path, name, text), row, needle)


def test_binary_file_without_extension_is_an_unknown_type(tmp_path):
    p = tmp_path / "blob"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    _refused(p, None, "unknown file type '(no extension)'")


def test_rounded_rotations_reach_the_cli_once_as_a_warning_in_the_result(tmp_path: Path, capsys) -> None:
    """Published rotations printed to 6 digits: calibrated, one warning line, and the same in the JSON."""
    from gtsam_handeye import cli
    from gtsam_handeye.paper.sample_data import load_sample

    s = load_sample()
    robot = tmp_path / "robot.npy"
    np.save(robot, s.base_T_tcp)
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps([np.round(T, 6).tolist() for T in s.cam_T_target]))
    code = cli.main(["calibrate", str(robot), str(camera), "--json", "-q"])
    out, err = capsys.readouterr()
    assert code == 0, err
    lines = [line for line in err.splitlines() if "orthonormal" in line]
    assert len(lines) == 1 and lines[0].startswith("warning:"), err
    assert any("orthonormal" in w for w in json.loads(out)["warnings"])
