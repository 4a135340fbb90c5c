"""The station sandwich, its test against the model's covariance and the grown covariance (covariance/sandwich.py)."""

from __future__ import annotations

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.covariance import sandwich as sw
from gtsam_handeye.covariance import uncertainty as unc
from helpers import gaussian_stations

ROT, TRA = np.deg2rad(0.05), 0.5e-3  # per axis [rad], [m]


def linear_fit(rng: np.random.Generator, J: np.ndarray,
               scale: np.ndarray | float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Whitened residuals (n, k) of a linear least-squares fit of ``J x = e`` and the estimate x (p,)."""
    e = rng.normal(size=J.shape[:2]) * scale
    x = np.linalg.lstsq(J.reshape(-1, J.shape[2]), e.ravel(), rcond=None)[0]
    return e - J @ x, x


def design(rng: np.random.Generator, n: int, p: int = 12) -> np.ndarray:
    """Random whitened Jacobians (n, 6, p), the last half of the columns 3x larger (uneven leverage)."""
    return rng.normal(size=(n, 6, p)) * np.r_[np.ones(p // 2), 3.0 * np.ones(p - p // 2)]


def test_sandwich_is_the_cr2_sandwich():
    rng = np.random.default_rng(0)
    J = design(rng, 18)
    r, _ = linear_fit(rng, J)
    test = sw.sandwich_test(J, r, slice(0, 6))
    np.testing.assert_allclose(test.sandwich, unc.sandwich_covariance(J, r, small_sample="CR2"), rtol=1e-10, atol=0)
    np.testing.assert_allclose(test.model, np.linalg.inv(np.einsum("nki,nkj->ij", J, J)), rtol=1e-10)


def test_moments_are_exact():
    """Mean and variance of T = r^T K r against the dense ``Q = (I - H) K (I - H)`` on a small problem."""
    rng = np.random.default_rng(1)
    n, k, p = 9, 6, 4
    J = rng.normal(size=(n, k, p))
    Jf = J.reshape(-1, p)
    A_inv = np.linalg.inv(Jf.T @ Jf)
    H, _ = sw._leverage_roots(J, A_inv)
    K = np.array([m @ m.T for m in rng.normal(size=(n, k, k))])
    mean, var = sw._quadratic_moments(J, A_inv, H, K)
    P = np.eye(n * k) - Jf @ A_inv @ Jf.T
    Kb = np.zeros((n * k, n * k))
    for i in range(n):
        Kb[i * k:(i + 1) * k, i * k:(i + 1) * k] = K[i]
    Q = P @ Kb @ P
    assert mean == pytest.approx(np.trace(Q), rel=1e-10)
    assert var == pytest.approx(2 * np.trace(Q @ Q), rel=1e-10)


def test_chi2_tail_matches_scipy():
    stats = pytest.importorskip("scipy.stats")
    for dof in (5.0, 12.5, 40.0, 150.0):
        for q in (0.5, 0.1, 0.01, 0.001):
            x = float(stats.chi2.isf(q, dof))
            assert sw.chi2_sf(x, dof) == pytest.approx(q, abs=max(2e-3, 0.1 * q))


def test_right_linear_model_sandwich_equals_model_in_expectation():
    """Gaussian errors, the model right (fixed seed, 2000 fits of 18 stations): the mean sandwich is the model's
    covariance within 3 % on its diagonal, ``T / E[T]`` averages 1 within 2 %, the test rejects 0.5-2 % at 1 %."""
    rng = np.random.default_rng(2)
    J = design(rng, 18)
    runs = [sw.sandwich_test(J, linear_fit(rng, J)[0], slice(0, 6)) for _ in range(2000)]
    mean_S = np.mean([t.sandwich for t in runs], axis=0)
    np.testing.assert_allclose(np.diag(mean_S) / np.diag(runs[0].model), 1.0, atol=0.03)
    assert np.mean([t.ratio for t in runs]) == pytest.approx(1.0, abs=0.02)
    assert 0.005 <= np.mean([t.rejected for t in runs]) <= 0.02
    weights = [sw.sandwich_weight(t) for t in runs]
    assert np.mean(weights) < 0.12


def test_heteroscedastic_stations_grow_the_covariance_to_honest():
    """Per-station noise scale ``exp(N(0, 1))``, the model homoscedastic: the model's NEES is many times 6, the
    grown covariance's within 6 +- 15 % (600 fits of 22 stations, fixed seed); never below the model's."""
    rng = np.random.default_rng(3)
    J = design(rng, 22)
    nees_model, nees_grown = [], []
    for _ in range(600):
        r, x = linear_fit(rng, J, np.exp(rng.normal(size=(22, 1))))
        test = sw.sandwich_test(J, r, slice(0, 6))
        M = test.model[:6, :6]
        C, w = sw.honest_block(test, M, slice(0, 6))
        assert np.linalg.eigvalsh(C - M).min() >= -1e-12 * np.abs(M).max()
        assert (w == 0.0) == np.array_equal(C, M)
        nees_model.append(x[:6] @ np.linalg.solve(M, x[:6]))
        nees_grown.append(x[:6] @ np.linalg.solve(C, x[:6]))
    assert np.mean(nees_model) > 20
    assert 5.1 <= np.mean(nees_grown) <= 6.9


def test_bad_input_is_named():
    rng = np.random.default_rng(4)
    J = design(rng, 18)
    r, _ = linear_fit(rng, J)
    with pytest.raises(ValueError, match="at least 14 stations"):
        sw.sandwich_test(J[:13], r[:13], slice(0, 6))
    with pytest.raises(ValueError, match="alpha"):
        sw.sandwich_test(J, r, slice(0, 6), alpha=1.5)
    with pytest.raises(ValueError, match=r"\(n, k, p\)"):
        sw.sandwich_test(J[0], r, slice(0, 6))
    with pytest.raises(ValueError, match="finite"):
        sw.sandwich_test(J, np.full_like(r, np.nan), slice(0, 6))
    with pytest.raises(ValueError, match="dof"):
        sw.chi2_sf(1.0, 0.0)


def test_calibrate_on_gaussian_stations_keeps_the_model_on_average():
    """calibrate() on exactly Gaussian stations (40 seeds, 20 stations): ``T / E[T]`` of the hand-eye averages 1
    within 10 %, the sandwich's weight is small on average and the record names what was reported."""
    ratios, weights = [], []
    for seed in range(40):
        d = gaussian_stations(seed, 20, np.r_[[ROT] * 3, [TRA] * 3], np.zeros(6))
        check = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"]).covariance_check
        assert check["reported"] in ("model", "model+sandwich")
        assert set(check["hand_eye"]) == {"ratio", "dof", "p_value", "alpha", "rejected", "weight"}
        ratios.append(check["hand_eye"]["ratio"])
        weights.append(check["hand_eye"]["weight"])
    assert np.mean(ratios) == pytest.approx(1.0, abs=0.1)
    assert np.mean(weights) < 0.2


def test_few_stations_and_the_paper_weighting_are_not_checked():
    d = gaussian_stations(0, 10, np.r_[[ROT] * 3, [TRA] * 3], np.zeros(6))
    few = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"])
    assert few.covariance_check["reported"] == "model" and "10 stations" in few.covariance_check["reason"]
    paper = ghe.calibrate(d["base_T_tcp"], d["cam_T_target"], noise="paper")
    assert paper.covariance_check == {}
