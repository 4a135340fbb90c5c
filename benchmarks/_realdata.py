"""Real hand-eye data sets for ``bench_realdata.py``: intrinsics, robot poses, target detection and PnP.

Not a public module (the package has no target detection yet): the benchmark imports it as ``_realdata``.
Everything here reads a data folder given by the caller; nothing is copied anywhere.

Frames (``docs/frames.md``): ``a_T_b`` is the pose of frame b in frame a, (4, 4), metres. A detection gives
``cam_T_target`` (what ``cv2.solvePnP`` returns: target points mapped into the camera frame), the robot files
give ``base_T_tcp``.

Targets, all detected with OpenCV (>= 4.7: ``cv2.aruco.ArucoDetector`` / ``CharucoDetector``):

* chessboard: ``cols x rows`` inner corners, square ``s`` [m]; ``findChessboardCornersSB``, else
  ``findChessboardCorners`` + ``cornerSubPix`` (11 x 11); corner k at ``((k % cols) s, (k // cols) s, 0)``;
  ``solvePnP`` (iterative, i.e. the pose of least reprojection error). A board whose square counts are
  both even (both inner-corner counts odd) looks the same turned by 180 deg, so the detector may number
  its corners from either end: :func:`resolve_flips` chooses, per station, the numbering whose camera
  motions turn by the same angles as the robot's (the angle of a motion is the same at both ends of the
  hand-eye loop), keeping the detector's numbering in most stations.
* AprilTag 36h11 of one id, side ``s`` [m]: ``ArucoDetector`` with ``CORNER_REFINE_APRILTAG``; both
  ``SOLVEPNP_IPPE_SQUARE`` solutions refined by LM, the lower reprojection error kept; ``flip_xy``
  turns the result by 180 deg about the tag's z axis (ViSP's tag frame has aruco's -x, -y).
* ChArUco: ``CharucoDetector``, ``board.matchImagePoints`` and ``solvePnP`` (iterative) on the corners found
  (at least 6).
"""

from __future__ import annotations

import json
import re
import xml.etree.ElementTree as ET
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, cast

import numpy as np

from gtsam_handeye.files.formats.matrices_txt import read_matrices_txt
from gtsam_handeye.files.formats.visp import natural_key, read_visp_pattern
from gtsam_handeye.geometry.poses import se3, so3_exp

