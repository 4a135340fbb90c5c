"""Joint hand-eye calibration with visual odometry: the camera's poses, scale, drift and clock in the graph.

Part 1, a metric VO with its own odometry factors. Without a calibration target the camera's poses come
from visual odometry (VO): noisy *relative* motions between consecutive stations, in a map frame ``world``
of the VO's own choosing (here the first camera frame). The eye-in-hand loop then reads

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

Part 2, a monocular VO (translations in its own units, scale s = 2 m per unit) whose map drifts against
the base as a random walk (1 mm and 0.02 deg per frame and axis), its frames stamped on another clock
(offset d = 30 ms, 1 ms jitter) than the robot's 200 Hz stream: 4 s of smooth motion, 121 frames
(:func:`gtsam_handeye.paper.recordings.simulate_recording`). One ``gtsam.NonlinearFactorGraph`` with the user's
own keys: ``X(0)`` the hand-eye, ``S(0)`` the scale, ``D(0)`` the offset, ``W(i)`` the VO map in the base
at frame i (``base_T_world[i]``):

  * ``ghe.stream_station_term(X(0), W(i), D(0), robot stream, camera stamps, cam_T_target, scale_key=S(0))``
    per frame (built for all frames, then ``term.split()`` and ``dataclasses.replace(part,
    robot_world_key=W(i))``): the robot stream interpolated at each camera stamp minus d;
  * ``ghe.drift_term(W(i), W(i+1), steps, scale_key=S(0))``: the map's random walk (in VO units);
  * the user's own factor beside them: a weak ``PriorFactorDouble`` on the scale (2 +- 0.1, e.g. from a
    known baseline), left as it is by the weighting.

All hand-eye terms are owned by one ``ghe.VarianceComponents`` (groups: the isotropic robot model, the
drift's random walk and the clock's jitter) whose ``optimize`` re-estimates every sigma between solves.
The start is cheap: the coarse offset (``timing.coarse_offset``), the robot stream interpolated there,
Andreff's closed form with scale on the consecutive motions, and each frame's map pose closing its loop.
``ghe.calibrate_streams(..., scale="estimate", formulation="drift")`` builds the same model in one call
(without the user's prior, with its own choice of noise model).

Measured (seed 0): scale 2.0157 +- 0.0323 (truth 2), offset 29.17 +- 0.39 ms (truth 30), hand-eye error
0.167 deg / 5.38 mm (its 1-sigma 0.21 deg / 11 mm; the closed-form start's 0.41 deg / 35 mm), drift
0.99 mm / 0.020 deg per frame and axis (truth 1 mm / 0.02 deg), jitter 0.99 ms (truth 1 ms), in 11
re-weighting rounds. ``calibrate_streams`` on the same recording: 2.0144 +- 0.034, 29.15 +- 0.39 ms,
0.170 deg / 5.33 mm. Over many recordings see ``benchmarks/bench_vo.py`` and ``bench_streams.py``.
The script runs in about 15 s on an idle 2-core machine (30 s on a busy one; part 2's variance-component
re-estimation on 121 frames is most of it).

Run:  python examples/visual_odometry_joint.py   (``--quick``: part 2 on 2 s of recording, 61 frames, about 5x
faster; the tests run it so)
"""

from __future__ import annotations

import dataclasses
import sys

import gtsam
import numpy as np
from gtsam.symbol_shorthand import C, D, S, W, X

import gtsam_handeye as ghe
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import pose_difference, se3_inv, to_matrix, to_pose3
from gtsam_handeye.paper.recordings import simulate_recording, stride_motions
from gtsam_handeye.paper.simulation import simulate
from gtsam_handeye.start.initialization_scale import andreff_scaled
from gtsam_handeye.weighting import variance

SEED = 5
VO_SIGMA_ROT = np.deg2rad(0.05)  # rad per axis and step
VO_SIGMA_TRA = 0.1e-3  # m per axis and step
HAND_EYE = gtsam.symbol("x", 0)  # tcp_T_cam
ROBOT_WORLD = gtsam.symbol("z", 0)  # base_T_world
# Part 2.
VO_SEED = 0
VO_SCALE = 2.0  # metres per VO unit (truth)
VO_DRIFT_TRA = 1e-3  # the VO map's random walk per frame and axis [m]
VO_DRIFT_ROT = np.deg2rad(0.02)  # ... and [rad]
VO_OFFSET = 0.03  # camera clock minus robot clock [s] (truth)
VO_JITTER = 1e-3  # camera stamp noise [s]
CAMERA_RATE = 30.0  # Hz
DURATION = 2.0 if "--quick" in sys.argv[1:] else 4.0  # part 2's recording [s]
SCALE_PRIOR = (2.0, 0.1)  # the user's prior on the scale: a known baseline, 5 % (mean, sigma)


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
    """Both parts; return their errors vs the truth (part 1: ``joint_*``, ``two_step_*``; part 2: ``vo_*``)."""
    result = stations_with_vo()
    result.update(streams_with_scale_and_drift())
    return result


