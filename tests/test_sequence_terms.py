"""The terms with float variables: StationTerm / MotionTerm with a scale, DriftTerm, StreamStationTerm.

Jacobians against GTSAM's numerical derivatives (scalar variables as floats), the factors built from them,
key dimensions and the messages for wrong values, the terms' refusals, and their residuals at the truth of
simulated recordings (:func:`gtsam_handeye.paper.recordings.simulate_recording`).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import D, S, X, Z
from gtsam.utils import numerical_derivative as nd

from gtsam_handeye.factors import factories as factors
from gtsam_handeye.factors.drift_batches import DriftChainTerm, DriftStationTerm, drift_terms
from gtsam_handeye.factors.motion_terms import MotionTerm
from gtsam_handeye.factors.sequence_terms import DriftTerm, StreamStationTerm
from gtsam_handeye.factors.terms import StationTerm
from gtsam_handeye.geometry import timing
from gtsam_handeye.geometry.poses import se3_inv
from gtsam_handeye.geometry.residuals import scale_translations
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.paper.recordings import simulate_recording, stride_motions
from gtsam_handeye.validation import ArgumentTypeError

#: numericalDerivative<N><k>: the derivative in the k-th of N arguments.
DERIVATIVES = {
    1: (nd.numericalDerivative11,),
    2: (nd.numericalDerivative21, nd.numericalDerivative22),
    3: (nd.numericalDerivative31, nd.numericalDerivative32, nd.numericalDerivative33),
    4: (nd.numericalDerivative41, nd.numericalDerivative42, nd.numericalDerivative43, nd.numericalDerivative44),
}
#: Central differences with step DELTA: truncation ~ DELTA^2 |r'''| / 6, round-off ~ 1e-16 |r| / DELTA. The
#: "paper" metric's weights ``sqrt(1 + |b| / |a|) / 2`` have large third derivatives near the truth (|a| ~ 1e-2
#: m): measured 2.5e-7 there with a step of 1e-5, 2.5e-9 with 1e-6 (the deviation falls as DELTA^2: the
#: analytic Jacobian is right). With 1e-6 the largest deviation over all the cases below is 2.6e-10.
DELTA = 1e-6
JACOBIAN_ATOL = 1e-8
TRUE_SCALE = 2.0  # metres per camera unit in the scaled data below


def _pose(rng: np.random.Generator, rot: float = 1.0, tra: float = 0.5) -> np.ndarray:
    """A random pose (4, 4): Expmap of N(0, rot^2) rotation [rad] and N(0, tra^2) translation [m]."""
    return gtsam.Pose3.Expmap(np.concatenate((rng.normal(0.0, rot, 3), rng.normal(0.0, tra, 3)))).matrix()


def _near(T: np.ndarray, rng: np.random.Generator, size: float = 0.05) -> np.ndarray:
    """``T`` right-perturbed by Exp of N(0, size^2) per coordinate."""
    return T @ gtsam.Pose3.Expmap(rng.normal(0.0, size, 6)).matrix()


def _variable(p: np.ndarray, dim: int) -> gtsam.Pose3 | float:
    return gtsam.Pose3(p) if dim == 6 else float(np.ravel(p)[0])


def _plain(x: gtsam.Pose3 | float | np.ndarray) -> np.ndarray:
    """What term.residual takes: a (4, 4) matrix for a pose, a (1,) array for a float (numericalDerivative
    passes a float or, perturbed, a (1,) array)."""
    return x.matrix() if isinstance(x, gtsam.Pose3) else np.ravel(np.asarray(x, dtype=float))


def assert_jacobians(term, poses: list[np.ndarray]) -> None:
    """Every key's Jacobian of ``term.residual`` equals numericalDerivative of the flattened residual."""
    r, J = term.residual(poses, True)
    r_plain, none = term.residual(poses, False)
    np.testing.assert_array_equal(r, r_plain)
    assert none is None and J is not None and len(J) == len(term.keys)
    args = [_variable(p, d) for p, d in zip(poses, term.key_dims)]

    def h(*xs):
        return term.residual([_plain(x) for x in xs], False)[0].reshape(-1)

    assert np.abs(r[:, :3]).max() < 2.0  # the premise of POINTS: rotations far from pi
    for k, (Jk, d) in enumerate(zip(J, term.key_dims)):
        assert Jk.shape == (term.size, term.rows // term.size, d)
        numeric = DERIVATIVES[len(args)][k](h, *args, delta=DELTA)
        np.testing.assert_allclose(Jk.reshape(-1, d), numeric, atol=JACOBIAN_ATOL, rtol=0,
                                   err_msg=f"{type(term).__name__}: Jacobian of key {k}")


# ---------------------------------------------------------------- data


@pytest.fixture(scope="module")
def paper():
    """The paper's simulation (seed 11, pose noise), camera translations halved: the true scale is 2."""
    return sim.simulate(11, noise_model=1)


def _scaled_cam(data) -> np.ndarray:
    return scale_translations(data.cam_T_target, 1.0 / TRUE_SCALE)


def _stream_poses(t: np.ndarray) -> np.ndarray:
    """A smooth tcp motion ``base_T_tcp(t)`` (n, 4, 4): T0 Exp(xi(t)), rotation up to 0.4 rad, translation 0.2 m."""
    T0 = gtsam.Pose3(gtsam.Rot3.RzRyRx(0.3, -1.2, 2.0), gtsam.Point3(0.5, 0.1, 0.4)).matrix()
    xi = np.stack([0.4 * np.sin(1.1 * t), 0.3 * np.sin(0.7 * t + 1.0), 0.2 * np.cos(1.3 * t),
                   0.1 * np.sin(0.9 * t), 0.05 * t, 0.1 * np.cos(0.6 * t)], axis=1)
    return np.array([T0 @ gtsam.Pose3.Expmap(x).matrix() for x in xi])


#: The robot stream: 41 samples over 2 s (20 Hz; the rotation moves < 0.04 rad per sample).
ROBOT_STAMPS = np.linspace(0.0, 2.0, 41)
#: The true clock offset d [s] of the stream data, and the camera frames: mid-segment at robot time.
TRUE_OFFSET = 0.013
SEGMENTS = np.array([3, 9, 14, 20, 26, 31, 36])
CAMERA_STAMPS = ROBOT_STAMPS[SEGMENTS] + 0.025 + TRUE_OFFSET


def _stream_data(scale: float = 1.0, seed: int = 0):
    """(robot_stamps, robot_poses, camera_stamps, cam_T_target, tcp_T_cam, base_T_target): the camera poses are
    those of the *interpolated* stream at ``camera_stamps - TRUE_OFFSET``, so the stream model is exact; their
    translations divided by ``scale``."""
    rng = np.random.default_rng(seed)
    poses = _stream_poses(ROBOT_STAMPS)
    tcp_T_cam = _pose(rng, 1.0, 0.1)
    base_T_target = _pose(rng, 1.0, 0.5)
    M = timing.interpolate(ROBOT_STAMPS, poses, CAMERA_STAMPS - TRUE_OFFSET)[0]
    cam_T_target = scale_translations(se3_inv(M @ tcp_T_cam) @ base_T_target, 1.0 / scale)
    return ROBOT_STAMPS, poses, CAMERA_STAMPS, cam_T_target, tcp_T_cam, base_T_target


def test_stream_data_stays_inside_segments() -> None:
    """The stream test data's premise: rotation steps small and every d below keeps t - d inside one segment,
    far more than DELTA (the numerical derivative's step) from a sample stamp."""
    steps = se3_inv(_stream_poses(ROBOT_STAMPS)[:-1]) @ _stream_poses(ROBOT_STAMPS)[1:]
    angles = np.array([np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(R))) for R in steps[:, :3, :3]])
    assert angles.max() < 0.04
    for d in (TRUE_OFFSET, 0.02, -0.004):
        frac = (CAMERA_STAMPS - d - ROBOT_STAMPS[SEGMENTS]) / 0.05
        assert np.all((frac > 0.05) & (frac < 0.95))


