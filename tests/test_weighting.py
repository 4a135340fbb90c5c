"""The owner of the hand-eye factors: automatic weighting, other factors untouched, ISAM2, robust kernels."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import H, L, W

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference
from gtsam_handeye.paper import simulation as sim
from helpers import perturbed_values


@pytest.fixture(scope="module")
def data():
    return sim.simulate(21, noise_model=1)


def _initial(data, perturb: float = 0.02) -> gtsam.Values:
    return perturbed_values({H(0): data.tcp_T_cam, W(0): data.base_T_target}, perturb, seed=1)


def _user_graph() -> tuple[gtsam.NonlinearFactorGraph, list]:
    """A user's graph with its own keys and factors: a prior on the robot-world and a landmark chain."""
    graph = gtsam.NonlinearFactorGraph()
    own = [
        gtsam.PriorFactorPose3(L(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)),
        gtsam.BetweenFactorPose3(L(0), L(1), gtsam.Pose3(gtsam.Rot3.Rz(0.2), np.array([1.0, 0, 0])),
                                 gtsam.noiseModel.Isotropic.Sigma(6, 0.05)),
    ]
    for f in own:
        graph.add(f)
    return graph, own


def test_weighting_settles_on_the_residual_rms(data) -> None:
    """After the automatic weighting, the sigmas are the RMS of theta and O_tra at the solution (Sec. III-D)."""
    owner = ghe.AutoWeighting([ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)])
    graph = gtsam.NonlinearFactorGraph()
    owner.add_to(graph)
    values = owner.optimize(graph, _initial(data))
    e = owner.errors(values)
    rms = np.sqrt(np.mean(e**2, axis=0))
    last = owner.history[-1]
    assert owner.converged
    # The last solve used sigmas that equal the RMS at its own solution to the 1e-3 settling tolerance.
    assert last.sigma_rot == pytest.approx(rms[0], rel=2e-3)
    assert last.sigma_tra == pytest.approx(rms[1], rel=2e-3)
    # ...and therefore the paper's cost is n (each term contributes 1 per station on average) there.
    assert last.cost == pytest.approx(2 * data.n, rel=5e-3)
    assert 2 <= len(owner.history) <= 8
    # Ratios recorded per round; the paper reports about three rounds (Fig. 2).
    assert all(r.ratio == pytest.approx(r.sigma_tra / r.sigma_rot) for r in owner.history)


def test_fixed_sigmas_are_kept(data) -> None:
    owner = ghe.AutoWeighting([ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)],
                               sigmas=(0.002, 0.0005), fixed=True)
    graph = gtsam.NonlinearFactorGraph()
    owner.add_to(graph)
    owner.optimize(graph, _initial(data))
    assert len(owner.history) == 1 and owner.sigmas == (0.002, 0.0005)


def test_reweighting_never_touches_other_factors(data) -> None:
    graph, own = _user_graph()
    owner = ghe.AutoWeighting([ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)])
    indices = owner.add_to(graph)
    assert indices == [2]
    initial = _initial(data)
    initial.insert(L(0), gtsam.Pose3())
    initial.insert(L(1), gtsam.Pose3())
    before = [graph.at(i).error(initial) for i in range(2)]
    values = owner.optimize(graph, initial)
    assert graph.size() == 3
    for i, f in enumerate(own):
        assert graph.at(i).equals(f, 0.0)  # the very same factor, same noise
        assert graph.at(i).error(initial) == before[i]
    # The user's own variables were solved too, in the same graph.
    assert values.atPose3(L(1)).equals(gtsam.Pose3(gtsam.Rot3.Rz(0.2), np.array([1.0, 0, 0])), 1e-6)


