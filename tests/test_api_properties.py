"""Property-based tests (hypothesis) of the factor factories and calibrate().

* random valid poses and batches: every factory builds a factor whose error is finite and >= 0 and whose
  Jacobians match ``gtsam.utils.numerical_derivative``;
* random invalid input (NaN, wrong shapes, wrong types, det -1, bad keys, bad noise models): always a
  ValueError or TypeError naming the argument, never another exception (nor a segfault of the wheel);
* calibrate() on random noise-free data recovers the truth.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import C, X, Z
from gtsam.utils import numerical_derivative as nd
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, se3, se3_inv, so3_exp, to_pose3

SETTINGS = settings(max_examples=25, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

# ---- valid poses ------------------------------------------------------------------------------------------

rotation_vectors = st.lists(st.floats(-3.0, 3.0, allow_nan=False), min_size=3, max_size=3).map(np.array)
translations = st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=3, max_size=3).map(np.array)
poses = st.builds(lambda w, t: se3(so3_exp(w), t), rotation_vectors, translations)


def batches(n: int) -> st.SearchStrategy[np.ndarray]:
    return st.lists(poses, min_size=n, max_size=n).map(np.array)


METRIC_NOISE = {"paper": lambda n: ghe.metric_noise_model(0.1, 0.05, n=n),
                "rms": lambda n: ghe.metric_noise_model(0.1, 0.05, n=n),
                "gaussian": lambda n: gtsam.noiseModel.Isotropic.Sigma(6 * n, 0.1)}


@st.composite
def factor_cases(draw: st.DrawFn) -> tuple[str, gtsam.CustomFactor, dict[int, np.ndarray], str]:
    """(factory name, factor, {key: pose of the linearisation point}, metric) from random valid poses."""
    kind = draw(st.sampled_from(["station", "motion", "robot_world", "station_camera", "motion_camera"]))
    metric = draw(st.sampled_from(sorted(METRIC_NOISE)))
    n = 1 if kind.endswith("camera") else draw(st.integers(1, 3))
    noise = METRIC_NOISE[metric](n)
    A, B = draw(batches(n)), draw(batches(n))
    point = {X(0): draw(poses)}
    if kind == "station":
        setup = draw(st.sampled_from(["eye_in_hand", "eye_to_hand"]))
        factor = ghe.station_factor(X(0), Z(0), A, B, noise, setup, metric)
        point[Z(0)] = draw(poses)
    elif kind == "motion":
        factor = ghe.motion_factor(X(0), A, B, noise, metric)
    elif kind == "robot_world":
        del point[X(0)]
        factor = ghe.robot_world_term(Z(0), draw(poses), A, B, metric=metric).factor(noise)
        point[Z(0)] = draw(poses)
    elif kind == "station_camera":
        factor = ghe.station_camera_factor(X(0), Z(0), C(0), A[0], noise, metric)
        point[Z(0)], point[C(0)] = draw(poses), draw(poses)
    else:
        factor = ghe.motion_camera_factor(X(0), C(0), C(1), A[0], noise, metric)
        point[C(0)], point[C(1)] = draw(poses), draw(poses)
    return kind, factor, point, metric


def _values(point: dict[int, np.ndarray]) -> gtsam.Values:
    values = gtsam.Values()
    for key, T in point.items():
        values.insert(key, to_pose3(T))
    return values


NUMERICAL = {1: [nd.numericalDerivative11], 2: [nd.numericalDerivative21, nd.numericalDerivative22],
             3: [nd.numericalDerivative31, nd.numericalDerivative32, nd.numericalDerivative33]}


@SETTINGS
@given(factor_cases())
def test_factories_build_factors_with_finite_errors_and_correct_jacobians(case) -> None:
    kind, factor, point, metric = case
    values = _values(point)
    error = factor.error(values)
    assert np.isfinite(error) and error >= 0.0, (kind, error)
    raw = np.asarray(factor.unwhitenedError(values)).reshape(-1, 6 if metric == "gaussian" else 9)
    # Away from the kinks of the metric: a rotation error near pi (Log), and |a| = 0 or |b| = 0 for "paper".
    assume(np.all(np.linalg.norm(raw[:, :3], axis=1) < 2.8))
    if metric == "paper":  # rows w_a a, w_b b with |w_a a|^2 = s |a| / 4, s = |a| + |b| = 2 |rows|
        ra, rb = np.linalg.norm(raw[:, 3:6], axis=1), np.linalg.norm(raw[:, 6:], axis=1)
        s = 2.0 * np.hypot(ra, rb)
        assume(np.all(s > 0) and np.all(4 * np.minimum(ra, rb) ** 2 / np.maximum(s, 1e-300) > 1e-2))
    keys = list(factor.keys())
    A, b = factor.linearize(values).jacobian()
    assert A.shape == (factor.dim(), 6 * len(keys)) and np.all(np.isfinite(A))

    def whitened(*args: gtsam.Pose3) -> np.ndarray:
        vv = gtsam.Values()
        for key, pose in zip(keys, args):
            vv.insert(key, pose)
        return np.asarray(factor.whitenedError(vv))

    at = [values.atPose3(k) for k in keys]
    numeric = np.hstack([derivative(whitened, *at, 1e-6) for derivative in NUMERICAL[len(keys)]])
    scale = 1.0 + np.abs(A).max()
    np.testing.assert_allclose(A, numeric, rtol=0, atol=2e-5 * scale, err_msg=kind)
    np.testing.assert_allclose(-b, factor.whitenedError(values), atol=1e-9 * scale)


# ---- invalid input ----------------------------------------------------------------------------------------


def _is_rigid(T: np.ndarray) -> bool:
    """An independent test of a rigid transform (4, 4) or stack, as the library accepts it."""
    if T.shape[-2:] != (4, 4) or T.ndim not in (2, 3) or T.size == 0 or not np.all(np.isfinite(T)):
        return False
    R = T[..., :3, :3]
    return bool(np.all(np.abs(T[..., 3, :] - [0, 0, 0, 1]) <= 1e-9)
                and np.all(np.abs(np.swapaxes(R, -1, -2) @ R - np.eye(3)) <= 1e-6)
                and np.all(np.linalg.det(R) > 0))


@st.composite
def broken_poses(draw: st.DrawFn) -> Any:
    """Input in place of a pose (or batch): NaN/inf, non-rotations, det -1, wrong shapes, wrong types."""
    good = draw(st.one_of(poses, batches(draw(st.integers(1, 3)))))
    kind = draw(st.sampled_from(["nonfinite", "scaled", "reflection", "bottom", "shape", "random", "type",
                                 "dtype", "elements"]))
    T = np.array(good)
    flat = T.reshape(-1, 4, 4)
    i = draw(st.integers(0, len(flat) - 1))
    if kind == "nonfinite":
        r, c = draw(st.integers(0, 3)), draw(st.integers(0, 3))
        flat[i, r, c] = draw(st.sampled_from([np.nan, np.inf, -np.inf]))
    elif kind == "scaled":
        factor = draw(st.one_of(st.floats(0.0, 0.999), st.floats(1.001, 10.0)))
        flat[i, :3, :3] *= factor
    elif kind == "reflection":
        flat[i, :3, draw(st.integers(0, 2))] *= -1.0
    elif kind == "bottom":
        flat[i, 3, draw(st.integers(0, 3))] += draw(st.sampled_from([-1.0, 0.5, 1e-3, 2.0]))
    elif kind == "shape":
        return draw(st.sampled_from([T.ravel(), T[..., :3, :], T[..., :, :3], T[None, None], np.moveaxis(T, -1, 0)
                                     if T.ndim == 3 else T[:3], T.reshape(-1)[:12], np.zeros((0, 4)), np.zeros(())]))
    elif kind == "random":
        shape = draw(st.sampled_from([(4, 4), (2, 4, 4), (3, 3), (4,), (1, 4, 4)]))
        values = draw(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64),
                               min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
        array = np.array(values, dtype=float).reshape(shape)
        assume(not _is_rigid(array))
        return array
    elif kind == "type":
        return draw(st.sampled_from([None, "base_T_tcp.csv", b"bytes", 3, 2.5, 1j, {"R": np.eye(3)}, {1, 2},
                                     object(), gtsam.Rot3(), [None, None], ["a"] * 4, [gtsam.Rot3()]]))
    elif kind == "dtype":
        return draw(st.sampled_from([T.astype(complex), T.astype(bool), T.astype(str), T.astype(object) * 1j]))
    else:  # elements: a sequence with one element that is no pose
        items: list[Any] = list(flat)
        items[i] = draw(st.sampled_from([None, "T", np.eye(3), np.eye(4)[:3], np.eye(4, dtype=complex), [1, 2]]))
        return items
    return T


bad_keys = st.one_of(st.none(), st.booleans(), st.text(max_size=3), st.floats(), st.integers(max_value=-1),
                     st.integers(min_value=2**64, max_value=2**70), st.just(np.array([1, 2])), st.just(1 + 2j))
bad_noise = st.one_of(st.none(), st.text(max_size=4), st.integers(), st.just(np.eye(9)),
                      st.integers(1, 30).filter(lambda d: d != 9).map(gtsam.noiseModel.Unit.Create))


FACTORIES = {name: getattr(ghe, name) for name in ("station_factor", "station_term", "motion_factor",
                                                   "robot_world_term", "station_camera_factor",
                                                   "motion_camera_factor")}
#: The arguments of each factory that take poses.
POSE_ARGUMENTS = {"station_factor": ("base_T_tcp", "cam_T_target"), "station_term": ("base_T_tcp", "cam_T_target"),
                  "motion_factor": ("tcp_i_T_tcp_j", "mounted_i_T_mounted_j"),
                  "robot_world_term": ("tcp_T_mounted", "base_T_tcp", "cam_T_target"),
                  "station_camera_factor": ("base_T_tcp",), "motion_camera_factor": ("tcp_i_T_tcp_j",)}


def _build(name: str, T: np.ndarray, other: np.ndarray, **overrides: Any) -> Any:
    """``FACTORIES[name]`` called by keyword with valid arguments (poses T, other), some replaced."""
    args: dict[str, Any] = {"hand_eye_key": X(0), "robot_world_key": Z(0), "camera_key": C(0),
                            "camera_i_key": C(0), "camera_j_key": C(1),
                            "noise_model": ghe.metric_noise_model(1e-3, 1e-3)}
    args.update(dict.fromkeys(POSE_ARGUMENTS[name], T))
    args[POSE_ARGUMENTS[name][-1]] = other
    keys = {"station_factor": ("hand_eye_key", "robot_world_key", "noise_model"),
            "station_term": ("hand_eye_key", "robot_world_key"), "motion_factor": ("hand_eye_key", "noise_model"),
            "robot_world_term": ("robot_world_key",),
            "station_camera_factor": ("hand_eye_key", "robot_world_key", "camera_key", "noise_model"),
            "motion_camera_factor": ("hand_eye_key", "camera_i_key", "camera_j_key", "noise_model")}[name]
    used = {k: args[k] for k in (*keys, *POSE_ARGUMENTS[name])}
    used.update(overrides)
    return FACTORIES[name](**used)


KEY_ARGUMENTS = {"station_factor": ("hand_eye_key", "robot_world_key"), "station_term": ("robot_world_key",),
                 "motion_factor": ("hand_eye_key",), "robot_world_term": ("robot_world_key",),
                 "station_camera_factor": ("camera_key",), "motion_camera_factor": ("camera_j_key",)}


@SETTINGS
@given(st.sampled_from(sorted(KEY_ARGUMENTS)), poses, poses, st.data())
def test_factories_refuse_broken_poses_with_a_named_error(name: str, T: np.ndarray, other: np.ndarray,
                                                         data: st.DataObject) -> None:
    _build(name, T, other)  # valid
    argument = data.draw(st.sampled_from(POSE_ARGUMENTS[name]))
    bad = data.draw(broken_poses())
    with pytest.raises((ValueError, TypeError)) as caught:
        _build(name, T, other, **{argument: bad})
    assert argument in str(caught.value), str(caught.value)


@SETTINGS
@given(st.sampled_from(sorted(KEY_ARGUMENTS)), poses, poses, st.data())
def test_factories_refuse_bad_keys_and_noise_models(name: str, T: np.ndarray, other: np.ndarray,
                                                    data: st.DataObject) -> None:
    argument = data.draw(st.sampled_from(KEY_ARGUMENTS[name]))
    with pytest.raises((ValueError, TypeError)) as caught:
        _build(name, T, other, **{argument: data.draw(bad_keys)})
    assert argument in str(caught.value), str(caught.value)
    if name.endswith("factor"):
        with pytest.raises((ValueError, TypeError), match="noise"):
            _build(name, T, other, noise_model=data.draw(bad_noise))


bad_numbers = st.one_of(st.none(), st.booleans(), st.text(max_size=3), st.just(1 + 2j), st.just(np.array([1.0, 2.0])),
                        st.floats(max_value=0.0), st.sampled_from([np.nan, np.inf, -np.inf]), st.integers(max_value=0))


@SETTINGS
@given(st.sampled_from(["sigma_rot", "sigma_tra", "n"]), st.data())
def test_metric_noise_model_refuses_bad_numbers(argument: str, data: st.DataObject) -> None:
    bad = data.draw(st.one_of(bad_numbers, st.floats()) if argument == "n" else bad_numbers)  # n: no floats at all
    args: dict[str, Any] = {"sigma_rot": 1e-3, "sigma_tra": 1e-3, "n": 1, argument: bad}
    with pytest.raises((ValueError, TypeError), match=argument):
        ghe.metric_noise_model(**args)


@settings(max_examples=15, deadline=None, database=None)
@given(broken_poses(), st.sampled_from(["base_T_tcp", "cam_T_target"]))
def test_calibrate_refuses_broken_poses(bad: Any, argument: str) -> None:
    from gtsam_handeye.paper import simulation as sim

    d = sim.simulate(11, noise_model=1)
    args = {"base_T_tcp": d.base_T_tcp, "cam_T_target": d.cam_T_target}
    args[argument] = bad
    with pytest.raises(ValueError) as caught:  # calibrate() documents ValueError (ArgumentTypeError is one)
        ghe.calibrate(**args)
    assert argument in str(caught.value) or "stations" in str(caught.value), str(caught.value)


# ---- calibrate() on noise-free data -----------------------------------------------------------------------


@settings(max_examples=8, deadline=None, database=None)
@given(st.integers(0, 2**32 - 1), st.integers(4, 12), st.sampled_from(["eye_in_hand", "eye_to_hand"]),
       st.sampled_from(["AX=ZB", "AX=XB"]), st.sampled_from(["auto", "paper"]))
def test_calibrate_recovers_the_truth_from_noise_free_data(seed: int, n: int, setup: str, formulation: str,
                                                           noise: str) -> None:
    rng = np.random.default_rng(seed)
    hand_eye = se3(so3_exp(rng.normal(size=3)), rng.uniform(-0.3, 0.3, 3))
    robot_world = se3(so3_exp(rng.normal(size=3)), rng.uniform(-1.0, 1.0, 3))
    base_T_tcp = np.array([se3(so3_exp(rng.uniform(-1.5, 1.5, 3)), rng.uniform(-1.0, 1.0, 3)) for _ in range(n)])
    mounted = se3_inv(robot_world) @ base_T_tcp @ hand_eye  # the loop base_T_tcp X = Z fixed_T_mounted
    cam_T_target = se3_inv(mounted) if setup == "eye_in_hand" else mounted
    r = ghe.calibrate(base_T_tcp, cam_T_target, formulation=formulation, setup=setup, noise=noise)
    for estimate, truth in ((r.hand_eye, hand_eye), (r.robot_world, robot_world)):
        d_rot, d_tra = pose_difference(estimate, truth)
        assert d_rot < 1e-8 and d_tra < 1e-8, (d_rot, d_tra)
