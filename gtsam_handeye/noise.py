"""Noise models of the paper's metric (Sec. III-C), optionally inside a robust kernel."""

from __future__ import annotations

import gtsam
import numpy as np

ROBUST_KERNELS = ("huber", "cauchy")
#: Default thresholds of the robust kernels, on the whitened residual norm of one factor. The norm of an
#: inlier is sqrt(theta^2/s_rot^2 + O_tra^2/s_tra^2), about sqrt(2) on average with the estimated sigmas.
#: Huber: the textbook 1.345; measured on the paper's set-up with 20 % gross outliers (8 seeds) it keeps
#: the hand-eye error at 1.55x the clean one (2.0: 1.9x), with no loss on clean data. Cauchy: 2.0 (1.1x).
ROBUST_DEFAULT_K = {"huber": 1.345, "cauchy": 2.0}

#: A robust kernel: None, a name of :data:`ROBUST_KERNELS` or a ``gtsam.noiseModel.mEstimator`` instance.
Robust = None | str | gtsam.noiseModel.mEstimator.Base


def metric_noise_model(
    sigma_rot: float, sigma_tra: float, robust: Robust = None, n: int = 1
) -> gtsam.noiseModel.Base:
    """Noise model of the paper's metric for a 9-row hand-eye residual (or a batch of n of them).

    Args:
        sigma_rot: sigma of the rotation error theta [rad] (the paper's *sigma_rot).
        sigma_tra: sigma of the translation error O_tra [m] (the paper's *sigma_tra).
        robust: None, "huber", "cauchy" (default thresholds :data:`ROBUST_DEFAULT_K`), or any
            ``gtsam.noiseModel.mEstimator`` instance, wrapped around the diagonal model. A robust kernel
            acts on a whole factor, so it needs n = 1 (one factor per station).
        n: number of stations or motions in the factor.

    Returns:
        ``Diagonal.Sigmas(([sigma_rot]*3 + [sigma_tra]*6) * n)``, optionally inside ``noiseModel.Robust``.
    """
    for name, value in (("sigma_rot", sigma_rot), ("sigma_tra", sigma_tra)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    base = gtsam.noiseModel.Diagonal.Sigmas(np.tile(np.array([sigma_rot] * 3 + [sigma_tra] * 6, dtype=float), n))
    if robust is None:
        return base
    if n != 1:
        raise ValueError("a robust kernel acts on a whole factor: use one factor per station (n = 1)")
    return gtsam.noiseModel.Robust.Create(robust_estimator(robust), base)


def robust_estimator(robust: str | gtsam.noiseModel.mEstimator.Base) -> gtsam.noiseModel.mEstimator.Base:
    """An m-estimator from a name ("huber", "cauchy") or an existing ``mEstimator`` instance."""
    if isinstance(robust, gtsam.noiseModel.mEstimator.Base):
        return robust
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(ROBUST_DEFAULT_K["huber"])
    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(ROBUST_DEFAULT_K["cauchy"])
    raise ValueError(f"robust must be None, one of {ROBUST_KERNELS} or a gtsam mEstimator, got {robust!r}")
