"""Names and rules shared by the result, its file and its text: units, frame names, the outlier rule.

Frames: see docs/frames.md.
"""

from __future__ import annotations

import numpy as np

#: Degrees per radian and millimetres per metre (the library computes in radians and metres).
DEG = 180.0 / np.pi
MM = 1000.0

#: The names of (hand-eye, robot-world) per set-up.
FRAME_NAMES = {"eye_in_hand": ("tcp_T_cam", "base_T_target"), "eye_to_hand": ("tcp_T_target", "base_T_cam")}

#: A station (motion) is flagged as an outlier when theta or O_tra exceeds this many estimated sigmas.
OUTLIER_SIGMAS = 3.0
#: The Gaussian models' outlier rule: a station (motion) whose squared Mahalanobis distance
#: ``r_i^T inv(Cov_i) r_i`` exceeds the 99.9 % quantile of chi-square with 6 degrees of freedom.
OUTLIER_CHI2 = 22.457744484825323

#: The pose convention, as written into result files.
CONVENTION = (
    "a_T_b is the pose of frame b in frame a: p_a = a_T_b @ p_b, metres; "
    "eye-in-hand: base_T_tcp[i] @ tcp_T_cam = base_T_target @ inv(cam_T_target[i])"
)


def outlier_mask(residuals: np.ndarray, sigma_rot: float, sigma_tra: float) -> np.ndarray:
    """Rows whose theta or O_tra exceeds :data:`OUTLIER_SIGMAS` sigmas.

    Args:
        residuals: (n, 2) ``[theta (rad), O_tra (m)]`` per station or motion.
        sigma_rot: sigma of theta [rad].
        sigma_tra: sigma of O_tra [m].

    Returns:
        (n,) bool mask.
    """
    e = np.asarray(residuals, dtype=float).reshape(-1, 2)
    return (e[:, 0] > OUTLIER_SIGMAS * sigma_rot) | (e[:, 1] > OUTLIER_SIGMAS * sigma_tra)
