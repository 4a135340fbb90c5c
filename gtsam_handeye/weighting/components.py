"""The Gaussian noise model's owner of hand-eye factors: whitened factors and re-estimated variance components.

Frames: see docs/frames.md; the model and the re-estimation: :mod:`gtsam_handeye.weighting.variance` and
docs/noise.md.

Speed: every linearisation point is evaluated once. The terms remember the residuals and Jacobians of
their last points (:meth:`~gtsam_handeye.factors.terms.HandEyeTerm.evaluate`: LM's ``error()`` at an accepted step,
its ``linearize()``, the re-estimation and the cost of a round share one evaluation); a weighting
remembers, per point, the stations of all its terms stacked (residuals, Jacobians, component matrices and
the re-estimation's :class:`~gtsam_handeye.weighting.variance.RemlSums`), so that the fixed point's iterations are a
few batched numpy products over all stations; the component matrices of the robot's groups, which do not
depend on the poses, are computed once per term.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, ClassVar

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.callback import key_columns, point_key, read_variables
from gtsam_handeye.factors.noise import robust_estimator
from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.results import WeightingRound
from gtsam_handeye.weighting.base import FactorWeighting
from gtsam_handeye.weighting.variance import (
    CLOCK_START_S,
    FISHER_SCORING_LIMIT,
    MODELS,
    POSE_FREE_GROUPS,
    VARIANCE_FLOOR,
    NoiseGroup,
    RemlSums,
    component_labels,
    component_matrices,
    covariances,
    scoring_step,
    sqrt_information,
)

#: Linearisation points whose residuals and component matrices a weighting remembers.
_REMEMBERED_POINTS = 2
#: Fixed-point iterations of the components per solve: the rounds iterate the fixed point anyway, and at
#: the poses of one round a few steps are as good as many (measured: 3 vs 8 changes no result beyond the
#: rounds' tolerance, at half the time).
INNER_PER_ROUND = 3
#: A component counts as settled when its sigma changed by at most the rounds' ``rtol`` or its variance by
#: at most this many of its standard errors (``sqrt(2 diag(S^-1))``): a component the data hardly determine
#: (e.g. a station noise beside a drift) wanders within its uncertainty without changing the estimate.
SETTLED_SE = 0.1


class _Point:
    """Everything the re-estimation needs at one linearisation point, over the stations of all terms.

    N is the number of stations (or motions) of all terms, in term order; K the number of components.

    Attributes:
        keys: the terms' keys, sorted: the columns of ``J`` are the keys' tangents (6 per pose, 1 per float)
            in this order (:attr:`columns`).
        r: (N, 6) unwhitened residuals ``[phi; a]`` [rad, m] (read-only).
        J: (N, 6, 6 len(keys)) their Jacobians with respect to the keys (GTSAM's right tangent).
        Q: (K, N, 6, 6) the component matrices ``Q_k,i`` (:func:`~gtsam_handeye.weighting.variance.component_matrices`).
    """

    def __init__(self, terms: Sequence[HandEyeTerm], poses: dict[int, np.ndarray], groups: Sequence[NoiseGroup],
                 camera_frame: str, camera_covariances: Sequence[np.ndarray | None]) -> None:
        self.keys = sorted(poses)
        self.columns = key_columns(self.keys, {k: d for t in terms for k, d in zip(t.keys, t.key_dims)})
        self._terms, self._poses = terms, poses
        self._groups, self._camera_frame, self._camera_covariances = groups, camera_frame, camera_covariances
        self._r: np.ndarray | None = None
        self._J: np.ndarray | None = None
        self._Q: np.ndarray | None = None
        self._sums: RemlSums | None = None

    @property
    def r(self) -> np.ndarray:
        if self._r is None:
            self._evaluate()
        assert self._r is not None
        return self._r

    @property
    def J(self) -> np.ndarray:
        if self._J is None:
            self._evaluate()
        assert self._J is not None
        return self._J

    @property
    def Q(self) -> np.ndarray:
        if self._Q is None:
            Qs = [self._blocks(t, c) for t, c in zip(self._terms, self._camera_covariances)]
            self._Q = Qs[0] if len(Qs) == 1 else np.concatenate(Qs, axis=1)
        return self._Q

    def _blocks(self, term: HandEyeTerm, camera_covariance: np.ndarray | None) -> np.ndarray:
        """:func:`~gtsam_handeye.weighting.variance.component_matrices` of one term, the pose-free groups' once per
        term."""
        blocks = []
        for group in self._groups:
            if group.name in POSE_FREE_GROUPS:
                key = ("component_matrices", group, self._camera_frame)
                blocks.append(term.remember(key, _PoseFreeBlocks(term, group, self._camera_frame)))
            else:
                blocks.append(component_matrices(term, self._poses, [group], self._camera_frame, camera_covariance))
        return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)

    @property
    def sums(self) -> RemlSums:
        """The re-estimation's sums at this point (:class:`~gtsam_handeye.weighting.variance.RemlSums`)."""
        if self._sums is None:
            self._sums = RemlSums(self.r, self.J, self.Q)
        return self._sums

    def _evaluate(self) -> None:
        col = self.columns
        n = sum(t.size for t in self._terms)
        r = np.empty((n, 6))
        J = np.zeros((n, 6, max(c.stop for c in col.values())))
        start = 0
        for term in self._terms:
            rt, H = term.evaluate([self._poses[k] for k in term.keys])
            stop = start + term.size
            r[start:stop] = rt.reshape(term.size, 6)
            for k, Hk in zip(term.keys, H):
                J[start:stop, :, col[k]] = Hk.reshape(term.size, 6, -1)
            start = stop
        r.setflags(write=False)
        J.setflags(write=False)
        self._r, self._J = r, J


@dataclass(frozen=True)
class _PoseFreeBlocks:
    """``component_matrices`` (read-only) of a group whose maps do not depend on the poses."""

    term: HandEyeTerm
    group: NoiseGroup
    camera_frame: str

    def __call__(self) -> np.ndarray:
        poses = {k: np.eye(4) for k in self.term.keys}  # unused by these groups' maps
        Q = component_matrices(self.term, poses, [self.group], self.camera_frame)
        Q.setflags(write=False)
        return Q


@dataclass
class VarianceComponents(FactorWeighting):
    """Hand-eye factors with a Gaussian noise model whose variance components are re-estimated.

    A drop-in for :class:`~gtsam_handeye.weighting.auto.AutoWeighting` (the same base: placement in graphs,
    ISAM2, :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize`, history) for terms built with
    ``metric="gaussian"``. Round k of ``optimize``: re-estimate the components at the current poses (the
    graph's other factors enter the redundancy correction), swap the factors, solve. It stops when no
    component's sigma changed by more than ``rtol`` (default 1e-2: weights within 1 % cost an efficiency of
    order 1e-4); the last solve's weights are then those of the returned estimate, to that tolerance.

    Args:
        terms: hand-eye terms with ``metric="gaussian"``.
        groups: the noise groups (default :data:`MODELS` ["isotropic"]).
        variances: start values of the components (K,) [rad^2, m^2 per axis; scale for "given"];
            default: from the residuals at the values of the first solve.
        camera_frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand).
        camera_covariances: per term, None or (n, 6, 6) camera covariances in the camera frame.
        fixed: keep the given variances.
        robust: a robust kernel per factor (terms of one station each).
        minimum: optional (K,) lower bounds of the estimated components (e.g. a drift that may vanish must
            not whiten its links by 1e12: a bound keeps the solver's system well conditioned).
    """

    groups: tuple[NoiseGroup, ...] = MODELS["isotropic"]
    variances: np.ndarray | None = None
    camera_frame: str = "mounted"
    camera_covariances: Sequence[np.ndarray | None] | None = None
    minimum: np.ndarray | None = None
    #: (N, 6, 6) ``S_i`` of every station of every term (``S_i^T S_i = inv(Cov_i)``): the factors' whitening.
    _sqrt_information: np.ndarray | None = field(default=None, repr=False)
    _graph: gtsam.NonlinearFactorGraph | None = field(default=None, repr=False)
    _points: dict[Any, _Point] = field(default_factory=dict, repr=False)
    _keys: list[int] = field(default_factory=list, repr=False)
    _dims: dict[int, int] = field(default_factory=dict, repr=False)
    #: The last re-estimation's S (the components' information is S / 2), or None.
    _fisher: np.ndarray | None = field(default=None, repr=False)
    _offsets: list[int] = field(default_factory=list, repr=False)

    default_rtol: ClassVar[float] = 1e-2
    round_tol: ClassVar[float] = 1e-10
    final_tol: ClassVar[float] = 1e-10
    final_solve: ClassVar[bool] = False

    def __post_init__(self) -> None:
        super().__post_init__()
        if any(t.metric != "gaussian" for t in self.terms):
            raise ValueError("VarianceComponents needs terms built with metric='gaussian'")
        if self.camera_frame not in ("mounted", "fixed"):
            raise ValueError(f"camera_frame must be 'mounted' or 'fixed', got {self.camera_frame!r}")
        self.groups = tuple(self.groups)
        self._keys = sorted({k for t in self.terms for k in t.keys})
        self._dims = {k: d for t in self.terms for k, d in zip(t.keys, t.key_dims)}
        self._offsets = [int(i) for i in np.cumsum([t.size for t in self.terms])[:-1]]  # each term's first station
        covs = self.camera_covariances
        self.camera_covariances = tuple(covs) if covs is not None else (None,) * len(self.terms)
        if len(self.camera_covariances) != len(self.terms):
            raise ValueError("camera_covariances needs one entry (None or (n, 6, 6)) per term")
        if self.variances is not None:
            given = np.asarray(self.variances) if not isinstance(self.variances, str) else np.array("")
            if given.dtype.kind not in "fiu":
                raise validation.ArgumentTypeError(f"variances must be {len(self.labels)} real numbers "
                                                   f"({self.labels}), got {type(self.variances).__name__}")
            self.variances = np.array(given, dtype=float)
            if self.variances.shape != (len(self.labels),) or not np.all(self.variances >= 0):
                raise ValueError(f"variances must be {len(self.labels)} non-negative numbers ({self.labels})")
        elif self.fixed:
            raise ValueError("fixed=True needs the variances")
        if self.minimum is not None:
            self.minimum = np.array(self.minimum, dtype=float)
            if self.minimum.shape != (len(self.labels),) or not np.all(self.minimum >= 0):
                raise ValueError(f"minimum must be {len(self.labels)} non-negative numbers ({self.labels})")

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

    # ---- the linearisation points ------------------------------------------------------------------

    def _poses(self, values: gtsam.Values | None) -> dict[int, np.ndarray]:
        if values is None:
            return {k: np.eye(4) if self._dims[k] == 6 else np.ones(1) for k in self._keys}
        try:
            return dict(zip(self._keys, read_variables(values, self._keys, [self._dims[k] for k in self._keys])))
        except (RuntimeError, AttributeError, TypeError):  # say which key, instead of gtsam's RuntimeError
            for term in self.terms:
                term.poses_at(values)
            raise

    def _point(self, values: gtsam.Values | None) -> _Point:
        """The residuals and component matrices at ``values`` (identity poses for None), remembered."""
        poses = self._poses(values)
        key = (point_key(list(poses.values())), self.groups, self.camera_frame, id(self.camera_covariances))
        point = self._points.pop(key, None)  # re-inserted below: the most recently used point comes last
        if point is None:
            assert self.camera_covariances is not None
            point = _Point(self.terms, poses, self.groups, self.camera_frame, self.camera_covariances)
            while len(self._points) >= _REMEMBERED_POINTS:
                self._points.pop(next(iter(self._points)))
        self._points[key] = point
        return point

    def _split(self, stacked: np.ndarray) -> list[np.ndarray]:
        """Per-term views of an array over all stations (axis 0), in the order of :attr:`terms`."""
        return np.split(stacked, self._offsets) if self._offsets else [stacked]

    # ---- factors -----------------------------------------------------------------------------------

    def covariances(self, values: gtsam.Values) -> list[np.ndarray]:
        """The current per-station covariances ``Cov_i`` (n, 6, 6) of each term's residuals at ``values``."""
        return self._split(covariances(self._point(values).Q, self._current()))

    def implied_sigmas(self, values: gtsam.Values) -> tuple[float, float]:
        """The RMS rotation angle [rad] and translation [m] per station that the covariances imply."""
        covs = covariances(self._point(values).Q, self._current())
        return (float(np.sqrt(np.mean(np.trace(covs[:, :3, :3], axis1=1, axis2=2)))),
                float(np.sqrt(np.mean(np.trace(covs[:, 3:, 3:], axis1=1, axis2=2)))))

    def _current(self) -> np.ndarray:
        return self.variances if self.variances is not None else self._default_variances()

    def _factors(self) -> list[gtsam.CustomFactor]:
        if self._sqrt_information is None:
            self._sqrt_information = sqrt_information(covariances(self._point(None).Q, self._current()))
        out = []
        for term, S in zip(self.terms, self._split(self._sqrt_information)):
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
                elif group.structure == "scalar":
                    out.append(CLOCK_START_S**2 * len(self.groups))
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
        inner = validation.as_count(inner, "inner")
        self._set_state(self._estimate(values, inner=inner), values)

    def _state(self) -> Any:
        return self.variances

    def _set_state(self, state: Any, values: gtsam.Values) -> None:
        self.variances = np.array(state, dtype=float)
        self._sqrt_information = sqrt_information(covariances(self._point(values).Q, self._current()))

    def _settled(self, old: Any, new: Any, rtol: float) -> bool:
        if old is None:
            return False
        old_s, new_s = np.sqrt(np.asarray(old)), np.sqrt(np.asarray(new))
        live = new_s > 1e-3 * max(float(new_s.max()), 1e-300)  # components that matter
        within = np.abs(new_s / np.maximum(old_s, 1e-300) - 1.0) <= rtol
        if self._fisher is not None:  # or a change well inside the component's own uncertainty
            se = np.sqrt(np.maximum(2.0 * np.diag(np.linalg.pinv(self._fisher, hermitian=True)), 0.0))
            within |= np.abs(np.asarray(new) - np.asarray(old)) <= SETTLED_SE * se
        return bool(np.all(within[live]))

    def _estimate(self, values: gtsam.Values, inner: int = 8, tol: float = 1e-4) -> Any:
        """Variance components re-estimated at ``values`` (the fixed point above, iterated at this point)."""
        point = self._point(values)
        r, Q = point.r, point.Q
        if self.variances is None:
            theta = self._default_variances(np.mean(r**2, axis=0))
        else:
            theta = np.maximum(self.variances, VARIANCE_FLOOR)
        # Information the rest of the graph holds about these keys (0 standalone): C^-1 = N_own + N_other.
        n_other = self._other_information(values, point)
        scoring = len(theta) * len(r) <= FISHER_SCORING_LIMIT
        sums = point.sums
        for _ in range(inner):
            q, trace, S = sums(covariances(Q, theta), n_other, scoring)
            new = scoring_step(theta, q, trace, S, quasi=not sums.exact_fisher)
            if self.minimum is not None:
                new = np.maximum(new, self.minimum)
            done = bool((np.abs(new - theta) <= tol * np.maximum(new, 1e-300)).all())
            theta = new
            if done:
                break
        self._fisher = S
        return theta

    def _other_information(self, values: gtsam.Values, point: _Point) -> np.ndarray:
        """The information (6p, 6p) about the point's keys from the graph's other factors (zero without)."""
        p = point.J.shape[2]
        graph = self._graph
        if graph is None or len(self.indices) != len(self.terms) or graph.size() == len(self.indices):
            return np.zeros((p, p))
        others = gtsam.NonlinearFactorGraph()
        own = set(self.indices)
        for i in range(graph.size()):
            if i not in own and graph.at(i) is not None:
                others.add(graph.at(i))
        if others.size() == 0:
            return np.zeros((p, p))
        # Condition the other factors' information on these keys: the joint information of the whole graph
        # minus this owner's own (at the current whitening).
        try:
            C_all = gtsam.Marginals(graph, values).jointMarginalCovariance(gtsam.KeyVector(point.keys)).fullMatrix()
        except RuntimeError:
            return np.zeros((p, p))
        S = self._sqrt_information
        assert S is not None
        SJ = S @ point.J
        n_own = np.tensordot(SJ, SJ, axes=([0, 1], [0, 1]))
        other = np.linalg.inv(C_all) - n_own
        return 0.5 * (other + other.T)

    # ---- records, cost, uncertainty ----------------------------------------------------------------

    def mahalanobis(self, values: gtsam.Values) -> np.ndarray:
        """Squared whitened residual ``d_i^2 = r_i^T inv(Cov_i) r_i`` per station or motion, (n,)."""
        point = self._point(values)
        S = self._sqrt_information
        if S is None:
            S = sqrt_information(covariances(point.Q, self._current()))
        return np.sum(np.einsum("nab,nb->na", S, point.r) ** 2, axis=1)

    def cost(self, values: gtsam.Values) -> float:
        """Sum of the squared whitened residuals (twice the hand-eye factors' GTSAM error)."""
        return float(np.sum(self.mahalanobis(values)))

    def log_likelihood(self, values: gtsam.Values) -> float:
        """Gaussian log-likelihood of the residuals at ``values`` with the current covariances."""
        point = self._point(values)
        cov = covariances(point.Q, self._current())
        _, logdet = np.linalg.slogdet(cov)
        d2 = np.einsum("na,na->n", point.r, np.linalg.solve(cov, point.r[..., None])[..., 0])
        return -0.5 * float(np.sum(d2 + logdet + 6 * np.log(2 * np.pi)))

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

    def corrected_covariance(self, values: gtsam.Values) -> tuple[list[int], np.ndarray]:
        """The joint covariance of the terms' keys including the estimated components' uncertainty.

        ``gtsam.Marginals`` at the estimated components, grown by
        :func:`gtsam_handeye.covariance.uncertainty.kenward_roger`; the information of the graph's other factors is
        included while :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` runs, or when the graph is
        passed through :meth:`marginals` first.

        Args:
            values: the solution (the poses of every key of the terms).

        Returns:
            ``(keys, covariance)``: the keys, sorted, and their joint covariance [rad, m; a float key in its
            unit] with the block of each key at :meth:`columns` ``[key]`` (6 rows per pose, 1 per float).
        """
        from gtsam_handeye.covariance.uncertainty import inverse_information, kenward_roger

        point = self._point(values)
        N = self.information(values)
        return list(point.keys), kenward_roger(point.J, point.Q, self._current(), inverse_information(N))

    def information(self, values: gtsam.Values) -> np.ndarray:
        """The information ``sum_i J_i^T inv(Cov_i) J_i`` (p, p) about the terms' keys at ``values`` (columns:
        :meth:`columns`), with the graph's other factors' while
        :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` runs."""
        point = self._point(values)
        W = np.linalg.inv(covariances(point.Q, self._current()))
        J = point.J
        p = J.shape[2]
        return J.reshape(-1, p).T @ (W @ J).reshape(-1, p) + self._other_information(values, point)

    def columns(self) -> dict[int, slice]:
        """The rows / columns of each key in :meth:`corrected_covariance` (6 per pose, 1 per float)."""
        return key_columns(self._keys, self._dims)

    def marginals(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Marginals:
        """``gtsam.Marginals`` of ``graph`` at ``values``: the factors are Gaussian, no correction needed."""
        self._check_indices(graph)
        validation.check_initial(graph, values, "values")
        return gtsam.Marginals(graph, values)

    # ---- the rounds of optimize() ------------------------------------------------------------------

    def _estimate_round(self, values: gtsam.Values) -> Any:
        return self._estimate(values, inner=INNER_PER_ROUND)

    def _final_state(self, values: gtsam.Values) -> Any:
        return self._state()  # the only solve with fixed variances

    @contextlib.contextmanager
    def _solving(self, graph: gtsam.NonlinearFactorGraph) -> Iterator[None]:
        self._graph = graph  # the other factors' information enters the re-estimation
        try:
            yield
        finally:
            self._graph = None
