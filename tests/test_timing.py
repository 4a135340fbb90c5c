"""gtsam_handeye.geometry.timing: stamp checks, interpolation of a pose stream with its body rate, angular speeds and
the coarse clock offset from the cross-correlation of the robot's and the camera's angular speeds."""

from __future__ import annotations

import time

import numpy as np
import pytest

from gtsam_handeye.files.pairing import interpolate_pose
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import random_rotation, se3, se3_inv, so3_exp, so3_log


def _random_stream(rng: np.random.Generator, m: int) -> tuple[np.ndarray, np.ndarray]:
    """``m`` irregular stamps [s] and unrelated random poses: segments rotate by up to a half turn."""
    stamps = 10.0 + np.cumsum(rng.uniform(0.005, 0.3, m))
    poses = np.array([se3(random_rotation(rng), rng.normal(size=3)) for _ in range(m)])
    return stamps, poses


def _tcp_rotations(t: np.ndarray) -> np.ndarray:
    """base_R_tcp (n, 3, 3) of a smooth motion: Exp of sinusoids of 0.3 rad at 0.23, 0.52 and 0.87 Hz."""
    freqs = np.array([0.23, 0.52, 0.87])
    phases = np.array([0.4, 2.1, 4.0])
    R0 = so3_exp(np.array([0.2, -2.5, 0.4]))
    w = 0.3 * np.sin(2.0 * np.pi * freqs * t[:, None] + phases)
    return np.array([R0 @ so3_exp(x) for x in w])


def _tcp_poses(t: np.ndarray) -> np.ndarray:
    """base_T_tcp (n, 4, 4) of the smooth motion (translation [m] a slow curve)."""
    T = np.zeros((t.size, 4, 4))
    T[:, :3, :3] = _tcp_rotations(t)
    T[:, :3, 3] = np.stack([0.4 + 0.1 * np.sin(0.7 * t), 0.2 * np.cos(0.5 * t), 0.3 + 0.05 * t], axis=1)
    T[:, 3, 3] = 1.0
    return T


