"""Noise models of the paper's metric (Sec. III-C), optionally inside a robust kernel."""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.validation import ArgumentTypeError, as_count, as_positive

#: The robust kernels known by name (``robust="huber"`` / ``"cauchy"``).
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
        sigma_rot: sigma of the rotation error theta [rad] (the paper's ``*sigma_rot``).
        sigma_tra: sigma of the translation error O_tra [m] (the paper's ``*sigma_tra``).
        robust: None, "huber", "cauchy" (default thresholds :data:`ROBUST_DEFAULT_K`), or any
            ``gtsam.noiseModel.mEstimator`` instance, wrapped around the diagonal model. A robust kernel
            acts on a whole factor, so it needs n = 1 (one factor per station).
        n: number of stations or motions in the factor, an integer >= 1.

    Returns:
        ``Diagonal.Sigmas(([sigma_rot]*3 + [sigma_tra]*6) * n)``, optionally inside ``noiseModel.Robust``.

    Raises:
        ArgumentTypeError: a sigma that is not a real number, ``n`` not an integer, ``robust`` of another type.
        ValueError: a sigma that is not positive and finite, ``n < 1``, an unknown kernel name, or a
            kernel with ``n > 1``.
    """
    sigma_rot = as_positive(sigma_rot, "sigma_rot", "rad")
    sigma_tra = as_positive(sigma_tra, "sigma_tra", "m")
    n = as_count(n, "n")
    estimator = None if robust is None else robust_estimator(robust)
    base = gtsam.noiseModel.Diagonal.Sigmas(np.tile(np.array([sigma_rot] * 3 + [sigma_tra] * 6, dtype=float), n))
    if estimator is None:
        return base
    if n != 1:
        raise ValueError("a robust kernel acts on a whole factor: use one factor per station (n = 1)")
    return gtsam.noiseModel.Robust.Create(estimator, base)


def robust_estimator(robust: str | gtsam.noiseModel.mEstimator.Base) -> gtsam.noiseModel.mEstimator.Base:
    """An m-estimator from a name ("huber", "cauchy") or an existing ``mEstimator`` instance."""
    if isinstance(robust, gtsam.noiseModel.mEstimator.Base):
        return robust
    if not isinstance(robust, str):
        raise ArgumentTypeError(
            f"robust must be None, one of {ROBUST_KERNELS} or a gtsam mEstimator, got {type(robust).__name__} "
            f"{robust!r:.60}"
        )
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(ROBUST_DEFAULT_K["huber"])
    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(ROBUST_DEFAULT_K["cauchy"])
    raise ValueError(f"robust must be None, one of {ROBUST_KERNELS} or a gtsam mEstimator, got {robust!r}")


def check_robust(robust: Any, extra: tuple[str, ...] = ()) -> None:
    """Raise unless ``robust`` is None, a name of ``extra`` (e.g. "auto"), a kernel name or an mEstimator.

    Raises:
        ArgumentTypeError: neither None, a string nor a ``gtsam.noiseModel.mEstimator``.
        ValueError: an unknown name.
    """
    if robust is None or (isinstance(robust, str) and robust in extra):
        return
    message = (f"robust must be None, {', '.join(repr(e) for e in extra) + ', ' if extra else ''}one of "
               f"{ROBUST_KERNELS} or a gtsam mEstimator, got {robust!r:.60}")
    if not isinstance(robust, (str, gtsam.noiseModel.mEstimator.Base)):
        raise ArgumentTypeError(message)
    if isinstance(robust, str) and robust not in ROBUST_KERNELS:
        raise ValueError(message)
