"""The public API refuses bad arguments with a ValueError / TypeError that names the argument and says what
to do; degenerate camera data are diagnosed before solving; no gtsam RuntimeError escapes calibrate();
small problems run with one BLAS thread."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import C, W, X, Z
from threadpoolctl import threadpool_info

import gtsam_handeye as ghe
from gtsam_handeye import validation
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.pipeline import calibration

NOISE = ghe.metric_noise_model(1e-3, 1e-3)


@pytest.fixture(scope="module")
def data():
    return sim.simulate(11, noise_model=1)


def _bad_pose(what: str, good: np.ndarray) -> object:
    T = np.array(good, dtype=float)
    if what == "nan":
        T[1, 2] = np.nan
    elif what == "scaled":
        T[:3, :3] *= 2.0
    elif what == "reflection":
        T[:3, 0] *= -1.0
    elif what == "flat16":
        return T.ravel()
    elif what == "complex":
        return T.astype(complex)
    elif what == "bool":
        return np.eye(4, dtype=bool)
    elif what == "string":
        return "robot.csv"
    elif what == "none":
        return None
    elif what == "3x4":
        return T[:3]
    return T


POSE_ERRORS = [
    ("nan", ValueError, "contains NaN"),
    ("scaled", ValueError, r"not a rotation \(max \|R\^T R - I\| = 3.00e\+00"),
    ("reflection", ValueError, "det = -1"),
    ("flat16", ValueError, r"got shape \(16,\): a flat 16-vector\? reshape"),
    ("complex", TypeError, "expected real numbers, got dtype complex128"),
    ("bool", TypeError, "expected real numbers, got dtype bool"),
    ("string", TypeError, "got str 'robot.csv': read the file first"),
    ("none", TypeError, "got NoneType"),
    ("3x4", ValueError, r"add the bottom row \[0, 0, 0, 1\]"),
]


def _factories(data):
    """Each factory as f(robot pose, camera-side pose) with its argument names, on valid keys."""
    B, Cm = data.base_T_tcp, data.cam_T_target
    return {
        "station_factor": (lambda b, c: ghe.station_factor(X(0), Z(0), b, c, NOISE), "base_T_tcp", "cam_T_target"),
        "motion_factor": (lambda b, c: ghe.motion_factor(X(0), b, c, NOISE), "tcp_i_T_tcp_j", "mounted_i_T_mounted_j"),
        "robot_world_term": (lambda b, c: ghe.robot_world_term(Z(0), data.tcp_T_cam, b, c), "base_T_tcp",
                             "cam_T_target"),
        "station_camera_factor": (lambda b, c: ghe.station_camera_factor(X(0), Z(0), C(0), b, NOISE), "base_T_tcp",
                                  None),
        "motion_camera_factor": (lambda b, c: ghe.motion_camera_factor(X(0), C(0), C(1), b, NOISE), "tcp_i_T_tcp_j",
                                 None),
        "tcp_motion": (lambda b, c: ghe.tcp_motion(b, B[1]), "base_T_tcp_i", None),
        "mounted_motion": (lambda b, c: ghe.mounted_motion(Cm[0], c, "eye_in_hand"), None, "cam_T_target_j"),
    }, B[0], Cm[0]


@pytest.mark.parametrize("what, error, message", POSE_ERRORS)
def test_factories_refuse_bad_poses_naming_the_argument(data, what: str, error: type, message: str) -> None:
    factories, b, c = _factories(data)
    for name, (build, robot_arg, camera_arg) in factories.items():
        build(b, c)  # valid input builds
        for position, arg in ((0, robot_arg), (1, camera_arg)):
            if arg is None:
                continue
            args = [b, c]
            args[position] = _bad_pose(what, args[position])
            with pytest.raises(error, match=message) as caught:
                build(*args)
            assert str(caught.value).startswith(arg), (name, str(caught.value))


def test_rotation_tolerance_is_kept_strict_and_the_message_says_by_how_much(data) -> None:
    B = data.base_T_tcp.copy()
    B[3, :3, :3] *= 1 + 2e-7  # max |R^T R - I| = 4e-7: accepted, as before
    ghe.station_term(X(0), Z(0), B, data.cam_T_target)
    B[7, :3, :3] *= 1 + 1e-6  # 2e-6: refused, naming station 7 and the deviation
    with pytest.raises(ValueError, match=r"base_T_tcp: the rotation of station 7 is not a rotation \(max "
                                         r"\|R\^T R - I\| = 2.00e-06, accepted up to 1e-06.*re-orthonormalise"):
        ghe.station_term(X(0), Z(0), B, data.cam_T_target)
    with pytest.raises(ValueError, match=r"motion 1 is not a rotation"):
        ghe.motion_term(X(0), B[6:8], B[6:8])


@pytest.mark.parametrize("build, message", [
    (lambda d: ghe.station_factor(X(0), X(0), d.base_T_tcp[0], d.cam_T_target[0], NOISE),
     "hand_eye_key and robot_world_key are the same key x0"),
    (lambda d: ghe.station_term(W(1), W(1), d.base_T_tcp, d.cam_T_target), "the same key w1"),
    (lambda d: ghe.station_camera_factor(X(0), Z(0), Z(0), d.base_T_tcp[0], NOISE),
     "robot_world_key and camera_key are the same key z0"),
    (lambda d: ghe.motion_camera_factor(X(0), C(1), C(1), d.base_T_tcp[0], NOISE),
     "camera_i_key and camera_j_key are the same key c1"),
])
def test_equal_keys_are_refused(data, build, message: str) -> None:
    with pytest.raises(ValueError, match=message + ".*different variables"):
        build(data)


@pytest.mark.parametrize("key, error, message", [
    ("x0", TypeError, "hand_eye_key must be a gtsam key.*got str"),
    (1.5, TypeError, "hand_eye_key must be a gtsam key.*got float 1.5"),
    (True, TypeError, "hand_eye_key must be a gtsam key.*got bool"),
    (np.array([1, 2]), TypeError, "hand_eye_key must be a gtsam key.*got ndarray"),
    (-1, ValueError, r"hand_eye_key = -1 is not a gtsam key"),
    (2**64, ValueError, r"is not a gtsam key: keys are integers in \[0, 2\*\*64\)"),
])
def test_bad_keys_are_refused_by_name(data, key, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        ghe.station_factor(key, Z(0), data.base_T_tcp[0], data.cam_T_target[0], NOISE)
    assert ghe.station_term(np.uint64(X(0)), gtsam.Symbol("z", 0), data.base_T_tcp, data.cam_T_target).keys == (
        X(0), Z(0))


def test_batches_must_match(data) -> None:
    B, Cm = data.base_T_tcp, data.cam_T_target
    noise = ghe.metric_noise_model(1e-3, 1e-3, n=3)
    with pytest.raises(ValueError, match="base_T_tcp has 3 poses but cam_T_target has 1: they must hold the same"):
        ghe.station_factor(X(0), Z(0), B[:3], Cm[0], noise)  # a batch of robot poses for one camera pose
    with pytest.raises(ValueError, match="base_T_tcp has 3 poses but cam_T_target has 2"):
        ghe.station_factor(X(0), Z(0), B[:3], Cm[:2], noise)
    with pytest.raises(ValueError, match="base_T_tcp has 2 poses but cam_T_target has 3"):
        ghe.robot_world_term(Z(0), data.tcp_T_cam, B[:2], Cm[:3])
    with pytest.raises(ValueError, match="base_T_tcp_i has 2 poses but base_T_tcp_j has 3"):
        ghe.tcp_motion(B[:2], B[:3])
    with pytest.raises(ValueError, match="expected one pose, got 2.*holds one station.*one factor per station"):
        ghe.station_camera_factor(X(0), Z(0), C(0), B[:2], NOISE)
    with pytest.raises(ValueError, match="no poses given"):
        ghe.station_term(X(0), Z(0), B[:0], Cm[:0])


@pytest.mark.parametrize("kwargs, error, message", [
    ({"n": 0}, ValueError, "n must be an integer >= 1, got 0"),
    ({"n": -2}, ValueError, "n must be an integer >= 1, got -2"),
    ({"n": 1.5}, TypeError, "n must be an integer >= 1, got float"),
    ({"sigma_rot": "1e-3"}, TypeError, "sigma_rot must be a real number, got str"),
    ({"sigma_tra": 1e-3 + 0j}, TypeError, "sigma_tra must be a real number, got complex"),
    ({"sigma_tra": -1.0}, ValueError, r"sigma_tra must be a positive finite number \[m\]"),
    ({"robust": np.array([1.0])}, TypeError, "robust must be None, one of"),
    ({"robust": 3}, TypeError, "robust must be None, one of"),
])
def test_metric_noise_model_arguments(kwargs: dict, error: type, message: str) -> None:
    args = {"sigma_rot": 1e-3, "sigma_tra": 1e-3, **kwargs}
    with pytest.raises(error, match=message):
        ghe.metric_noise_model(**args)


@pytest.mark.parametrize("noise_model, error, message", [
    (None, TypeError, r"noise_model must be a gtsam noise model, got NoneType None: use metric_noise_model\("),
    ("huber", TypeError, "noise_model must be a gtsam noise model, got str"),
    (gtsam.noiseModel.Unit.Create(6), ValueError, "noise model has 6 rows, the StationTerm needs 9"),
])
def test_noise_model_argument(data, noise_model, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        ghe.station_factor(X(0), Z(0), data.base_T_tcp[0], data.cam_T_target[0], noise_model)


@pytest.mark.parametrize("kwargs, message", [
    ({"setup": np.array(["eye_in_hand"])}, "setup must be one of"),  # was: "truth value ... is ambiguous"
    ({"setup": None}, "setup must be one of"),
    ({"metric": ["paper"]}, "metric must be one of"),
])
def test_options_of_the_wrong_type(data, kwargs: dict, message: str) -> None:
    with pytest.raises(TypeError, match=message):
        ghe.station_factor(X(0), Z(0), data.base_T_tcp[0], data.cam_T_target[0], NOISE, **kwargs)


def test_missing_keys_are_named(data) -> None:
    term = ghe.station_term(X(1), W(2), data.base_T_tcp[:4], data.cam_T_target[:4])
    values = gtsam.Values()
    values.insert(X(1), gtsam.Pose3(data.tcp_T_cam))
    message = r"values has no value for robot_world_key w2: insert a gtsam.Pose3"
    with pytest.raises(ValueError, match=message):
        term.errors(values)
    weighting = ghe.AutoWeighting([term])
    for method in (weighting.errors, weighting.estimate_sigmas, weighting.cost):
        with pytest.raises(ValueError, match=message):
            method(values)
    gaussian = ghe.VarianceComponents([term.with_metric("gaussian")])
    with pytest.raises(ValueError, match=message):
        gaussian.cost(values)
    values.insert(W(2), 1.0)
    with pytest.raises(TypeError, match="robot_world_key w2 holds a value that is not a gtsam.Pose3"):
        term.errors(values)
    with pytest.raises(TypeError, match="values must be a gtsam.Values"):
        term.errors({X(1): data.tcp_T_cam})


def test_weighting_arguments(data) -> None:
    term = ghe.station_term(X(1), W(2), data.base_T_tcp, data.cam_T_target)
    with pytest.raises(TypeError, match="terms must be a list of hand-eye terms"):
        ghe.AutoWeighting(3)  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"terms\[1\] must be a hand-eye term"):
        ghe.AutoWeighting([term, term.factor(ghe.metric_noise_model(1e-3, 1e-3, n=18))])
    with pytest.raises(TypeError, match="sigmas must be None or"):
        ghe.AutoWeighting([term], sigmas="ab")  # type: ignore[arg-type]
    weighting = ghe.AutoWeighting([term])
    graph = gtsam.NonlinearFactorGraph()
    initial = gtsam.Values()
    initial.insert(X(1), gtsam.Pose3(data.tcp_T_cam))
    with pytest.raises(ValueError, match="initial has no value for w2"):
        weighting.optimize(graph, initial)
    with pytest.raises(TypeError, match="graph must be a gtsam.NonlinearFactorGraph"):
        weighting.optimize(None, initial)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="max_rounds must be an integer >= 0"):
        weighting.optimize(graph, initial, max_rounds=-1)
    with pytest.raises(TypeError, match="progress must be None or a function"):
        weighting.optimize(graph, initial, progress=3)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="values has no value for w2"):
        weighting.marginals(graph, initial)


def test_motion_pairs_arguments() -> None:
    with pytest.raises(ValueError, match=r"expected shape \(m, 2\)"):
        ghe.motion_pairs(4, [(0,)])
    with pytest.raises(TypeError, match="station indices are integers"):
        ghe.motion_pairs(4, [(0.0, 1.0)])
    with pytest.raises(TypeError, match="n_stations must be an integer"):
        ghe.motion_pairs("4")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"expected shape \(m, 2\) with m >= 1"):
        ghe.motion_pairs(4, [])


# ---- calibrate() ----------------------------------------------------------------------------------------


def test_initial_must_be_rigid_transforms(data) -> None:
    B, Cm = data.base_T_tcp, data.cam_T_target
    with pytest.raises(ValueError, match=r"initial\[0\] \(the hand-eye\): the pose has bottom row "
                                         r"\[0.0, 0.0, 0.0, 2.0\]"):
        ghe.calibrate(B, Cm, initial=(2 * data.tcp_T_cam, data.base_T_target))
    scaled = data.tcp_T_cam.copy()
    scaled[:3, :3] *= 2
    with pytest.raises(ValueError, match=r"initial\[0\] \(the hand-eye\): the rotation of the pose is not a rotation"):
        ghe.calibrate(B, Cm, initial=(scaled, data.base_T_target))
    with pytest.raises(ValueError, match=r"initial\[1\] \(the robot-world\): the pose contains NaN"):
        ghe.calibrate(B, Cm, initial=(data.tcp_T_cam, np.full((4, 4), np.nan)))
    with pytest.raises(ValueError, match="initial must be None or a pair.*got 1 items"):
        ghe.calibrate(B, Cm, initial=(data.tcp_T_cam,))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="initial must be None or a pair.*got Pose3"):
        ghe.calibrate(B, Cm, initial=gtsam.Pose3(data.tcp_T_cam))  # type: ignore[arg-type]
    with pytest.raises(TypeError, match=r"initial\[0\] \(the hand-eye\): expected a gtsam.Pose3"):
        ghe.calibrate(B, Cm, initial=(None, None))  # type: ignore[arg-type]
    r = ghe.calibrate(B, Cm, initial=(gtsam.Pose3(data.tcp_T_cam), None), noise="paper")
    assert pose_difference(r.hand_eye, data.tcp_T_cam)[1] < 1e-3


@pytest.mark.parametrize("kwargs, error, message", [
    ({"sigmas": "ab"}, TypeError, "sigmas must be None or"),
    ({"start_sigmas": (1e-3, "x")}, TypeError, "start_sigmas must be None or"),
    ({"max_rounds": 0}, ValueError, "max_rounds must be an integer >= 1"),
    ({"max_rounds": "3"}, TypeError, "max_rounds must be an integer >= 1"),
    ({"progress": 3}, TypeError, "progress must be None or a function"),
    ({"formulation": np.array(["AX=ZB"])}, TypeError, "formulation must be one of"),
    ({"noise": None}, TypeError, "noise must be one of"),
    ({"robust": 1.0}, TypeError, "robust must be None, 'auto', one of"),
    ({"camera_covariances": np.zeros((18, 6, 6), complex)}, TypeError, "camera_covariances must be a real array"),
    ({"formulation": "AX=XB", "pairs": [(0, 1), (0, 1, 2)]}, ValueError, "pairs must be"),
])
def test_calibrate_options(data, kwargs: dict, error: type, message: str) -> None:
    with pytest.raises(error, match=message):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, **kwargs)


def test_calibrate_refuses_complex_input(data) -> None:
    with pytest.raises(TypeError, match="cam_T_target: expected real numbers, got dtype complex128"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target.astype(complex))
    with pytest.raises(ValueError):  # also a ValueError: what calibrate() documents and the file tool catches
        ghe.calibrate(data.base_T_tcp.astype(complex), data.cam_T_target)


def _one_axis(T0: np.ndarray, n: int) -> np.ndarray:
    return np.array([T0 @ gtsam.Pose3(gtsam.Rot3.Rz(a), np.array([0.01 * a, 0.0, 0.0])).matrix()
                     for a in np.linspace(0.0, 1.0, n)])


@pytest.mark.parametrize("case, message", [
    ("identical", "cam_T_target: all 18 camera poses are the same pose while the robot moves"),
    ("same_rotation", "cam_T_target: the camera's rotation is the same at all 18 stations"),
    ("two_views", "the camera's rotations are all about one axis.*only 2 distinct rotations among 18 stations"),
    ("one_axis", "cam_T_target: the camera's rotations are all about one axis"),
])
@pytest.mark.parametrize("noise", ["auto", "paper"])
@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_degenerate_camera_poses_are_diagnosed_before_solving(data, case: str, message: str, noise: str,
                                                              formulation: str) -> None:
    """All camera poses identical, or their rotations about one axis: a ValueError saying so, not gtsam's
    'indeterminate linear system' from the Marginals."""
    Cm = data.cam_T_target
    bad = {"identical": np.repeat(Cm[:1], len(Cm), axis=0),
           "two_views": Cm[np.arange(len(Cm)) % 2],
           "one_axis": _one_axis(Cm[0], len(Cm))}.get(case)
    if case == "same_rotation":
        bad = Cm.copy()
        bad[:, :3, :3] = Cm[0, :3, :3]
    with pytest.raises(ValueError, match=message + ".*check that cam_T_target"):
        ghe.calibrate(data.base_T_tcp, bad, noise=noise, formulation=formulation)


def test_degenerate_motion_pairs_are_diagnosed(data) -> None:
    with pytest.raises(ValueError, match="pairs: the 4 motions' robot rotations are all about one axis"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, formulation="AX=XB", pairs=[(0, 1)] * 4)


def test_the_file_tool_reports_degenerate_camera_files(data, tmp_path, capsys) -> None:
    from gtsam_handeye import cli
    from gtsam_handeye.files import write_poses

    write_poses(tmp_path / "robot.csv", data.base_T_tcp)
    write_poses(tmp_path / "camera.csv", np.repeat(data.cam_T_target[:1], len(data.cam_T_target), axis=0))
    assert cli.main(["calibrate", str(tmp_path / "robot.csv"), str(tmp_path / "camera.csv")]) != 0
    assert "all 18 camera poses are the same pose" in capsys.readouterr().err


@pytest.mark.parametrize("noise", ["auto", "paper"])
def test_no_gtsam_runtime_error_escapes_calibrate(data, monkeypatch, noise: str) -> None:
    """Data the checks let through and gtsam finds undetermined: a ValueError naming the variable."""
    monkeypatch.setattr(calibration, "check_camera_rotations_determine", lambda *_: [])
    same = np.repeat(data.cam_T_target[:1], len(data.cam_T_target), axis=0)
    with pytest.raises(ValueError, match="the data do not determine the hand-eye pose: the solver found an "
                                         "indeterminate linear system.*add stations") as caught:
        ghe.calibrate(data.base_T_tcp, same, noise=noise)
    assert isinstance(caught.value.__cause__, RuntimeError) and not isinstance(caught.value, RuntimeError)


def test_other_solver_errors_become_value_errors(data, monkeypatch) -> None:
    def fail(*_args, **_kwargs):
        raise RuntimeError("Attempting to at the key \"x0\", which does not exist in the Values.")

    monkeypatch.setattr(ghe.AutoWeighting, "marginals", fail)
    with pytest.raises(ValueError, match="the solver failed on these data .*does not exist"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper")


def test_a_progress_callbacks_own_error_is_not_translated(data) -> None:
    def progress(_round) -> None:
        raise RuntimeError("stop, says the user")

    with pytest.raises(RuntimeError, match="stop, says the user"):
        ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper", progress=progress)


# ---- BLAS threads -----------------------------------------------------------------------------------------


def _blas_threads() -> list[int]:
    return [p["num_threads"] for p in threadpool_info() if p["user_api"] == "blas"]


def test_small_problems_run_with_one_blas_thread(data, monkeypatch) -> None:
    outside = _blas_threads()
    seen: list[list[int]] = []
    ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper", progress=lambda _r: seen.append(_blas_threads()))
    assert seen and all(threads == [1] * len(outside) for threads in seen)
    assert _blas_threads() == outside  # restored
    monkeypatch.setattr(calibration, "SINGLE_THREAD_STATIONS", len(data.base_T_tcp))  # 18 stations: "large"
    seen.clear()
    ghe.calibrate(data.base_T_tcp, data.cam_T_target, noise="paper", progress=lambda _r: seen.append(_blas_threads()))
    assert seen and all(threads == outside for threads in seen)


def test_the_thread_limit_does_not_change_results(data, monkeypatch) -> None:
    one = ghe.calibrate(data.base_T_tcp, data.cam_T_target)
    monkeypatch.setattr(calibration, "SINGLE_THREAD_STATIONS", 0)
    default = ghe.calibrate(data.base_T_tcp, data.cam_T_target)
    np.testing.assert_allclose(one.hand_eye.matrix(), default.hand_eye.matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.robot_world.matrix(), default.robot_world.matrix(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(one.covariance_hand_eye, default.covariance_hand_eye, rtol=1e-9, atol=0)
    assert one.noise_model == default.noise_model


def test_argument_type_error_is_both_kinds() -> None:
    error = validation.ArgumentTypeError
    assert issubclass(error, TypeError) and issubclass(error, ValueError)
    assert validation.ORTHONORMAL_TOL == 1e-6


def test_small_motions_about_spread_axes_determine_axxb() -> None:
    """A 30 Hz stream's neighbouring motions rotate by about a degree each: spread axes are accepted (their
    off-axis RMS, ~0.5 deg, is below the absolute bound but half their size); one axis with noise is not."""
    from gtsam_handeye.degeneracy import ONE_AXIS_ERROR_RAD, _off_axis, check_motions_determine
    from gtsam_handeye.geometry.poses import se3, so3_exp, so3_log

    rng = np.random.default_rng(4)
    spread = np.array([se3(so3_exp(rng.normal(size=3) * np.deg2rad(0.35)), rng.normal(size=3) * 1e-3)
                       for _ in range(60)])
    off, _ = _off_axis(np.array([so3_log(T[:3, :3]) for T in spread]))
    assert off < ONE_AXIS_ERROR_RAD  # the premise: below the absolute bound (the old test refused these)
    check_motions_determine(spread, spread)
    axis = np.array([se3(so3_exp(np.deg2rad(0.8) * np.r_[0, 0, 1] + rng.normal(size=3) * np.deg2rad(0.02)),
                         rng.normal(size=3) * 1e-3) for _ in range(60)])
    with pytest.raises(ValueError, match="all about one axis"):
        check_motions_determine(axis, axis)
