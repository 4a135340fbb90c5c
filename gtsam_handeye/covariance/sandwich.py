"""The station sandwich and a test of the noise model against it: a covariance that stays honest when the model is not.

Frames and conventions: every covariance is in GTSAM's Pose3 tangent ``[omega; v]`` (rad, m), right perturbation;
``J_i`` and ``r_i`` are the whitened Jacobians (n, 6, p) and residuals (n, 6) of the stations (the noise model's
``S_i r_i`` and ``S_i J_i``, ``S_i^T S_i = inv(Cov_i)``).

``gtsam.Marginals`` (with Kenward-Roger's growth, :func:`~gtsam_handeye.covariance.uncertainty.kenward_roger`) is
the model's covariance ``M = A^-1``, ``A = sum_i J_i^T J_i``: right when the noise model is. When it is not (robot
errors that depend on the pose, some stations noisier than others), the estimate's covariance is the sandwich
``A^-1 (sum_i s_i s_i^T) A^-1`` of the station scores ``s_i = J_i^T (I - H_ii)^(-1/2) r_i`` (CR2, exactly unbiased
when the model is right; :func:`~gtsam_handeye.covariance.uncertainty.sandwich_covariance`). The sandwich is itself
estimated from n stations (about n - p degrees of freedom), so reported always it would make the NEES of a right
model average far above its dimension; this module tests the model first:

    T = tr(M_bb^-1 S_bb)        (the block b, e.g. the hand-eye's 6 columns; E[T] = l when the model is right)

is, for Gaussian station errors and the model right, a quadratic form ``e^T Q e`` of the whitened errors e with
``Q = (I - H) K (I - H)`` (K block-diagonal, one 6 x 6 block per station): its mean ``tr(Q)`` and variance
``2 tr(Q^2)`` are exact (computed in O(n p^2), :func:`sandwich_test`), and ``T ~ g chi2_h`` (Satterthwaite) with
the Wilson-Hilferty tail gives the p-value (one-sided: a sandwich larger than the model; calibrated on linear
Gaussian models of 14-60 stations: 0.9-1.5 % below 1 %). The covariance reported (:func:`honest_block`) is not a
switch at the test's threshold (a pre-test estimator: the sandwich alone is noisy, and a model just short of
rejection keeps all of its error) but the model grown by the sandwich's excess, weighted by the evidence
(:func:`sandwich_weight`, a positive-part James-Stein weight of ``T / E[T] - 1`` against its spread); the test's
p-value is reported beside it. Kenward-Roger's growth for the estimated components stays in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from gtsam_handeye.covariance.uncertainty import symmetric, whiten
from gtsam_handeye.weighting.reml import inverse_information

#: The test's false-alarm rate (the ``rejected`` flag; the covariance reported does not switch on it).
ALPHA = 0.01
#: The test needs at least this many stations more than parameters (the sandwich's degrees of freedom).
MIN_EXTRA_STATIONS = 2


@dataclass(frozen=True)
class SandwichTest:
    """The comparison of the station sandwich with the model's covariance in one block of the parameters.

    Attributes:
        ratio: ``T / E[T]``, ``T = tr(M_bb^-1 S_bb)``: how many times the model's variance the sandwich shows, on
            average over the block's directions (1 when the model is right).
        dof: ``h``, the Satterthwaite degrees of freedom of ``T`` (``T ~ g chi2_h``).
        p_value: ``P(T' >= T)`` for a right Gaussian model (one-sided).
        alpha: the false-alarm rate the test was run at.
        rejected: ``p_value < alpha``: the model's covariance is too small for these data.
        sandwich: (p, p) the CR2 sandwich over all parameters [rad^2, m^2].
        model: (p, p) ``A^-1``, the model's covariance the sandwich was compared with.
    """

    ratio: float
    dof: float
    p_value: float
    alpha: float
    rejected: bool
    sandwich: np.ndarray
    model: np.ndarray

    def summary(self) -> dict[str, float | bool]:
        """The test's numbers as plain floats (for a result's ``covariance_check``)."""
        return {"ratio": self.ratio, "dof": self.dof, "p_value": self.p_value, "alpha": self.alpha,
                "rejected": self.rejected}


def chi2_sf(x: float, dof: float) -> float:
    """``P(chi2_dof >= x)`` by Wilson-Hilferty (``(X / dof)^(1/3)`` normal; 1e-3 absolute near 1 %, dof >= 2).

    Args:
        x: the statistic (>= 0).
        dof: its degrees of freedom (> 0, not necessarily an integer).
    """
    if dof <= 0:
        raise ValueError(f"dof must be positive, got {dof}")
    if x <= 0:
        return 1.0
    v = 2.0 / (9.0 * dof)
    z = ((x / dof) ** (1.0 / 3.0) - (1.0 - v)) / math.sqrt(v)
    return 0.5 * math.erfc(z / math.sqrt(2.0))


def _leverage_roots(J: np.ndarray, A_inv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``H_ii = J_i A^-1 J_i^T`` (n, k, k) and ``(I - H_ii)^(-1/2)`` (n, k, k) per station."""
    H = symmetric(J @ A_inv @ np.swapaxes(J, 1, 2))
    w, V = np.linalg.eigh(np.eye(J.shape[1]) - H)
    w = np.maximum(w, 1e-12)  # a station that alone determines a direction: leverage 1
    return H, (V / np.sqrt(w)[:, None, :]) @ np.swapaxes(V, 1, 2)


