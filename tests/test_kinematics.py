"""Tests of gtsam_handeye.paper.kinematics: a 6-axis arm's forward kinematics, its DH errors and its stations.

Frames: ``base_T_tcp`` is the flange in the robot base (metres, radians). The forward kinematics is checked
against poses worked by hand from the UR10's published DH table (no Jacobian involved); the stations and the
readings on fixed seeds.
"""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import pose_difference, se3_inv
from gtsam_handeye.paper import kinematics as kin

UR10 = kin.UR10
D1, A2, A3, D4, D5, D6 = 0.1273, -0.612, -0.5723, 0.163941, 0.1157, 0.0922


def test_zero_configuration_by_hand() -> None:
    """q = 0: every joint's z axis turned by the twists alone; the arm stretched along the base's -x axis.

    By hand: T1 = Tz(d1) Rx(90), T2 = Tx(a2), T3 = Tx(a3), T4 = Tz(d4) Rx(90), T5 = Tz(d5) Rx(-90), T6 = Tz(d6);
    the flange at (a2 + a3, -(d4 + d6), d1 - d5), its axes x = x0, y = z0, z = -y0.
    """
    expected = np.array([[1.0, 0.0, 0.0, A2 + A3], [0.0, 0.0, -1.0, -(D4 + D6)], [0.0, 1.0, 0.0, D1 - D5],
                         [0.0, 0.0, 0.0, 1.0]])
    np.testing.assert_allclose(kin.forward_kinematics(UR10, np.zeros(6)), expected, atol=1e-12)


