"""AX=XB hand-eye calibration from motions, with ``calibrate()`` and by hand from the factors.

AX=XB compares the robot's *motion* between two stations with the motion the model predicts from the
camera's motion,

    tcp_i_T_tcp_j  =  tcp_T_cam @ cam_i_T_cam_j @ inv(tcp_T_cam),

    tcp_i_T_tcp_j = inv(base_T_tcp[i]) @ base_T_tcp[j],   cam_i_T_cam_j = cam_T_target[i] @ inv(cam_T_target[j]).

It is the right formulation when the robot's error accumulates along the motion (the paper's noise
model #2: every consecutive motion carries independent noise, so the absolute pose error is a random
walk). Then AX=ZB, which assumes independent errors per station, is biased by the drift, and the motions
between *consecutive* stations are the independent measurements: pairing every station with every other
(``pairs="all"``) re-uses the same increments in many long motions, whose accumulated errors are
correlated and large, and is worse here. (Under noise model #1 the picture reverses.)

Part 3 builds the same estimator by hand: ``ghe.tcp_motion`` / ``ghe.mounted_motion`` for the motions,
``ghe.motion_term`` for the factor data, ``AutoWeighting`` for the automatic weighting, LM to solve.

Run (after pip install .):  python examples/calibrate_axxb.py
"""

from __future__ import annotations

import gtsam
import numpy as np

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, to_pose3
from gtsam_handeye.paper.simulation import SimulatedCalibration, simulate
from gtsam_handeye.start.initialization import park_martin

SEED = 3


def error_vs_truth(tcp_T_cam: gtsam.Pose3, data: SimulatedCalibration) -> tuple[float, float]:
    """Hand-eye error vs the simulated truth: (rotation [deg], translation [mm])."""
    rot, tra = pose_difference(tcp_T_cam, data.tcp_T_cam)
    return float(np.rad2deg(rot)), tra * 1e3


def calibrate_by_hand(data: SimulatedCalibration) -> tuple[gtsam.Pose3, ghe.AutoWeighting]:
    """AX=XB on consecutive motions, assembled from the package's building blocks."""
    B, C = data.base_T_tcp, data.cam_T_target
    # Motions between consecutive stations, (N-1, 4, 4) each.
    tcp_motions = ghe.tcp_motion(B[:-1], B[1:])  # tcp_i_T_tcp_j
    mounted_motions = ghe.mounted_motion(C[:-1], C[1:], "eye_in_hand")  # cam_i_T_cam_j

    # One batched factor for all motions (one numpy evaluation per linearisation); use one term per
    # motion instead if each needs its own robust kernel.
    X = gtsam.symbol("x", 0)  # the hand-eye tcp_T_cam
    weighting = ghe.AutoWeighting([ghe.motion_term(X, tcp_motions, mounted_motions)])
    graph = gtsam.NonlinearFactorGraph()
    weighting.add_to(graph)

    # Start from a closed-form solution (Park & Martin); optimize() re-weights and runs LM each round.
    initial = gtsam.Values()
    initial.insert(X, to_pose3(park_martin(tcp_motions, mounted_motions)))
    values = weighting.optimize(graph, initial)
    return values.atPose3(X), weighting


def main() -> dict[str, float]:
    """Run the three AX=XB variants (and AX=ZB for contrast) on noise model #2 and return the errors."""
    data = simulate(SEED, noise_model=2)
    print(f"simulated data: seed {SEED}, {data.n} stations, noise model #2 ({data.noise_model} noise: "
          f"{np.rad2deg(data.sigma_rot_rad):.2f} deg, {data.sigma_tra_m * 1e3:.2f} mm per motion)")

    # 1. calibrate() with AX=XB on consecutive motions (the default pairing).
    axxb = ghe.calibrate(data.base_T_tcp, data.cam_T_target, formulation="AX=XB", noise="paper")
    print(f"\n[1] calibrate(formulation='AX=XB'): {len(axxb.motion_pairs)} consecutive motions, "
          f"start '{axxb.initializer}', {len(axxb.weighting_history)} weighting rounds")
    for rnd in axxb.weighting_history:
        print(f"    round {rnd.index}: sigma_rot {np.rad2deg(rnd.sigma_rot):.4f} deg, "
              f"sigma_tra {rnd.sigma_tra * 1e3:.4f} mm, "
              f"ratio {rnd.sigma_tra * 1e3 / np.rad2deg(rnd.sigma_rot):.4f} mm/deg")
    std = axxb.hand_eye_std
    print(f"    1-sigma: rotation [deg] {np.array2string(np.rad2deg(std[:3]), precision=4)}, "
          f"translation [mm] {np.array2string(std[3:] * 1e3, precision=3)}")
    # The robot-world pose is not part of AX=XB; calibrate() estimates it afterwards from every station.
    # Under motion noise the absolute robot poses drift, so this pose is much less accurate than the hand-eye.
    rw_rot, rw_tra = pose_difference(axxb.robot_world, data.base_T_target)
    print(f"    base_T_target (estimated after the hand-eye): "
          f"error {np.rad2deg(rw_rot):.4f} deg, {rw_tra * 1e3:.4f} mm")

    # 2. The same with every pair (i < j) of stations: N(N-1)/2 motions.
    all_pairs = ghe.calibrate(data.base_T_tcp, data.cam_T_target, formulation="AX=XB", pairs="all", noise="paper")
    print(f"\n[2] calibrate(formulation='AX=XB', pairs='all'): {len(all_pairs.motion_pairs)} motions")

    # 3. By hand: motion factors + AutoWeighting + LM.
    by_hand, weighting = calibrate_by_hand(data)
    print(f"\n[3] by hand (tcp_motion, mounted_motion, motion_term, AutoWeighting.optimize): "
          f"{len(weighting.history)} weighting rounds, final sigmas {np.rad2deg(weighting.sigmas[0]):.4f} deg, "
          f"{weighting.sigmas[1] * 1e3:.4f} mm")
    diff_rot, diff_tra = pose_difference(by_hand, axxb.hand_eye)
    print(f"    difference to [1]: {np.rad2deg(diff_rot):.2e} deg, {diff_tra * 1e3:.2e} mm")

    # For contrast: AX=ZB treats the drifting absolute poses as independent measurements.
    axzb = ghe.calibrate(data.base_T_tcp, data.cam_T_target, formulation="AX=ZB", noise="paper")

    results = {
        "AX=XB consecutive": error_vs_truth(axxb.hand_eye, data),
        "AX=XB all pairs": error_vs_truth(all_pairs.hand_eye, data),
        "AX=XB by hand": error_vs_truth(by_hand, data),
        "AX=ZB (contrast)": error_vs_truth(axzb.hand_eye, data),
    }
    print("\nhand-eye tcp_T_cam error vs truth:")
    for name, (rot, tra) in results.items():
        print(f"  {name:<18} {rot:.4f} deg  {tra:.4f} mm")

    return {
        "hand_eye_rot_deg": results["AX=XB consecutive"][0],
        "hand_eye_tra_mm": results["AX=XB consecutive"][1],
        "all_pairs_rot_deg": results["AX=XB all pairs"][0],
        "all_pairs_tra_mm": results["AX=XB all pairs"][1],
        "axzb_rot_deg": results["AX=ZB (contrast)"][0],
        "axzb_tra_mm": results["AX=ZB (contrast)"][1],
        "by_hand_vs_calibrate_rot_deg": float(np.rad2deg(diff_rot)),
        "by_hand_vs_calibrate_tra_mm": diff_tra * 1e3,
    }


if __name__ == "__main__":
    main()
