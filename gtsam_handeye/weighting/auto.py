"""The paper's automatic weighting (Sec. III-D, Fig. 2) of a calibration's hand-eye factors in any GTSAM graph.

An :class:`AutoWeighting` is a :class:`~gtsam_handeye.weighting.base.FactorWeighting` (the factors' placement
in a graph or an ISAM2, the rounds of :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize`) whose
noise model is the paper's two sigmas. After a solve it re-estimates

    sigma_rot^2 = mean_i theta_i^2,    sigma_tra^2 = mean_i O_tra_i^2        (over its own factors only)

rebuilds its own factors with the new noise model and swaps them in, until the ratio
``sigma_tra / sigma_rot`` has settled.

With a robust kernel, the sigmas are re-estimated robustly from the medians,
``sigma^2 = median(e_i^2) / 0.4549`` (0.4549 = median of chi^2 with one degree of freedom, so that for the
paper's Gaussian error model the estimate is consistent with the mean of squares), so that outliers do
not inflate them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.noise import metric_noise_model
from gtsam_handeye.results import WeightingRound
from gtsam_handeye.weighting.base import FactorWeighting

#: Median of the chi-square distribution with one degree of freedom.
_CHI2_1_MEDIAN = 0.454936423119572
#: Floors of re-estimated sigmas (noise-free data give zero residuals).
SIGMA_FLOOR_ROT = 1e-12
SIGMA_FLOOR_TRA = 1e-12


@dataclass
class AutoWeighting(FactorWeighting):
    """The hand-eye factors of one calibration, their noise model and its automatic re-weighting.

    Args:
        terms: the factors as data, from the ``*_term`` functions of :mod:`gtsam_handeye.factors.factories`.
        sigmas: ``(sigma_rot [rad], sigma_tra [m])`` to start from; with ``fixed=True`` they are kept.
        fixed: keep the given sigmas (no re-weighting; keyword only).
        robust: None, "huber", "cauchy" or a ``gtsam.noiseModel.mEstimator`` around the noise model
            (keyword only).
    """

    sigmas: tuple[float, float] = (1e-3, 1e-3)

    def __post_init__(self) -> None:
        super().__post_init__()
        sigmas = validation.as_sigma_pair(self.sigmas, "sigmas")
        if sigmas is None:
            raise validation.ArgumentTypeError("sigmas must be (sigma_rot_rad, sigma_tra_m), both > 0, got None")
        self.sigmas = sigmas
        self._factors()  # validates the term sizes now

    def noise_model(self, n: int = 1) -> gtsam.noiseModel.Base:
        """The current noise model of a hand-eye factor of n stations or motions (9n rows)."""
        return metric_noise_model(*self.sigmas, self.robust, n)

    def _factors(self) -> list[gtsam.CustomFactor]:
        noise = {n: self.noise_model(n) for n in {term.size for term in self.terms}}
        return [term.factor(noise[term.size]) for term in self.terms]

    # ---- uncertainty ------------------------------------------------------------------------------

    def marginals(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Marginals:
        """``gtsam.Marginals`` of ``graph`` at ``values`` with the hand-eye factors in their covariance form.

        The paper's translation term (|a| + |b|)/2 is a norm, not smooth: at its minimum a station can sit
        exactly on |a| = 0, where its Jacobian is unbounded and GTSAM's Cholesky fails. For the
        covariance the hand-eye factors are therefore replaced (in a new graph; ``graph`` is untouched)
        by the smooth "rms" metric, whose Hessian agrees with the paper's where |a| = |b|, with per-axis
        sigmas: sigma_rot^2 = E[theta^2] spreads over the 3 axes of the rotation vector, hence
        sigma_rot/sqrt(3) per row (likewise for translation), and a degrees-of-freedom correction
        ``sqrt(m / (m - p))`` for the sigmas estimated from the same residuals (m = 6 per station or
        motion, p = tangent dimensions of the variables shared by all hand-eye factors). Other factors are
        shared as they are.
        """
        self._check_indices(graph)
        validation.check_initial(graph, values, "values")
        cov_graph = gtsam.NonlinearFactorGraph()
        for i in range(graph.size()):
            cov_graph.add(graph.at(i))
        m = 6 * sum(term.size for term in self.terms)
        # Only the variables every hand-eye factor shares (hand-eye, robot-world) are fitted to these
        # residuals; per-station camera poses are held mostly by the user's other factors.
        p = 6 * len(set.intersection(*(set(term.keys) for term in self.terms)))
        dof = 1.0 if self.fixed else float(np.sqrt(m / max(m - p, 1)))
        scale = dof / np.sqrt(3.0)
        for i, term in zip(self.indices, self.terms):
            smooth = term.with_metric("rms")
            cov_graph.replace(i, smooth.factor(metric_noise_model(
                self.sigmas[0] * scale, self.sigmas[1] * scale, self.robust, term.size)))
        return gtsam.Marginals(cov_graph, values)

    # ---- the metric and the re-estimation of the sigmas -------------------------------------------

    def estimate_sigmas(self, values: gtsam.Values) -> tuple[float, float]:
        """Sigmas re-estimated from the residuals at ``values`` (Sec. III-D; robustly with a kernel)."""
        e2 = self.errors(values) ** 2
        scale = np.median(e2, axis=0) / _CHI2_1_MEDIAN if self.robust is not None else np.mean(e2, axis=0)
        return max(float(np.sqrt(scale[0])), SIGMA_FLOOR_ROT), max(float(np.sqrt(scale[1])), SIGMA_FLOOR_TRA)

    def cost(self, values: gtsam.Values) -> float:
        """The paper's cost ``sum_i theta_i^2/sigma_rot^2 + O_tra_i^2/sigma_tra^2`` with the current sigmas."""
        e2 = self.errors(values) ** 2
        return float(np.sum(e2[:, 0]) / self.sigmas[0] ** 2 + np.sum(e2[:, 1]) / self.sigmas[1] ** 2)

    # ---- the state the weighting re-estimates ---------------------------------------------------------

    def _state(self) -> Any:
        """The current noise parameters: here ``(sigma_rot, sigma_tra)``."""
        return self.sigmas

    def _estimate(self, values: gtsam.Values) -> Any:
        """Noise parameters re-estimated from the residuals at ``values``."""
        return self.estimate_sigmas(values)

    def _set_state(self, state: Any, values: gtsam.Values) -> None:
        """Adopt re-estimated parameters (``values``: where they were estimated)."""
        self.sigmas = state

    def _settled(self, old: Any, new: Any, rtol: float) -> bool:
        """Whether the re-weighting has settled: the ratio sigma_tra / sigma_rot changed by <= rtol."""
        return abs((new[1] / new[0]) / (old[1] / old[0]) - 1.0) <= rtol

    def _round(self, values: gtsam.Values, iterations: int | None, new: Any) -> WeightingRound:
        """The record of a solve at ``values`` (before the parameters ``new`` are adopted)."""
        return WeightingRound(
            index=len(self.history),
            sigma_rot=self.sigmas[0],
            sigma_tra=self.sigmas[1],
            ratio=self.sigmas[1] / self.sigmas[0],
            rms_theta=new[0],
            rms_tra=new[1],
            cost=self.cost(values),
            iterations=iterations,
        )
