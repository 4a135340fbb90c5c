"""calibrate(): truth recovery, exact minimum, honest covariance, bad input, inputs untouched."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from scipy.optimize import minimize
from scipy.spatial.transform import Rotation

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, to_pose3
from helpers import eye_in_hand, make_data


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_noise_free_recovers_truth_from_a_perturbed_start(setup_name: str, formulation: str) -> None:
    d = make_data(setup_name, 3, noise_model=0)
    rng = np.random.default_rng(0)
    start_x = to_pose3(d.hand_eye).retract(np.concatenate((rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.02)))
    start_z = to_pose3(d.robot_world).retract(np.concatenate((rng.normal(size=3) * 0.1, rng.normal(size=3) * 0.02)))
    # Closed-form start, and a start 6 deg / 2 cm off (AX=XB takes no robot-world start: it follows from the hand-eye).
    for initial in (None, (start_x, start_z if formulation == "AX=ZB" else None)):
        r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation=formulation, setup=setup_name, initial=initial)
        for est, truth in ((r.hand_eye, d.hand_eye), (r.robot_world, d.robot_world)):
            dr, dt = pose_difference(est, truth)
            assert dr < 1e-9 and dt < 1e-9, (initial is None, dr, dt)
        assert r.residuals.shape == (d.base_T_tcp.shape[0] - (formulation == "AX=XB"), 2)


def _inv(T: np.ndarray) -> np.ndarray:
    R = np.swapaxes(T[..., :3, :3], -1, -2)
    out = np.zeros_like(T)
    out[..., :3, :3] = R
    out[..., :3, 3] = -np.einsum("...ij,...j->...i", R, T[..., :3, 3])
    out[..., 3, 3] = 1.0
    return out


def _pose(p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(p[:3]).as_matrix()
    T[:3, 3] = p[3:]
    return T


def _params(X: np.ndarray, Z: np.ndarray) -> np.ndarray:
    return np.concatenate([Rotation.from_matrix(T[:3, :3]).as_rotvec().tolist() + T[:3, 3].tolist() for T in (X, Z)])


def _paper_cost(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, s_rot: float, s_tra: float):
    """The paper's AX=ZB cost written independently of the package (scipy rotations, numpy)."""
    target_T_cam, tcp_T_base = _inv(cam_T_target), _inv(base_T_tcp)

    def cost(p: np.ndarray) -> float:
        X, Z = _pose(p[:6]), _pose(p[6:])
        P = Z @ target_T_cam @ _inv(X)  # predicted base_T_tcp
        E, G = _inv(P) @ base_T_tcp, P @ tcp_T_base
        theta = np.arccos(np.clip((np.einsum("nii->n", E[:, :3, :3]) - 1) / 2, -1, 1))
        o_tra = 0.5 * (np.linalg.norm(E[:, :3, 3], axis=1) + np.linalg.norm(G[:, :3, 3], axis=1))
        return float(np.sum(theta**2) / s_rot**2 + np.sum(o_tra**2) / s_tra**2)

    return cost