def sandwich_test(jacobians: np.ndarray, residuals: np.ndarray, block: slice, alpha: float = ALPHA) -> SandwichTest:
    """The CR2 station sandwich and the test of the model's covariance against it in ``block``.

    Args:
        jacobians: (n, k, p) whitened station Jacobians ``J_i`` (k rows per station, p parameters).
        residuals: (n, k) whitened residuals ``r_i`` at the estimate.
        block: the parameters' columns tested (e.g. the hand-eye's ``slice(0, 6)``).
        alpha: the false-alarm rate (0 < alpha < 1).

    Returns:
        The :class:`SandwichTest`.

    Raises:
        ValueError: shapes, non-finite input, ``alpha`` out of (0, 1), or too few stations
            (fewer than ``p +`` :data:`MIN_EXTRA_STATIONS`).
    """
    return _block_test(_StationSandwich.of(jacobians, residuals, alpha), block)


@dataclass(frozen=True)
class _StationSandwich:
    """What every block's test shares: ``J``, ``r``, ``A^-1``, ``H_ii``, ``(I - H_ii)^(-1/2)`` and the sandwich."""

    J: np.ndarray  # (n, k, p)
    r: np.ndarray  # (n, k)
    A_inv: np.ndarray  # (p, p)
    H: np.ndarray  # (n, k, k)
    root: np.ndarray  # (n, k, k)
    S: np.ndarray  # (p, p)
    alpha: float

    @classmethod
    def of(cls, jacobians: np.ndarray, residuals: np.ndarray, alpha: float) -> _StationSandwich:
        """Checks the input (see :func:`sandwich_test`) and forms the shared parts."""
        J = np.asarray(jacobians, dtype=float)
        if J.ndim != 3:
            raise ValueError(f"jacobians must be (n, k, p), got shape {J.shape}")
        n, k, p = J.shape
        r = np.asarray(residuals, dtype=float).reshape(n, k)
        if not (np.all(np.isfinite(J)) and np.all(np.isfinite(r))):
            raise ValueError("jacobians and residuals must be finite")
        if not 0.0 < alpha < 1.0:
            raise ValueError(f"alpha must be in (0, 1), got {alpha}")
        if n < p + MIN_EXTRA_STATIONS:
            raise ValueError(f"the sandwich test needs at least {p + MIN_EXTRA_STATIONS} stations for {p} "
                             f"parameters, got {n}: keep the model's covariance")
        flat = J.reshape(-1, p)
        A_inv = inverse_information(flat.T @ flat)
        H, root = _leverage_roots(J, A_inv)
        scores = (np.swapaxes(J, 1, 2) @ (root @ r[:, :, None]))[:, :, 0]  # s_i = J_i^T (I - H_ii)^(-1/2) r_i
        S = symmetric(A_inv @ (scores.T @ scores) @ A_inv)
        return cls(J, r, A_inv, H, root, S, alpha)


