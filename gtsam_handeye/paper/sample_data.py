"""The small sample data set shipped with the package (used by ``gtsam-handeye demo``).

18 stations of the paper's Sec. IV set-up (eye-in-hand), robot readings with the paper's noise model #1
(0.15 deg, 0.35 mm), exact camera poses, and the truth they were made from, stored in
``gtsam_handeye/data/sample_stations.npz``. Regenerate it with ``python -m gtsam_handeye.paper.sample_data``
(deterministic: seed :data:`SAMPLE_SEED`). Frames: ``docs/frames.md``.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from gtsam_handeye.paper import simulation

#: Simulation seed of the sample.
SAMPLE_SEED = 2006
#: File name of the sample in the package's ``data`` folder.
SAMPLE_FILE = "sample_stations.npz"


@dataclass(frozen=True)
class SampleData:
    """The shipped stations and their truth (all (4, 4) or (N, 4, 4) arrays, metres).

    Attributes:
        base_T_tcp: (18, 4, 4) noisy robot readings A_i.
        cam_T_target: (18, 4, 4) camera poses of the target (exact).
        tcp_T_cam: (4, 4) true hand-eye X.
        base_T_target: (4, 4) true robot-world Z.
        sigma_rot_rad: rotation noise used per frame [rad].
        sigma_tra_m: translation noise used [m].
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    tcp_T_cam: np.ndarray
    base_T_target: np.ndarray
    sigma_rot_rad: float
    sigma_tra_m: float


def make_sample() -> SampleData:
    """Generate the sample from the simulation (deterministic).

    Returns:
        ``simulation.simulate(SAMPLE_SEED, noise_model=1)`` as :class:`SampleData`.
    """
    d = simulation.simulate(SAMPLE_SEED, noise_model=1)
    return SampleData(d.base_T_tcp, d.cam_T_target, d.tcp_T_cam, d.base_T_target, d.sigma_rot_rad, d.sigma_tra_m)


def load_sample() -> SampleData:
    """Load the shipped sample (``gtsam_handeye/data/sample_stations.npz``).

    Returns:
        The sample, as :func:`make_sample` made it.
    """
    with resources.files("gtsam_handeye").joinpath("data").joinpath(SAMPLE_FILE).open("rb") as f:
        z = np.load(f)
        return SampleData(
            base_T_tcp=np.array(z["base_T_tcp"]),
            cam_T_target=np.array(z["cam_T_target"]),
            tcp_T_cam=np.array(z["tcp_T_cam"]),
            base_T_target=np.array(z["base_T_target"]),
            sigma_rot_rad=float(z["sigma_rot_rad"]),
            sigma_tra_m=float(z["sigma_tra_m"]),
        )


def write_sample(path: Path) -> None:
    """Write :func:`make_sample` to ``path``.

    Args:
        path: the .npz file to write (every :class:`SampleData` field as an array).
    """
    s = make_sample()
    np.savez(path, **{k: getattr(s, k) for k in SampleData.__dataclass_fields__})


if __name__ == "__main__":
    target = Path(__file__).resolve().parent.parent / "data" / SAMPLE_FILE
    write_sample(target)
    print(f"wrote {target}")