#: The fewest ChArUco corners a pose is computed from.
MIN_CHARUCO_CORNERS = 6


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera with OpenCV's (plumb_bob) distortion.

    Attributes:
        K: (3, 3) camera matrix [px].
        dist: (5,) distortion ``k1, k2, p1, p2, k3`` (dimensionless).
    """

    K: np.ndarray
    dist: np.ndarray


@dataclass(frozen=True)
class Target:
    """A calibration target.

    Attributes:
        kind: "chessboard", "apriltag" or "charuco".
        size: chessboard: ``(cols, rows)`` inner corners; ChArUco: ``(squares x, squares y)``; AprilTag: ().
        square: chessboard / ChArUco square, AprilTag side [m].
        marker: ChArUco marker side [m] (0 otherwise).
        dictionary: ``cv2.aruco`` dictionary name, e.g. "DICT_APRILTAG_36h11" ("" for a chessboard).
        tag_id: the AprilTag's id (-1 otherwise).
        flip_xy: turn the detected pose by 180 deg about the target's z axis.
    """

    kind: str
    size: tuple[int, ...]
    square: float
    marker: float = 0.0
    dictionary: str = ""
    tag_id: int = -1
    flip_xy: bool = False


@dataclass(frozen=True)
class Detection:
    """The target's pose in one image.

    Attributes:
        cam_T_target: (4, 4) pose of the target in the camera [m].
        points: how many target points were used.
        rms_px: RMS reprojection error of those points [px].
        detector: which detector found the target (e.g. "findChessboardCornersSB").
    """

    cam_T_target: np.ndarray
    points: int
    rms_px: float
    detector: str = ""


@dataclass(frozen=True)
class RealSet:
    """One real data set: images with robot poses, the camera, the target.

    Attributes:
        name: short name.
        setup: "eye_in_hand" or "eye_to_hand" (as ``ghe.calibrate`` spells it).
        images: (N,) image files, one per station.
        base_T_tcp: (N, 4, 4) robot readings [m].
        intrinsics: the camera.
        target: the target.
        reference: (4, 4) a published hand-eye ``tcp_T_mounted`` [m] to compare with, or None.
        reference_label: where ``reference`` comes from.
    """

    name: str
    setup: str
    images: tuple[Path, ...]
    base_T_tcp: np.ndarray
    intrinsics: Intrinsics
    target: Target
    reference: np.ndarray | None = None
    reference_label: str = ""


# ------------------------------------------------------------------------------------------------------
# Files


def read_ros_camera_info(path: Path) -> Intrinsics:
    """ROS ``camera_info`` YAML (``camera_matrix``, ``distortion_coefficients``; plumb_bob only).

    Raises:
        ValueError: another distortion model.
    """
    import yaml

    d = yaml.safe_load(path.read_text())
    model = d.get("distortion_model", "plumb_bob")
    if model != "plumb_bob":
        raise ValueError(f"{path}: distortion model {model!r}: only plumb_bob is read")
    K = np.asarray(d["camera_matrix"]["data"], dtype=float).reshape(3, 3)
    dist = np.asarray(d["distortion_coefficients"]["data"], dtype=float).reshape(-1)
    return Intrinsics(K, np.pad(dist, (0, 5 - len(dist)))[:5])


def read_visp_camera_xml(path: Path) -> Intrinsics:
    """ViSP ``vpXmlParserCamera`` file: ``px, py, u0, v0`` of the first model (no distortion is applied).

    Raises:
        ValueError: the model has a non-zero ``kud`` (ViSP's radial model is not OpenCV's).
    """
    model = ET.parse(path).getroot().find("camera/model")
    if model is None:
        raise ValueError(f"{path}: no camera/model element")

    def value(tag: str, default: str | None = None) -> float:
        node = model.find(tag)
        if node is None or node.text is None:
            if default is None:
                raise ValueError(f"{path}: no {tag} in camera/model")
            return float(default)
        return float(node.text)

    if value("kud", "0") != 0.0:
        raise ValueError(f"{path}: a ViSP distortion term kud: not converted to OpenCV's model")
    K = np.array([[value("px"), 0.0, value("u0")], [0.0, value("py"), value("v0")], [0.0, 0.0, 1.0]])
    return Intrinsics(K, np.zeros(5))


def _number_after(text: str, word: str) -> float:
    """The first number after ``word`` in ``text`` (e.g. ``square size: 0.0236 m``)."""
    m = re.search(re.escape(word) + r"[^0-9]*([0-9.]+)", text)
    if m is None:
        raise ValueError(f"no number after {word!r} in {text!r}")
    return float(m.group(1))


def _theta_u_pose(v: Any) -> np.ndarray:
    """(4, 4) pose of a ViSP pose vector ``[tx, ty, tz (m), theta-u (rad)]``."""
    v = np.asarray(v, dtype=float)
    return se3(so3_exp(v[3:]), v[:3])


def _visp_reference(folder: Path, name: str) -> tuple[np.ndarray | None, str]:
    """ViSP's published hand-eye of a set, if the derived file is there."""
    path = folder.parent / "derived" / f"{name}_stations.json"
    if not path.is_file():
        return None, ""
    ref = json.loads(path.read_text()).get("reference") or {}
    if "hand_eye_pose_vector" not in ref:
        return None, ""
    return _theta_u_pose(ref["hand_eye_pose_vector"]), str(ref.get("label", "ViSP"))


def load_visp(folder: Path, setup: str) -> RealSet:
    """ViSP's Franka set in ``folder`` (``franka_image-K.png``, ``franka_pose_rPe_K.yaml``, ``franka_camera.xml``).

    Eye-in-hand: a chessboard (``chessboard-data.txt``: ``C x R`` inner corners, ``square size``).
    Eye-to-hand: AprilTag 36h11 id 10 (``apriltag-data.txt``: ``size``) in ViSP's tag frame (flip_xy).
    """
    table = read_visp_pattern(str(folder / "franka_pose_rPe_*.yaml"), 1.0)
    images = tuple(folder / f"franka_image-{row}.png" for row in table.rows)
    if setup == "eye_in_hand":
        text = (folder / "chessboard-data.txt").read_text()
        m = re.search(r"(\d+)\s*x\s*(\d+)", text)
        if m is None:
            raise ValueError(f"{folder}: no 'C x R' in chessboard-data.txt")
        target = Target("chessboard", (int(m.group(1)), int(m.group(2))), _number_after(text, "size"))
    else:
        size = _number_after((folder / "apriltag-data.txt").read_text(), "size")
        target = Target("apriltag", (), size, dictionary="DICT_APRILTAG_36h11", tag_id=10, flip_xy=True)
    reference, label = _visp_reference(folder, setup)
    name = "visp_" + ("eih" if setup == "eye_in_hand" else "eth")
    return RealSet(name, setup, images, table.poses, read_visp_camera_xml(folder / "franka_camera.xml"),
                   target, reference, label)