def _block_test(parts: _StationSandwich, block: slice) -> SandwichTest:
    """:func:`sandwich_test` in ``block`` from the shared parts."""
    J, r, A_inv = parts.J, parts.r, parts.A_inv
    M_inv = np.linalg.inv(A_inv[block, block])
    G = A_inv[block] @ np.swapaxes(J, 1, 2) @ parts.root  # a_i = G_i r_i, the block of A^-1 s_i (n, l, k)
    K = np.swapaxes(G, 1, 2) @ M_inv @ G  # T = sum_i r_i^T K_i r_i (n, k, k)
    T = float(np.sum((K @ r[:, :, None])[:, :, 0] * r))
    mean, var = _quadratic_moments(J, A_inv, parts.H, K)
    g, h = var / (2.0 * mean), 2.0 * mean**2 / var
    p_value = chi2_sf(T / g, h)
    return SandwichTest(ratio=T / mean, dof=h, p_value=p_value, alpha=parts.alpha, rejected=p_value < parts.alpha,
                        sandwich=parts.S, model=A_inv)


def _quadratic_moments(J: np.ndarray, A_inv: np.ndarray, H: np.ndarray, K: np.ndarray) -> tuple[float, float]:
    """Mean and variance of ``r^T K r`` for ``r = (I - H) e``, ``e ~ N(0, I)``, ``H = J A^-1 J^T`` (a projection).

    ``Q = (I - H) K (I - H)``: ``tr(Q) = tr(K) - tr(K H)`` and ``tr(Q^2) = tr(K^2) - 2 tr(K^2 H) + tr((K H)^2)``,
    with ``tr(K H) = sum_i tr(K_i H_ii)``, ``tr(K^2 H) = sum_i tr(K_i^2 H_ii)`` and ``tr((K H)^2) = tr(Z^2)``,
    ``Z = (sum_i J_i^T K_i J_i) A^-1`` (p, p).
    """
    Ht = np.swapaxes(H, 1, 2)
    tr_K = float(np.trace(K, axis1=1, axis2=2).sum())
    tr_KH = float(np.sum(K * Ht))
    K2 = K @ K
    Z = (np.swapaxes(J, 1, 2) @ K @ J).sum(axis=0) @ A_inv
    tr_Q2 = float(np.trace(K2, axis1=1, axis2=2).sum()) - 2.0 * float(np.sum(K2 * Ht)) + float(np.trace(Z @ Z))
    return tr_K - tr_KH, 2.0 * tr_Q2


def sandwich_weight(test: SandwichTest) -> float:
    """The weight of the sandwich's excess over the model in :func:`honest_block`, in [0, 1).

    The positive-part James-Stein weight ``max(0, 1 - v / (R - 1)^2)`` of the evidence ``R - 1`` (``R`` =
    :attr:`SandwichTest.ratio`) against its spread for a right model, ``v = Var(R) = 2 / h``; zero for
    ``R <= 1``. A right model gets a small weight now and then (about 0.08 on average, measured on linear Gaussian
    models of 14-40 stations; the NEES of the block drops by about 2.5 %); a sandwich far above the model
    (``R - 1`` many times ``sqrt(v)``) gets nearly all its excess.
    """
    excess = test.ratio - 1.0
    if excess <= 0.0:
        return 0.0
    return max(0.0, 1.0 - (2.0 / test.dof) / excess**2)


