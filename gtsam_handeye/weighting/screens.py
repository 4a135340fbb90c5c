"""The held-poses screens of the noise-model ladder: a richer model's BIC with the poses of a simpler fit held.

Frames: see docs/frames.md. :func:`~gtsam_handeye.weighting.fitting.fit_auto` fits a richer model only when its
screen (:func:`screen_model`: its variance components re-estimated at the isotropic solution) predicts a BIC
(:func:`bic`, of the restricted likelihood) below the isotropic model's, by a margin; on few stations the camera
models' screens get :func:`screen_allowance`, as their held poses make a loose bound.
"""

from __future__ import annotations

import gtsam
import numpy as np

from gtsam_handeye.weighting import camera_planar, variance
from gtsam_handeye.weighting.components import VarianceComponents

#: Fixed-point iterations of a richer model's components in the screen (fewer only loosen its upper bound).
SCREEN_INNER = 6
#: A richer model is screened to the end only when its first iteration's quadratic prediction of the BIC
#: is below the isotropic model's plus this margin (:func:`screen_model`). Measured on the four Gaussian
#: cases of ``bench_noise`` (paper and cap geometries, 70 trials each, every model screened to the end): no
#: model that passed its screen had a prediction above the isotropic BIC + 3.2.
PRESCREEN_MARGIN = 8.0

def shape_parameters(groups: tuple[variance.NoiseGroup, ...]) -> int:
    """The parameters of ``groups`` besides their variance components: a planar camera's half-sizes."""
    return sum(camera_planar.SHAPE_PARAMETERS for g in groups if g.name == "camera_planar")


def bic(weighting: VarianceComponents, values: gtsam.Values) -> float:
    """Bayesian information criterion of the restricted likelihood, ``-2 (log L - log det N / 2) + k log(rows)``
    of a fitted weighting (N: the information about the fitted poses; k components and shape parameters).

    The components are restricted-likelihood (REML) estimates, and the models compared share the poses, so
    their restricted likelihoods compare (the constant of the poses' p dimensions is left out). The plain
    likelihood overstates a richer model's gain on few stations, whose residuals the fitted poses have shrunk:
    with every model fitted, bench_noise's paper geometry (18 stations, isotropic robot noise) kept a richer
    model in 12 of 200 trials by chance (hand-eye translation 1.033x the oracle), the restricted one in 6
    (1.025x). With a singular information (the same for every model) the plain likelihood is used.
    """
    rows = sum(t.rows for t in weighting.terms)
    logdet, _ = weighting.information_logdet(values)
    restricted = weighting.log_likelihood(values) - (0.5 * logdet if np.isfinite(logdet) else 0.0)
    parameters = len(weighting.labels) + shape_parameters(weighting.groups)
    return float(-2.0 * restricted + parameters * np.log(rows))


def screen_allowance(extra: int, rows: int) -> float:
    """How far above the isotropic model's BIC a richer model's screened BIC may be and the model still be
    fitted: ``extra (log(rows) - 2)``, BIC's penalty of its ``extra`` components less AIC's, so that a model is
    fitted when its AIC with the poses held is below the isotropic model's.

    The screen holds the poses of the isotropic solution, where a model that moves them far has a loose upper
    bound (bench_noise, paper geometry, the camera's errors dominant: in 13 of 200 trials the camera model's
    screen ended 1-8 above the isotropic BIC, its full fit 3-26 below it). The fitted models are still chosen
    by their BIC.
    """
    return max(extra, 0) * max(float(np.log(rows)) - 2.0, 0.0)


def screen_model(screen: VarianceComponents, values: gtsam.Values, bic_base: float,
                 margin: float = PRESCREEN_MARGIN) -> tuple[float, bool]:
    """A richer model's screened BIC at the poses ``values`` held, and whether its screen ran to the end.

    The screen is :data:`SCREEN_INNER` fixed-point iterations of its components from their start, then the
    BIC. After the first iteration, the quadratic model of the restricted log-likelihood ``l`` of the
    second (gradient ``(q - trace) / 2``, information ``S / 2``:
    :class:`~gtsam_handeye.weighting.reml.RemlSums`) predicts the gain of the rest,
    ``2 dl = (q - trace)^T S^-1 (q - trace) / 2``; a model whose predicted BIC stays above ``bic_base`` by
    ``margin`` (:data:`PRESCREEN_MARGIN`, :data:`~gtsam_handeye.weighting.fitting.PRESCREEN_MARGINS`) is not
    screened further, and its BIC
    after the first iteration (an upper bound of its BIC: a point of the model) is returned with False. The
    iterations are those of one uninterrupted screen
    (:meth:`~gtsam_handeye.weighting.components.VarianceComponents.reestimate`), so a model screened to the end
    has the same components as without the prediction.
    """
    start = np.asarray(screen.variances, dtype=float)
    screen.reestimate(values, inner=1, whiten=False)
    theta = np.asarray(screen.variances, dtype=float)
    first = bic(screen, values)
    if (np.abs(theta - start) <= 1e-4 * np.maximum(theta, 1e-300)).all():  # the screen's own stop (_estimate's tol)
        return first, True
    point = screen._point(values)
    q, trace, S = point.sums(point.covariances(theta), None, True)
    g = q - trace
    try:
        gain = 0.5 * float(g @ np.linalg.solve(S, g)) if S is not None else np.inf
    except np.linalg.LinAlgError:
        gain = np.inf
    if np.isfinite(gain) and gain >= 0.0 and first - gain >= bic_base + margin:
        return first, False
    screen.reestimate(values, inner=SCREEN_INNER - 1, whiten=False)
    return bic(screen, values), True


__all__ = ["PRESCREEN_MARGIN", "SCREEN_INNER", "bic", "screen_allowance", "screen_model", "shape_parameters"]