def load_koide(folder: Path, camera_info: Path, target: Target, pose_suffix: str) -> RealSet:
    """One of Koide's sets: ``NNN_image.jpg`` with ``NNN<pose_suffix>`` (4x4 matrix text, ``base_T_tcp``)."""
    images = tuple(sorted(folder.glob("*_image.jpg"), key=natural_key))
    poses = []
    for image in images:
        pose_file = folder / (image.name.removesuffix("_image.jpg") + pose_suffix)
        table = read_matrices_txt(pose_file, 1.0)
        if len(table) != 1:
            raise ValueError(f"{pose_file}: {len(table)} poses, expected one")
        poses.append(table.poses[0])
    return RealSet("koide_" + folder.name, "eye_in_hand", images, np.asarray(poses),
                   read_ros_camera_info(camera_info), target)


def load_sets(root: Path) -> list[RealSet]:
    """Every set found under ``root`` (``visp_franka/``, ``koide_st_handeye/``); missing folders are skipped."""
    sets = []
    visp = root / "visp_franka"
    for setup, sub in (("eye_in_hand", "data-eye-in-hand"), ("eye_to_hand", "data-eye-to-hand")):
        if (visp / sub).is_dir():
            sets.append(load_visp(visp / sub, setup))
    koide = root / "koide_st_handeye"
    board = Target("chessboard", (9, 11), 0.0202)
    for sub in ("calib_a", "calib_b"):
        if (koide / sub).is_dir():
            sets.append(load_koide(koide / sub, koide / "camera_info.yaml", board, "_pose.csv"))
    if (koide / "20231006").is_dir():
        charuco = Target("charuco", (5, 7), 0.024, marker=0.018, dictionary="DICT_4X4_250")
        sets.append(load_koide(koide / "20231006", koide / "20230920_camera_info.yaml", charuco, ".csv"))
    return sets


# ------------------------------------------------------------------------------------------------------
# Detection


def _pose_from_rvec(rvec: np.ndarray, tvec: np.ndarray) -> np.ndarray:
    """(4, 4) ``cam_T_target`` of OpenCV's ``rvec, tvec`` [rad, m]."""
    return se3(so3_exp(np.asarray(rvec, dtype=float).reshape(3)), np.asarray(tvec, dtype=float).reshape(3))


def reprojection_rms(obj: np.ndarray, img: np.ndarray, cam_T_target: np.ndarray, cam: Intrinsics) -> float:
    """RMS reprojection error [px] of target points ``obj`` (n, 3) [m] seen at ``img`` (n, 2) [px]."""
    import cv2

    from gtsam_handeye.geometry.poses import so3_log

    rvec = so3_log(cam_T_target[:3, :3])
    proj, _ = cv2.projectPoints(obj.reshape(-1, 1, 3), rvec, cam_T_target[:3, 3], cam.K, cam.dist)
    return float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))


