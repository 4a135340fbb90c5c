"""Standalone AX=ZB hand-eye calibration with the paper's metric and automatic weighting.

Eye-in-hand set-up (camera on the robot's tool flange, calibration target fixed in the cell). Per
station i we have the robot reading ``base_T_tcp[i]`` (noisy) and the camera's pose of the target
``cam_T_target[i]`` (what PnP returns). The unknowns close the loop

    base_T_tcp[i] @ tcp_T_cam = base_T_target @ inv(cam_T_target[i])

``ghe.calibrate`` estimates the hand-eye ``tcp_T_cam`` and the robot-world ``base_T_target`` jointly,
re-estimating the weights sigma_rot, sigma_tra of the paper's metric (Strobl & Hirzinger 2006,
Sec. III-D) until their ratio has settled.

The data are the paper's simulation (Sec. IV): 18 stations, noise model #1 (independent pose noise on
every robot reading: 0.15 deg, 0.35 mm), for which AX=ZB is the right formulation.

Run (after pip install .):  python examples/calibrate_axzb.py
"""

from __future__ import annotations

import numpy as np

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, so3_log
from gtsam_handeye.paper.simulation import simulate

SEED = 7


def describe(name: str, pose: np.ndarray) -> str:
    """One line: the rotation vector [deg] and translation [mm] of a (4, 4) pose."""
    rotvec = np.rad2deg(so3_log(pose[:3, :3]))
    translation = np.array2string(pose[:3, 3] * 1e3, precision=2)
    return f"{name:<14} rotvec [deg] {np.array2string(rotvec, precision=3)}  t [mm] {translation}"


def main() -> dict[str, float]:
    """Calibrate one simulated data set; print the result and return its errors vs the truth."""
    data = simulate(SEED, noise_model=1)
    print(f"simulated data: seed {SEED}, {data.n} stations, noise model #1 ({data.noise_model} noise: "
          f"{np.rad2deg(data.sigma_rot_rad):.2f} deg, {data.sigma_tra_m * 1e3:.2f} mm)")

    # The whole calibration: closed-form start, LM on the paper's metric, automatic weighting, covariance.
    result = ghe.calibrate(data.base_T_tcp, data.cam_T_target)  # formulation="AX=ZB", setup="eye_in_hand"

    X = result.hand_eye.matrix()  # tcp_T_cam
    Z = result.robot_world.matrix()  # base_T_target
    print(f"\nstarted from the closed-form solution '{result.initializer}'; weighting converged: {result.converged}")
    print(describe("tcp_T_cam", X))
    print(describe("base_T_target", Z))

    # 1-sigma of the hand-eye, GTSAM tangent order: rotation about x, y, z, then translation x, y, z.
    std = result.hand_eye_std
    print(f"1-sigma tcp_T_cam: rotation [deg] {np.array2string(np.rad2deg(std[:3]), precision=4)}, "
          f"translation [mm] {np.array2string(std[3:] * 1e3, precision=3)}")

    # The automatic weighting (paper's Fig. 2): each round solves with sigma_rot, sigma_tra, then
    # re-estimates them as the RMS of theta and O_tra at the solution; the ratio settles quickly.
    print("\nweighting history (sigmas used in each solve):")
    print("  round  sigma_rot [deg]  sigma_tra [mm]  ratio [mm/deg]  LM iterations")
    for rnd in result.weighting_history:
        print(f"  {rnd.index:5d}  {np.rad2deg(rnd.sigma_rot):15.4f}  {rnd.sigma_tra * 1e3:14.4f}  "
              f"{rnd.sigma_tra * 1e3 / np.rad2deg(rnd.sigma_rot):14.4f}  {rnd.iterations}")
    print(f"estimated robot noise: sigma_rot = {np.rad2deg(result.sigma_rot):.4f} deg, "
          f"sigma_tra = {result.sigma_tra * 1e3:.4f} mm")

    # Per-station residuals of the paper's metric: theta (rotation) and O_tra (translation) between the
    # predicted and the measured robot reading.
    print("\nper-station residuals:")
    print("  station  theta [deg]  O_tra [mm]")
    for i, (theta, o_tra) in enumerate(result.residuals):
        print(f"  {i:7d}  {np.rad2deg(theta):11.4f}  {o_tra * 1e3:10.4f}")

    # Compare with the simulated truth.
    he_rot, he_tra = pose_difference(X, data.tcp_T_cam)
    rw_rot, rw_tra = pose_difference(Z, data.base_T_target)
    errors = {
        "hand_eye_rot_deg": float(np.rad2deg(he_rot)),
        "hand_eye_tra_mm": he_tra * 1e3,
        "robot_world_rot_deg": float(np.rad2deg(rw_rot)),
        "robot_world_tra_mm": rw_tra * 1e3,
    }
    print("\nerror vs truth:")
    print(f"  tcp_T_cam      {errors['hand_eye_rot_deg']:.4f} deg  {errors['hand_eye_tra_mm']:.4f} mm")
    print(f"  base_T_target  {errors['robot_world_rot_deg']:.4f} deg  {errors['robot_world_tra_mm']:.4f} mm")
    return errors


if __name__ == "__main__":
    main()