def stations_with_vo() -> dict[str, float]:
    """Part 1: two-step and joint calibration on simulated robot + VO data; return both errors vs the truth."""
    data = simulate(SEED, noise_model=1)
    vo = simulate_vo(data.target_T_cam, np.random.default_rng(SEED + 1000))
    n = data.n
    # Truth in the VO map frame (world = first camera frame): base_T_world = base_T_target @ target_T_cam[0].
    truth = (data.tcp_T_cam, data.base_T_target @ data.target_T_cam[0])
    print("== part 1: metric VO motions as odometry factors, the camera poses as variables ==")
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


# ---- part 2: monocular VO with scale and drift, stamped streams, one hand-built graph -------------


def streams_with_scale_and_drift() -> dict[str, float]:
    """Part 2: scale, drift and clock offset as variables of one graph beside the user's own factor."""
    rec = simulate_recording(VO_SEED, duration=DURATION, camera_rate=CAMERA_RATE, robot_rate=200.0, scale=VO_SCALE,
                             drift_tra=VO_DRIFT_TRA, drift_rot=VO_DRIFT_ROT, time_offset=VO_OFFSET, jitter=VO_JITTER,
                             vo_sigma_rot=np.deg2rad(0.05), vo_sigma_tra=0.2e-3, robot_sigma_rot=np.deg2rad(0.02),
                             robot_sigma_tra=0.05e-3)
    n = rec.n
    print(f"\n== part 2: monocular VO (scale {VO_SCALE:g} m per unit, drift {VO_DRIFT_TRA * 1e3:g} mm and "
          f"{np.rad2deg(VO_DRIFT_ROT):g} deg per frame and axis), robot stream 200 Hz, camera {CAMERA_RATE:g} Hz "
          f"with offset {VO_OFFSET * 1e3:g} ms and jitter {VO_JITTER * 1e3:g} ms; {n} frames, seed {VO_SEED} ==")

    # ---- the start: coarse offset, robot readings there, Andreff's closed form with scale -----------
    offset0 = timing.coarse_offset(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps, rec.cam_T_target)
    robot0 = timing.interpolate(rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps - offset0)[0]
    X0, scale0 = andreff_scaled(*stride_motions(robot0, rec.cam_T_target))
    e0 = pose_difference(X0, rec.tcp_T_cam)
    print(f"start: coarse offset {offset0 * 1e3:.2f} ms; andreff_scaled: scale {scale0:.4f}, hand-eye error "
          f"{np.rad2deg(e0[0]):.4f} deg, {e0[1] * 1e3:.3f} mm")

    # ---- the graph: one stream station per frame on its own map pose W(i), W(i) -- W(i+1) drift links,
    # ---- the scale S(0) and the offset D(0) shared, and the user's own prior on the scale ------------
    batch = ghe.stream_station_term(X(0), W(0), D(0), rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps,
                                    rec.cam_T_target, scale_key=S(0), reference_offset=offset0)
    stations = [dataclasses.replace(part, robot_world_key=W(i)) for i, part in enumerate(batch.split())]
    frames = np.maximum(np.round(np.diff(rec.camera_stamps) * CAMERA_RATE), 1.0)  # walk steps (dropped frames)
    links = [ghe.drift_term(W(i), W(i + 1), steps=float(frames[i]), scale_key=S(0)) for i in range(n - 1)]
    groups = variance.MODELS["isotropic"] + (variance.DRIFT, variance.CLOCK)
    labels = variance.component_labels(groups)
    # Start sigmas (rough guesses: robot and VO noise, drift [in VO units: the scale divides it], jitter).
    guess = {"robot_tcp.rot": np.deg2rad(0.05), "robot_tcp.tra": 0.3e-3, "robot_base.rot": np.deg2rad(0.01),
             "drift.rot": np.deg2rad(0.02), "drift.tra": 0.5e-3 / scale0, "clock.jitter": 1e-3}
    start = np.array([guess[label] ** 2 for label in labels])
    weighting = ghe.VarianceComponents(stations + links, groups=groups, variances=start, minimum=1e-6 * start,
                                       fixed=True)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(gtsam.PriorFactorDouble(S(0), SCALE_PRIOR[0], gtsam.noiseModel.Isotropic.Sigma(1, SCALE_PRIOR[1])))
    weighting.add_to(graph)

    initial = gtsam.Values()
    initial.insert(X(0), to_pose3(X0))
    initial.insert(S(0), float(scale0))
    initial.insert(D(0), float(offset0))
    world_T_cam = se3_inv(rec.cam_T_target)
    world_T_cam[:, :3, 3] *= scale0
    for i, pose in enumerate(robot0 @ X0 @ se3_inv(world_T_cam)):  # each frame's map pose: its loop closed
        initial.insert(W(i), to_pose3(pose))
    # Every loop closes exactly at the start: re-estimated there, the stations' noise would be zero (and stay
    # there). One solve at the guessed sigmas first, then the solves that re-estimate them.
    values = weighting.optimize(graph, initial)
    weighting.fixed = False
    values = weighting.optimize(graph, values)
    sigmas = weighting.sigmas_by_component
    print(f"variance components: {len(weighting.history) - 1} re-estimating rounds, converged {weighting.converged}")

    # ---- the answer -----------------------------------------------------------------------------------
    marginals = weighting.marginals(graph, values)
    scale, offset = values.atDouble(S(0)), values.atDouble(D(0))
    scale_std = float(np.sqrt(marginals.marginalCovariance(S(0))[0, 0]))
    offset_std = float(np.sqrt(marginals.marginalCovariance(D(0))[0, 0]))
    e = pose_difference(values.atPose3(X(0)), rec.tcp_T_cam)
    cov_x = marginals.marginalCovariance(X(0))  # rotation first [rad^2], then translation [m^2]
    he_sigma = (float(np.sqrt(np.trace(cov_x[:3, :3]))), float(np.sqrt(np.trace(cov_x[3:, 3:]))))
    drift_tra = sigmas["drift.tra"] * scale  # the walk was in VO units
    print(f"scale   {scale:.4f} +- {scale_std:.4f} m per VO unit   (truth {VO_SCALE:g}; error "
          f"{100 * (scale / VO_SCALE - 1):+.2f} %; the user's prior {SCALE_PRIOR[0]:g} +- {SCALE_PRIOR[1]:g})")
    print(f"offset  {offset * 1e3:.3f} +- {offset_std * 1e3:.3f} ms          (truth {VO_OFFSET * 1e3:g} ms)")
    print(f"hand-eye error vs truth: {np.rad2deg(e[0]):.4f} deg, {e[1] * 1e3:.3f} mm   (1-sigma of the error's "
          f"length: {np.rad2deg(he_sigma[0]):.4f} deg, {he_sigma[1] * 1e3:.3f} mm)")
    print(f"drift   {drift_tra * 1e3:.3f} mm, {np.rad2deg(sigmas['drift.rot']):.4f} deg per frame and axis (truth "
          f"{VO_DRIFT_TRA * 1e3:g} mm, {np.rad2deg(VO_DRIFT_ROT):g} deg); stamp jitter "
          f"{sigmas['clock.jitter'] * 1e3:.3f} ms (truth {VO_JITTER * 1e3:g} ms)")
    print(f"station noise: robot_tcp {np.rad2deg(sigmas['robot_tcp.rot']):.4f} deg, "
          f"{sigmas['robot_tcp.tra'] * 1e3:.3f} mm; robot_base {np.rad2deg(sigmas['robot_base.rot']):.4f} deg")
    return {
        "vo_scale": float(scale), "vo_scale_std": scale_std, "vo_offset_ms": float(offset * 1e3),
        "vo_offset_std_ms": offset_std * 1e3, "vo_hand_eye_rot_deg": float(np.rad2deg(e[0])),
        "vo_hand_eye_tra_mm": float(e[1] * 1e3), "vo_start_hand_eye_tra_mm": float(e0[1] * 1e3),
        "vo_hand_eye_sigma_rot_deg": float(np.rad2deg(he_sigma[0])), "vo_hand_eye_sigma_tra_mm": he_sigma[1] * 1e3,
        "vo_drift_tra_mm": float(drift_tra * 1e3), "vo_drift_rot_deg": float(np.rad2deg(sigmas["drift.rot"])),
        "vo_jitter_ms": float(sigmas["clock.jitter"] * 1e3),
    }


if __name__ == "__main__":
    main()