def solve_pnp(obj: np.ndarray, img: np.ndarray, cam: Intrinsics) -> Detection:
    """``cam_T_target`` of least reprojection error (``cv2.solvePnP`` iterative) from n >= 4 correspondences.

    Args:
        obj: (n, 3) target points [m].
        img: (n, 2) their image points [px].
        cam: the camera.
    """
    import cv2

    ok, rvec, tvec = cv2.solvePnP(obj.reshape(-1, 1, 3), img.reshape(-1, 1, 2), cam.K, cam.dist,
                                  flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise RuntimeError("solvePnP failed")
    T = _pose_from_rvec(rvec, tvec)
    return Detection(T, len(obj), reprojection_rms(obj, img, T, cam))


def _chessboard_corners(gray: np.ndarray, size: tuple[int, ...]) -> tuple[np.ndarray, str] | None:
    """(cols * rows, 2) inner corners [px] row by row and the detector's name, or None when not found.

    Tries ``findChessboardCornersSB`` (plain, then exhaustive), then ``findChessboardCorners`` +
    ``cornerSubPix`` (11 x 11).
    """
    import cv2

    pattern = (int(size[0]), int(size[1]))
    corners, name = None, ""
    for flags, label in ((0, "findChessboardCornersSB"),
                         (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY, "findChessboardCornersSB exhaustive")):
        found, found_corners = cv2.findChessboardCornersSB(gray, pattern, flags=flags)
        if found:
            corners, name = found_corners, label
            break
    if corners is None:
        flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        found, found_corners = cv2.findChessboardCorners(gray, pattern, flags=flags)
        if not found:
            return None
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
        corners = cv2.cornerSubPix(gray, found_corners, (11, 11), (-1, -1), criteria)
        name = "findChessboardCorners + cornerSubPix"
    return np.asarray(corners, dtype=float).reshape(-1, 2), name


def detect_chessboard(gray: np.ndarray, target: Target, cam: Intrinsics) -> Detection | None:
    """The chessboard's pose in a grey image (module docstring), or None when it is not found."""
    found = _chessboard_corners(gray, target.size)
    if found is None:
        return None
    img, name = found
    cols, rows = target.size[:2]
    k = np.arange(cols * rows)
    obj = np.column_stack([(k % cols) * target.square, (k // cols) * target.square, np.zeros(len(k))])
    return replace(solve_pnp(obj, img, cam), detector=name)


def _flip_xy(cam_T_target: np.ndarray) -> np.ndarray:
    """The pose turned by 180 deg about the target's own z axis."""
    return cam_T_target @ np.diag([-1.0, -1.0, 1.0, 1.0])


def detect_apriltag(gray: np.ndarray, target: Target, cam: Intrinsics) -> Detection | None:
    """The tag's pose (module docstring), or None when the tag id is not found."""
    import cv2

    params = cv2.aruco.DetectorParameters()
    params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_APRILTAG
    detector = cv2.aruco.ArucoDetector(cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, target.dictionary)),
                                       params)
    corners, ids, _ = detector.detectMarkers(gray)
    if ids is None or target.tag_id not in ids.ravel():
        return None
    img = np.asarray(corners[int(np.flatnonzero(ids.ravel() == target.tag_id)[0])], dtype=float).reshape(4, 2)
    h = target.square / 2
    obj = np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])
    _, rvecs, tvecs, _ = cv2.solvePnPGeneric(obj, img, cam.K, cam.dist, flags=cv2.SOLVEPNP_IPPE_SQUARE)
    best: Detection | None = None
    for rvec, tvec in zip(rvecs, tvecs):
        rvec, tvec = cv2.solvePnPRefineLM(obj, img, cam.K, cam.dist, rvec.copy(), tvec.copy())
        T = _pose_from_rvec(rvec, tvec)
        det = Detection(T, 4, reprojection_rms(obj, img, T, cam), "ArucoDetector + IPPE_SQUARE")
        if best is None or det.rms_px < best.rms_px:
            best = det
    if best is None:
        return None
    return replace(best, cam_T_target=_flip_xy(best.cam_T_target)) if target.flip_xy else best


def detect_charuco(gray: np.ndarray, target: Target, cam: Intrinsics) -> Detection | None:
    """The ChArUco board's pose (module docstring), or None with fewer than :data:`MIN_CHARUCO_CORNERS`."""
    import cv2

    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, target.dictionary))
    board = cv2.aruco.CharucoBoard((int(target.size[0]), int(target.size[1])), target.square, target.marker,
                                   dictionary)
    corners, ids, _, _ = cv2.aruco.CharucoDetector(board).detectBoard(gray)
    if ids is None or len(ids) < MIN_CHARUCO_CORNERS:
        return None
    obj, img = cast(Any, board).matchImagePoints(corners, ids)
    det = solve_pnp(np.asarray(obj, dtype=float).reshape(-1, 3), np.asarray(img, dtype=float).reshape(-1, 2), cam)
    return replace(det, detector="CharucoDetector")


DETECTORS: dict[str, Callable[[np.ndarray, Target, Intrinsics], Detection | None]] = {
    "chessboard": detect_chessboard, "apriltag": detect_apriltag, "charuco": detect_charuco,
}


def detect(image: Path, target: Target, cam: Intrinsics) -> Detection | None:
    """The target's pose in an image file, or None when it is not found.

    Raises:
        FileNotFoundError: the image cannot be read.
    """
    import cv2

    gray = cv2.imread(str(image), cv2.IMREAD_GRAYSCALE)
    if gray is None:
        raise FileNotFoundError(f"{image}: cannot be read as an image")
    return DETECTORS[target.kind](gray, target, cam)


