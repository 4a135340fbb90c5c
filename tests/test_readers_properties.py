"""Property-based tests of the pose readers (hypothesis): round trips, and nothing but InputError on bad input.

Round trips: random valid poses written by every writer read back equal within the format's precision.
Robustness: random bytes, random text, random numbers in CSV / TUM / 4x4-matrix text and random JSON / YAML
documents make the readers return a table or raise :class:`InputError`, never another exception, and quickly
(sizes are small and every example has a deadline).
"""

from __future__ import annotations

import contextlib
import json
import math
import tempfile
import warnings
from datetime import timedelta
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from gtsam_handeye.files import FORMATS, InputError, PoseTable, pair_by_stamp, read_poses, write_poses, write_visp
from gtsam_handeye.files.covariances import read_covariances
from gtsam_handeye.files.table import ROUNDING_TOL
from gtsam_handeye.geometry.poses import quat_xyzw_to_matrix, se3

FAST = settings(max_examples=60, deadline=timedelta(seconds=3), suppress_health_check=[HealthCheck.too_slow],
                database=None)
FUZZ = settings(max_examples=120, deadline=timedelta(seconds=3), suppress_health_check=[HealthCheck.too_slow],
                database=None)

# ---------------------------------------------------------------------------------------------------------------
# strategies
# ---------------------------------------------------------------------------------------------------------------

unit = st.floats(-1.0, 1.0, allow_nan=False)
metres = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)


@st.composite
def poses_and_stamps(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    """1-6 random poses (N, 4, 4) [m] and distinct finite stamps (N,) [s]."""
    n = draw(st.integers(1, 6))
    out = []
    for _ in range(n):
        q = np.array(draw(st.lists(unit, min_size=4, max_size=4)))
        assume(np.linalg.norm(q) > 0.1)
        out.append(se3(quat_xyzw_to_matrix(q), draw(st.lists(metres, min_size=3, max_size=3))))
    stamps = draw(st.lists(st.floats(-1e9, 1e9, allow_nan=False), min_size=n, max_size=n, unique=True))
    return np.array(out), np.array(stamps)


#: Cells a file may hold: numbers of every size, non-finite words, integers of 300+ digits, junk.
number_text = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.floats(-2.0, 2.0).map(lambda v: f"{v:.6f}"),
    st.integers(-(10**400), 10**400).map(str),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "-0", "0x10", "1_000", "", " ", "1,5", "e", "--1", "NaN"]),
    st.text(alphabet="0123456789.-+eE", max_size=8),
)

leaf = st.one_of(st.none(), st.booleans(), st.floats(), st.integers(-(10**400), 10**400), st.text(max_size=6))
documents = st.recursive(leaf, lambda c: st.lists(c, max_size=5) | st.dictionaries(st.text(max_size=6), c, max_size=4),
                         max_leaves=40)
entry = st.one_of(st.floats(), st.floats(-2.0, 2.0), st.integers(-(10**400), 10**400), leaf)
matrix_like = st.one_of(
    st.lists(st.lists(entry, min_size=4, max_size=4), min_size=4, max_size=4),
    st.lists(st.lists(entry, min_size=3, max_size=5), min_size=3, max_size=5),
)


@st.composite
def near_poses(draw: st.DrawFn) -> list:
    """1-4 identity matrices (nested lists) with a few entries replaced by random values."""
    n = draw(st.integers(1, 4))
    M = [np.eye(4).tolist() for _ in range(n)]
    for _ in range(draw(st.integers(0, 3))):
        M[draw(st.integers(0, n - 1))][draw(st.integers(0, 3))][draw(st.integers(0, 3))] = draw(entry)
    return M


pose_lists = st.one_of(st.lists(matrix_like, max_size=4), near_poses())
stamps_like = st.one_of(documents, st.lists(st.one_of(st.floats(), st.integers(-(10**400), 10**400)), max_size=5))
pose_documents = st.one_of(
    documents,
    pose_lists,
    st.fixed_dictionaries({"poses": pose_lists}, optional={"stamps": stamps_like}),
    st.fixed_dictionaries({"rows": leaf, "cols": leaf, "data": documents}),
    st.fixed_dictionaries({"rows": st.just(6), "cols": st.just(1),
                           "data": st.lists(st.one_of(entry, st.lists(entry, max_size=2)), min_size=5, max_size=7)}),
)