# ---------------------------------------------------------------- Jacobians


#: The points at which the Jacobians are checked: perturbations of the truth of these sizes (per coordinate,
#: [rad] and [m]), from near it to far from it (residual rotations up to ~1.5 rad: near pi the rotation log
#: amplifies the round-off of the numerical derivative, which is not the Jacobian's error).
POINTS = (0.05, 0.2, 0.4)


@pytest.mark.parametrize("metric", ["gaussian", "paper", "rms"])
@pytest.mark.parametrize("size", POINTS)
def test_station_term_with_scale_jacobians(paper, metric: str, size: float) -> None:
    term = factors.station_term(X(0), Z(0), paper.base_T_tcp, _scaled_cam(paper), metric=metric, scale_key=S(0))
    rng = np.random.default_rng(int(size * 100))
    poses = [_near(paper.tcp_T_cam, rng, size), _near(paper.base_T_target, rng, size),
             np.array([TRUE_SCALE * (1.0 + size)])]
    assert_jacobians(term, poses)


@pytest.mark.parametrize("metric", ["gaussian", "paper", "rms"])
@pytest.mark.parametrize("size", POINTS)
def test_motion_term_with_scale_jacobians(paper, metric: str, size: float) -> None:
    C = _scaled_cam(paper)
    term = factors.motion_term(X(0), factors.tcp_motion(paper.base_T_tcp[:-1], paper.base_T_tcp[1:]),
                               factors.mounted_motion(C[:-1], C[1:], "eye_in_hand"), metric, scale_key=S(0))
    rng = np.random.default_rng(int(size * 100) + 1)
    assert_jacobians(term, [_near(paper.tcp_T_cam, rng, size), np.array([TRUE_SCALE * (1.0 - size)])])


@pytest.mark.parametrize("with_scale", [False, True])
@pytest.mark.parametrize("size", (0.01, *POINTS))
def test_drift_term_jacobians(with_scale: bool, size: float) -> None:
    rng = np.random.default_rng(int(size * 100) + 2)
    zi = _pose(rng)
    term = factors.drift_term(Z(0), Z(1), steps=2.5, scale_key=S(0) if with_scale else None)
    poses = [zi, _near(zi, rng, size)] + ([np.array([0.6 + 3 * size])] if with_scale else [])
    assert_jacobians(term, poses)


