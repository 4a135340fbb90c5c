"""Tests of the simulated robot / monocular-VO recordings (gtsam_handeye.paper.recordings)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import pose_difference, se3_inv, so3_log_stack
from gtsam_handeye.paper.recordings import (
    FREQUENCY_RANGE_HZ,
    ROBOT_MARGIN_S,
    ROTATION_AMPLITUDE_RANGE_RAD,
    TRANSLATION_AMPLITUDE_RANGE_M,
    Recording,
    simulate_recording,
    stride_motions,
)
from gtsam_handeye.start.initialization_scale import andreff_scaled, scale_translations


def loop_error(
    base_T_tcp: np.ndarray, tcp_T_cam: np.ndarray, base_T_fixed: np.ndarray, cam_T_target: np.ndarray
) -> float:
    """max |base_T_tcp[i] tcp_T_cam - base_T_fixed[i] inv(cam_T_target[i])| (entries; metres)."""
    return float(np.abs(base_T_tcp @ tcp_T_cam - base_T_fixed @ se3_inv(cam_T_target)).max())


def right_errors(truth: np.ndarray, noisy: np.ndarray) -> np.ndarray:
    """[omega; v] (N, 6) of inv(truth[i]) noisy[i] = (Exp(omega), v): the right perturbation."""
    E = se3_inv(truth) @ noisy
    return np.hstack([so3_log_stack(E[:, :3, :3]), E[:, :3, 3]])


@pytest.fixture(scope="module")
def clean() -> Recording:
    return simulate_recording(11)


# ---------------------------------------------------------------- geometry of a noise-free recording


def test_noise_free_loop(clean: Recording) -> None:
    r = clean
    assert r.n == 121 and r.cam_T_target.shape == (121, 4, 4) and r.base_T_tcp_at_camera.shape == (121, 4, 4)
    assert loop_error(r.base_T_tcp_at_camera, r.tcp_T_cam, r.base_T_target, r.cam_T_target) < 1e-9
    np.testing.assert_allclose(r.base_T_world, np.broadcast_to(r.base_T_target, r.base_T_world.shape), atol=1e-15)
    np.testing.assert_allclose(r.trajectory(r.robot_stamps), r.base_T_tcp, atol=1e-15)  # no robot noise
    np.testing.assert_allclose(r.trajectory(r.capture_times), r.base_T_tcp_at_camera, atol=1e-15)
    np.testing.assert_allclose(r.capture_times, np.arange(121) / 30.0, atol=1e-15)
    np.testing.assert_allclose(r.camera_stamps, r.capture_times, atol=0.0)
    assert 0.08 <= np.linalg.norm(r.tcp_T_cam[:3, 3]) <= 0.12


def test_same_seed_same_recording() -> None:
    a, b = simulate_recording(5, drift_rot=1e-3, robot_sigma_tra=1e-4, jitter=1e-3, drop=0.2), simulate_recording(
        5, drift_rot=1e-3, robot_sigma_tra=1e-4, jitter=1e-3, drop=0.2
    )
    for name in ("robot_stamps", "base_T_tcp", "camera_stamps", "cam_T_target", "base_T_world", "frame_indices"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))


@pytest.mark.parametrize("seed", range(10))
def test_trajectory_ranges_and_view(seed: int) -> None:
    """Amplitudes and frequencies as documented; the camera stays 0.3-0.75 m from the target, which stays in
    front of it (observed over seeds 0-199, 10 s: 0.31-0.72 m, at most 42 deg off the optical axis)."""
    r = simulate_recording(seed, duration=10.0)
    totals = r.trajectory.amplitudes.sum(axis=1)
    lo, hi = ROTATION_AMPLITUDE_RANGE_RAD
    assert np.all((totals[:3] >= lo) & (totals[:3] <= hi))
    lo, hi = TRANSLATION_AMPLITUDE_RANGE_M
    assert np.all((totals[3:] >= lo) & (totals[3:] <= hi))
    f = r.trajectory.frequencies
    assert np.all((f >= FREQUENCY_RANGE_HZ[0]) & (f <= FREQUENCY_RANGE_HZ[1]))
    t = r.cam_T_target[:, :3, 3]
    distance = np.linalg.norm(t, axis=1)
    assert np.all((distance > 0.3) & (distance < 0.75))
    assert np.all(np.degrees(np.arccos(t[:, 2] / distance)) < 60.0)


@pytest.mark.parametrize("seed", range(10))
def test_rotation_axes_spread(seed: int) -> None:
    """Unit rotation axes of the tcp motions 10 frames apart span all three directions. Observed over seeds
    0-199: smallest singular value >= 0.75 (>= 0.07 of the RMS sqrt(n)); asserted > 0.2 and > 0.03 sqrt(n)."""
    r = simulate_recording(seed)
    A, _ = stride_motions(r.base_T_tcp_at_camera, r.cam_T_target, 10)
    w = so3_log_stack(A[:, :3, :3])
    axes = w / np.linalg.norm(w, axis=1, keepdims=True)
    s_min = np.linalg.svd(axes, compute_uv=False)[-1]
    assert s_min > 0.2
    assert s_min > 0.03 * np.sqrt(len(axes))


def test_scale_halves_camera_translations() -> None:
    one, two = simulate_recording(3, drift_tra=1e-3, drift_rot=1e-3), simulate_recording(
        3, scale=2.0, drift_tra=1e-3, drift_rot=1e-3
    )
    np.testing.assert_allclose(two.cam_T_target[:, :3, 3], 0.5 * one.cam_T_target[:, :3, 3], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(two.cam_T_target[:, :3, :3], one.cam_T_target[:, :3, :3])
    np.testing.assert_array_equal(two.base_T_world, one.base_T_world)  # the metric truth does not depend on scale
    assert two.scale == 2.0
    s2 = simulate_recording(3, scale=2.0)
    metric = scale_translations(s2.cam_T_target, 2.0)
    assert loop_error(s2.base_T_tcp_at_camera, s2.tcp_T_cam, s2.base_T_target, metric) < 1e-9


# ---------------------------------------------------------------- drift, VO and robot noise


@pytest.mark.parametrize("drop", [0.0, 0.3])
def test_drift_loop_and_increments(drop: float) -> None:
    """The loop holds with the drifting map base_T_world[i]; the increments are right increments with std
    drift per axis and frame index (also across dropped frames: a gap of g frames has variance g drift^2)."""
    drift_rot, drift_tra = 2e-3, 1e-3
    r = simulate_recording(21, duration=20.0, scale=0.5, drift_rot=drift_rot, drift_tra=drift_tra, drop=drop)
    metric = scale_translations(r.cam_T_target, 0.5)
    assert loop_error(r.base_T_tcp_at_camera, r.tcp_T_cam, r.base_T_world, metric) < 1e-9
    if r.frame_indices[0] == 0:
        np.testing.assert_allclose(r.base_T_world[0], r.base_T_target, atol=1e-15)
    gaps = np.diff(r.frame_indices)
    steps = right_errors(r.base_T_world[:-1], r.base_T_world[1:]) / np.sqrt(gaps)[:, None]  # ~N(0, drift^2)
    # ~600 steps x 3 axes: std error of a std ~ 1/sqrt(2 * 1800) = 1.7 %; 8 % is a ~5-sigma margin.
    # (Across a gap the rotation increments compose; at these sizes that is exact to ~1e-6 relative.)
    np.testing.assert_allclose(steps[:, :3].std(), drift_rot, rtol=0.08)
    np.testing.assert_allclose(steps[:, 3:].std(), drift_tra, rtol=0.08)
    assert pose_difference(r.base_T_world[-1], r.base_T_target)[0] > 5 * drift_rot  # it does drift


def test_vo_noise_in_the_camera_frame() -> None:
    sig_rot, sig_tra = 1e-3, 2e-3
    r = simulate_recording(4, duration=20.0, scale=2.0, vo_sigma_rot=sig_rot, vo_sigma_tra=sig_tra)
    world_T_cam_true = se3_inv(r.base_T_world) @ r.base_T_tcp_at_camera @ r.tcp_T_cam
    world_T_cam = scale_translations(se3_inv(r.cam_T_target), 2.0)  # back to metres
    e = right_errors(world_T_cam_true, world_T_cam)  # right perturbation: in the camera's axes
    # 601 frames x 3 axes: std error 1.7 %, bound 8 %; means within ~5 standard errors.
    np.testing.assert_allclose(e[:, :3].std(), sig_rot, rtol=0.08)
    np.testing.assert_allclose(e[:, 3:].std(), sig_tra, rtol=0.08)
    assert np.all(np.abs(e.mean(axis=0)) < 5 * np.repeat([sig_rot, sig_tra], 3) / np.sqrt(r.n))


def test_robot_stream_and_noise() -> None:
    sig_rot, sig_tra = 5e-4, 2e-4
    r = simulate_recording(8, duration=4.0, robot_rate=250.0, robot_sigma_rot=sig_rot, robot_sigma_tra=sig_tra)
    s = r.robot_stamps
    assert s[0] == -ROBOT_MARGIN_S and abs(s[-1] - (4.0 + ROBOT_MARGIN_S)) < 1e-12
    np.testing.assert_allclose(np.diff(s), 1.0 / 250.0, atol=1e-12)
    assert len(s) == len(r.base_T_tcp) == 1251
    e = right_errors(r.trajectory(s), r.base_T_tcp)  # noise in the tcp frame
    # 1251 samples x 3 axes: std error 1.2 %, bound 6 %.
    np.testing.assert_allclose(e[:, :3].std(), sig_rot, rtol=0.06)
    np.testing.assert_allclose(e[:, 3:].std(), sig_tra, rtol=0.06)
    # The camera stays noise-free and the loop exact: only the readings carry the noise.
    assert loop_error(r.base_T_tcp_at_camera, r.tcp_T_cam, r.base_T_target, r.cam_T_target) < 1e-9


# ---------------------------------------------------------------- stamps: drop, offset, jitter


def test_drop_fraction() -> None:
    """Exactly round(drop * count) frames are removed, at random; a larger drop removes a superset."""
    r0 = simulate_recording(9, duration=10.0)
    r1 = simulate_recording(9, duration=10.0, drop=0.1)
    r3 = simulate_recording(9, duration=10.0, drop=0.3)
    assert r0.n == 301 and r1.n == 301 - 30 and r3.n == 301 - 90
    assert np.all(np.diff(r3.frame_indices) > 0) and r3.frame_indices.max() <= 300
    assert set(r3.frame_indices) <= set(r1.frame_indices)
    np.testing.assert_allclose(r3.capture_times, r3.frame_indices / 30.0, atol=1e-15)
    np.testing.assert_array_equal(r3.cam_T_target, r0.cam_T_target[r3.frame_indices])  # same frames, same poses
    gaps = np.diff(r3.frame_indices)
    assert gaps.max() > 1  # frames are missing inside the recording, not only at its ends
    with pytest.raises(ValueError, match="drop"):
        simulate_recording(9, drop=1.0)


def test_time_offset_and_jitter() -> None:
    """camera_stamps = capture_times + time_offset + N(0, jitter^2); the capture times stay on the grid."""
    jitter, offset = 2e-3, 0.2
    r = simulate_recording(12, duration=20.0, time_offset=offset, jitter=jitter)
    np.testing.assert_allclose(r.capture_times, np.arange(601) / 30.0, atol=1e-15)
    e = r.camera_stamps - r.capture_times - offset
    # 601 draws: std error of the std 2.9 %, bound 12 % (~4 sigma); mean within 4 standard errors.
    np.testing.assert_allclose(e.std(), jitter, rtol=0.12)
    assert abs(e.mean()) < 4 * jitter / np.sqrt(len(e))
    no_jitter = simulate_recording(12, duration=20.0, time_offset=offset)
    np.testing.assert_allclose(no_jitter.camera_stamps, no_jitter.capture_times + offset, atol=1e-15)
    np.testing.assert_array_equal(no_jitter.cam_T_target, r.cam_T_target)  # jitter is a stamp error only
    # The offset-shifted stamps stay inside the robot stream (the 0.5 s margins).
    assert r.robot_stamps[0] < r.camera_stamps.min() and r.camera_stamps.max() < r.robot_stamps[-1]


# ---------------------------------------------------------------- paired stations, interpolation, Andreff


def test_stations_interpolate_at_capture_times(clean: Recording) -> None:
    """stations() interpolates the readings at the true capture times. 30 Hz frames fall between 200 Hz
    samples: the SLERP / linear error of the smooth motion is ~1e-5 (observed 9e-6 for seed 0); 25 Hz frames
    coincide with samples, so the stations are exact."""
    base_T_tcp, cam_T_target = clean.stations()
    assert base_T_tcp.shape == cam_T_target.shape == (clean.n, 4, 4)
    np.testing.assert_array_equal(cam_T_target, clean.cam_T_target)
    assert cam_T_target is not clean.cam_T_target
    assert np.abs(base_T_tcp - clean.base_T_tcp_at_camera).max() < 1e-4
    exact = simulate_recording(11, camera_rate=25.0)
    np.testing.assert_allclose(exact.stations()[0], exact.base_T_tcp_at_camera, atol=1e-12)


@pytest.mark.parametrize("scale", [2.0, 0.37])
def test_andreff_on_a_recording(scale: float) -> None:
    """Noise-free scaled recording, camera at 25 Hz (on the 200 Hz robot grid), motions of stride 5."""
    r = simulate_recording(13, camera_rate=25.0, scale=scale)
    X, s = andreff_scaled(*stride_motions(*r.stations(), stride=5))
    d_rot, d_tra = pose_difference(X, r.tcp_T_cam)
    assert d_rot < 1e-6 and d_tra < 1e-6 and abs(s - scale) < 1e-6 * scale, (d_rot, d_tra, s)


# ---------------------------------------------------------------- settings and speed


@pytest.mark.parametrize(
    "kwargs", [{"duration": 0.0}, {"camera_rate": -1.0}, {"robot_rate": 0.0}, {"scale": 0.0}, {"jitter": -1e-3},
               {"drift_rot": -1.0}, {"drop": -0.1}, {"time_offset": float("nan")}, {"duration": 0.01}]
)
def test_invalid_settings_raise(kwargs: dict) -> None:
    with pytest.raises(ValueError):
        simulate_recording(0, **kwargs)


def test_runtime_at_500_hz() -> None:
    """Camera and robot at 500 Hz for 4 s with every noise source on: < 0.2 s (best of 3; ~10 ms measured)."""
    best = np.inf
    for _ in range(3):
        start = time.perf_counter()
        simulate_recording(1, camera_rate=500.0, robot_rate=500.0, drift_rot=1e-3, drift_tra=1e-3, vo_sigma_rot=1e-3,
                           vo_sigma_tra=1e-3, robot_sigma_rot=1e-3, robot_sigma_tra=1e-3, jitter=1e-3, drop=0.1)
        best = min(best, time.perf_counter() - start)
    assert best < 0.2, best
