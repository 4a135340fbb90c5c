"""Shared test helpers: simulated data of the paper's Sec. IV set-up, an eye-to-hand variant, perturbed values,
stations with exactly Gaussian robot noise."""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.paper import simulation as sim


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

    from gtsam_handeye.geometry.poses import to_pose3

    rng = np.random.default_rng(seed)
    v = gtsam.Values()
    for key, T in poses.items():
        v.insert(key, to_pose3(T).retract(rng.normal(size=6) * perturb))
    return v


def make_data(setup: str, seed: int, noise_model: int) -> Data:
    return (eye_in_hand if setup == "eye_in_hand" else eye_to_hand)(seed, noise_model)


def gaussian_stations(seed: int, n: int, sigma_T: np.ndarray, sigma_B: np.ndarray) -> dict[str, np.ndarray]:
    """Paper-like stations (n of them, random positions around the target) with exactly Gaussian robot noise
    ``Exp(e_B) @ base_T_tcp @ Exp(e_T)``, e_T ~ N(0, diag(sigma_T^2)) (tcp frame), e_B likewise (base frame)."""
    rng = np.random.default_rng(seed)
    tcp_T_cam, base_T_target = sim.random_hand_eye(rng), sim.random_hand_eye(rng)
    positions = np.column_stack([rng.uniform(-0.3, 0.3, n), rng.uniform(-0.3, 0.3, n), rng.uniform(0.25, 0.45, n)])
    target_T_cam = np.array([sim.camera_looking_at_origin(p, rng.uniform(-np.pi / 4, np.pi / 4)) for p in positions])
    truth = base_T_target @ target_T_cam @ se3_inv(tcp_T_cam)
    noisy = np.array([gtsam.Pose3.Expmap(rng.normal(size=6) * sigma_B).matrix() @ T
                      @ gtsam.Pose3.Expmap(rng.normal(size=6) * sigma_T).matrix() for T in truth])
    return {"base_T_tcp": noisy, "cam_T_target": se3_inv(target_T_cam), "tcp_T_cam": tcp_T_cam,
            "base_T_target": base_T_target}


def run(args: list[str], capsys) -> tuple[int, str, str]:
    """Run the command line in this process: ``(exit status, stdout, stderr)``."""
    from gtsam_handeye import cli

    code = cli.main(args)
    cap = capsys.readouterr()  # after the command: its output
    return code, cap.out, cap.err