def test_detects_a_reordered_graph(data) -> None:
    owner = ghe.AutoWeighting([ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)])
    graph = gtsam.NonlinearFactorGraph()
    owner.add_to(graph)
    other = gtsam.NonlinearFactorGraph()
    other.add(gtsam.PriorFactorPose3(L(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    with pytest.raises(RuntimeError, match="add_to"):
        owner.replace_in(other)


def test_isam2_gives_the_batch_answer(data) -> None:
    """Re-weighting inside ISAM2 (removeFactorIndices) reaches the batch LM solution."""
    terms = [ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)]
    batch_owner = ghe.AutoWeighting(terms)
    graph, _ = _user_graph()
    batch_owner.add_to(graph)
    initial = _initial(data)
    initial.insert(L(0), gtsam.Pose3())
    initial.insert(L(1), gtsam.Pose3())
    batch = batch_owner.optimize(graph, initial, rtol=1e-6)

    params = gtsam.ISAM2Params()
    params.setRelinearizeThreshold(0.0)
    params.relinearizeSkip = 1
    isam = gtsam.ISAM2(params)
    first = batch_owner.history[0]
    owner = ghe.AutoWeighting(terms, sigmas=(first.sigma_rot, first.sigma_tra))
    other, _ = _user_graph()
    owner.update_isam2(isam, initial, other)
    for _ in range(30):
        isam.update()
    for _ in range(12):
        owner.reweight_isam2(isam, relinearize_steps=30)
    est = isam.calculateEstimate()
    dr, dt = pose_difference(est.atPose3(H(0)), batch.atPose3(H(0)))
    # Agreement to 1e-8 rad / 1e-9 m: far below the calibration's own uncertainty (~1e-4 rad / 1e-4 m).
    assert dr < 1e-8 and dt < 1e-9
    assert owner.sigmas == pytest.approx(batch_owner.sigmas, rel=1e-5)
    assert isam.getFactorsUnsafe().size() >= 3  # the removed factors leave empty slots, user factors remain


def test_robust_kernel_recovers_from_gross_outliers() -> None:
    """20 % gross outliers (5 deg, 30 mm): Huber and Cauchy stay within 2x the clean error.

    The statistic is the RMS over 8 seeds of the hand-eye translation and rotation errors; the margin is
    the issue's 2x (measured: 1.15x / 1.05x for Cauchy, 1.56x / 1.55x for Huber, rotation / translation).
    """
    clean, robust_err = {"huber": [], "cauchy": []}, {"huber": [], "cauchy": []}
    plain = []
    for seed in range(8):
        d = sim.simulate(100 + seed, noise_model=1)
        rng = np.random.default_rng(seed)
        bad = rng.choice(d.n, size=round(0.2 * d.n), replace=False)
        B = d.base_T_tcp.copy()
        for i in bad:
            B[i] = B[i] @ gtsam.Pose3.Expmap(np.concatenate((rng.normal(size=3) * np.deg2rad(5) / np.sqrt(3),
                                                             rng.normal(size=3) * 0.03 / np.sqrt(3)))).matrix()
        for kernel in ("huber", "cauchy"):
            c = ghe.calibrate(d.base_T_tcp, d.cam_T_target, robust=kernel, noise="paper")
            r = ghe.calibrate(B, d.cam_T_target, robust=kernel, noise="paper")
            clean[kernel].append(pose_difference(c.hand_eye, d.tcp_T_cam))
            robust_err[kernel].append(pose_difference(r.hand_eye, d.tcp_T_cam))
        plain.append(pose_difference(ghe.calibrate(B, d.cam_T_target, noise="paper").hand_eye, d.tcp_T_cam))
    rms = lambda e: np.sqrt(np.mean(np.square(e), axis=0))
    for kernel in ("huber", "cauchy"):
        ratio = rms(robust_err[kernel]) / rms(clean[kernel])
        assert np.all(ratio < 2.0), (kernel, ratio)
    # Without a kernel the outliers ruin the calibration (sanity check that they are gross).
    assert np.all(rms(plain) > 3 * rms(clean["cauchy"]))


def test_both_owners_share_one_base_and_one_optimize() -> None:
    """AutoWeighting and VarianceComponents are siblings: the factor bookkeeping and optimize() are the base's."""
    from gtsam_handeye.weighting.base import FactorWeighting

    for owner in (ghe.AutoWeighting, ghe.VarianceComponents):
        assert issubclass(owner, FactorWeighting)
        for name in ("optimize", "add_to", "replace_in", "update_isam2", "reweight_isam2"):
            assert name not in vars(owner), (owner.__name__, name)
    assert not issubclass(ghe.VarianceComponents, ghe.AutoWeighting)


def _dogleg(calls: list[int]):
    def solve(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[gtsam.Values, int]:
        params = gtsam.DoglegParams()
        params.setRelativeErrorTol(1e-12)
        optimizer = gtsam.DoglegOptimizer(graph, values, params)
        calls.append(1)
        return optimizer.optimize(), int(optimizer.iterations())
    return solve


@pytest.mark.parametrize("metric", ["paper", "gaussian"])
def test_an_optimizer_replaces_lm_in_every_solve(data, metric: str) -> None:
    """``optimizer=`` is honoured by both noise models: every solve is the given one, the answer LM's."""
    term = ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target)
    make = ((lambda: ghe.AutoWeighting([term])) if metric == "paper"
            else (lambda: ghe.VarianceComponents([term.with_metric("gaussian")])))
    lm_owner = make()
    lm = lm_owner.optimize(gtsam.NonlinearFactorGraph(), _initial(data))
    calls: list[int] = []
    owner = make()
    values = owner.optimize(gtsam.NonlinearFactorGraph(), _initial(data), optimizer=_dogleg(calls))
    assert len(calls) == len(owner.history) == len(lm_owner.history)
    dr, dt = pose_difference(values.atPose3(H(0)), lm.atPose3(H(0)))
    assert dr < 1e-7 and dt < 1e-8
    with pytest.raises(ValueError, match="params .* or optimizer"):
        owner.optimize(gtsam.NonlinearFactorGraph(), _initial(data), gtsam.LevenbergMarquardtParams(),
                       optimizer=_dogleg(calls))


def test_variance_components_can_start_from_the_given_variances(data) -> None:
    """``sigmas_from_initial=False``: the first solve uses the given variances, as a fixed weighting would."""
    term = ghe.station_term(H(0), W(0), data.base_T_tcp, data.cam_T_target, metric="gaussian")
    given = np.array([1e-5, 4e-6, 1e-5])
    fixed = ghe.VarianceComponents([term], variances=given.copy(), fixed=True)
    held = fixed.optimize(gtsam.NonlinearFactorGraph(), _initial(data))
    owner = ghe.VarianceComponents([term], variances=given.copy())
    first = owner.optimize(gtsam.NonlinearFactorGraph(), _initial(data), max_rounds=1, sigmas_from_initial=False)
    assert first.atPose3(H(0)).equals(held.atPose3(H(0)), 0.0)
    assert owner.history[0].cost == fixed.history[0].cost
    assert not np.array_equal(owner.variances, given)  # re-estimated after that solve
    restarted = ghe.VarianceComponents([term], variances=given.copy())
    restarted.optimize(gtsam.NonlinearFactorGraph(), _initial(data), max_rounds=1)
    assert restarted.history[0].cost != fixed.history[0].cost  # re-estimated at initial first