@pytest.mark.parametrize("with_scale", [False, True])
@pytest.mark.parametrize("offset", [TRUE_OFFSET, 0.02, -0.004])
def test_stream_station_term_jacobians(with_scale: bool, offset: float) -> None:
    stamps, poses, camera, cam_T_target, tcp_T_cam, base_T_target = _stream_data(1.7 if with_scale else 1.0)
    rng = np.random.default_rng(int(offset * 1e3) + 7)
    term = factors.stream_station_term(X(0), Z(0), D(0), stamps, poses, camera, cam_T_target,
                                       scale_key=S(0) if with_scale else None, reference_offset=0.01)
    variables = [_near(tcp_T_cam, rng), _near(base_T_target, rng)]
    if with_scale:
        variables.append(np.array([1.6]))
    assert_jacobians(term, [*variables, np.array([offset])])


# ---------------------------------------------------------------- factors


def _consistent_problems():
    """{kind: (term, truth Values, start Values, extra factors)}: noise-free data, starts perturbed."""
    rng = np.random.default_rng(5)
    out = {}
    data = sim.simulate(11, noise_model=0)
    C = _scaled_cam(data)

    def values(items):
        v = gtsam.Values()
        for key, val in items:
            v.insert(key, gtsam.Pose3(val) if np.ndim(val) == 2 else float(val))
        return v

    station = factors.station_term(X(0), Z(0), data.base_T_tcp, C, metric="gaussian", scale_key=S(0))
    out["station+scale"] = (station, values([(X(0), data.tcp_T_cam), (Z(0), data.base_T_target), (S(0), 2.0)]),
                            values([(X(0), _near(data.tcp_T_cam, rng, 0.02)),
                                    (Z(0), _near(data.base_T_target, rng, 0.02)), (S(0), 2.2)]), [])
    A, Bm = stride_motions(data.base_T_tcp, C)
    motion = factors.motion_term(X(0), A, Bm, "gaussian", scale_key=S(0))
    out["motion+scale"] = (motion, values([(X(0), data.tcp_T_cam), (S(0), 2.0)]),
                           values([(X(0), _near(data.tcp_T_cam, rng, 0.02)), (S(0), 1.8)]), [])
    zi = _pose(rng)
    prior = gtsam.PriorFactorPose3(Z(0), gtsam.Pose3(zi), gtsam.noiseModel.Isotropic.Sigma(6, 1e-3))
    drift = factors.drift_term(Z(0), Z(1), 3.0)
    out["drift"] = (drift, values([(Z(0), zi), (Z(1), zi)]),
                    values([(Z(0), _near(zi, rng)), (Z(1), _near(zi, rng))]), [prior])
    drift_s = factors.drift_term(Z(0), Z(1), 3.0, scale_key=S(0))
    scale_prior = gtsam.PriorFactorDouble(S(0), 2.0, gtsam.noiseModel.Isotropic.Sigma(1, 1e-2))
    out["drift+scale"] = (drift_s, values([(Z(0), zi), (Z(1), zi), (S(0), 2.0)]),
                          values([(Z(0), _near(zi, rng)), (Z(1), _near(zi, rng)), (S(0), 2.1)]), [prior, scale_prior])
    for with_scale in (False, True):
        s_true = 1.7 if with_scale else 1.0
        stamps, poses, camera, cam_T_target, tcp_T_cam, base_T_target = _stream_data(s_true)
        term = factors.stream_station_term(X(0), Z(0), D(0), stamps, poses, camera, cam_T_target,
                                           scale_key=S(0) if with_scale else None)
        scale_items = [(S(0), s_true)] if with_scale else []
        start_scale = [(S(0), 1.6)] if with_scale else []
        out["stream+scale" if with_scale else "stream"] = (
            term, values([(X(0), tcp_T_cam), (Z(0), base_T_target), *scale_items, (D(0), TRUE_OFFSET)]),
            values([(X(0), _near(tcp_T_cam, rng, 0.01)), (Z(0), _near(base_T_target, rng, 0.01)), *start_scale,
                    (D(0), TRUE_OFFSET + 0.004)]), [])
    return out


PROBLEMS = _consistent_problems()


def _roles(term) -> list[str]:
    """'float' for a scale or offset key, 'pose' otherwise (from the field names, not from key_dims)."""
    role = {getattr(term, name): name for name in ("scale_key", "offset_key") if getattr(term, name, None) is not None}
    return ["float" if k in role else "pose" for k in term.keys]