def _simulate(robot_hz: float, offset: float, seed: int, duration: float = 5.0, jitter: float = 2e-3,
              drop: float = 0.1, noise_deg: float = 0.05) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Robot and camera streams of the smooth motion, the camera's clock ahead of the robot's by ``offset`` [s].

    The camera (30 Hz) is rigidly attached to the tcp (``tcp_T_cam``) and sees a fixed target
    (``base_T_target``); its stamps have N(0, jitter^2) jitter, a fraction ``drop`` of its frames is lost,
    and its target poses carry N(0, (noise_deg deg)^2) rotation noise per axis (and 0.1 mm translation noise).

    Returns:
        ``(robot_stamps (N,), base_T_tcp (N, 4, 4), camera_stamps (M,), cam_T_target (M, 4, 4))``.
    """
    rng = np.random.default_rng(seed)
    tcp_T_cam = se3(random_rotation(rng), np.array([0.05, -0.02, 0.1]))
    base_T_target = se3(random_rotation(rng), np.array([0.8, 0.1, 0.0]))
    robot_stamps = np.arange(0.0, duration, 1.0 / robot_hz)
    base_T_tcp = _tcp_poses(robot_stamps)
    capture = np.arange(rng.uniform(0.0, 1.0 / 30), duration, 1.0 / 30)  # robot time of each camera frame
    capture = capture[rng.random(capture.size) >= drop]
    cam_T_target = se3_inv(_tcp_poses(capture) @ tcp_T_cam) @ base_T_target
    for T in cam_T_target:
        T[:3, :3] = T[:3, :3] @ so3_exp(rng.normal(size=3) * np.deg2rad(noise_deg))
        T[:3, 3] += rng.normal(size=3) * 1e-4
    camera_stamps = capture + offset + rng.normal(size=capture.size) * jitter
    return robot_stamps, base_T_tcp, camera_stamps, cam_T_target


# ----------------------------------------------------------------------------------------------------------
# check_stamps
# ----------------------------------------------------------------------------------------------------------


def test_check_stamps_returns_a_float_copy() -> None:
    given = np.array([1, 2, 5])
    out = timing.check_stamps(given, "robot_stamps")
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, [1.0, 2.0, 5.0])
    out[0] = 99.0
    assert given[0] == 1


@pytest.mark.parametrize(
    ("stamps", "pattern"),
    [
        (np.array([0.0, 1.0, 1.0, 2.0]), r"camera_stamps.*strictly increasing.*stamp 2.*drop duplicate stamps"),
        (np.array([0.0, 2.0, 1.0, 3.0]), r"camera_stamps.*strictly increasing.*stamp 2.*sort the rows by time"),
        (np.array([0.0, np.nan, 2.0]), r"camera_stamps.*finite.*stamp 1"),
        (np.array([0.0, np.inf]), r"camera_stamps.*finite.*stamp 1"),
        (np.array([1.0]), r"camera_stamps.*at least 2"),
        (np.zeros((3, 2)), r"camera_stamps.*1-D"),
    ],
)
def test_check_stamps_refuses_bad_stamps(stamps: np.ndarray, pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        timing.check_stamps(stamps, "camera_stamps")


# ----------------------------------------------------------------------------------------------------------
# interpolate
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_interpolate_agrees_with_pairing(seed: int) -> None:
    rng = np.random.default_rng(seed)
    stamps, poses = _random_stream(rng, 40)
    query = np.concatenate([rng.uniform(stamps[0], stamps[-1], 300), stamps[[0, 7, -1]]])
    got, _ = timing.interpolate(stamps, poses, query)
    for T, q in zip(got, query):
        j = min(int(np.searchsorted(stamps, q, side="right")) - 1, stamps.size - 2)
        a = (q - stamps[j]) / (stamps[j + 1] - stamps[j])
        np.testing.assert_allclose(T, interpolate_pose(poses[j], poses[j + 1], a), rtol=0, atol=1e-12)


@pytest.mark.parametrize("eps", [1e-3, 1e-6, 1e-9])
def test_interpolate_agrees_with_pairing_near_a_half_turn(eps: float) -> None:
    axis = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])
    R0 = so3_exp(np.array([0.1, 0.2, -0.3]))
    poses = np.array([se3(R0, np.zeros(3)), se3(R0 @ so3_exp((np.pi - eps) * axis), np.ones(3))])
    fractions = np.linspace(0.0, 1.0, 13)
    got, rates = timing.interpolate(np.array([2.0, 2.5]), poses, 2.0 + 0.5 * fractions)
    for T, a in zip(got, fractions):
        np.testing.assert_allclose(T, interpolate_pose(poses[0], poses[1], a), rtol=0, atol=1e-12)
    np.testing.assert_allclose(rates[:, :3], np.tile((np.pi - eps) * axis / 0.5, (13, 1)), rtol=0, atol=1e-9)


def test_interpolate_returns_the_samples_at_their_stamps() -> None:
    rng = np.random.default_rng(5)
    stamps, poses = _random_stream(rng, 25)
    got, _ = timing.interpolate(stamps, poses, stamps)
    np.testing.assert_array_equal(got, poses)


def test_interpolate_uses_the_segment_starting_at_a_stamp() -> None:
    rng = np.random.default_rng(6)
    stamps, poses = _random_stream(rng, 6)
    _, rates = timing.interpolate(stamps, poses, stamps)
    for k in range(stamps.size):
        j = min(k, stamps.size - 2)  # the last sample takes the last segment
        dt = stamps[j + 1] - stamps[j]
        Ra, Rb = poses[j, :3, :3], poses[j + 1, :3, :3]
        np.testing.assert_allclose(rates[k, :3], so3_log(Ra.T @ Rb) / dt, rtol=1e-12, atol=1e-12)
        v = poses[k, :3, :3].T @ (poses[j + 1, :3, 3] - poses[j, :3, 3]) / dt
        np.testing.assert_allclose(rates[k, 3:], v, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", [0, 1])
def test_interpolate_rates_are_the_body_derivative(seed: int) -> None:
    """rates = [Log(R(t)^T R(t+h)); R(t)^T (p(t+h) - p(t))] / h by central differences, inside each segment."""
    rng = np.random.default_rng(seed)
    stamps, poses = _random_stream(rng, 30)
    j = rng.integers(0, stamps.size - 1, 200)
    dt = stamps[j + 1] - stamps[j]
    t = stamps[j] + rng.uniform(0.05, 0.95, j.size) * dt
    h = 1e-6 * dt
    (T, rates), (Tm, _), (Tp, _) = (timing.interpolate(stamps, poses, x) for x in (t, t - h, t + h))
    for k in range(t.size):
        omega = so3_log(Tm[k, :3, :3].T @ Tp[k, :3, :3]) / (2 * h[k])
        v = T[k, :3, :3].T @ (Tp[k, :3, 3] - Tm[k, :3, 3]) / (2 * h[k])
        numeric = np.concatenate([omega, v])
        assert np.linalg.norm(rates[k] - numeric) <= 1e-6 * np.linalg.norm(numeric), (k, rates[k], numeric)


def test_interpolate_refuses_queries_outside_the_stamps() -> None:
    stamps = np.array([1.0, 2.0, 3.0])
    poses = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match=r"2 of 5 query times lie outside the stamp range \[1, 3\] s"):
        timing.interpolate(stamps, poses, np.array([0.5, 1.0, 2.0, 3.0, 3.0 + 1e-9]))


def test_interpolate_extrapolates_the_end_segments_on_request() -> None:
    rng = np.random.default_rng(7)
    stamps, poses = _random_stream(rng, 5)
    before, after = stamps[0] - 0.3 * (stamps[1] - stamps[0]), stamps[-1] + 0.2 * (stamps[-1] - stamps[-2])
    with pytest.raises(ValueError, match="2 of 3 query times lie outside"):
        timing.interpolate(stamps, poses, np.array([before, stamps[2], after]))
    got, rates = timing.interpolate(stamps, poses, np.array([before, stamps[2], after]), extrapolate=True)
    inside, inside_rates = timing.interpolate(stamps, poses, stamps[[0, 2, -1]])
    np.testing.assert_array_equal(got[1], inside[1])
    np.testing.assert_allclose(rates[:, :3], inside_rates[:, :3], rtol=0, atol=1e-12)  # the end segments' rates
    # continuing the end segments' motion: R(t_end) = R(t) Exp(omega dt), p(t_end) = p(t) + R(t) v dt
    for T, xi, T_end, dt in ((got[0], rates[0], poses[0], stamps[0] - before), (got[2], rates[2], poses[-1],
                                                                              stamps[-1] - after)):
        np.testing.assert_allclose(T[:3, :3] @ so3_exp(xi[:3] * dt), T_end[:3, :3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(T[:3, 3] + T[:3, :3] @ xi[3:] * dt, T_end[:3, 3], rtol=0, atol=1e-12)


def test_interpolate_refuses_non_increasing_stamps() -> None:
    poses = np.tile(np.eye(4), (3, 1, 1))
    with pytest.raises(ValueError, match=r"stamps.*strictly increasing.*stamp 2"):
        timing.interpolate(np.array([1.0, 2.0, 2.0]), poses, np.array([1.5]))
    with pytest.raises(ValueError, match=r"poses.*\(3, 4, 4\)"):
        timing.interpolate(np.array([1.0, 2.0, 3.0]), poses[:2], np.array([1.5]))


# ----------------------------------------------------------------------------------------------------------
# angular_speeds
# ----------------------------------------------------------------------------------------------------------


def test_angular_speeds_of_a_constant_rotation() -> None:
    stamps = np.array([0.0, 0.1, 0.3, 0.35])
    omega = np.array([0.5, -1.0, 2.0])  # |omega| = 2.29 rad/s
    poses = np.array([se3(so3_exp(omega * t), np.zeros(3)) for t in stamps])
    mid, speed = timing.angular_speeds(stamps, poses)
    np.testing.assert_allclose(mid, [0.05, 0.2, 0.325], rtol=0, atol=1e-15)
    np.testing.assert_allclose(speed, np.linalg.norm(omega), rtol=1e-12)


def test_angular_speeds_agree_for_the_tcp_and_the_camera() -> None:
    """The camera's target poses and the tcp poses have the same angular speed (conjugate relative rotations)."""
    robot_stamps, base_T_tcp, _, _ = _simulate(200.0, 0.0, seed=3)
    t = robot_stamps[::7]
    rng = np.random.default_rng(3)
    cam_T_target = se3_inv(base_T_tcp[::7] @ se3(random_rotation(rng), np.ones(3))) @ se3(random_rotation(rng),
                                                                                          np.zeros(3))
    _, w_tcp = timing.angular_speeds(t, base_T_tcp[::7])
    _, w_cam = timing.angular_speeds(t, cam_T_target)
    assert w_tcp.std() > 0.1
    np.testing.assert_allclose(w_cam, w_tcp, rtol=1e-9)