def _independent_minimum(cost, p0: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """BFGS, then alternating Nelder-Mead / Powell restarts (derivative-free: the cost has kinks)."""
    f = lambda q: cost(p0 + q * scale)
    res = minimize(f, np.zeros(12), method="BFGS", options={"gtol": 1e-9})
    for _ in range(3):
        res = minimize(f, res.x, method="Nelder-Mead",
                       options={"xatol": 1e-10, "fatol": 1e-14, "maxfev": 20000, "adaptive": True})
        res = minimize(f, res.x, method="Powell", options={"xtol": 1e-10, "ftol": 1e-15, "maxfev": 100000})
    return p0 + res.x * scale


@pytest.mark.parametrize("seed", [0, 2])
def test_estimate_is_the_exact_minimum_of_the_papers_cost(seed: int) -> None:
    """Compare with scipy minimising an independent implementation of the cost, at the final sigmas.

    (a) started from the simulated truth, the independent minimiser never finds a lower cost than ours
        (relative margin 1e-9; on seed 0 it stalls at a kink, 1e-6 above ours);
    (b) started from our estimate, it finds no lower cost and does not move it by more than 1e-7 rad / m
        (the estimate's own uncertainty is ~1e-4: agreement far below any physical meaning).
    """
    d = eye_in_hand(seed, noise_model=1)
    r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, noise="paper")
    last = r.weighting_history[-1]
    cost = _paper_cost(d.base_T_tcp, d.cam_T_target, last.sigma_rot, last.sigma_tra)
    ours = _params(r.hand_eye.matrix(), r.robot_world.matrix())
    scale = np.array([last.sigma_rot] * 3 + [last.sigma_tra] * 3 + [last.sigma_rot] * 3 + [last.sigma_tra] * 3)
    assert cost(ours) == pytest.approx(last.cost, rel=1e-9)

    from_truth = _independent_minimum(cost, _params(d.hand_eye, d.robot_world), scale)
    assert cost(ours) <= cost(from_truth) * (1 + 1e-9)

    from_ours = _independent_minimum(cost, ours, scale)
    assert cost(from_ours) >= cost(ours) * (1 - 1e-9)
    for a, b in ((from_ours[:6], ours[:6]), (from_ours[6:], ours[6:])):
        dr, dt = pose_difference(_pose(a), _pose(b))
        assert dr < 1e-7 and dt < 1e-7


def test_covariance_is_honest_under_the_papers_noise() -> None:
    """Monte Carlo: the mean NEES of tcp_T_cam, e^T Cov^-1 e with e = Log(estimate^-1 truth), is ~6.

    150 runs of the paper's set-up, noise model #1, AX=ZB. For a calibrated 6-D covariance the mean
    NEES is 6 with a standard error of sqrt(12/150) = 0.28; we require 6 +- 1.2 (over 4 standard errors).
    Measured: 5.62; per component the reported sigmas match the RMS errors within about 10 %.
    """
    nees = []
    for seed in range(150):
        d = eye_in_hand(seed, noise_model=1)
        r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, noise="paper")
        e = r.hand_eye.localCoordinates(to_pose3(d.hand_eye))
        nees.append(e @ np.linalg.solve(r.covariance_hand_eye, e))
    assert abs(np.mean(nees) - 6.0) < 1.2, np.mean(nees)


def test_result_fields(setup_name: str) -> None:
    d = make_data(setup_name, 4, noise_model=1)
    r = ghe.calibrate([gtsam.Pose3(T) for T in d.base_T_tcp], [gtsam.Pose3(T) for T in d.cam_T_target],
                      setup=setup_name, noise="paper")
    assert isinstance(r.hand_eye, gtsam.Pose3) and isinstance(r.robot_world, gtsam.Pose3)
    assert r.covariance_hand_eye.shape == (6, 6) and r.covariance_robot_world.shape == (6, 6)
    assert np.all(np.linalg.eigvalsh(r.covariance_hand_eye) > 0)
    assert r.residuals.shape == (18, 2)
    # sigma^2 is the mean of the squared residuals at the solution (Sec. III-D), to the settling tolerance.
    rms = np.sqrt(np.mean(r.residuals**2, axis=0))
    np.testing.assert_allclose([r.sigma_rot, r.sigma_tra], rms, rtol=2e-3)
    assert r.converged and len(r.weighting_history) >= 2
    assert r.initializer in r.initial_costs and r.initial_costs[r.initializer] == min(r.initial_costs.values())
    dr, dt = pose_difference(r.hand_eye, d.hand_eye)
    assert dr < np.deg2rad(0.5) and dt < 2e-3  # ~8 sigma of the paper's noise level


def test_axxb_estimates_robot_world_after_hand_eye() -> None:
    d = eye_in_hand(6, noise_model=2)
    r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation="AX=XB")
    assert r.motion_pairs == [(i, i + 1) for i in range(17)]
    dr, dt = pose_difference(r.robot_world, d.robot_world)
    assert dr < np.deg2rad(2) and dt < 0.02  # noise #2 accumulates: the robot-world is poorly defined
    r_all = ghe.calibrate(d.base_T_tcp, d.cam_T_target, formulation="AX=XB", pairs="all")
    assert len(r_all.motion_pairs) == 153 and r_all.residuals.shape == (153, 2)


