"""The paper's own metric on SE(3): "SE" (AX = ZB) and "se" (AX = XB), both by :func:`gtsam_handeye.calibrate`.

Strobl & Hirzinger 2006, Sec. III-C (the metric) and III-D (the automatic weighting). Letters and the
registry: :mod:`gtsam_handeye.paper.methods`; frames: ``docs/frames.md``.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from gtsam_handeye.paper.methods.common import (
    MethodResult,
    axxb_result,
    check_ratio,
    checked_stations,
)
from gtsam_handeye.pipeline.calibration import CalibrationResult, calibrate


def _metric_sigmas(ratio: float | None) -> tuple[float, float] | None:
    """``calibrate``'s ``sigmas`` for a ratio [m/rad]: None (automatic weighting) or ``(1 rad, ratio m)``."""
    return None if ratio is None else (1.0, ratio)


def _rounds(result: CalibrationResult, ratio: float | None) -> int | None:
    """Re-weighting solves of an automatic calibration (its history less the final tight solve); None if fixed."""
    return None if ratio is not None else len(result.weighting_history) - 1


def SE(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"SE": the paper's metric on SE(3) within A X = Z B (Strobl & Hirzinger 2006, Sec. III-C, D).

    Minimises ``sum_i theta_i^2 / sigma_rot^2 + O_tra_i^2 / sigma_tra^2`` over X = ``tcp_T_cam`` and
    Z = ``base_T_target`` with :func:`gtsam_handeye.calibrate` (``formulation="AX=ZB"``), where theta_i
    and O_tra_i compare the predicted robot reading ``base_T_target @ target_T_cam[i] @ inv(tcp_T_cam)``
    with the measured ``base_T_tcp[i]``.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: ``sigma_tra / sigma_rot`` [m/rad], fixed (``sigmas=(1.0, ratio)``); None for the
            paper's automatic weighting (Sec. III-D).

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio, rounds)``; ``ratio`` is the given one or the
        final automatically estimated ``sigma_tra / sigma_rot``.

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = check_ratio(ratio, "SE")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    result = calibrate(base_T_tcp, cam_T_target, "AX=ZB", sigmas=_metric_sigmas(ratio), noise="paper")
    return MethodResult(result.hand_eye.matrix(), result.robot_world.matrix(), result.sigma_tra / result.sigma_rot,
                        _rounds(result, ratio))


def se(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, ratio: float | None = None) -> MethodResult:
    """"se": the paper's metric on SE(3) within A X = X B (Strobl & Hirzinger 2006, Sec. III-C, D).

    Minimises the metric over X = ``tcp_T_cam`` alone, comparing the predicted tcp motion
    ``tcp_T_cam @ cam_i_T_cam_j @ inv(tcp_T_cam)`` with the measured ``tcp_i_T_tcp_j`` for the
    consecutive motions (j = i + 1), with :func:`gtsam_handeye.calibrate` (``formulation="AX=XB"``).
    ``base_T_target`` is the chordal mean over the stations (:func:`~.common.axxb_result`), as for the
    other AX = XB methods; ``calibrate(..., "AX=XB")`` itself would refine it further with the metric.

    Args:
        base_T_tcp: (N, 4, 4) robot readings, pose of the tcp in the base [m], N >= 3.
        cam_T_target: (N, 4, 4) pose of the target in the camera per station [m].
        ratio: ``sigma_tra / sigma_rot`` [m/rad], fixed; None for the automatic weighting.

    Returns:
        ``MethodResult(tcp_T_cam, base_T_target, ratio, rounds)``; ``ratio`` as for :func:`SE`.

    Raises:
        ValueError: bad input or a non-positive / non-finite ratio.
    """
    ratio = check_ratio(ratio, "se")
    base_T_tcp, cam_T_target = checked_stations(base_T_tcp, cam_T_target)
    result = calibrate(base_T_tcp, cam_T_target, "AX=XB", sigmas=_metric_sigmas(ratio), noise="paper")
    return replace(axxb_result(base_T_tcp, cam_T_target, result.hand_eye.matrix(), result.sigma_tra / result.sigma_rot),
                   rounds=_rounds(result, ratio))


__all__ = ["SE", "se"]