@dataclass(frozen=True)
class Stations:
    """The stations of a set whose image gave a pose.

    Attributes:
        base_T_tcp: (n, 4, 4) robot readings [m].
        cam_T_target: (n, 4, 4) detected target poses [m].
        detections: (n,) the detections.
        kept: (N,) bool: which of the set's images gave a pose.
        flipped: (n,) bool: stations whose symmetric board was renumbered (:func:`resolve_flips`).
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    detections: tuple[Detection, ...]
    kept: np.ndarray
    flipped: np.ndarray


def symmetric_board(target: Target) -> bool:
    """Whether a chessboard looks the same turned by 180 deg (both counts of squares even)."""
    return target.kind == "chessboard" and all(c % 2 == 1 for c in target.size[:2])


def board_flip(target: Target) -> np.ndarray:
    """(4, 4) ``old_T_new`` of a chessboard's corners numbered from the other end (180 deg about z)."""
    cols, rows = target.size[:2]
    return se3(np.diag([-1.0, -1.0, 1.0]), np.array([(cols - 1) * target.square, (rows - 1) * target.square, 0.0]))


def _angles(R_ref: np.ndarray, R: np.ndarray, left: bool) -> np.ndarray:
    """(n,) rotation angles [rad] of ``R_ref R_j^T`` (``left``) or ``R_ref^T R_j`` for a stack R (n, 3, 3)."""
    rel = np.einsum("ij,nkj->nik", R_ref, R) if left else np.einsum("ji,njk->nik", R_ref, R)
    return np.arccos(np.clip((np.trace(rel, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0))


def _flips_from(ref: int, B: np.ndarray, C: np.ndarray, C_flip: np.ndarray, left: bool) -> tuple[np.ndarray, float]:
    """The flips relative to station ``ref`` and their summed angle mismatch [rad]."""
    robot = _angles(B[ref, :3, :3], B[:, :3, :3], left=False)
    as_detected = np.abs(_angles(C[ref, :3, :3], C[:, :3, :3], left) - robot)
    turned = np.abs(_angles(C[ref, :3, :3], C_flip[:, :3, :3], left) - robot)
    flipped = turned < as_detected
    flipped[ref] = False
    return flipped, float(np.sum(np.minimum(as_detected, turned)))


def resolve_flips(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, flip: np.ndarray,
                  setup: str) -> tuple[np.ndarray, np.ndarray]:
    """Per station ``cam_T_target`` or ``cam_T_target @ flip``: whichever turns by the robot's angles.

    The rotation angle of a motion is the same for the tcp and for the mounted frame (``A X = X B``):
    eye-in-hand the camera's ``cam_i_T_cam_j = C_i inv(C_j)``, eye-to-hand the target's ``inv(C_i) C_j``.
    The flips are chosen relative to each station in turn, and the reference whose motions then match the
    robot's best is kept (one bad station does not decide). When more than half the stations would be
    flipped, the others are flipped instead (one target frame for all, the detector's in most).

    Args:
        base_T_tcp: (n, 4, 4) robot readings [m].
        cam_T_target: (n, 4, 4) detected target poses [m].
        flip: (4, 4) ``old_T_new`` of the other numbering (:func:`board_flip`).
        setup: "eye_in_hand" or "eye_to_hand".

    Returns:
        ((n, 4, 4) the chosen poses, (n,) bool: which are flipped).
    """
    B = np.asarray(base_T_tcp, dtype=float)
    C = np.asarray(cam_T_target, dtype=float)
    C_flip = C @ flip
    left = setup == "eye_in_hand"
    flipped, _ = min((_flips_from(ref, B, C, C_flip, left) for ref in range(len(C))), key=lambda fc: fc[1])
    if flipped.sum() > len(C) / 2:
        flipped = ~flipped
    return np.where(flipped[:, None, None], C_flip, C), flipped


def detect_stations(data: RealSet) -> Stations:
    """Detect the target in every image of ``data``; stations without a detection are dropped.

    The numbering of a symmetric chessboard is made consistent by :func:`resolve_flips`.
    """
    found = [detect(image, data.target, data.intrinsics) for image in data.images]
    kept = np.array([d is not None for d in found])
    dets = tuple(d for d in found if d is not None)
    B = data.base_T_tcp[kept]
    C = np.array([d.cam_T_target for d in dets]).reshape(-1, 4, 4)
    flipped = np.zeros(len(C), dtype=bool)
    if symmetric_board(data.target) and len(C) >= 2:
        C, flipped = resolve_flips(B, C, board_flip(data.target), data.setup)
    return Stations(B, C, dets, kept, flipped)
