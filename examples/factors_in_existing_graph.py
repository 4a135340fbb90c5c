"""The hand-eye factors inside a graph you already have: your keys, your other factors, batch and ISAM2.

The user's graph below already holds

  * a prior on the robot-world pose ``base_T_target`` (key ``w0``) from a rough tape measurement
    (2 deg, 10 mm: large sigmas, it barely informs the calibration), and
  * an unrelated little pose chain ``X(0) - X(1) - X(2)`` (a prior and two ``BetweenFactorPose3``).

The calibration adds one AX=ZB factor over all stations on the user's own keys ``h0`` (hand-eye
``tcp_T_cam``) and ``w0``. ``AutoWeighting`` owns only that factor: its automatic weighting
(Strobl & Hirzinger 2006, Sec. III-D) swaps *its own* factor between solves and never touches the
user's factors, which keep their fixed noise models. The script checks this by comparing the user's
factor objects (identity) and their errors before and after.

The same problem is then solved incrementally with ISAM2 (``update_isam2`` once, then a few
``reweight_isam2`` rounds) and compared with the batch answer.

Run (after pip install .):  python examples/factors_in_existing_graph.py
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, to_pose3
from gtsam_handeye.paper.simulation import SimulatedCalibration, simulate
from gtsam_handeye.start.initialization import shah

SEED = 11
HAND_EYE = gtsam.symbol("h", 0)  # tcp_T_cam, the user's key
ROBOT_WORLD = gtsam.symbol("w", 0)  # base_T_target, the user's key
ISAM2_ROUNDS = 6


def user_graph(data: SimulatedCalibration) -> gtsam.NonlinearFactorGraph:
    """The graph the user had before the calibration: a tape-measure prior and an unrelated pose chain."""
    graph = gtsam.NonlinearFactorGraph()
    # Tape measurement of base_T_target: the truth, off by about 1 deg and 10 mm; sigmas 2 deg, 10 mm.
    tape_error = np.r_[np.deg2rad([1.0, -0.5, 0.5]), 0.006, -0.007, 0.004]
    tape = to_pose3(data.base_T_target).compose(gtsam.Pose3.Expmap(tape_error))
    tape_noise = gtsam.noiseModel.Diagonal.Sigmas(np.r_[[np.deg2rad(2.0)] * 3, [0.010] * 3])
    graph.add(gtsam.PriorFactorPose3(ROBOT_WORLD, tape, tape_noise))
    # Something else entirely: a three-pose chain with its own prior and odometry.
    graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3)))
    step = gtsam.Pose3(gtsam.Rot3.Yaw(0.1), np.array([1.0, 0.0, 0.0]))
    for k in range(2):
        graph.add(gtsam.BetweenFactorPose3(X(k), X(k + 1), step, gtsam.noiseModel.Isotropic.Sigma(6, 0.01)))
    return graph


def initial_values(data: SimulatedCalibration) -> gtsam.Values:
    """Initial values of every variable: the calibration's from a closed form (Shah), the chain's rough."""
    X0, Z0 = shah(data.base_T_tcp, data.target_T_cam)
    values = gtsam.Values()
    values.insert(HAND_EYE, to_pose3(X0))
    values.insert(ROBOT_WORLD, to_pose3(Z0))
    for k in range(3):
        values.insert(X(k), gtsam.Pose3(gtsam.Rot3.Yaw(0.1 * k + 0.05), np.array([k + 0.1, 0.2, 0.0])))
    return values


def pose_gap(a: gtsam.Values, b: gtsam.Values, key: int) -> tuple[float, float]:
    """Difference of one pose between two solutions: (rotation [deg], translation [mm])."""
    rot, tra = pose_difference(a.atPose3(key), b.atPose3(key))
    return float(np.rad2deg(rot)), tra * 1e3


def main() -> dict[str, float]:
    """Solve the joint graph in batch and with ISAM2; check the user's factors; return the errors."""
    data = simulate(SEED, noise_model=1)
    graph = user_graph(data)
    initial = initial_values(data)

    # Snapshot of the user's factors: the objects themselves and their errors at a fixed point.
    user_indices = list(range(graph.size()))
    user_factors = [graph.at(i) for i in user_indices]
    user_errors = [f.error(initial) for f in user_factors]

    # The calibration's factor (all 18 stations in one batched factor) on the user's keys.
    terms = [ghe.station_term(HAND_EYE, ROBOT_WORLD, data.base_T_tcp, data.cam_T_target)]
    weighting = ghe.AutoWeighting(terms)
    hand_eye_indices = weighting.add_to(graph)
    print(f"graph: {len(user_indices)} user factors at {user_indices}, hand-eye factor(s) at {hand_eye_indices}")

    # ---- batch: LM on the whole graph, re-weighting the hand-eye factor between solves -----------
    batch = weighting.optimize(graph, initial)
    print("\nbatch weighting history:")
    for rnd in weighting.history:
        print(f"  round {rnd.index}: sigma_rot {np.rad2deg(rnd.sigma_rot):.4f} deg, sigma_tra "
              f"{rnd.sigma_tra * 1e3:.4f} mm, ratio {rnd.sigma_tra * 1e3 / np.rad2deg(rnd.sigma_rot):.4f} mm/deg, "
              f"{rnd.iterations} LM iterations")

    # The user's factors: still the very same objects at the same indices, with the same errors.
    same_objects = all(graph.at(i) is f for i, f in zip(user_indices, user_factors))
    same_errors = all(graph.at(i).error(initial) == e for i, e in zip(user_indices, user_errors))
    print(f"user factors untouched by the re-weighting: same objects {same_objects}, same errors {same_errors}")

    # Uncertainty of the joint solution (the weighting swaps in the smooth covariance form of its factor).
    marginals = weighting.marginals(graph, batch)
    std_h = np.sqrt(np.diag(marginals.marginalCovariance(HAND_EYE)))
    std_w = np.sqrt(np.diag(marginals.marginalCovariance(ROBOT_WORLD)))
    print(f"1-sigma h0 (tcp_T_cam):     rot [deg] {np.array2string(np.rad2deg(std_h[:3]), precision=4)}, "
          f"tra [mm] {np.array2string(std_h[3:] * 1e3, precision=3)}")
    print(f"1-sigma w0 (base_T_target): rot [deg] {np.array2string(np.rad2deg(std_w[:3]), precision=4)}, "
          f"tra [mm] {np.array2string(std_w[3:] * 1e3, precision=3)}")

    he_rot, he_tra = pose_difference(batch.atPose3(HAND_EYE), data.tcp_T_cam)
    rw_rot, rw_tra = pose_difference(batch.atPose3(ROBOT_WORLD), data.base_T_target)
    print(f"batch error vs truth: tcp_T_cam {np.rad2deg(he_rot):.4f} deg {he_tra * 1e3:.4f} mm, "
          f"base_T_target {np.rad2deg(rw_rot):.4f} deg {rw_tra * 1e3:.4f} mm")

    # ---- ISAM2: the same factors, added incrementally ---------------------------------------------
    # Relinearise every variable on every update: the weights of the paper's metric depend on the
    # linearisation point, so the cached linearisation must follow the estimate.
    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.0)
    params.relinearizeSkip = 1
    isam = gtsam.ISAM2(params)
    others = gtsam.NonlinearFactorGraph()
    for f in user_factors:
        others.add(f)
    isam_weighting = ghe.AutoWeighting(terms)  # a fresh weighting: starts from the default sigmas (1 mrad, 1 mm)
    isam_weighting.update_isam2(isam, initial, others)
    print(f"\nISAM2 ({ISAM2_ROUNDS} re-weighting rounds, 3 relinearisation steps each):")
    for _ in range(ISAM2_ROUNDS):
        rnd = isam_weighting.reweight_isam2(isam, relinearize_steps=3)
        gap = pose_gap(isam.calculateEstimate(), batch, HAND_EYE)
        print(f"  round {rnd.index}: sigma_rot {np.rad2deg(rnd.sigma_rot):.4f} deg, sigma_tra "
              f"{rnd.sigma_tra * 1e3:.4f} mm; after the swap h0 differs from batch by "
              f"{gap[0]:.2e} deg, {gap[1]:.2e} mm")
    # ISAM2 ends on the fixed point of the weighting; batch stopped once the ratio changed by < 1e-3
    # (``optimize(rtol=1e-3)``), so the two differ by ~1e-7 deg / 1e-6 mm (with ``rtol=1e-10`` by ~1e-9).
    estimate = isam.calculateEstimate()
    gaps = {key: pose_gap(estimate, batch, key) for key in (HAND_EYE, ROBOT_WORLD, X(0), X(1), X(2))}
    print("ISAM2 vs batch at the end:")
    for key, (rot, tra) in gaps.items():
        print(f"  {gtsam.DefaultKeyFormatter(key):>3}: {rot:.2e} deg, {tra:.2e} mm")

    return {
        "hand_eye_rot_deg": float(np.rad2deg(he_rot)),
        "hand_eye_tra_mm": he_tra * 1e3,
        "robot_world_rot_deg": float(np.rad2deg(rw_rot)),
        "robot_world_tra_mm": rw_tra * 1e3,
        "user_factors_same_objects": float(same_objects),
        "user_factors_same_errors": float(same_errors),
        "isam2_vs_batch_rot_deg": max(rot for rot, _ in gaps.values()),
        "isam2_vs_batch_tra_mm": max(tra for _, tra in gaps.values()),
    }


if __name__ == "__main__":
    main()