@pytest.mark.parametrize("kind", list(PROBLEMS))
def test_factor_error_and_linearisation(kind: str) -> None:
    """error() = |r|^2 / 2 with a unit noise model; linearize() has one block of 6 (pose) or 1 (float) columns
    per key, equal to the term's Jacobians, and b = -r."""
    term, _, start, _ = PROBLEMS[kind]
    f = term.factor(gtsam.noiseModel.Unit.Create(term.rows))
    assert list(f.keys()) == list(term.keys)
    poses = term.poses_at(start)
    r, J = term.residual(poses, True)
    assert f.error(start) == pytest.approx(0.5 * float(np.sum(r**2)), rel=1e-12)
    lin = f.linearize(start)
    A, b = lin.jacobian()
    widths = [6 if kind_of == "pose" else 1 for kind_of in _roles(term)]
    assert A.shape == (term.rows, sum(widths))
    np.testing.assert_allclose(A, np.hstack([Jk.reshape(term.rows, -1) for Jk in J]), rtol=0, atol=1e-12)
    np.testing.assert_allclose(-b, r.reshape(-1), rtol=0, atol=1e-12)
    gradient = gtsam.GaussianFactorGraph()
    gradient.push_back(lin)
    g = gradient.gradientAtZero()  # GTSAM's own block of each key: 6 entries for a pose, 1 for a float
    assert [g.at(k).shape for k in term.keys] == [(w,) for w in widths]


@pytest.mark.parametrize("kind", list(PROBLEMS))
def test_factor_optimises_to_the_truth(kind: str) -> None:
    """LM on the factor (and a prior where the term leaves a gauge) drives a perturbed start to the noise-free
    truth: the final error is 0 (to 1e-16) and every variable is recovered."""
    term, truth, start, extra = PROBLEMS[kind]
    graph = gtsam.NonlinearFactorGraph()
    graph.add(term.factor(gtsam.noiseModel.Unit.Create(term.rows)))
    for f in extra:
        graph.add(f)
    assert graph.error(start) > 1e-6
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-20)
    result = gtsam.LevenbergMarquardtOptimizer(graph, start, params).optimize()
    assert graph.error(result) < 1e-16
    for key, dim in zip(term.keys, term.key_dims):
        if dim == 1:
            assert result.atDouble(key) == pytest.approx(truth.atDouble(key), abs=1e-7)
        else:
            np.testing.assert_allclose(result.atPose3(key).matrix(), truth.atPose3(key).matrix(), atol=1e-7)


# ---------------------------------------------------------------- keys and values


def _terms():
    """One term of each kind with its float keys: {name: term}."""
    stamps, poses, camera, cam_T_target, _, _ = _stream_data()
    B = _stream_poses(np.array([0.1, 0.5, 0.9]))
    C = se3_inv(B)
    return {
        "station": factors.station_term(X(0), Z(0), B, C, metric="gaussian"),
        "station+scale": factors.station_term(X(0), Z(0), B, C, metric="gaussian", scale_key=S(0)),
        "motion+scale": factors.motion_term(X(0), B, C, "gaussian", scale_key=S(0)),
        "drift": factors.drift_term(Z(0), Z(1)),
        "drift+scale": factors.drift_term(Z(0), Z(1), scale_key=S(0)),
        "stream": factors.stream_station_term(X(0), Z(0), D(0), stamps, poses, camera, cam_T_target),
        "stream+scale": factors.stream_station_term(X(0), Z(0), D(0), stamps, poses, camera, cam_T_target,
                                                    scale_key=S(0)),
    }


def test_keys_and_key_dims() -> None:
    terms = _terms()
    expected = {
        "station": ((X(0), Z(0)), (6, 6)),
        "station+scale": ((X(0), Z(0), S(0)), (6, 6, 1)),
        "motion+scale": ((X(0), S(0)), (6, 1)),
        "drift": ((Z(0), Z(1)), (6, 6)),
        "drift+scale": ((Z(0), Z(1), S(0)), (6, 6, 1)),
        "stream": ((X(0), Z(0), D(0)), (6, 6, 1)),
        "stream+scale": ((X(0), Z(0), S(0), D(0)), (6, 6, 1, 1)),
    }
    for name, term in terms.items():
        assert (term.keys, term.key_dims) == expected[name], name
    assert isinstance(terms["drift"], DriftTerm) and isinstance(terms["stream"], StreamStationTerm)
    assert isinstance(terms["station+scale"], StationTerm) and isinstance(terms["motion+scale"], MotionTerm)


def _full_values(term, skip: int | None = None, pose_at: int | None = None, float_at: int | None = None):
    """Values for ``term``: Pose3 at pose keys and 1.5 at float keys; key ``skip`` left out; a Pose3 put at
    the float key ``pose_at`` / a float at the pose key ``float_at``."""
    v = gtsam.Values()
    for key, dim in zip(term.keys, term.key_dims):
        if key == skip:
            continue
        as_pose = (dim == 6 and key != float_at) or key == pose_at
        v.insert(key, gtsam.Pose3() if as_pose else 1.5)
    return v