def honest_block(test: SandwichTest, reported: np.ndarray, block: slice) -> tuple[np.ndarray, float]:
    """The covariance of ``block`` to report: the model's grown by the sandwich's excess, weighted by the evidence.

    ``reported + w M^(1/2) (E - I)_+ M^(1/2)``, ``E = M^(-1/2) S M^(-1/2)`` (``S``, ``M`` the block of the
    sandwich and of ``A^-1``; ``(.)_+`` the eigenvalues above 1 only) and ``w`` =
    :func:`sandwich_weight`: only the directions where the data show more spread than the model grow, so the
    report is never smaller than the model's. Measured on linear models of 18-22 stations with a per-station
    noise scale ``exp(N(0, 1))`` (heteroscedastic, the model homoscedastic): mean NEES of the block 6.2-6.4 where
    the model's is 42-48 and the sandwich reported on rejection (1 %) 7.5-7.8; on right models 5.8-6.0 where
    the model's is 5.9-6.1.

    Args:
        test: :func:`sandwich_test`'s result.
        reported: (l, l) the model's covariance of the block as reported (e.g. with Kenward-Roger's growth for the
            estimated components) [rad^2, m^2].
        block: the block's columns in ``test.sandwich``.

    Returns:
        ``(covariance, w)``: the (l, l) covariance to report and the weight ``w`` (0: ``reported`` unchanged).
    """
    C = np.asarray(reported, dtype=float)
    w = sandwich_weight(test)
    if w == 0.0:
        return C, 0.0
    S, M = test.sandwich[block, block], test.model[block, block]
    ev, V = np.linalg.eigh(M)
    root, inv_root = (V * np.sqrt(ev)) @ V.T, (V / np.sqrt(ev)) @ V.T
    e, U = np.linalg.eigh(symmetric(inv_root @ S @ inv_root))
    excess = root @ (U * np.maximum(e - 1.0, 0.0)) @ U.T @ root
    return symmetric(C + w * excess), w


def station_check(
    moments: tuple[np.ndarray, np.ndarray, np.ndarray], blocks: dict[str, slice], reported: dict[str, np.ndarray],
    alpha: float = ALPHA,
) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """The covariances to report of a station fit, each block grown by :func:`honest_block`, and the check's record.

    Args:
        moments: ``(r, Cov, J)`` per station: residuals (n, 6) [rad, m], the model's covariances (n, 6, 6) and the
            Jacobians (n, 6, p) (:meth:`~gtsam_handeye.weighting.components.VarianceComponents.station_moments`).
        blocks: the blocks tested by name (e.g. ``{"hand_eye": slice(0, 6), "robot_world": slice(6, 12)}``).
        reported: the model's covariance of each block by the same names [rad^2, m^2].
        alpha: the test's false-alarm rate.

    Returns:
        ``(covariances, record)``: the covariance of each block to report, and ``record`` with ``"reported"``
        ("model", or "model+sandwich" when a block grew), per block :meth:`SandwichTest.summary` and its
        ``weight``, or ``"reason"`` when there are too few stations to test (then the covariances are
        ``reported``).
    """
    r, cov, J = moments
    if len(r) < J.shape[2] + MIN_EXTRA_STATIONS:
        return dict(reported), {"reported": "model", "reason": f"{len(r)} stations for {J.shape[2]} parameters: "
                                f"the sandwich needs at least {J.shape[2] + MIN_EXTRA_STATIONS}"}
    rw, Jw = whiten(cov, r, J)
    parts = _StationSandwich.of(Jw, rw, alpha)
    out, record = {}, {}
    for name, block in blocks.items():
        test = _block_test(parts, block)
        out[name], w = honest_block(test, reported[name], block)
        record[name] = {**test.summary(), "weight": w}
    grown = any(v["weight"] > 0.0 for v in record.values())
    return out, {"reported": "model+sandwich" if grown else "model", **record}


__all__ = [
    "ALPHA",
    "MIN_EXTRA_STATIONS",
    "SandwichTest",
    "chi2_sf",
    "honest_block",
    "sandwich_test",
    "sandwich_weight",
    "station_check",
]
