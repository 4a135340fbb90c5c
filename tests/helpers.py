"""Shared test helpers: simulated data of the paper's Sec. IV set-up, an eye-to-hand variant, perturbed values."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.poses import se3_inv


@dataclass(frozen=True)
class Data:
    """Stations of one set-up: the inputs of calibrate() and the truth."""

    base_T_tcp: np.ndarray  # (N, 4, 4)
    cam_T_target: np.ndarray  # (N, 4, 4)
    hand_eye: np.ndarray  # (4, 4) tcp_T_cam or tcp_T_target
    robot_world: np.ndarray  # (4, 4) base_T_target or base_T_cam
    setup: str


def eye_in_hand(seed: int, noise_model: int) -> Data:
    d = sim.simulate(seed, noise_model=noise_model)
    return Data(d.base_T_tcp, d.cam_T_target, d.tcp_T_cam, d.base_T_target, "eye_in_hand")


def eye_to_hand(seed: int, noise_model: int) -> Data:
    """Camera fixed in the base, target on the tcp: base_T_tcp[i] @ tcp_T_target = base_T_cam @ cam_T_target[i].

    The robot presents the target to the camera at the paper's 18 relative poses (the target seen from
    the camera as in the paper's camera stations), so the geometry is the paper's with roles swapped.
    """
    rng = np.random.default_rng(seed)
    tcp_T_target = sim.random_hand_eye(rng)
    base_T_cam = sim.random_hand_eye(rng)
    cam_T_target = se3_inv(sim.paper_camera_stations(rng))  # the target as seen from the camera
    base_T_tcp_true = base_T_cam @ cam_T_target @ se3_inv(tcp_T_target)
    if noise_model == 0:
        noisy = base_T_tcp_true
    else:
        noisy = np.array(
            [sim.perturb_pose(T, rng, sim.PAPER_SIGMA_ROT_RAD, sim.PAPER_SIGMA_TRA_M) for T in base_T_tcp_true]
        )
    return Data(noisy, cam_T_target, tcp_T_target, base_T_cam, "eye_to_hand")


def perturbed_values(poses: dict, perturb: float, seed: int):
    """``gtsam.Values`` holding each (4, 4) pose of ``{key: pose}`` retracted by N(0, perturb^2) noise."""
    import gtsam

    from gtsam_handeye.poses import to_pose3

    rng = np.random.default_rng(seed)
    v = gtsam.Values()
    for key, T in poses.items():
        v.insert(key, to_pose3(T).retract(rng.normal(size=6) * perturb))
    return v


def make_data(setup: str, seed: int, noise_model: int) -> Data:
    return (eye_in_hand if setup == "eye_in_hand" else eye_to_hand)(seed, noise_model)