@pytest.mark.parametrize("name, key, role", [
    ("station+scale", S(0), "scale_key"), ("motion+scale", S(0), "scale_key"), ("drift+scale", S(0), "scale_key"),
    ("stream", D(0), "offset_key"), ("stream+scale", S(0), "scale_key"), ("stream+scale", D(0), "offset_key"),
])
def test_poses_at_names_the_float_key(name: str, key: int, role: str) -> None:
    """A Pose3 where a float belongs, or no value at all: the error names the key's role."""
    term = _terms()[name]
    read = term.poses_at(_full_values(term))
    assert [np.shape(p) for p in read] == [(4, 4) if d == 6 else (1,) for d in term.key_dims]
    assert all(float(p[0]) == 1.5 for p, d in zip(read, term.key_dims) if d == 1)
    with pytest.raises(ArgumentTypeError, match=role):
        term.poses_at(_full_values(term, pose_at=key))
    with pytest.raises(ValueError, match=f"no value for {role}"):
        term.poses_at(_full_values(term, skip=key))


@pytest.mark.parametrize("name, key, role", [
    ("drift+scale", Z(1), "robot_world_j_key"), ("drift", Z(0), "robot_world_i_key"),
    ("stream+scale", X(0), "hand_eye_key"), ("station+scale", Z(0), "robot_world_key"),
])
def test_poses_at_names_the_pose_key(name: str, key: int, role: str) -> None:
    term = _terms()[name]
    with pytest.raises(ArgumentTypeError, match=role):
        term.poses_at(_full_values(term, float_at=key))
    with pytest.raises(ValueError, match=f"no value for {role}"):
        term.poses_at(_full_values(term, skip=key))


# ---------------------------------------------------------------- refusals, split and select


def test_stream_station_term_refusals() -> None:
    stamps, poses, camera, cam_T_target, _, _ = _stream_data()
    mounted = se3_inv(cam_T_target)
    with pytest.raises(ValueError, match="metric='gaussian'"):
        StreamStationTerm(X(0), Z(0), D(0), stamps, poses, camera, mounted, metric="paper")
    for bad in (stamps[::-1], np.r_[stamps[:5], stamps[4], stamps[6:]]):  # decreasing; a repeated stamp
        with pytest.raises(ValueError, match="robot_stamps"):
            factors.stream_station_term(X(0), Z(0), D(0), bad, poses, camera, cam_T_target)
    with pytest.raises(ValueError, match="robot_poses has 40 poses for 41 robot_stamps"):
        StreamStationTerm(X(0), Z(0), D(0), stamps, poses[:-1], camera, mounted)
    with pytest.raises(ValueError, match="camera_stamps must be 7 finite stamps"):
        StreamStationTerm(X(0), Z(0), D(0), stamps, poses, camera[:-1], mounted)
    with pytest.raises(ValueError, match="camera_stamps"):
        StreamStationTerm(X(0), Z(0), D(0), stamps, poses, np.r_[camera[:-1], np.nan], mounted)
    with pytest.raises(ValueError, match="reference_offset"):
        StreamStationTerm(X(0), Z(0), D(0), stamps, poses, camera, mounted, reference_offset=np.inf)
    with pytest.raises(ValueError, match="differ|distinct|same key"):
        StreamStationTerm(X(0), Z(0), X(0), stamps, poses, camera, mounted)


@pytest.mark.parametrize("steps", [0, 0.0, -1.0, np.nan, np.inf, True, "2"])
def test_drift_term_refuses_bad_steps(steps) -> None:
    with pytest.raises(ValueError, match="steps must be a positive number"):
        DriftTerm(Z(0), Z(1), steps)


def test_drift_term_refusals_and_parts() -> None:
    with pytest.raises(ValueError, match="metric='gaussian'"):
        DriftTerm(Z(0), Z(1), 1.0, metric="paper")
    with pytest.raises(ValueError):
        DriftTerm(Z(0), Z(0), 1.0)  # one key twice
    term = DriftTerm(Z(0), Z(1), 4)
    assert term.steps == 4.0 and isinstance(term.steps, float)
    assert term.size == 1 and term.rows == 6 and term.split() == [term] and term.select(np.array([True])) is term
    with pytest.raises(ValueError, match="mask must be"):
        term.select(np.array([False]))
    with pytest.raises(ValueError, match="mask must be"):
        term.select(np.array([True, True]))


def test_stream_split_and_select_keep_camera_stamps_aligned() -> None:
    """Every part holds its station's camera stamp and pose, and gives that station's rows of the residual."""
    stamps, poses, camera, cam_T_target, tcp_T_cam, base_T_target = _stream_data(1.7)
    term = factors.stream_station_term(X(0), Z(0), D(0), stamps, poses, camera, cam_T_target, scale_key=S(0))
    rng = np.random.default_rng(9)
    at = [_near(tcp_T_cam, rng), _near(base_T_target, rng), np.array([1.6]), np.array([0.017])]
    r = term.residual(at, False)[0]
    parts = term.split()
    assert len(parts) == term.size == len(camera)
    for k, part in enumerate(parts):
        assert part.size == 1 and part.camera_stamps.tolist() == [camera[k]]
        np.testing.assert_array_equal(part.fixed_T_mounted[0], term.fixed_T_mounted[k])
        # The station residual's stacked products round by the batch's size (one station vs all: 1e-17 apart);
        # another station's rows would differ by the residual itself (1e-3 and more).
        np.testing.assert_allclose(part.residual(at, False)[0][0], r[k], rtol=0, atol=1e-12)
        np.testing.assert_array_equal(part.robot_stamps, stamps)  # every part keeps the whole stream
        assert part.robot_poses.shape == poses.shape
    mask = np.array([True, False, True, True, False, False, True])
    chosen = term.select(mask)
    np.testing.assert_array_equal(chosen.camera_stamps, camera[mask])
    np.testing.assert_array_equal(chosen.residual(at, False)[0], r[mask])
    np.testing.assert_array_equal(chosen.base_T_tcp, term.base_T_tcp[mask])
    with pytest.raises(ValueError, match="mask"):
        term.select(np.zeros(7, dtype=bool))


