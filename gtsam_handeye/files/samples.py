"""The sample pose files shipped in ``gtsam_handeye/data/samples``: one set of stations in every input format.

:func:`write_sample_files` writes given poses; ``scripts/make_sample_files.py`` (repository root) calls
it with the package's sample (:func:`gtsam_handeye.paper.sample_data.load_sample`) to regenerate the
shipped copies. Frames: see docs/frames.md.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from gtsam_handeye.files.formats.visp import write_visp
from gtsam_handeye.files.registry import write_poses
from gtsam_handeye.files.table import PathLike

__all__ = ["SAMPLE_CAMERA_DELAY_S", "SAMPLE_STATION_PERIOD_S", "write_sample_files"]

#: Seconds between two stations in the sample files' stamps.
SAMPLE_STATION_PERIOD_S = 4.0
#: The camera's stamps in the sample files lag the robot's by this [s] (exercises the pairing).
SAMPLE_CAMERA_DELAY_S = 0.003


def write_sample_files(
    folder: PathLike,
    base_T_tcp: np.ndarray | Iterable,
    cam_T_target: np.ndarray | Iterable,
    force: bool = True,
) -> list[Path]:
    """Write one set of stations in every input format.

    Files: ``robot.csv`` (stamp, x, y, z, qx, qy, qz, qw), ``camera.csv`` (the same columns, stamps
    +3 ms), ``robot.tum``, ``camera.json`` (a list of 4x4 matrices), ``robot.npy`` and
    ``visp/pose_fPe_{i}.yaml`` + ``visp/pose_cPo_{i}.yaml`` (i = 1..N). Robot stamps are
    ``4 s * station index``.

    Args:
        folder: an existing folder (its ``visp`` subfolder is created).
        base_T_tcp: (N, 4, 4) robot poses [m].
        cam_T_target: (N, 4, 4) camera poses of the target [m], one per robot pose.
        force: overwrite existing files.

    Returns:
        The files written.

    Raises:
        FileExistsError: a file exists and ``force`` is false.
        OutputError: ``folder`` does not exist.
        ValueError: malformed poses, or different numbers of robot and camera poses.
    """
    folder = Path(folder)
    B, C = np.asarray(base_T_tcp, dtype=float), np.asarray(cam_T_target, dtype=float)
    if len(B) != len(C):
        raise ValueError(f"{len(B)} robot poses but {len(C)} camera poses: give one of each per station")
    robot_stamps = SAMPLE_STATION_PERIOD_S * np.arange(len(B))
    camera_stamps = robot_stamps + SAMPLE_CAMERA_DELAY_S
    written = []
    for name, poses, stamps in (("robot.csv", B, robot_stamps),
                                ("camera.csv", C, camera_stamps),
                                ("robot.tum", B, robot_stamps),
                                ("camera.json", C, None),
                                ("robot.npy", B, None)):
        write_poses(folder / name, poses, stamps, force=force)
        written.append(folder / name)
    (folder / "visp").mkdir(exist_ok=True)
    written += write_visp(folder / "visp", B, "pose_fPe", force=force)
    written += write_visp(folder / "visp", C, "pose_cPo", force=force)
    return written
