"""Joint hand-eye calibration with visual odometry: the camera poses are variables of the graph.

Without a calibration target the camera's poses come from visual odometry (VO): noisy *relative*
motions between consecutive stations, in a map frame ``world`` of the VO's own choosing (here the
first camera frame). The eye-in-hand loop then reads

    base_T_tcp[i] @ tcp_T_cam = base_T_world @ world_T_cam[i]

with the unknowns ``tcp_T_cam`` (hand-eye), ``base_T_world`` (robot-world) and every ``world_T_cam[i]``.

The joint graph:
  * VO: ``BetweenFactorPose3(C(i), C(i+1), cam_i_T_cam_{i+1})`` with the VO's own fixed noise
    (0.05 deg, 0.1 mm per axis and step) and a prior fixing ``C(0)`` at the identity (the VO gauge);
  * robot: one ``ghe.station_camera_term(x0, z0, C(i), base_T_tcp[i])`` per station (AX=ZB with the
    camera pose as a variable). ``AutoWeighting.optimize`` re-weights these hand-eye factors only
    (Strobl & Hirzinger 2006, Sec. III-D); the odometry keeps its noise model.
  When the robot's errors accumulate along its motions (the paper's noise model #2), use
  ``ghe.motion_camera_term(x0, C(i), C(i+1), ghe.tcp_motion(base_T_tcp[i], base_T_tcp[i+1]))`` instead:
  the AX=XB factor on the two camera poses (there is then no robot-world variable).

The two-step alternative integrates the VO motions into camera poses first and calibrates on them as
if they were exact, ``ghe.calibrate(base_T_tcp, inv(world_T_cam))``; the joint solve starts from it.

Robot readings: the paper's simulation (Sec. IV), 18 stations, noise model #1. Over the seeds 0..19 the
RMS hand-eye error was 0.079 deg / 0.69 mm joint vs 0.092 deg / 0.80 mm two-step, and the robot-world
0.14 deg / 1.02 mm vs 0.25 deg / 1.85 mm: the joint solve spreads the VO drift instead of taking it as exact.

Run:  python examples/visual_odometry_joint.py
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import C

import gtsam_handeye as ghe
from gtsam_handeye.paper.simulation import simulate
from gtsam_handeye.poses import pose_difference, se3_inv, to_matrix, to_pose3

SEED = 5
VO_SIGMA_ROT = np.deg2rad(0.05)  # rad per axis and step
VO_SIGMA_TRA = 0.1e-3  # m per axis and step
HAND_EYE = gtsam.symbol("x", 0)  # tcp_T_cam
ROBOT_WORLD = gtsam.symbol("z", 0)  # base_T_world


def simulate_vo(target_T_cam: np.ndarray, rng: np.random.Generator) -> list[gtsam.Pose3]:
    """Noisy VO motions ``cam_i_T_cam_{i+1}``: the true motion times Exp(xi), xi ~ N(0, VO sigmas^2).

    The perturbation uses the same chart as BetweenFactorPose3, so the factor's noise model is exact.
    """
    sigmas = np.r_[[VO_SIGMA_ROT] * 3, [VO_SIGMA_TRA] * 3]
    motions = se3_inv(target_T_cam[:-1]) @ target_T_cam[1:]
    return [to_pose3(M).compose(gtsam.Pose3.Expmap(rng.normal(0.0, sigmas))) for M in motions]


def integrate(motions: list[gtsam.Pose3]) -> list[gtsam.Pose3]:
    """Camera poses ``world_T_cam[i]`` in the VO map frame (the first camera), chained from the motions."""
    poses = [gtsam.Pose3()]
    for motion in motions:
        poses.append(poses[-1].compose(motion))
    return poses


def errors(tcp_T_cam: gtsam.Pose3, base_T_world: gtsam.Pose3, truth: tuple[np.ndarray, np.ndarray]) -> list[float]:
    """[hand-eye deg, hand-eye mm, robot-world deg, robot-world mm] errors vs the truth."""
    he = pose_difference(tcp_T_cam, truth[0])
    rw = pose_difference(base_T_world, truth[1])
    return [float(np.rad2deg(he[0])), he[1] * 1e3, float(np.rad2deg(rw[0])), rw[1] * 1e3]


def main() -> dict[str, float]:
    """Two-step and joint calibration on simulated robot + VO data; return both errors vs the truth."""
    data = simulate(SEED, noise_model=1)
    vo = simulate_vo(data.target_T_cam, np.random.default_rng(SEED + 1000))
    n = data.n
    # Truth in the VO map frame (world = first camera frame): base_T_world = base_T_target @ target_T_cam[0].
    truth = (data.tcp_T_cam, data.base_T_target @ data.target_T_cam[0])
    print(f"simulated data: seed {SEED}, {n} stations, robot noise model #1 "
          f"({np.rad2deg(data.sigma_rot_rad):.2f} deg, {data.sigma_tra_m * 1e3:.2f} mm), "
          f"VO noise {np.rad2deg(VO_SIGMA_ROT):.2f} deg, {VO_SIGMA_TRA * 1e3:.2f} mm per axis and step")

    # ---- two-step: integrate the VO, then calibrate as if the camera poses were exact -------------
    world_T_cam = integrate(vo)
    drift = pose_difference(world_T_cam[-1], se3_inv(data.target_T_cam[0]) @ data.target_T_cam[-1])
    print(f"VO drift at the last station: {np.rad2deg(drift[0]):.4f} deg, {drift[1] * 1e3:.4f} mm")
    cam_T_world = np.array([se3_inv(to_matrix(T)) for T in world_T_cam])
    two_step = ghe.calibrate(data.base_T_tcp, cam_T_world)

    # ---- joint: camera poses as variables, VO between factors + hand-eye factors -------------------
    graph = gtsam.NonlinearFactorGraph()
    # The VO gauge: the map frame is the first camera frame.
    graph.add(gtsam.PriorFactorPose3(C(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-9)))
    vo_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[VO_SIGMA_ROT] * 3, [VO_SIGMA_TRA] * 3])
    for i, motion in enumerate(vo):
        graph.add(gtsam.BetweenFactorPose3(C(i), C(i + 1), motion, vo_noise))
    # One hand-eye factor per station, on (tcp_T_cam, base_T_world, world_T_cam[i]).
    terms = [ghe.station_camera_term(HAND_EYE, ROBOT_WORLD, C(i), data.base_T_tcp[i]) for i in range(n)]
    weighting = ghe.AutoWeighting(terms)
    weighting.add_to(graph)

    # Start from the two-step answer and the integrated VO.
    initial = gtsam.Values()
    initial.insert(HAND_EYE, two_step.hand_eye)
    initial.insert(ROBOT_WORLD, two_step.robot_world)
    for i, pose in enumerate(world_T_cam):
        initial.insert(C(i), pose)
    joint = weighting.optimize(graph, initial)

    print("\njoint weighting history (hand-eye factors only; the VO noise stays fixed):")
    for rnd in weighting.history:
        print(f"  round {rnd.index}: sigma_rot {np.rad2deg(rnd.sigma_rot):.4f} deg, sigma_tra "
              f"{rnd.sigma_tra * 1e3:.4f} mm, {rnd.iterations} LM iterations")
    cam_err = [pose_difference(joint.atPose3(C(i)), se3_inv(data.target_T_cam[0]) @ data.target_T_cam[i])
               for i in range(n)]
    vo_err = [pose_difference(world_T_cam[i], se3_inv(data.target_T_cam[0]) @ data.target_T_cam[i]) for i in range(n)]
    print(f"camera poses, max error vs truth: integrated VO {np.rad2deg(max(e[0] for e in vo_err)):.4f} deg "
          f"{max(e[1] for e in vo_err) * 1e3:.4f} mm, joint {np.rad2deg(max(e[0] for e in cam_err)):.4f} deg "
          f"{max(e[1] for e in cam_err) * 1e3:.4f} mm")

    # ---- side by side ------------------------------------------------------------------------------
    e_two = errors(two_step.hand_eye, two_step.robot_world, truth)
    e_joint = errors(joint.atPose3(HAND_EYE), joint.atPose3(ROBOT_WORLD), truth)
    print("\nerror vs truth     tcp_T_cam [deg]  [mm]    base_T_world [deg]  [mm]")
    for name, e in (("two-step", e_two), ("joint", e_joint)):
        print(f"  {name:<16} {e[0]:10.4f}  {e[1]:8.4f}  {e[2]:14.4f}  {e[3]:8.4f}")

    keys = ("hand_eye_rot_deg", "hand_eye_tra_mm", "robot_world_rot_deg", "robot_world_tra_mm")
    result = {f"joint_{k}": v for k, v in zip(keys, e_joint)}
    result.update({f"two_step_{k}": v for k, v in zip(keys, e_two)})
    return result


if __name__ == "__main__":
    main()