# ---------------------------------------------------------------- at the truth of simulated recordings


@pytest.mark.parametrize("metric", ["gaussian", "paper", "rms"])
def test_scaled_stations_and_motions_vanish_at_the_truth(metric: str) -> None:
    """A noise-free recording in camera units (scale 2): stations and motions are exact at the true hand-eye,
    robot-world and scale (robot 300 Hz, a multiple of the camera's 30 Hz: stations() interpolates nothing),
    and not at a scale 0.1 % off (measured >= 3.8e-4 (stations) and >= 7e-6 (motions): far above 1e-9)."""
    rec = simulate_recording(3, duration=2.0, robot_rate=300.0, scale=TRUE_SCALE)
    B, C = rec.stations()
    np.testing.assert_allclose(B, rec.base_T_tcp_at_camera, rtol=0, atol=1e-12)
    station = factors.station_term(X(0), Z(0), B, C, metric=metric, scale_key=S(0))
    A, Bm = stride_motions(B, C)
    motion = factors.motion_term(X(0), A, Bm, metric, scale_key=S(0))
    for s, zero in ((TRUE_SCALE, True), (TRUE_SCALE * 1.001, False)):
        r_station = station.residual([rec.tcp_T_cam, rec.base_T_target, np.array([s])], False)[0]
        r_motion = motion.residual([rec.tcp_T_cam, np.array([s])], False)[0]
        assert (np.abs(r_station).max() < 1e-9) == zero and (np.abs(r_motion).max() < 1e-9) == zero
        if not zero:
            assert np.abs(r_station).max() > 1e-4 and np.abs(r_motion).max() > 1e-6


@pytest.mark.parametrize("scale", [1.0, TRUE_SCALE])
def test_drift_model_at_the_true_track(scale: float) -> None:
    """A drifting VO map (1.5 mm and 1 mrad per frame and axis, noise-free): every station closes at its own
    true ``base_T_world[i]``; each link's residual is the walk's step ``[Log(R_i^T R_j); R_i^T (t_j - t_i)]``
    (translation in camera units with a scale key), and the links vanish on a recording without drift."""
    rec = simulate_recording(4, duration=2.0, robot_rate=300.0, scale=scale, drift_tra=1.5e-3, drift_rot=1e-3)
    B, C = rec.stations()
    W = rec.base_T_world
    s_key = S(0) if scale != 1.0 else None
    s_val = [np.array([scale])] if s_key is not None else []
    for i in range(rec.n):
        term = factors.station_term(X(0), Z(i), B[i], C[i], metric="gaussian", scale_key=s_key)
        assert np.abs(term.residual([rec.tcp_T_cam, W[i], *s_val], False)[0]).max() < 1e-9
    steps = []
    for i in range(rec.n - 1):
        link = factors.drift_term(Z(i), Z(i + 1), scale_key=s_key)
        r = link.residual([W[i], W[i + 1], *s_val], False)[0][0]
        E = se3_inv(W[i]) @ W[i + 1]
        np.testing.assert_allclose(r[:3], gtsam.Rot3.Logmap(gtsam.Rot3(E[:3, :3])), rtol=0, atol=1e-12)
        np.testing.assert_allclose(r[3:], E[:3, 3] / scale, rtol=0, atol=1e-12)
        steps.append(r[3:] * scale)
    # 60 links x 3 axes of N(0, (1.5 mm)^2): the sample std has a relative sigma of 1/sqrt(360) = 5.3 %; +-20 %
    # is 3.8 sigma (measured 1.508 mm).
    assert np.std(steps) == pytest.approx(1.5e-3, rel=0.2)
    still = simulate_recording(4, duration=2.0, robot_rate=300.0, scale=scale)
    link = factors.drift_term(Z(0), Z(1), scale_key=s_key)
    for i in range(still.n - 1):
        assert np.abs(link.residual([still.base_T_world[i], still.base_T_world[i + 1], *s_val], False)[0]).max() == 0