# ----------------------------------------------------------------------------------------------------------
# coarse_offset
# ----------------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("robot_hz", [200.0, 500.0])
@pytest.mark.parametrize(("offset", "seed"), [(0.05, 11), (-0.12, 12)])
def test_coarse_offset_recovers_the_offset(robot_hz: float, offset: float, seed: int) -> None:
    streams = _simulate(robot_hz, offset, seed)
    assert np.diff(streams[2]).max() > 1.5 / 30  # frames were dropped
    assert abs(timing.coarse_offset(*streams) - offset) < 3e-3


def test_coarse_offset_is_exact_without_camera_errors() -> None:
    """An offset half-way between two grid lags: the parabola finds it (the best grid lag is 0.5 ms off)."""
    streams = _simulate(500.0, 0.0735, seed=13, jitter=0.0, drop=0.0, noise_deg=0.0)
    assert abs(timing.coarse_offset(*streams) - 0.0735) < 1e-4


@pytest.mark.parametrize(("jitter", "noise_deg", "tolerance"), [(0.0, 0.0, 1e-4), (2e-3, 0.05, 3e-3)])
def test_coarse_offset_leaves_out_a_long_gap(jitter: float, noise_deg: float, tolerance: float) -> None:
    """The target out of view for 1.5 s: the gap is left out of the correlation (interpolating the speed
    across it would shift the offset by about 2 ms on exact data)."""
    robot_stamps, base_T_tcp, camera_stamps, cam_T_target = _simulate(
        500.0, 0.0735, seed=14, duration=6.0, jitter=jitter, drop=0.0, noise_deg=noise_deg)
    keep = (camera_stamps < 1.5) | (camera_stamps > 3.0)
    d = timing.coarse_offset(robot_stamps, base_T_tcp, camera_stamps[keep], cam_T_target[keep])
    assert abs(d - 0.0735) < tolerance