def test_fixed_sigmas() -> None:
    d = eye_in_hand(7, noise_model=1)
    r = ghe.calibrate(d.base_T_tcp, d.cam_T_target, sigmas=(np.deg2rad(0.15), 0.35e-3), noise="paper")
    assert (r.sigma_rot, r.sigma_tra) == (np.deg2rad(0.15), 0.35e-3)
    assert len(r.weighting_history) == 1


def test_inputs_are_never_modified() -> None:
    d = eye_in_hand(8, noise_model=1)
    B, C = d.base_T_tcp.copy(), d.cam_T_target.copy()
    B.setflags(write=False)
    C.setflags(write=False)
    for formulation in ("AX=ZB", "AX=XB"):
        ghe.calibrate(B, C, formulation=formulation)
        ghe.calibrate(B, C, formulation=formulation, robust="huber")
    np.testing.assert_array_equal(B, d.base_T_tcp)
    np.testing.assert_array_equal(C, d.cam_T_target)


def _bad(d, what: str):
    B, C = d.base_T_tcp.copy(), d.cam_T_target.copy()
    if what == "shape":
        return B[:, :3, :], C
    if what == "length":
        return B[:-1], C
    if what == "nan":
        B[4, 0, 3] = np.nan
        return B, C
    if what == "inf":
        C[2, 1, 1] = np.inf
        return B, C
    if what == "not_rotation":
        B[5, :3, :3] *= 1.01
        return B, C
    if what == "reflection":
        B[5, :3, 0] *= -1
        return B, C
    if what == "bottom_row":
        B[1, 3, 0] = 0.2
        return B, C
    if what == "too_few":
        return B[:2], C[:2]
    if what == "type":
        return "base.csv", C
    raise AssertionError(what)


@pytest.mark.parametrize(
    "what, message",
    [
        ("shape", r"base_T_tcp: expected shape \(N, 4, 4\)"),
        ("length", "18 stations but cam_T_target has|17 stations but cam_T_target has 18"),
        ("nan", "base_T_tcp: station 4 contains NaN"),
        ("inf", "cam_T_target: station 2 contains NaN or inf"),
        ("not_rotation", "base_T_tcp: the rotation of station 5 is not a rotation"),
        ("reflection", "station 5 is not a rotation.*det = -1"),
        ("bottom_row", "station 1 has bottom row"),
        ("too_few", "2 stations given, at least 3"),
        ("type", "base_T_tcp: expected"),
    ],
)
def test_bad_input_is_refused_with_a_clear_message(what: str, message: str) -> None:
    d = eye_in_hand(9, noise_model=1)
    B, C = _bad(d, what)
    with pytest.raises(ValueError, match=message):
        ghe.calibrate(B, C)


def test_rotations_about_one_axis_are_refused() -> None:
    """A robot that only turns about its tool z axis cannot determine the calibration: say so."""
    d = eye_in_hand(10, noise_model=0)
    angles = np.linspace(0, 2.5, 10)
    B = np.array([d.base_T_tcp[0] @ gtsam.Pose3(gtsam.Rot3.Rz(a), np.array([0.05 * a, 0.02, 0.0])).matrix()
                  for a in angles])
    C = np.linalg.inv(np.linalg.inv(d.robot_world) @ B @ d.hand_eye)  # consistent camera poses
    with pytest.raises(ValueError, match=r"all about one axis.*tilt the tool about an axis perpendicular"):
        ghe.calibrate(B, C)


@pytest.mark.parametrize("kwargs, message", [
    ({"formulation": "AX=YB"}, "formulation must be one of"),
    ({"setup": "eye_on_base"}, "setup must be one of"),
    ({"sigmas": (0.0, 1e-3)}, "sigmas must be None or"),
    ({"robust": "l1"}, "robust must be None"),
])
def test_bad_options(kwargs: dict, message: str) -> None:
    d = eye_in_hand(9, noise_model=1)
    with pytest.raises(ValueError, match=message):
        ghe.calibrate(d.base_T_tcp, d.cam_T_target, **kwargs)