def test_stream_term_at_the_true_offset() -> None:
    """A noise-free recording whose camera clock is 50 ms ahead, no jitter: at the true offset the residuals
    are the interpolation's error alone: exactly 0 for the frames on a robot sample (every third at 500 Hz),
    at most 1.7e-6 rad / 5.5e-7 m measured at 500 Hz (bounds 5e-6 rad, 2e-6 m), falling as the square of the
    robot's period (measured 200 -> 500 Hz: 6.25 = 2.5^2); 1 ms off, they are ~1e-3 rad."""
    worst = {}
    for rate in (200.0, 500.0):
        rec = simulate_recording(3, duration=2.0, robot_rate=rate, time_offset=0.05)
        term = factors.stream_station_term(X(0), Z(0), D(0), rec.robot_stamps, rec.base_T_tcp, rec.camera_stamps,
                                           rec.cam_T_target)
        r = term.residual([rec.tcp_T_cam, rec.base_T_target, np.array([0.05])], False)[0]
        worst[rate] = np.abs(r[:, :3]).max(), np.abs(r[:, 3:]).max()
        if rate == 500.0:
            on_sample = rec.frame_indices % 3 == 0  # k / 30 s = (50 k / 3) / 500 s
            assert on_sample.sum() == 21 and np.abs(r[on_sample]).max() < 1e-9
            assert worst[rate][0] < 5e-6 and worst[rate][1] < 2e-6
            late = term.residual([rec.tcp_T_cam, rec.base_T_target, np.array([0.051])], False)[0]
            assert np.abs(late[:, :3]).max() > 100 * worst[rate][0]
    ratio = np.array(worst[200.0]) / np.array(worst[500.0])
    assert np.all((ratio > 5.0) & (ratio < 7.5))


def test_stream_term_with_the_offset_held() -> None:
    """offset_key None: d is held at reference_offset; the residual is that of the free-offset term at that
    d, the keys leave the offset out, and time_jacobian is the free term's offset Jacobian."""
    stamps, poses, camera, cam_T_target, tcp_T_cam, base_T_target = _stream_data()
    mounted = se3_inv(cam_T_target)
    free = StreamStationTerm(X(0), Z(0), D(0), stamps, poses, camera, mounted, reference_offset=TRUE_OFFSET)
    held = StreamStationTerm(X(0), Z(0), None, stamps, poses, camera, mounted, reference_offset=TRUE_OFFSET + 2e-3)
    assert held.keys == (X(0), Z(0)) and held.key_dims == (6, 6)
    X_ = tcp_T_cam @ gtsam.Pose3.Expmap(np.full(6, 1e-3)).matrix()
    r_free, H_free = free.residual([X_, base_T_target, np.array([TRUE_OFFSET + 2e-3])], True)
    r_held, H_held = held.residual([X_, base_T_target], True)
    np.testing.assert_allclose(r_held, r_free, atol=1e-15)
    assert len(H_held) == 2
    for a, b in zip(H_held, H_free[:2]):
        np.testing.assert_allclose(a, b, atol=1e-15)
    np.testing.assert_allclose(held.time_jacobian([X_, base_T_target]), H_free[2], atol=1e-15)


# ---------------------------------------------------------------- a drift model's batches


def assert_many_key_jacobians(term, poses: list[np.ndarray]) -> None:
    """Every key's Jacobian of ``term.residual`` equals central differences of the residual along GTSAM's right
    tangent (numericalDerivative takes at most 6 arguments: these terms have more keys); the compact Jacobians
    are those of each station's own keys, to the bit."""
    r, J = term.residual(poses, True)
    np.testing.assert_array_equal(r, term.residual(poses, False)[0])
    assert J is not None and len(J) == len(term.keys)
    for k, (Jk, d) in enumerate(zip(J, term.key_dims)):
        assert Jk.shape == (term.size, 6, d)
        numeric = np.zeros((r.size, d))
        for j in range(d):
            plus, minus = list(poses), list(poses)
            if d == 6:
                step = np.zeros(6)
                step[j] = DELTA
                plus[k] = poses[k] @ gtsam.Pose3.Expmap(step).matrix()
                minus[k] = poses[k] @ gtsam.Pose3.Expmap(-step).matrix()
            else:
                plus[k], minus[k] = poses[k] + DELTA, poses[k] - DELTA
            numeric[:, j] = (term.residual(plus, False)[0] - term.residual(minus, False)[0]).reshape(-1) / (2 * DELTA)
        np.testing.assert_allclose(Jk.reshape(-1, d), numeric, atol=JACOBIAN_ATOL, rtol=0,
                                   err_msg=f"{type(term).__name__}: Jacobian of key {k}")
    r_c, J_c = term.evaluate_compact(poses)
    np.testing.assert_array_equal(r_c, r)
    position = {key: i for i, key in enumerate(term.keys)}
    for role, (Jr, keys) in enumerate(zip(J_c, term.station_keys().T)):
        assert Jr.shape == (term.size, 6, term.role_dims()[role])
        for i, key in enumerate(keys):
            np.testing.assert_array_equal(Jr[i], J[position[int(key)]][i])


def _drift_stations(n: int, seed: int, with_scale: bool):
    """n consistent stations on their own robot-world poses (each a random pose), and values near the truth."""
    rng = np.random.default_rng(seed)
    X_true, Z_true = _pose(rng, 1.0, 0.1), [_pose(rng) for _ in range(n)]
    B = np.array([_pose(rng) for _ in range(n)])
    s = 1.7 if with_scale else 1.0
    F = scale_translations(np.array([se3_inv(Z_true[i]) @ B[i] @ X_true for i in range(n)]), 1.0 / s)
    stations = factors.station_term(X(0), Z(100), B, se3_inv(F), metric="gaussian",
                                    scale_key=S(0) if with_scale else None)
    poses = [_near(X_true, rng)] + [_near(z, rng) for z in Z_true] + ([np.array([1.6])] if with_scale else [])
    return stations, poses