def test_coarse_offset_is_fast() -> None:
    streams = _simulate(500.0, 0.05, seed=15, duration=4.0)
    elapsed = []
    for _ in range(5):
        start = time.perf_counter()
        timing.coarse_offset(*streams)
        elapsed.append(time.perf_counter() - start)
    assert min(elapsed) < 0.05


def test_coarse_offset_refuses_static_motion() -> None:
    robot_stamps, base_T_tcp, camera_stamps, cam_T_target = _simulate(200.0, 0.0, seed=16)
    static_robot = np.tile(base_T_tcp[0], (robot_stamps.size, 1, 1))
    static_camera = np.tile(cam_T_target[0], (camera_stamps.size, 1, 1))
    with pytest.raises(ValueError, match="the robot must change its speed during the recording"):
        timing.coarse_offset(robot_stamps, static_robot, camera_stamps, static_camera)


def test_coarse_offset_refuses_constant_speed() -> None:
    omega = np.array([0.3, 0.4, -0.2])
    robot_stamps = np.arange(0.0, 5.0, 1 / 200)
    camera_stamps = np.arange(0.0, 5.0, 1 / 30) + 0.02
    base_T_tcp = np.array([se3(so3_exp(omega * t), np.zeros(3)) for t in robot_stamps])
    cam_T_target = np.array([se3(so3_exp(-omega * (t - 0.02)), np.zeros(3)) for t in camera_stamps])
    with pytest.raises(ValueError, match="the robot must change its speed during the recording"):
        timing.coarse_offset(robot_stamps, base_T_tcp, camera_stamps, cam_T_target)


def test_coarse_offset_refuses_a_short_overlap() -> None:
    streams = _simulate(200.0, 0.0, seed=17, duration=1.4)  # at a lag of 0.5 s only ~0.9 s overlap
    with pytest.raises(ValueError, match=r"overlap for only 0\.\d+ s.*at least 1 s"):
        timing.coarse_offset(*streams)
    timing.coarse_offset(*streams, max_offset=0.2)  # at most 0.2 s lag: ~1.2 s overlap is enough


def test_coarse_offset_refuses_an_offset_outside_the_search() -> None:
    streams = _simulate(200.0, 0.3, seed=18)
    with pytest.raises(ValueError, match="end of the searched range.*larger max_offset"):
        timing.coarse_offset(*streams, max_offset=0.1)


def test_coarse_offset_refuses_bad_arguments() -> None:
    streams = _simulate(200.0, 0.0, seed=19)
    with pytest.raises(ValueError, match="resolution must be a positive"):
        timing.coarse_offset(*streams, resolution=0.0)
    with pytest.raises(ValueError, match="max_offset must be a positive"):
        timing.coarse_offset(*streams, max_offset=-0.1)
    with pytest.raises(ValueError, match=r"cam_T_target.*\(\d+, 4, 4\)"):
        timing.coarse_offset(*streams[:3], streams[3][:-1])
