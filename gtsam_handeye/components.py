"""The Gaussian noise model's owner of hand-eye factors: whitened factors and re-estimated variance components.

Frames: see docs/frames.md; the model and the re-estimation: :mod:`gtsam_handeye.variance` and
docs/noise.md.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from .noise import robust_estimator
from .results import WeightingRound
from .variance import (
    FISHER_SCORING_LIMIT,
    MODELS,
    VARIANCE_FLOOR,
    NoiseGroup,
    component_labels,
    component_matrices,
    covariances,
    inverse_information,
    scoring_step,
    sqrt_information,
)
from .weighting import AutoWeighting, default_lm_params


@dataclass
class VarianceComponents(AutoWeighting):
    """Hand-eye factors with a Gaussian noise model whose variance components are re-estimated.

    A drop-in for :class:`~gtsam_handeye.weighting.AutoWeighting` (same placement in graphs, ISAM2,
    :meth:`optimize`, history) for terms built with ``metric="gaussian"``.

    Args:
        terms: hand-eye terms with ``metric="gaussian"``.
        groups: the noise groups (default :data:`MODELS` ["isotropic"]).
        variances: start values of the components (K,) [rad^2, m^2 per axis; scale for "given"];
            default: from the residuals at the values of the first solve.
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
        camera_covariances: per term, None or (n, 6, 6) camera covariances in the camera frame.
        fixed: keep the given variances.
        robust: a robust kernel per factor (terms of one station each).
    """

    groups: tuple[NoiseGroup, ...] = MODELS["isotropic"]
    variances: np.ndarray | None = None
    camera_frame: str = "mounted"
    camera_covariances: Sequence[np.ndarray | None] | None = None
    _whitening: list[np.ndarray] = field(default_factory=list, repr=False)
    _graph: gtsam.NonlinearFactorGraph | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.terms = tuple(self.terms)
        if not self.terms:
            raise ValueError("VarianceComponents needs at least one term")
        if any(t.metric != "gaussian" for t in self.terms):
            raise ValueError("VarianceComponents needs terms built with metric='gaussian'")
        if self.camera_frame not in ("mounted", "fixed"):
            raise ValueError(f"camera_frame must be 'mounted' or 'fixed', got {self.camera_frame!r}")
        self.groups = tuple(self.groups)
        covs = self.camera_covariances
        self.camera_covariances = tuple(covs) if covs is not None else (None,) * len(self.terms)
        if len(self.camera_covariances) != len(self.terms):
            raise ValueError("camera_covariances needs one entry (None or (n, 6, 6)) per term")
        if self.variances is not None:
            self.variances = np.array(self.variances, dtype=float)
            if self.variances.shape != (len(self.labels),) or not np.all(self.variances >= 0):
                raise ValueError(f"variances must be {len(self.labels)} non-negative numbers ({self.labels})")
        elif self.fixed:
            raise ValueError("fixed=True needs the variances")
        self.sigmas = (1e-3, 1e-3)
        if self.robust is not None:
            robust_estimator(self.robust)

    @property
    def labels(self) -> list[str]:
        """The names of the variance components, e.g. ``["robot_tcp.rot", "robot_tcp.tra", ...]``."""
        return component_labels(self.groups)

    @property
    def sigmas_by_component(self) -> dict[str, float]:
        """The current sigma (square root of each variance) per component [rad, m per axis]."""
        if self.variances is None:
            return {}
        return {label: float(np.sqrt(v)) for label, v in zip(self.labels, self.variances)}

    # ---- factors -----------------------------------------------------------------------------------

    def _poses(self, values: gtsam.Values | None) -> dict[int, np.ndarray]:
        keys = {k for t in self.terms for k in t.keys}
        if values is None:
            return {k: np.eye(4) for k in keys}
        return {k: values.atPose3(k).matrix() for k in keys}

    def covariances(self, values: gtsam.Values) -> list[np.ndarray]:
        """The current per-station covariances ``Cov_i`` (n, 6, 6) of each term's residuals at ``values``."""
        return [covariances(Q, self._current()) for Q in self._q(values)]

    def implied_sigmas(self, values: gtsam.Values) -> tuple[float, float]:
        """The RMS rotation angle [rad] and translation [m] per station that the covariances imply."""
        covs = np.concatenate(self.covariances(values))
        return (float(np.sqrt(np.mean(np.trace(covs[:, :3, :3], axis1=1, axis2=2)))),
                float(np.sqrt(np.mean(np.trace(covs[:, 3:, 3:], axis1=1, axis2=2)))))

    def _current(self) -> np.ndarray:
        return self.variances if self.variances is not None else self._default_variances()

    def _q(self, values: gtsam.Values | None) -> list[np.ndarray]:
        poses = self._poses(values)
        assert self.camera_covariances is not None
        return [component_matrices(t, poses, self.groups, self.camera_frame, c)
                for t, c in zip(self.terms, self.camera_covariances)]

    def _factors(self) -> list[gtsam.CustomFactor]:
        if not self._whitening:
            variances = self.variances if self.variances is not None else self._default_variances()
            self._whitening = [sqrt_information(covariances(Q, variances)) for Q in self._q(None)]
        out = []
        for term, S in zip(self.terms, self._whitening):
            unit = gtsam.noiseModel.Unit.Create(term.rows)
            noise = unit if self.robust is None else gtsam.noiseModel.Robust.Create(robust_estimator(self.robust), unit)
            out.append(term.factor(noise, S))
        return out

    def _default_variances(self, r2: np.ndarray | None = None) -> np.ndarray:
        """Start values: the mean squared residual per axis block, shared by the groups."""
        rot, tra = (1e-6, 1e-6)
        if r2 is not None:
            rot, tra = max(r2[:3].mean(), VARIANCE_FLOOR), max(r2[3:].mean(), VARIANCE_FLOOR)
        out = []
        for group in self.groups:
            for _, E in group.components():
                if E is None:
                    out.append(1.0)
                else:
                    out.append(rot if np.trace(E[:3, :3]) > 0 else tra)
        return np.array(out) / len(self.groups)

    # ---- the re-estimation -------------------------------------------------------------------------

    def set_point(self, values: gtsam.Values) -> None:
        """Recompute the covariances (and the factors' whitening) at ``values`` with the current components."""
        self._set_state(self._current(), values)

    def reestimate(self, values: gtsam.Values, inner: int = 30) -> None:
        """Re-estimate the variance components at ``values`` (the poses held) and adopt them.

        Args:
            values: the poses of the terms' keys.
            inner: iterations of the fixed point at these poses.
        """
        self._set_state(self._estimate(values, inner=inner), values)

    def _state(self) -> Any:
        return self.variances

    def _set_state(self, state: Any, values: gtsam.Values) -> None:
        self.variances = np.array(state, dtype=float)
        self._whitening = [sqrt_information(covariances(Q, self._current())) for Q in self._q(values)]

    def _settled(self, old: Any, new: Any, rtol: float) -> bool:
        if old is None:
            return False
        old_s, new_s = np.sqrt(np.asarray(old)), np.sqrt(np.asarray(new))
        live = new_s > 1e-3 * max(float(new_s.max()), 1e-300)  # components that matter
        return bool(np.all(np.abs(new_s[live] / np.maximum(old_s[live], 1e-300) - 1.0) <= rtol))

    def _residuals(self, values: gtsam.Values) -> tuple[list[np.ndarray], list[np.ndarray], list[int]]:
        """Unwhitened residuals (n, 6) and Jacobians (n, 6, p) over the union of keys, per term."""
        keys = sorted({k for t in self.terms for k in t.keys})
        col = {k: 6 * j for j, k in enumerate(keys)}
        rs, Js = [], []
        for term in self.terms:
            r, H = term.residual([values.atPose3(k).matrix() for k in term.keys], True)
            assert H is not None
            r = r.reshape(term.size, 6)
            J = np.zeros((term.size, 6, 6 * len(keys)))
            for k, Hk in zip(term.keys, H):
                J[:, :, col[k]:col[k] + 6] = Hk.reshape(term.size, 6, 6)
            rs.append(r)
            Js.append(J)
        return rs, Js, keys

    def _estimate(self, values: gtsam.Values, inner: int = 8, tol: float = 1e-4) -> Any:
        """Variance components re-estimated at ``values`` (the fixed point above, iterated at this point)."""
        rs, Js, keys = self._residuals(values)
        Qs = self._q(values)
        if self.variances is None:
            r2 = np.mean(np.concatenate(rs) ** 2, axis=0)
            theta = self._default_variances(r2)
        else:
            theta = np.maximum(self.variances, VARIANCE_FLOOR)
        # Information the rest of the graph holds about these keys (0 standalone): C^-1 = N_own + N_other.
        n_other = self._other_information(values, keys, Qs, Js, theta)
        K = len(theta)
        scoring = K * sum(len(r) for r in rs) <= FISHER_SCORING_LIMIT
        for _ in range(inner):
            W = [np.linalg.inv(covariances(Q, theta)) for Q in Qs]
            Us = [Wi @ J for Wi, J in zip(W, Js)]  # (n, 6, p)
            N = n_other + sum(np.tensordot(J, U, axes=([0, 1], [0, 1])) for J, U in zip(Js, Us))
            C = inverse_information(N)
            q, trace, S = np.zeros(K), np.zeros(K), np.zeros((K, K))
            for r, Q, Wi, U in zip(rs, Qs, W, Us):
                n = len(r)
                Wr = (Wi @ r[..., None])[..., 0]  # (n, 6)
                V = (U @ C) @ np.swapaxes(U, -1, -2)  # (n, 6, 6): the fitted part of W
                Qf = Q.reshape(K, n * 36)
                q += Qf @ (Wr[:, :, None] * Wr[:, None, :]).reshape(n * 36)
                trace += Qf @ np.swapaxes(Wi - V, -1, -2).reshape(n * 36)  # tr(P Q_k), P_i = W_i - V_i
                if scoring:
                    WQ = Wi[None] @ Q  # (K, n, 6, 6)
                    WQt = np.swapaxes(WQ, -1, -2).reshape(K, n * 36)
                    A = np.sum(np.swapaxes(U, -1, -2)[None] @ (Q @ U[None]), axis=1)  # sum_i U_i^T Q_k,i U_i
                    CA = C[None] @ A
                    S += (WQ.reshape(K, n * 36) @ WQt.T  # tr(P Q_k P Q_l), P = W - U C U^T
                          - 2.0 * (V[None] @ Q).reshape(K, n * 36) @ WQt.T
                          + np.tensordot(CA, np.swapaxes(CA, -1, -2), axes=([1, 2], [1, 2])))
            new = scoring_step(theta, q, trace, S if scoring else None)
            done = bool(np.all(np.abs(new - theta) <= tol * np.maximum(new, 1e-300)))
            theta = new
            if done:
                break
        return theta

    def _other_information(self, values: gtsam.Values, keys: list[int], Qs: list[np.ndarray],
                           Js: list[np.ndarray], theta: np.ndarray) -> np.ndarray:
        """The information (6p, 6p) about ``keys`` from the graph's other factors (zero without a graph)."""
        p = 6 * len(keys)
        if self._graph is None or len(self.indices) != len(self.terms):
            return np.zeros((p, p))
        others = gtsam.NonlinearFactorGraph()
        own = set(self.indices)
        for i in range(self._graph.size()):
            if i not in own and self._graph.at(i) is not None:
                others.add(self._graph.at(i))
        if others.size() == 0:
            return np.zeros((p, p))
        # Condition the other factors' information on these keys: the joint information of the whole graph
        # minus this owner's own (at the current whitening).
        try:
            C_all = gtsam.Marginals(self._graph, values).jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()
        except RuntimeError:
            return np.zeros((p, p))
        W = [S.swapaxes(-1, -2) @ S for S in self._whitening]
        n_own = sum(np.sum(np.swapaxes(J, -1, -2) @ Wi @ J, axis=0) for J, Wi in zip(Js, W))
        other = np.linalg.inv(C_all) - n_own
        return 0.5 * (other + other.T)

    # ---- records, cost, uncertainty ----------------------------------------------------------------

    def mahalanobis(self, values: gtsam.Values) -> np.ndarray:
        """Squared whitened residual ``d_i^2 = r_i^T inv(Cov_i) r_i`` per station or motion, (n,)."""
        rs, _, _ = self._residuals(values)
        Ws = self._whitening or [sqrt_information(covariances(Q, self._current())) for Q in self._q(values)]
        return np.concatenate([np.sum(np.einsum("nab,nb->na", S, r) ** 2, axis=1) for r, S in zip(rs, Ws)])

    def cost(self, values: gtsam.Values) -> float:
        """Sum of the squared whitened residuals (twice the hand-eye factors' GTSAM error)."""
        return float(np.sum(self.mahalanobis(values)))

    def log_likelihood(self, values: gtsam.Values) -> float:
        """Gaussian log-likelihood of the residuals at ``values`` with the current covariances."""
        covs = self.covariances(values)
        rs, _, _ = self._residuals(values)
        total = 0.0
        for r, cov in zip(rs, covs):
            _, logdet = np.linalg.slogdet(cov)
            d2 = np.einsum("na,na->n", r, np.linalg.solve(cov, r[..., None])[..., 0])
            total += float(np.sum(d2 + logdet + 6 * np.log(2 * np.pi)))
        return -0.5 * total

    def _round(self, values: gtsam.Values, iterations: int | None, new: Any) -> WeightingRound:
        e = self.errors(values)
        rms = np.sqrt(np.mean(e**2, axis=0))
        return WeightingRound(
            index=len(self.history), sigma_rot=float(rms[0]), sigma_tra=float(rms[1]),
            ratio=float(rms[1] / max(rms[0], 1e-300)), rms_theta=float(rms[0]), rms_tra=float(rms[1]),
            cost=self._graph_cost(values), iterations=iterations,
            variances=dict(zip(self.labels, (float(v) for v in new))),
        )

    def _graph_cost(self, values: gtsam.Values) -> float:
        """Sum of squared whitened residuals of these factors: twice their error in the graph being solved."""
        if self._graph is None or len(self.indices) != len(self.terms):
            return self.cost(values)
        return 2.0 * float(sum(self._graph.at(i).error(values) for i in self.indices))

    def marginals(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Marginals:
        """``gtsam.Marginals`` of ``graph`` at ``values``: the factors are Gaussian, no correction needed."""
        self._check_indices(graph)
        return gtsam.Marginals(graph, values)

    def optimize(  # type: ignore[override]
        self,
        graph: gtsam.NonlinearFactorGraph,
        initial: gtsam.Values,
        params: gtsam.LevenbergMarquardtParams | None = None,
        max_rounds: int = 20,
        rtol: float = 1e-2,
        progress: Callable[[WeightingRound], None] | None = None,
    ) -> gtsam.Values:
        """Solve ``graph`` (holding these factors) and re-estimate the variance components between solves.

        Round k: re-estimate the components at the current poses (the graph's other factors enter the
        redundancy correction), swap the factors, solve. It stops when no component's sigma changed by
        more than ``rtol`` (default 1e-2: weights within 1 % cost an efficiency of order 1e-4); the last
        solve's weights are then those of the returned estimate, to that tolerance.

        Args:
            graph: the user's graph, holding these factors at :attr:`indices` (added if not yet).
            initial: initial values of every variable of ``graph``; not modified.
            params: LM parameters (default: :func:`~gtsam_handeye.weighting.default_lm_params` with a
                relative tolerance of 1e-10).
            max_rounds: maximum number of solves.
            rtol: relative change of every component's sigma at which the weighting counts as settled.
            progress: called with each recorded round.

        Returns:
            The solution of the last solve.
        """
        if len(self.indices) != len(self.terms):
            self.add_to(graph)
        if params is None:
            params = default_lm_params()
            params.setRelativeErrorTol(1e-10)
        self._graph = graph
        try:
            values = initial
            if not self.fixed:
                self._set_state(self._estimate(values), values)
                self.replace_in(graph)
            self.converged = self.fixed
            for _ in range(1 if self.fixed else max_rounds):
                optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
                values = optimizer.optimize()
                new = self._state() if self.fixed else self._estimate(values)
                rnd = self._round(values, int(optimizer.iterations()), new)
                self.history.append(rnd)
                if progress:
                    progress(rnd)
                if self.fixed:
                    break
                self.converged = self._settled(self._state(), new, rtol)
                self._set_state(new, values)
                self.replace_in(graph)
                if self.converged:
                    break
            return values
        finally:
            self._graph = None