@pytest.mark.parametrize("with_scale", [False, True])
def test_drift_station_term_jacobians(with_scale: bool) -> None:
    stations, poses = _drift_stations(4, 3, with_scale)
    term = DriftStationTerm(stations, tuple(Z(i) for i in range(4)))
    assert term.keys == (X(0), *(Z(i) for i in range(4)), *((S(0),) if with_scale else ()))
    assert term.size == 4 and term.rows == 24
    assert_many_key_jacobians(term, poses)


def test_drift_station_term_of_a_stream_jacobians() -> None:
    stamps, poses, camera, cam_T_target, tcp_T_cam, base_T_target = _stream_data(1.7)
    stream = factors.stream_station_term(X(0), Z(100), D(0), stamps, poses, camera, cam_T_target, scale_key=S(0))
    term = DriftStationTerm(stream, tuple(Z(i) for i in range(stream.size)))
    rng = np.random.default_rng(4)
    at = [_near(tcp_T_cam, rng)] + [_near(base_T_target, rng) for _ in range(stream.size)]
    assert_many_key_jacobians(term, [*at, np.array([1.6]), np.array([0.012])])


@pytest.mark.parametrize("with_scale", [False, True])
def test_drift_chain_term_jacobians_and_links(with_scale: bool) -> None:
    """The chain's link i is the DriftTerm between its keys i and i + 1 (to rounding: numpy's products of a
    stack and of one matrix may differ in the last bit)."""
    rng = np.random.default_rng(5)
    track = [_pose(rng)]
    for _ in range(4):
        track.append(_near(track[-1], rng, 0.05))
    scale = [np.array([1.3])] if with_scale else []
    s_key = S(0) if with_scale else None
    chain = DriftChainTerm(tuple(Z(i) for i in range(5)), np.array([1.0, 2.0, 0.5, 3.0]), scale_key=s_key)
    assert chain.size == 4 and chain.keys[:5] == tuple(Z(i) for i in range(5))
    assert_many_key_jacobians(chain, track + scale)
    r = chain.residual(track + scale, False)[0]
    for i in range(4):
        link = DriftTerm(Z(i), Z(i + 1), chain.steps[i], scale_key=s_key)
        np.testing.assert_allclose(link.residual([track[i], track[i + 1], *scale], False)[0][0], r[i], rtol=0,
                                   atol=1e-15)


def test_drift_terms_batches_share_one_evaluation() -> None:
    """drift_terms() cuts 19 stations into batches of 8 (8, 8, 3) and the 18 links alike, link batch c ending on
    the first key of station batch c + 1; a factor of a batch gives its own residuals and Jacobians, taken from
    one evaluation of every station (the first factor evaluated at a point evaluates all)."""
    stations, poses = _drift_stations(19, 6, True)
    keys = [Z(i) for i in range(19)]
    station_terms, link_terms = drift_terms(stations, keys, np.ones(18), S(0), batch=8)
    assert [t.size for t in station_terms] == [8, 8, 3] and [t.size for t in link_terms] == [8, 8, 2]
    assert link_terms[0].robot_world_keys[-1] == station_terms[1].robot_world_keys[0]
    values = gtsam.Values()
    values.insert(X(0), gtsam.Pose3(poses[0]))
    values.insert(S(0), float(poses[-1][0]))
    track = [_near(poses[1], np.random.default_rng(i), 0.01) for i in range(19)]
    for key, pose in zip(keys, track):
        values.insert(key, gtsam.Pose3(pose))
    parent = station_terms[0].parent
    assert parent is not None and all(t.parent is parent for t in station_terms)
    for term in [*station_terms, *link_terms]:
        factor = term.factor(gtsam.noiseModel.Unit.Create(term.rows))
        own = DriftStationTerm(term.stations, term.robot_world_keys) if isinstance(term, DriftStationTerm) else \
            DriftChainTerm(term.robot_world_keys, term.steps, scale_key=S(0))
        at = own.poses_at(values)
        r, J = own.residual(at, True)
        A, b = factor.linearize(values).jacobian()
        np.testing.assert_allclose(-b, r.reshape(-1), rtol=0, atol=1e-14)
        np.testing.assert_allclose(A, np.hstack([Jk.reshape(term.rows, -1) for Jk in J]), rtol=0, atol=1e-13)
    assert len(parent.__dict__["_full"]) == 1  # the stations' batches were all served by one evaluation
    with pytest.raises(ValueError, match="one robot-world key per station"):
        DriftStationTerm(stations, tuple(keys[:5]))
    with pytest.raises(ValueError, match="same key"):
        DriftChainTerm((Z(0), Z(1), Z(0)), np.ones(2))
    with pytest.raises(ValueError, match="positive"):
        DriftChainTerm((Z(0), Z(1)), np.zeros(1))
