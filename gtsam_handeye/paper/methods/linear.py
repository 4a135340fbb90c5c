"""The closed-form baselines: "LI" (A X = Z B), "li" and "dq" (A X = X B); none has a weighting.

Each wraps a closed-form solver of :mod:`gtsam_handeye.start.initialization` (Strobl & Hirzinger 2006,
Sec. III-a, III-d and IV). Letters and the registry: :mod:`gtsam_handeye.paper.methods`; frames:
``docs/frames.md``.
"""

from __future__ import annotations

import numpy as np

from gtsam_handeye.factors.factories import fixed_T_mounted
from gtsam_handeye.paper.methods.common import (
    MethodResult,
    axxb_result,
    checked_stations,
    consecutive_motions,
    require_no_ratio,
)
from gtsam_handeye.start import initialization


def LI(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"LI": linear least-squares solution in rotation, then translation, within A X = Z B.

    :func:`gtsam_handeye.start.initialization.linear_axzb`: the quaternion equations ``q_A q_X = q_Z q_B``
    (A_i = ``base_T_tcp[i]``, B_i = ``target_T_cam[i]``) of all stations as one homogeneous linear system
    (SVD), then both translations by linear least squares.

    Reference: H. Zhuang, Z. S. Roth, R. Sudhakar, IEEE Trans. Robotics and Automation 10(4):549-554,
    1994; the linear part of Dornaika & Horaud 1998; Strobl & Hirzinger 2006, Sec. III-a and IV.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    require_no_ratio(ratio, "LI")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    tcp_T_cam, base_T_target = initialization.linear_axzb(base_T_tcp, fixed_T_mounted(cam_T_target, "eye_in_hand"))
    return MethodResult(tcp_T_cam, base_T_target, None)


def li(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"li": linear least-squares solution in rotation, then translation, within A X = X B.

    :func:`gtsam_handeye.start.initialization.tsai_lenz` on the consecutive motions (A_k = ``tcp_i_T_tcp_j``,
    B_k = ``cam_i_T_cam_j``, j = i + 1): the rotation from the linear least-squares system
    ``[P_A + P_B]x P' = P_B - P_A`` in the modified Rodrigues parameters, then the translation from the
    linear least-squares system ``(R_A - I) t_X = R_X t_B - t_A``. Tsai-Lenz rather than Park-Martin
    because it is literally a *linear* least-squares problem in the rotation parameters, the classical
    decoupled solution the paper means (Shiu & Ahmad 1989, Tsai & Lenz 1989, cited in its Sec. I);
    Park-Martin's rotation is an orthogonal-Procrustes (SVD) fit on SO(3) instead, and serves as the
    start of nl (:func:`~.horaud_dornaika.nl`).

    Reference: R. Y. Tsai, R. K. Lenz, IEEE Trans. Robotics and Automation 5(3):345-358, 1989;
    Strobl & Hirzinger 2006, Sec. III-a and IV.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``, ``base_T_target`` from the stations.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    require_no_ratio(ratio, "li")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    tcp_T_cam = initialization.tsai_lenz(*consecutive_motions(base_T_tcp, cam_T_target))
    return axxb_result(base_T_tcp, cam_T_target, tcp_T_cam, None)


def dq(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"dq": Daniilidis's dual-quaternion solution of A X = X B (one SVD for rotation and translation).

    :func:`gtsam_handeye.start.initialization.daniilidis` on the consecutive motions (A_k = ``tcp_i_T_tcp_j``,
    B_k = ``cam_i_T_cam_j``, j = i + 1).

    Reference: K. Daniilidis, "Hand-eye calibration using dual quaternions", IJRR 18(3):286-298, 1999;
    Strobl & Hirzinger 2006, Sec. III-d and IV.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: must be None (the method has no weighting).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, None)``, ``base_T_target`` from the stations.

    Raises:
        ValueError: bad input, or a ratio given.
    """
    require_no_ratio(ratio, "dq")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    tcp_T_cam = initialization.daniilidis(*consecutive_motions(base_T_tcp, cam_T_target))
    return axxb_result(base_T_tcp, cam_T_target, tcp_T_cam, None)


__all__ = ["LI", "dq", "li"]
