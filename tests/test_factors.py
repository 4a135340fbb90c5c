"""The CustomFactor factories: the whitened norm is the paper's cost, Jacobians, keys, shape guards."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import C, W, X

import gtsam_handeye as ghe
from gtsam_handeye.factors import factories as factors
from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import se3_inv, to_pose3
from gtsam_handeye.paper import simulation as sim
from helpers import perturbed_values

SIGMA_ROT, SIGMA_TRA = 0.003, 0.0008


@pytest.fixture(scope="module")
def data():
    return sim.simulate(11, noise_model=1)


def _values(data, perturb: float = 0.0) -> gtsam.Values:
    return perturbed_values({X(1): data.tcp_T_cam, W(2): data.base_T_target}, perturb, seed=0)


@pytest.mark.parametrize("setup", factors.SETUPS)
def test_whitened_norm_equals_the_papers_cost(data, setup: str) -> None:
    """2 * factor.error == theta^2/sigma_rot^2 + O_tra^2/sigma_tra^2, for one station and for a batch."""
    noise = ghe.metric_noise_model(SIGMA_ROT, SIGMA_TRA)
    cam_T_target = data.cam_T_target if setup == "eye_in_hand" else se3_inv(data.cam_T_target)
    v = _values(data, 0.01)
    total = 0.0
    for i in range(data.n):
        f = ghe.station_factor(X(1), W(2), data.base_T_tcp[i], cam_T_target[i], noise, setup)
        P = residuals.predict_base_T_tcp(v.atPose3(X(1)).matrix(), v.atPose3(W(2)).matrix(),
                                         factors.fixed_T_mounted(cam_T_target[i], setup)[0])
        theta, o_tra = residuals.metric_errors(P, data.base_T_tcp[i])
        paper = theta**2 / SIGMA_ROT**2 + o_tra**2 / SIGMA_TRA**2
        assert 2 * f.error(v) == pytest.approx(paper, rel=1e-12)
        total += paper
    batch = ghe.station_factor(X(1), W(2), data.base_T_tcp, cam_T_target,
                               ghe.metric_noise_model(SIGMA_ROT, SIGMA_TRA, n=data.n), setup)
    assert 2 * batch.error(v) == pytest.approx(total, rel=1e-12)


def test_factor_jacobians_match_numerical_linearisation(data) -> None:
    """The linearised factor's Jacobian equals a numerical derivative of its whitened error vector."""
    from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22

    noise = ghe.metric_noise_model(SIGMA_ROT, SIGMA_TRA)
    f = ghe.station_factor(X(1), W(2), data.base_T_tcp[3], data.cam_T_target[3], noise)
    v = _values(data, 0.01)
    A, b = f.linearize(v).jacobian()

    def whitened(x: gtsam.Pose3, z: gtsam.Pose3) -> np.ndarray:
        vv = gtsam.Values()
        vv.insert(X(1), x)
        vv.insert(W(2), z)
        return f.whitenedError(vv)

    x, z = v.atPose3(X(1)), v.atPose3(W(2))
    numeric = np.hstack((numericalDerivative21(whitened, x, z, 1e-7), numericalDerivative22(whitened, x, z, 1e-7)))
    # Whitened rows are O(1/sigma) ~ 1e3 larger than the raw ones: tolerance scaled accordingly.
    np.testing.assert_allclose(A, numeric, atol=1e-3)
    np.testing.assert_allclose(-b, f.whitenedError(v), atol=1e-9)


def test_motion_and_camera_factors_linearise(data) -> None:
    """Every factory builds a factor on the user's keys that linearises to the right shapes."""
    noise = ghe.metric_noise_model(SIGMA_ROT, SIGMA_TRA)
    A = ghe.tcp_motion(data.base_T_tcp[0], data.base_T_tcp[1])
    Bm = ghe.mounted_motion(data.cam_T_target[0], data.cam_T_target[1], "eye_in_hand")
    v = _values(data, 0.01)
    v.insert(C(0), to_pose3(data.target_T_cam[0]))
    v.insert(C(1), to_pose3(data.target_T_cam[1]))
    built = [
        (ghe.motion_factor(X(1), A, Bm, noise), [X(1)]),
        (ghe.motion_camera_factor(X(1), C(0), C(1), A, noise), [X(1), C(0), C(1)]),
        (ghe.station_camera_factor(X(1), W(2), C(0), data.base_T_tcp[0], noise), [X(1), W(2), C(0)]),
    ]
    for f, keys in built:
        assert list(f.keys()) == keys
        A_lin, _ = f.linearize(v).jacobian()
        assert A_lin.shape == (9, 6 * len(keys)) and np.all(np.isfinite(A_lin))
    # The camera-variable station factor equals the fixed-measurement one at the measured camera pose.
    fixed = ghe.station_factor(X(1), W(2), data.base_T_tcp[0], data.cam_T_target[0], noise)
    assert built[2][0].error(v) == pytest.approx(fixed.error(v), rel=1e-12)
    motion_fixed = built[0][0].error(v)
    assert built[1][0].error(v) == pytest.approx(motion_fixed, rel=1e-10)


