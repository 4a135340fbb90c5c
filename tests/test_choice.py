"""formulation="auto" (gtsam_handeye.pipeline.choice) on robot errors that are systematic and on a drifting world.

A robot whose DH parameters are off (gtsam_handeye.paper.kinematics) errs by a smooth function of its
configuration: neighbouring stations of a tour err alike, which a drift test might read as a drifting world.
auto must keep a model that is as accurate as the better of AX=ZB and the drift model there, and still keep
the drift model on a world that drifts. Fixed seeds; errors of ``tcp_T_cam`` against the truth.
"""

from __future__ import annotations

import numpy as np

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import kinematics
from gtsam_handeye.paper.recordings import simulate_recording

NOISE = {"vo_sigma_rot": 1e-3, "vo_sigma_tra": 5e-4, "robot_sigma_rot": 2e-4, "robot_sigma_tra": 1e-4}


def _rms_errors(errors: list[tuple[float, float]]) -> np.ndarray:
    """(2,) RMS rotation [rad] and translation [m] errors."""
    return np.sqrt(np.mean(np.square(errors), axis=0))


def test_auto_on_dh_errors_is_as_accurate_as_the_better_model() -> None:
    """8 UR10s with DH errors and encoder noise, 20 stations in a tour (bench_robot_errors.py's case, seeds
    [0, k]): auto's RMS errors within 1.02 x the better of AX=ZB's and the drift model's (measured: auto keeps
    AX=ZB on all 8; AX=ZB 0.080 deg / 0.68 mm, the drift model 0.082 deg / 0.70 mm)."""
    errors: dict[str, list[tuple[float, float]]] = {"AX=ZB": [], "drift": [], "auto": []}
    for k in range(8):
        d = kinematics.simulate_robot_errors(np.random.default_rng([0, k]), 20)
        for formulation, found in errors.items():
            result = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation=formulation)
            found.append(pose_difference(result.hand_eye, d.tcp_T_cam))
    rms = {name: _rms_errors(e) for name, e in errors.items()}
    assert np.all(rms["auto"] <= 1.02 * np.minimum(rms["AX=ZB"], rms["drift"]))


def test_auto_still_keeps_the_drift_model_of_a_drifting_world() -> None:
    """A VO map drifting 2 mm per frame (2 s at 30 Hz, seed 0): auto keeps the drift model, whose hand-eye is
    closer to the truth than AX=ZB's."""
    rec = simulate_recording(0, duration=2.0, drift_tra=2e-3, **NOISE)
    B, C = rec.stations()
    auto = ghe.calibrate(B, C, formulation="auto")
    axzb = ghe.calibrate(B, C)
    assert auto.formulation == "drift"
    assert pose_difference(auto.hand_eye, rec.tcp_T_cam)[1] < pose_difference(axzb.hand_eye, rec.tcp_T_cam)[1]