SUFFIXES = [".csv", ".json", ".yaml", ".yml", ".tum", ".txt", ".dat", "", ".npy"]


def _read(path: Path | str, **kwargs) -> PoseTable | None:
    """read_poses(path), or None after an InputError; any other exception (or numpy warning) fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            t = read_poses(path, **kwargs)
        except InputError as exc:
            msg = str(exc)
            assert "\n" not in msg and msg.startswith(str(path)), msg
            return None
    assert isinstance(t, PoseTable) and t.poses.shape == (len(t), 4, 4) and np.all(np.isfinite(t.poses))
    assert len(t.rows) == len(t) and (t.stamps is None or len(t.stamps) == len(t))
    return t


def _file(folder: str, suffix: str, data: bytes) -> Path:
    p = Path(folder) / f"poses{suffix}"
    p.write_bytes(data)
    return p


# ---------------------------------------------------------------------------------------------------------------
# round trips
# ---------------------------------------------------------------------------------------------------------------

WRITABLE = [name for name, f in FORMATS.items() if f.write is not None]
EXACT = ("json-matrices", "yaml-matrices", "npy", "matrices-txt")  # the matrices themselves, at 17 digits


@pytest.mark.parametrize("fmt", WRITABLE)
@FAST
@given(data=poses_and_stamps())
def test_round_trip(fmt, data):
    poses, stamps = data
    spec = FORMATS[fmt]
    st_ = None if spec.stamps == "never" else stamps
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / f"p{spec.extensions[0]}"
        assert write_poses(path, poses, st_, fmt=fmt) == fmt
        t = read_poses(path)
    assert t.format == fmt and len(t) == len(poses) and t.warnings == ()
    if fmt in EXACT:
        np.testing.assert_array_equal(t.poses, poses)
    else:  # a quaternion or a rotation vector in between: rounding of the conversions only
        np.testing.assert_allclose(t.poses[:, :3, :3], poses[:, :3, :3], rtol=0, atol=1e-9)
        np.testing.assert_array_equal(t.poses[:, :3, 3], poses[:, :3, 3])
    if st_ is None:
        assert t.stamps is None
    else:
        np.testing.assert_array_equal(t.stamps, st_)


@FAST
@given(data=poses_and_stamps())
def test_round_trip_visp(data):
    poses, _ = data
    with tempfile.TemporaryDirectory() as d:
        write_visp(d, poses, "pose_fPe")
        t = read_poses(d)
    assert t.format == "visp" and t.rows == tuple(range(1, len(poses) + 1))
    np.testing.assert_allclose(t.poses[:, :3, :3], poses[:, :3, :3], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(t.poses[:, :3, 3], poses[:, :3, 3])


@FAST
@given(data=poses_and_stamps(), digits=st.integers(5, 9))
def test_printed_with_few_digits_reads_back_within_that_precision(data, digits):
    poses, _ = data
    text = f"{len(poses)}\n" + "\n".join("\n".join(" ".join(f"{v:.{digits}f}" for v in r) for r in T) for T in poses)
    with tempfile.TemporaryDirectory() as d:
        t = read_poses(_file(d, ".txt", text.encode()))
    R = t.poses[:, :3, :3]
    assert np.abs(np.swapaxes(R, 1, 2) @ R - np.eye(3)).max() <= ROUNDING_TOL  # repaired (or only float rounding)
    np.testing.assert_allclose(t.poses, poses, rtol=0, atol=3 * 10.0**-digits)
    assert len(t.warnings) <= 1


# ---------------------------------------------------------------------------------------------------------------
# robustness: InputError or a valid table, nothing else
# ---------------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("suffix", SUFFIXES)
@FUZZ
@given(data=st.binary(max_size=400))
def test_random_bytes(suffix, data):
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, suffix, data))
        if suffix == ".npy":
            _read(_file(d, suffix, b"\x93NUMPY" + data))


@pytest.mark.parametrize("suffix", SUFFIXES)
@FUZZ
@given(text=st.text(max_size=300))
def test_random_text(suffix, text):
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, suffix, text.encode("utf-8", "surrogatepass")))


HEADERS = ["x,y,z,qx,qy,qz,qw", "stamp,x,y,z,qx,qy,qz,qw", "qw,qx,qy,qz,tx,ty,tz", "x,y,z,rx,ry,rz",
           "time,tx,ty,tz,rx,ry,rz,extra"]


@FUZZ
@given(header=st.sampled_from(HEADERS), rows=st.lists(st.lists(number_text, min_size=5, max_size=9), max_size=5),
       units=st.sampled_from(["m", "mm"]))
def test_random_numbers_in_csv(header, rows, units):
    text = header + "\n" + "".join(",".join(r) + "\n" for r in rows)
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, ".csv", text.encode()), units=units)


@pytest.mark.parametrize("suffix", [".tum", ".txt", ".dat", ""])
@FUZZ
@given(head=st.sampled_from(["", "3\n", "2\n", "# comment\n"]),
       rows=st.lists(st.lists(number_text, min_size=1, max_size=9), max_size=12))
def test_random_numbers_in_text_files(suffix, head, rows):
    text = head + "".join(" ".join(r) + "\n" for r in rows)
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, suffix, text.encode()))


@st.composite
def near_poses_text(draw: st.DrawFn) -> str:
    """4x4-matrix text of valid poses with a few entries replaced by random numbers."""
    n = draw(st.integers(1, 3))
    M = np.tile(np.eye(4), (n, 1, 1)).astype(object)
    for _ in range(draw(st.integers(0, 4))):
        k, i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, 3)), draw(st.integers(0, 3))
        M[k, i, j] = draw(number_text)
    return "\n\n".join("\n".join(" ".join(str(v) for v in r) for r in T) for T in M) + "\n"


@FUZZ
@given(text=near_poses_text())
def test_almost_valid_matrices_txt(text):
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, ".txt", text.encode()))


def _json_text(doc) -> str:
    try:
        return json.dumps(doc, allow_nan=True)
    except ValueError:  # an integer beyond Python's int-to-string limit: write it by hand
        return "[" + "7" * 4400 + "]"


@FUZZ
@given(doc=pose_documents)
def test_random_json_documents(doc):
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, ".json", _json_text(doc).encode()))


@FUZZ
@given(doc=pose_documents)
def test_random_yaml_documents(doc):
    try:
        text = yaml.safe_dump(doc)
    except (ValueError, yaml.YAMLError):
        text = "- " + "7" * 4400 + "\n"
    with tempfile.TemporaryDirectory() as d:
        _read(_file(d, ".yaml", text.encode()))
        p = Path(d) / "pose_fPe_1.yaml"
        p.write_text(text)
        _read(d)  # as a ViSP series


@FUZZ
@given(shape=st.lists(st.integers(0, 5), max_size=4), dtype=st.sampled_from(["f8", "f4", "i4", "u1", "c16", "?", "U2"]),
       fill=st.floats() | st.integers(-5, 5))
def test_random_npy_arrays(shape, dtype, fill):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # casting nan / inf to an integer dtype
        arr = np.full(shape, fill).astype(dtype)
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "p.npy"
        np.save(p, arr)
        _read(p)


@pytest.mark.parametrize("suffix", [".csv", ".json", ".yaml", ".npy"])
@FUZZ
@given(data=st.binary(max_size=300) | st.text(max_size=300).map(str.encode))
def test_random_covariance_files(suffix, data):
    with tempfile.TemporaryDirectory() as d, contextlib.suppress(InputError):
        read_covariances(_file(d, suffix, data))


@FUZZ
@given(robot=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=8, unique=True),
       camera=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=1, max_size=8),
       interpolate=st.booleans(), tolerance=st.floats(0.0, 1e3))
def test_pairing_random_stamps(robot, camera, interpolate, tolerance):
    def table(stamps: list[float], path: str) -> PoseTable:
        poses = np.array([se3(np.eye(3), [math.tanh(k), 0.0, 0.0]) for k in range(len(stamps))])
        return PoseTable(poses, np.array(stamps), tuple(range(1, len(stamps) + 1)), path, "tum")

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        try:
            b, c, rep = pair_by_stamp(table(robot, "r.tum"), table(camera, "c.tum"), tolerance, interpolate)
        except InputError:
            return
    assert len(b) == len(c) == rep["paired"] >= 3 and np.all(np.isfinite(b))
    assert rep["max_dt_s"] >= 0 and math.isfinite(rep["max_dt_s"])
