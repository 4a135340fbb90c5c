"""Tests of the paper's seven methods (gtsam_handeye.paper.methods) on the simulated eye-in-hand data of Sec. IV.

Frames: ``a_T_b`` is the pose of b in a (metres, radians); the truth is ``tcp_T_cam`` and ``base_T_target``.
"""

from __future__ import annotations

import numpy as np
import pytest

from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import methods, simulation
from gtsam_handeye.paper.methods import METHODS, MethodResult, common, horaud_dornaika

SEEDS = (0, 1, 2)
NAMES = list(METHODS)
WEIGHTED = {name for name, method in METHODS.items() if method.weighted}
FORMULATION = {name: method.formulation for name, method in METHODS.items()}
WEIGHTED_NAMES = [name for name in NAMES if name in WEIGHTED]
UNWEIGHTED_NAMES = [name for name in NAMES if name not in WEIGHTED]
#: A given weighting ratio sigma_tra / sigma_rot [m/rad] (the paper's noise: 0.35 mm / 0.15 deg ~ 0.13).
GIVEN_RATIO = 0.05
#: Exact data: both transformations to this [rad] and [m].
EXACT_TOL = 1e-8
#: Noise model #1 (0.15 deg / 0.35 mm per pose): every method within this of the truth, per run. Measured
#: over 30 seeds the worst single run of any method is 0.23 deg / 1.4 mm (tcp_T_cam); RMS 0.06-0.10 deg.
NOISY_TOL_DEG, NOISY_TOL_MM = 0.5, 3.0


def _data(seed: int, noise_model: int) -> simulation.SimulatedCalibration:
    return simulation.simulate(seed, noise_model=noise_model)


def _errors(result: MethodResult, data: simulation.SimulatedCalibration) -> tuple[float, float, float, float]:
    """(rot [rad], tra [m]) errors of tcp_T_cam, then of base_T_target."""
    hand_eye = pose_difference(result.tcp_T_cam, data.tcp_T_cam)
    return (*hand_eye, *pose_difference(result.base_T_target, data.base_T_target))