def test_wrong_shaped_jacobian_raises_instead_of_segfaulting(data, monkeypatch) -> None:
    """A residual returning a wrong-shaped Jacobian is stopped in Python, before GTSAM sees it."""
    good = ghe.StationTerm.residual

    def bad(term, poses, jac):
        r, H = good(term, poses, jac)
        return r, ([h[..., :5] for h in H] if jac else None)

    monkeypatch.setattr(ghe.StationTerm, "residual", bad)
    f = ghe.station_factor(X(1), W(2), data.base_T_tcp[0], data.cam_T_target[0], ghe.metric_noise_model(1e-3, 1e-3))
    graph = gtsam.NonlinearFactorGraph()
    graph.add(f)
    with pytest.raises(RuntimeError, match="Jacobian 0 has shape"):
        graph.linearize(_values(data))


def test_noise_model_rows_must_match_batch(data) -> None:
    with pytest.raises(ValueError, match="needs 162"):
        ghe.station_factor(X(1), W(2), data.base_T_tcp, data.cam_T_target, ghe.metric_noise_model(1e-3, 1e-3))


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_noise_model_rejects_bad_sigmas(bad: float) -> None:
    with pytest.raises(ValueError, match="sigma_rot"):
        ghe.metric_noise_model(bad, 1e-3)


def test_robust_noise_model() -> None:
    assert isinstance(ghe.metric_noise_model(1e-3, 1e-3, "huber"), gtsam.noiseModel.Robust)
    assert isinstance(ghe.metric_noise_model(1e-3, 1e-3, gtsam.noiseModel.mEstimator.Cauchy.Create(1.0)),
                      gtsam.noiseModel.Robust)
    with pytest.raises(ValueError, match="robust"):
        ghe.metric_noise_model(1e-3, 1e-3, "tukey-ish")
    with pytest.raises(ValueError, match="one factor per station"):
        ghe.metric_noise_model(1e-3, 1e-3, "huber", n=3)


def test_measurements_are_copied_and_read_only(data) -> None:
    B = data.base_T_tcp.copy()
    term = ghe.station_term(X(1), W(2), B, data.cam_T_target)
    B[0, 0, 3] += 1.0  # the caller changes its array afterwards: the term must not see it
    assert term.base_T_tcp[0, 0, 3] == data.base_T_tcp[0, 0, 3]
    with pytest.raises(ValueError):
        term.base_T_tcp[0, 0, 3] = 0.0


def test_motion_pairs() -> None:
    assert ghe.motion_pairs(4) == [(0, 1), (1, 2), (2, 3)]
    assert len(ghe.motion_pairs(5, "all")) == 10
    assert ghe.motion_pairs(3, [(0, 2)]) == [(0, 2)]
    with pytest.raises(ValueError, match="distinct stations"):
        ghe.motion_pairs(3, [(0, 3)])


def test_terms_are_typed_and_compare_by_identity(data) -> None:
    term = ghe.station_term(X(1), W(2), data.base_T_tcp, data.cam_T_target)
    assert isinstance(term, ghe.StationTerm) and term.keys == (X(1), W(2)) and term.size == 18
    twin = ghe.station_term(X(1), W(2), data.base_T_tcp, data.cam_T_target)
    assert term == term and term != twin  # noqa: PLR0124 - and len({term, twin}) == 2  # neither == nor hash() raises
    parts = term.split()
    assert [p.size for p in parts] == [1] * 18 and all(isinstance(p, ghe.StationTerm) for p in parts)
    np.testing.assert_array_equal(parts[4].base_T_tcp[0], data.base_T_tcp[4])


def test_term_batches_must_have_equal_lengths(data) -> None:
    with pytest.raises(ValueError, match="same number of poses"):
        ghe.station_term(X(1), W(2), data.base_T_tcp, data.cam_T_target[:17])
    with pytest.raises(ValueError, match="holds one station"):
        ghe.station_camera_term(X(1), W(2), X(3), data.base_T_tcp[:2])


def test_gaussian_station_errors_are_remembered_at_the_last_point_only(data) -> None:
    """A "gaussian" StationTerm keeps its errors at the last values: equal to a fresh evaluation, a copy each
    time (the caller may modify it), recomputed at other values, and left out of its pickles."""
    import pickle

    from gtsam_handeye.factors.terms import StationTerm

    term = StationTerm(X(1), W(2), data.base_T_tcp, factors.fixed_T_mounted(data.cam_T_target, "eye_in_hand"),
                       "gaussian")
    v, w = _values(data, 0.01), _values(data, 0.02)
    first = term.errors(v)
    first[:] = 0.0
    again = term.errors(v)
    fresh = residuals.metric_errors(*term.predicted_and_measured(v))
    np.testing.assert_allclose(again, fresh, rtol=1e-12, atol=1e-15)
    assert not np.array_equal(term.errors(w), again)
    np.testing.assert_array_equal(term.errors(v), again)
    assert "_errors" not in pickle.loads(pickle.dumps(term)).__dict__