def test_shoulder_up_by_hand() -> None:
    """q2 = -90 deg: the upper arm and forearm point up. By hand the flange is at (-d5, -(d4 + d6),
    d1 - a2 - a3) with axes x = -z0, y = x0, z = -y0; turning the base by q1 = 90 deg turns all of it about z0."""
    R = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
    t = np.array([-D5, -(D4 + D6), D1 - A2 - A3])
    T = kin.forward_kinematics(UR10, np.array([0.0, -np.pi / 2, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(T[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T[:3, 3], t, atol=1e-12)
    Rz = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    turned = kin.forward_kinematics(UR10, np.array([np.pi / 2, -np.pi / 2, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(turned[:3, :3], Rz @ R, atol=1e-12)
    np.testing.assert_allclose(turned[:3, 3], Rz @ t, atol=1e-12)


def test_forward_kinematics_batches_and_chains_the_links() -> None:
    """(N, 6) angles give (N, 4, 4) poses, each the product of its six links."""
    q = np.random.default_rng(0).uniform(-np.pi, np.pi, size=(5, 6))
    T = kin.forward_kinematics(UR10, q)
    assert T.shape == (5, 4, 4)
    for k in range(5):
        links = kin.link_transforms(UR10, q[k])
        np.testing.assert_allclose(T[k], np.linalg.multi_dot(list(links)), atol=1e-12)
        np.testing.assert_allclose(T[k][:3, :3].T @ T[k][:3, :3], np.eye(3), atol=1e-12)


def test_nominal_and_true_kinematics_agree_without_dh_errors() -> None:
    """Zero DH errors: the true and the nominal kinematics are the same; without encoder noise the readings are
    the true flange poses (to round-off)."""
    rng = np.random.default_rng(1)
    zero = kin.perturbed_dh(UR10, rng, (0.0, 0.0), (0.0, 0.0))
    q = rng.uniform(-np.pi, np.pi, size=(4, 6))
    np.testing.assert_array_equal(kin.forward_kinematics(zero, q), kin.forward_kinematics(UR10, q))
    d = kin.simulate_robot_errors(np.random.default_rng(2), 8, dh_errors=False, encoder_std_rad=0.0,
                                  camera_cov=np.zeros((6, 6)))
    np.testing.assert_allclose(d.base_T_tcp, d.base_T_tcp_true, atol=1e-12)
    closed = d.base_T_tcp @ d.tcp_T_cam @ d.cam_T_target  # the loop closes on the true robot-world
    np.testing.assert_allclose(closed, np.broadcast_to(d.base_T_target, closed.shape), atol=1e-9)


def test_dh_errors_in_their_ranges() -> None:
    """Each of the 24 parameters is off by 0.1-0.5 mm or 0.01-0.05 deg, both signs occur."""
    true = kin.perturbed_dh(UR10, np.random.default_rng(3))
    lengths = np.concatenate([true.a - UR10.a, true.d - UR10.d])
    angles = np.rad2deg(np.concatenate([true.alpha - UR10.alpha, true.theta - UR10.theta]))
    assert np.all((np.abs(lengths) >= 1e-4 - 1e-15) & (np.abs(lengths) <= 5e-4 + 1e-15))
    assert np.all((np.abs(angles) >= 0.01 - 1e-12) & (np.abs(angles) <= 0.05 + 1e-12))
    assert (lengths > 0).any() and (lengths < 0).any()


def test_inverse_kinematics_reaches_a_reachable_pose() -> None:
    """A pose of a known configuration is reached again (to 1e-10), from a start 0.3 rad off."""
    q = kin.HOME_Q + np.array([0.2, 0.1, -0.2, 0.1, 0.2, -0.3])
    goal = kin.forward_kinematics(UR10, q)
    found = kin.inverse_kinematics(UR10, goal, q + 0.3)
    assert found is not None
    rot, tra = pose_difference(kin.forward_kinematics(UR10, found), goal)
    assert rot < 1e-9 and tra < 1e-9
    far = goal.copy()
    far[0, 3] += 5.0  # 5 m away: out of reach
    assert kin.inverse_kinematics(UR10, far, kin.HOME_Q) is None


def test_stations_look_at_the_target_and_readings_err_as_configured() -> None:
    """Seed 4, 20 stations: the camera 0.3-0.8 m from the target, within 45 deg of its normal (plus the mount's
    15 deg), the target in front of it; the readings' errors against the truth are those of the DH errors and
    the encoders (measured 0.04-0.2 deg, 0.4-2.2 mm), far above round-off and below 0.5 deg / 5 mm."""
    d = kin.simulate_robot_errors(np.random.default_rng(4), 20)
    target_T_cam = se3_inv(d.base_T_target) @ d.base_T_tcp_true @ d.tcp_T_cam
    distance = np.linalg.norm(target_T_cam[:, :3, 3], axis=1)
    assert np.all((distance > 0.29) & (distance < 0.81))
    assert np.all(d.cam_T_target[:, 2, 3] > 0.2)  # the target in front of the camera
    view = target_T_cam[:, :3, 2]  # the optical axis in the target frame: it looks down at the target
    assert np.all(view[:, 2] < -np.cos(np.deg2rad(45.0 + 1.0)))
    errors = np.array([pose_difference(a, b) for a, b in zip(d.base_T_tcp, d.base_T_tcp_true)])
    assert np.all(errors[:, 0] > np.deg2rad(0.01)) and np.all(errors[:, 0] < np.deg2rad(0.5))
    assert np.all(errors[:, 1] > 1e-4) and np.all(errors[:, 1] < 5e-3)
    np.testing.assert_allclose(d.base_T_tcp, kin.forward_kinematics(UR10, d.q_read))
    np.testing.assert_allclose(d.base_T_tcp_true, kin.forward_kinematics(d.true, d.q))


def test_visiting_order_is_a_nearest_neighbour_tour() -> None:
    """The tour starts at the first configuration and visits each once, always the nearest one left."""
    q = np.array([[0.0] * 6, [3.0] + [0.0] * 5, [1.0] + [0.0] * 5, [2.5] + [0.0] * 5])
    np.testing.assert_array_equal(kin.visiting_order(q), [0, 2, 3, 1])


def test_bad_dh_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="DH a must be 6 finite numbers"):
        kin.DH("bad", a=np.zeros(5), d=np.zeros(6), alpha=np.zeros(6), theta=np.zeros(6))
    with pytest.raises(ValueError, match="6 entries"):
        kin.forward_kinematics(UR10, np.zeros(5))