def _assert_rigid(T: np.ndarray) -> None:
    assert T.shape == (4, 4)
    np.testing.assert_allclose(T[3], [0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-12)
    assert np.linalg.det(T[:3, :3]) > 0


def test_registry_is_the_papers() -> None:
    assert NAMES == ["SE", "FN", "LI", "se", "nl", "dq", "li"]
    assert set(WEIGHTED) == {"SE", "se", "FN", "nl"}
    assert set(FORMULATION) == set(NAMES)
    for name in NAMES:  # upper case AX=ZB, lower case AX=XB (the paper's convention)
        assert FORMULATION[name] == ("AX=ZB" if name.isupper() else "AX=XB")


# ----------------------------------------------------------------------------------------------
# Exact data


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_exact_data_default_weighting(name: str, seed: int) -> None:
    data = _data(seed, 0)
    result = METHODS[name](data.base_T_tcp, data.cam_T_target)
    assert isinstance(result, MethodResult)
    _assert_rigid(result.tcp_T_cam)
    _assert_rigid(result.base_T_target)
    assert max(_errors(result, data)) < EXACT_TOL
    if name in WEIGHTED:
        assert result.ratio is not None and result.ratio > 0
    else:
        assert result.ratio is None


@pytest.mark.parametrize("seed", SEEDS)
@pytest.mark.parametrize("name", WEIGHTED_NAMES)
def test_exact_data_given_ratio(name: str, seed: int) -> None:
    data = _data(seed, 0)
    result = METHODS[name](data.base_T_tcp, data.cam_T_target, GIVEN_RATIO)
    assert max(_errors(result, data)) < EXACT_TOL
    assert result.ratio == GIVEN_RATIO


# ----------------------------------------------------------------------------------------------
# Noisy data


@pytest.mark.parametrize("name", NAMES)
def test_noise_model_1_close_to_truth(name: str) -> None:
    for seed in SEEDS:
        data = _data(seed, 1)
        ratios = [None, GIVEN_RATIO] if name in WEIGHTED else [None]
        for ratio in ratios:
            rot, tra, rot_z, tra_z = _errors(METHODS[name](data.base_T_tcp, data.cam_T_target, ratio), data)
            assert np.rad2deg(rot) < NOISY_TOL_DEG and tra * 1e3 < NOISY_TOL_MM, (seed, ratio)
            assert np.rad2deg(rot_z) < NOISY_TOL_DEG and tra_z * 1e3 < NOISY_TOL_MM, (seed, ratio)


@pytest.mark.parametrize("name", WEIGHTED_NAMES)
def test_ratio_changes_the_weighted_solution(name: str) -> None:
    data = _data(0, 1)
    a = METHODS[name](data.base_T_tcp, data.cam_T_target, 1e-3).tcp_T_cam
    b = METHODS[name](data.base_T_tcp, data.cam_T_target, 1.0).tcp_T_cam
    assert pose_difference(a, b)[1] > 1e-6


def test_noise_model_2_favours_ax_xb() -> None:
    """The paper's Fig. 4: with motion noise every AX=XB method beats every AX=ZB one on tcp_T_cam."""
    rms = {}
    for name, method in METHODS.items():
        errs = []
        for seed in range(10):
            data = _data(seed, 2)
            errs.append(pose_difference(method(data.base_T_tcp, data.cam_T_target).tcp_T_cam, data.tcp_T_cam)[0])
        rms[name] = float(np.sqrt(np.mean(np.square(errs))))
    ax_xb = [rms[n] for n in NAMES if FORMULATION[n] == "AX=XB"]
    ax_zb = [rms[n] for n in NAMES if FORMULATION[n] == "AX=ZB"]
    assert max(ax_xb) < min(ax_zb), rms


# ----------------------------------------------------------------------------------------------
# Weighting defaults


def test_fn_default_is_one_to_one() -> None:
    data = _data(0, 1)
    default = methods.FN(data.base_T_tcp, data.cam_T_target)
    one = methods.FN(data.base_T_tcp, data.cam_T_target, 1.0)
    assert default.ratio == 1.0
    np.testing.assert_array_equal(default.tcp_T_cam, one.tcp_T_cam)


def test_nl_default_is_the_policy() -> None:
    data = _data(0, 1)
    s = methods.nl_policy_ratio(data.base_T_tcp, data.cam_T_target)
    assert 0.01 < s < 10.0  # RMS translation residual [m] / RMS axis residual [rad] at the start
    default = methods.nl(data.base_T_tcp, data.cam_T_target)
    assert default.ratio == s
    np.testing.assert_array_equal(default.tcp_T_cam, methods.nl(data.base_T_tcp, data.cam_T_target, s).tcp_T_cam)


def test_nl_policy_on_exact_data_falls_back_to_motion_length() -> None:
    data = _data(0, 0)
    C = data.cam_T_target
    cam_motions = C[:-1] @ np.linalg.inv(C[1:])
    expected = np.mean(np.linalg.norm(cam_motions[:, :3, 3], axis=1))
    assert methods.nl_policy_ratio(data.base_T_tcp, C) == pytest.approx(expected, rel=1e-12)


# ----------------------------------------------------------------------------------------------
# Input handling


@pytest.mark.parametrize("name", WEIGHTED_NAMES)
@pytest.mark.parametrize("ratio", [0.0, -0.1, float("nan"), float("inf"), "0.1", True])
def test_weighted_methods_reject_bad_ratio(name: str, ratio: object) -> None:
    data = _data(0, 0)
    with pytest.raises(ValueError, match="ratio"):
        METHODS[name](data.base_T_tcp, data.cam_T_target, ratio)


@pytest.mark.parametrize("name", UNWEIGHTED_NAMES)
def test_unweighted_methods_reject_any_ratio(name: str) -> None:
    data = _data(0, 0)
    with pytest.raises(ValueError, match="not a weighted method"):
        METHODS[name](data.base_T_tcp, data.cam_T_target, 0.1)


@pytest.mark.parametrize("name", NAMES)
def test_inputs_not_modified(name: str) -> None:
    data = _data(1, 1)
    B, C = data.base_T_tcp.copy(), data.cam_T_target.copy()
    result = METHODS[name](B, C, GIVEN_RATIO if name in WEIGHTED else None)
    np.testing.assert_array_equal(B, data.base_T_tcp)
    np.testing.assert_array_equal(C, data.cam_T_target)
    result.tcp_T_cam[0, 3] += 1.0  # the result does not alias the input either
    np.testing.assert_array_equal(B, data.base_T_tcp)
    np.testing.assert_array_equal(C, data.cam_T_target)


@pytest.mark.parametrize("name", NAMES)
def test_bad_input_raises(name: str) -> None:
    data = _data(0, 0)
    with pytest.raises(ValueError):
        METHODS[name](data.base_T_tcp[:2], data.cam_T_target[:2])  # too few stations
    with pytest.raises(ValueError):
        METHODS[name](data.base_T_tcp, data.cam_T_target[:-1])  # lengths differ
    with pytest.raises(ValueError):
        METHODS[name](data.base_T_tcp[:, :3, :], data.cam_T_target)  # not (N, 4, 4)


# ----------------------------------------------------------------------------------------------
# The numpy Levenberg-Marquardt and the analytic Jacobians


def _rosenbrock(x: np.ndarray) -> np.ndarray:
    return np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]])


def _rosenbrock_jacobian(x: np.ndarray) -> np.ndarray:
    return np.array([[-20.0 * x[0], 10.0], [-1.0, 0.0]])


@pytest.mark.parametrize("jac_fn", [None, _rosenbrock_jacobian])
def test_levenberg_marquardt_rosenbrock(jac_fn) -> None:
    x0 = np.array([-1.2, 1.0])
    x = common.levenberg_marquardt(_rosenbrock, x0, jac_fn)
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-7)
    np.testing.assert_array_equal(x0, [-1.2, 1.0])


def test_analytic_jacobians_match_finite_differences() -> None:
    data = _data(0, 1)
    B, C = data.base_T_tcp, data.cam_T_target
    A = np.linalg.inv(C)  # target_T_cam
    rng = np.random.default_rng(0)
    fn = horaud_dornaika._fn_problem(B[:, :3, :3], B[:, :3, 3], A[:, :3, :3], A[:, :3, 3], 1.0, 7.0, 1e2)
    nl = horaud_dornaika._nl_data(B, C).problem(7.0)
    for (residual, jacobian), n in ((fn, 24), (nl, 7)):
        x = rng.normal(size=n)
        J = jacobian(x)
        np.testing.assert_allclose(J, common.forward_difference_jacobian(residual, x), atol=1e-5 * np.abs(J).max())
