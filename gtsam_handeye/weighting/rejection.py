"""The robust pipeline's outlier test on few stations: predictive distances against an F bound.

Frames: see docs/frames.md. A station left out of a fit is predicted by it with the covariance
``Cov_i + J_i C J_i^T`` (its own noise plus the fitted variables' uncertainty ``C``, (p, p), mapped by its
Jacobian ``J_i``, (6, p)); a station in the fit has the residual covariance ``Cov_i - J_i C J_i^T``. The
test statistic of station i is ``d_i^2 = r_i^T inv(S_i) r_i`` with that covariance ``S_i``. When the
variance components were estimated from ``nu`` degrees of freedom, ``d_i^2 / 6`` of a clean station left
out is distributed as F(6, nu) (exactly so for one variance and a linear model), not as chi-square / 6:
the bound is ``6 F_{6, nu}(1 - alpha)``, which tends to chi2_6(1 - alpha)
(:data:`~gtsam_handeye.conventions.OUTLIER_CHI2`) as the stations grow in number. On 7 stations with
chi-square bounds and the plain ``Cov_i``, a fit of 4 declared the other 3 outliers (its variances were
estimated from 4 stations and its prediction of the others ignored its own uncertainty).

``nu`` is the fit's redundancy ``6 n - p`` shared by its ``K`` variance components: ``(6 n - p) / K``
(each component is estimated from its share of the residuals; the bound errs on the side of keeping).
"""

from __future__ import annotations

import functools
import math

import numpy as np

from gtsam_handeye.conventions import OUTLIER_CHI2

#: The chance of a clean station to exceed the bound (that of :data:`~gtsam_handeye.conventions.OUTLIER_CHI2`).
ALPHA = 0.001
#: Above this many degrees of freedom the bound is chi-square's (F(6, nu) differs from it by < 1 %).
CHI2_DOF = 20_000.0
#: From this many residual rows per fitted coordinate (6 n / p) on, the plain ``Cov_i`` is used: the
#: fitted variables' share ``J_i C J_i^T`` of a station's spread is about p / (6 n), below 0.1 %.
PLAIN_SHARE = 1000
#: Eigenvalues of a station's residual covariance kept at least this fraction of its largest (a station
#: of high leverage has a nearly singular ``Cov_i - J_i C J_i^T``).
LEVERAGE_FLOOR = 1e-3


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the incomplete beta function (modified Lentz; Numerical Recipes 6.4)."""
    tiny, qab, qap, qam = 1e-300, a + b, a + 1.0, a - 1.0
    c, d = 1.0, 1.0 - qab * x / qap
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for num in (m * (b - m) * x / ((qam + 2 * m) * (a + 2 * m)),
                    -(a + m) * (qab + m) * x / ((a + 2 * m) * (qap + 2 * m))):
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def beta_cdf(x: float, a: float, b: float) -> float:
    """The regularised incomplete beta function ``I_x(a, b)``, 0 <= x <= 1, a, b > 0."""
    if x <= 0.0:
        return 0.0
    if x >= 1.0:
        return 1.0
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1.0) / (a + b + 2.0):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def f_cdf(f: float, d1: float, d2: float) -> float:
    """The cumulative distribution of F(d1, d2) at ``f`` >= 0."""
    return beta_cdf(d1 * f / (d1 * f + d2), d1 / 2.0, d2 / 2.0)


@functools.lru_cache(maxsize=256)
def _f_quantile(q: float, d1: float, d2: float) -> float:
    lo, hi = 0.0, 1.0
    while f_cdf(hi, d1, d2) < q:
        hi *= 2.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f_cdf(mid, d1, d2) < q else (lo, mid)
        if hi - lo < 1e-12 * hi:
            break
    return 0.5 * (lo + hi)


def f_quantile(q: float, d1: float, d2: float) -> float:
    """The ``q`` quantile (0 < q < 1) of F(d1, d2), d1, d2 > 0 (bisection on :func:`f_cdf`)."""
    if not 0.0 < q < 1.0 or d1 <= 0.0 or d2 <= 0.0:
        raise ValueError(f"f_quantile needs 0 < q < 1 and positive degrees of freedom, got {q}, {d1}, {d2}")
    return _f_quantile(float(q), float(d1), round(float(d2), 6))


def outlier_bound(stations: int, coordinates: int, components: int) -> float:
    """The bound on ``d_i^2`` of a station left out of a fit (module doc): ``6 F_{6, nu}(1 - ALPHA)``.

    Args:
        stations: the stations (motions) of the fit, n.
        coordinates: the fitted coordinates p (12 for AX=ZB's two poses, 6 for AX=XB's hand-eye).
        components: the variance components estimated from the fit, K >= 1.

    Returns:
        The bound (dimensionless); chi2_6(1 - ALPHA) when ``nu`` exceeds :data:`CHI2_DOF`.
    """
    nu = (6.0 * stations - coordinates) / max(components, 1)
    if nu > CHI2_DOF:
        return OUTLIER_CHI2
    if nu <= 0.0:
        return math.inf  # nothing is estimated: nothing can be tested
    return 6.0 * f_quantile(1.0 - ALPHA, 6.0, nu)


def predictive_distances(r: np.ndarray, cov: np.ndarray, J: np.ndarray, C: np.ndarray,
                         fitted: np.ndarray) -> np.ndarray:
    """``d_i^2 = r_i^T inv(S_i) r_i`` (n,) with ``S_i = Cov_i -+ J_i C J_i^T`` (module doc).

    Args:
        r: (n, 6) residuals at the fit's solution (rotation first, [rad, m]).
        cov: (n, 6, 6) the stations' noise covariances ``Cov_i`` at the fitted variance components.
        J: (n, 6, p) the residuals' Jacobians with respect to the fitted coordinates.
        C: (p, p) the covariance of the fitted coordinates (the inverse of the fit's information).
        fitted: (n,) bool: the station was in the fit (minus sign) or left out (plus).
    """
    spread = J @ C @ np.swapaxes(J, 1, 2)
    S = np.where(fitted[:, None, None], cov - spread, cov + spread)
    S = 0.5 * (S + np.swapaxes(S, 1, 2))
    w, V = np.linalg.eigh(S)
    w = np.maximum(w, LEVERAGE_FLOOR * w[:, -1:])
    z = np.einsum("nab,na->nb", V, r)
    return np.sum(z * z / w, axis=1)
