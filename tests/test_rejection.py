"""The robust pipeline's outlier test on few stations (:mod:`gtsam_handeye.weighting.rejection`)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.conventions import OUTLIER_CHI2
from gtsam_handeye.paper import geometries, noise_cases
from gtsam_handeye.weighting import rejection

stats = pytest.importorskip("scipy.stats")


@pytest.mark.parametrize(("d1", "d2"), [(6.0, 1.5), (6.0, 4.0), (6.0, 10.0), (6.0, 32.0), (6.0, 500.0), (2.0, 3.3)])
@pytest.mark.parametrize("q", [0.5, 0.95, 0.999])
def test_f_quantile_equals_scipy(d1: float, d2: float, q: float) -> None:
    assert rejection.f_quantile(q, d1, d2) == pytest.approx(stats.f.ppf(q, d1, d2), rel=1e-9)


@pytest.mark.parametrize(("x", "a", "b"), [(0.1, 3.0, 2.0), (0.5, 0.5, 0.5), (0.97, 3.0, 16.0), (0.3, 40.0, 2.0)])
def test_beta_cdf_equals_scipy(x: float, a: float, b: float) -> None:
    assert rejection.beta_cdf(x, a, b) == pytest.approx(stats.beta.cdf(x, a, b), rel=1e-10, abs=1e-14)


def test_the_bound_widens_on_few_stations_and_tends_to_chi_square() -> None:
    bounds = [rejection.outlier_bound(n, 12, 3) for n in (3, 4, 7, 18, 100, 10_000)]
    assert all(a > b for a, b in itertools.pairwise(bounds))
    assert bounds[0] > 100 * OUTLIER_CHI2  # nu = 2: almost nothing is an outlier
    assert bounds[-1] == pytest.approx(OUTLIER_CHI2, rel=0.01)
    assert rejection.outlier_bound(10**6, 12, 3) == OUTLIER_CHI2
    assert rejection.outlier_bound(2, 12, 3) == np.inf


def test_predictive_distances_are_the_quadratic_forms() -> None:
    rng = np.random.default_rng(3)
    n, p = 5, 12
    r = rng.normal(size=(n, 6))
    A = rng.normal(size=(n, 6, 6))
    cov = A @ np.swapaxes(A, 1, 2) + 6 * np.eye(6)
    J = 0.3 * rng.normal(size=(n, 6, p))
    B = rng.normal(size=(p, p))
    C = 0.1 * (B @ B.T) / p
    fitted = np.array([True, False, True, False, False])
    d2 = rejection.predictive_distances(r, cov, J, C, fitted)
    for i in range(n):
        S = cov[i] + (-1 if fitted[i] else 1) * J[i] @ C @ J[i].T
        assert d2[i] == pytest.approx(r[i] @ np.linalg.solve(S, r[i]), rel=1e-10)


def _rejected(n: int, case: str, seeds: range, fraction: float = 0.0, kind: str | None = None
              ) -> tuple[int, int, int]:
    """(good stations rejected, outliers kept, outliers) over ``seeds`` on the cap geometry."""
    wrong = kept = outliers = 0
    for seed in seeds:
        rng = np.random.default_rng([seed, 7])
        truth = geometries.cap_geometry(rng, n)
        m = noise_cases.simulate_measurements(truth, noise_cases.CASES[case], rng, fraction, kind)
        inliers = np.asarray(ghe.calibrate(m.base_T_tcp, m.cam_T_target).inliers)
        wrong += int(np.sum(~m.outliers & ~inliers))
        kept += int(np.sum(m.outliers & inliers))
        outliers += int(m.outliers.sum())
    return wrong, kept, outliers


def test_clean_stations_are_kept_on_six_stations() -> None:
    """Clean data, 6 stations, anisotropic robot noise (the isotropic model fitted first): with the
    chi-square bound and the plain covariances 2 of 360 stations were rejected on these seeds (both in one
    data set, which lost a third of its stations; 0.1 % were expected: 0.36); with the predictive distances
    and the F bound none is. Margin: at most 1."""
    wrong, _, _ = _rejected(6, "robot_anisotropic", range(60))
    assert wrong <= 1


def test_gross_outliers_are_still_found_on_eight_stations() -> None:
    """One gross camera error in 8 stations: found in every one of 20 data sets, no good station lost."""
    wrong, kept, outliers = _rejected(8, "robot_camera", range(20), 0.125, "gross")
    assert outliers == 20
    assert kept == 0
    assert wrong == 0
