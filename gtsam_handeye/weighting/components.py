"""The Gaussian noise model's owner of hand-eye factors: whitened factors and re-estimated variance components.

Frames: see docs/frames.md; the model and the re-estimation: :mod:`gtsam_handeye.weighting.variance` and
docs/noise.md.

Speed: every linearisation point is evaluated once. The terms remember the residuals and Jacobians of
their last points (:meth:`~gtsam_handeye.factors.terms.HandEyeTerm.evaluate`: LM's ``error()`` at an accepted step,
its ``linearize()``, the re-estimation and the cost of a round share one evaluation); a weighting
remembers, per point, the stations of all its terms stacked (residuals, Jacobians, component matrices and
the re-estimation's :class:`~gtsam_handeye.weighting.reml.RemlSums`), so that the fixed point's iterations are a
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
from gtsam_handeye.results import WeightingRound
from gtsam_handeye.weighting.base import FactorWeighting, Solver, default_lm_params
from gtsam_handeye.weighting.lm import PYTHON_LM_KEYS, DenseSystem, LevenbergMarquardt, dense_optimize
from gtsam_handeye.weighting.point import Columns, Point
from gtsam_handeye.weighting.reml import (
    FISHER_SCORING_LIMIT,
    bounded_step,
    inverse_information,
    scoring_step,
    standard_errors,
)
from gtsam_handeye.weighting.variance import (
    CLOCK_START_S,
    MODELS,
    VARIANCE_FLOOR,
    NoiseGroup,
    component_labels,
    covariances,
    inverse_covariances,
    sqrt_information,
    squared_distances_logdets,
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
#: The most coordinates :meth:`VarianceComponents.information` forms densely (a drift model of about 330
#: stations; its dense Jacobians then take 60 MB).
DENSE_COORDINATES = 2000
#: Fixed-point iterations per round with the linearised re-solve: each is a step of restricted maximum
#: likelihood of the linearised model, so they converge within a round (measured, drift model of 1,000
#: stations: 4 rounds; 3 iterations per round took 13 rounds, iterations at poses held 20 and more).
INNER_RESOLVED = 30
#: The iterations with the linearised re-solve stop when every component changed by at most this many of its
#: standard errors (a component on its way to zero would otherwise take every iteration).
INNER_SE = 0.05
#: On many stations of few keys the first re-estimations of an optimize() (the start's and the first
#: round's) take the multiplicative steps; the bounded Newton steps (``VarianceComponents._estimate_scored``,
#: whose Fisher matrix costs about 50 ms on 10,000 stations) only when the first round did not settle.
SCORED_AFTER = 2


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
    _points: dict[Any, Point] = field(default_factory=dict, repr=False)
    _columns: Columns | None = field(default=None, repr=False)
    _keys: list[int] = field(default_factory=list, repr=False)
    _dims: dict[int, int] = field(default_factory=dict, repr=False)
    #: The last re-estimation's S (the components' information is S / 2), or None.
    _fisher: np.ndarray | None = field(default=None, repr=False)
    #: The standard errors of :attr:`_fisher` when the last re-estimation formed them, else None.
    _fisher_se: np.ndarray | None = field(default=None, repr=False)
    _offsets: list[int] = field(default_factory=list, repr=False)
    #: The last re-solved round's change of log theta, and the share of it the rounds take (:meth:`_estimate_round`).
    _last_change: np.ndarray | None = field(default=None, repr=False)
    _damping: float = field(default=1.0, repr=False)
    #: Re-estimations of the current optimize() on many stations of few keys (:meth:`_estimate_round`).
    _dense_rounds: int = field(default=0, repr=False)
    #: The whitening of the factors last placed in a graph (:meth:`add_to`, :meth:`replace_in`): the graph's, while it
    #: is :attr:`_sqrt_information`.
    _placed: np.ndarray | None = field(default=None, repr=False)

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

    def _point(self, values: gtsam.Values | None) -> Point:
        """The residuals and component matrices at ``values`` (identity poses for None), remembered."""
        poses = self._poses(values)
        # The groups and camera covariances by identity (a point holds both: no other object takes their ids
        # while it is remembered), not by hashing every group on each lookup.
        key = (point_key(list(poses.values())), id(self.groups), self.camera_frame, id(self.camera_covariances))
        point = self._points.pop(key, None)  # re-inserted below: the most recently used point comes last
        if point is None:
            assert self.camera_covariances is not None
            point = Point(self.terms, poses, self.groups, self.camera_frame, self.camera_covariances,
                          self._columns_of())
            while len(self._points) >= _REMEMBERED_POINTS:
                self._points.pop(next(iter(self._points)))
        self._points[key] = point
        return point

    def _columns_of(self) -> Columns:
        """The terms' :class:`~gtsam_handeye.weighting.point.Columns` (one term's: shared by its weightings)."""
        if self._columns is None:
            terms = self.terms
            self._columns = (terms[0].remember(("columns",), lambda: Columns(terms)) if len(terms) == 1
                             else Columns(terms))
        return self._columns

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

    def _placed_factors(self) -> None:
        self._placed = self._sqrt_information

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

    def reestimate(self, values: gtsam.Values, inner: int = 30, whiten: bool = True) -> None:
        """Re-estimate the variance components at ``values`` (the poses held) and adopt them.

        Args:
            values: the poses of the terms' keys.
            inner: iterations of the fixed point at these poses.
            whiten: also whiten the factors with them (False: only :attr:`variances` change, e.g. to compare
                models by their likelihood before any factor is built).
        """
        inner = validation.as_count(inner, "inner")
        estimate = self._estimate(values, inner=inner)
        if whiten:
            self._set_state(estimate, values)
        else:
            self.variances = np.array(estimate, dtype=float)
            self._sqrt_information = None

    def _state(self) -> Any:
        return self.variances

    def _set_state(self, state: Any, values: gtsam.Values) -> None:
        self.variances = np.array(state, dtype=float)
        self._sqrt_information = sqrt_information(self._point(values).covariances(self._current()))

    def _settled(self, old: Any, new: Any, rtol: float) -> bool:
        if old is None:
            return False
        old_s, new_s = np.sqrt(np.asarray(old)), np.sqrt(np.asarray(new))
        live = new_s > 1e-3 * max(float(new_s.max()), 1e-300)  # components that matter
        within = np.abs(new_s / np.maximum(old_s, 1e-300) - 1.0) <= rtol
        if self._fisher is not None:  # or a change well inside the component's own uncertainty
            se = standard_errors(self._fisher) if self._fisher_se is None else self._fisher_se
            within |= np.abs(np.asarray(new) - np.asarray(old)) <= SETTLED_SE * se
        return bool(np.all(within[live]))

    def _estimate(self, values: gtsam.Values, inner: int = 8, tol: float = 1e-4, resolve: bool = False,
                  settle: float | None = None) -> Any:
        """Variance components re-estimated at ``values`` (the fixed point above, iterated at this point).

        ``resolve``: each iteration takes the residuals of the linearised re-solve with its weights
        (:class:`~gtsam_handeye.weighting.reml.RemlSums` ``shift_from``), as the rounds of
        :meth:`optimize` do for many keys (a drift model, whose track moves with the weights); else the
        residuals at ``values`` as they are. ``settle``: the iterations also stop when every change is within
        this many of its standard error, and S is formed once (the first iteration's; the steps are then the
        quasi-Newton ones of :func:`~gtsam_handeye.weighting.reml.scoring_step`, whose fixed point is unchanged).
        """
        point = self._point(values)
        r = point.r
        if self.variances is None:
            theta = self._default_variances(np.mean(r**2, axis=0))
        else:
            theta = np.maximum(self.variances, VARIANCE_FLOOR)
        # Information the rest of the graph holds about these keys (0 standalone): C^-1 = N_own + N_other.
        n_other = self._other_information(values, point)
        scoring = resolve or len(theta) * len(r) <= FISHER_SCORING_LIMIT
        sums = point.sums
        shift_from = sums.gradient(point.covariances(self._current())) if resolve else None
        once = resolve or settle is not None  # S formed once per call (an approximation anyway when resolved)
        settle = INNER_SE if resolve else settle
        S = se = None
        for _ in range(inner):
            fresh = scoring and (S is None or not once)
            q, trace, S_new = sums(point.covariances(theta), n_other, fresh, shift_from)
            new = scoring_step(theta, q, trace, S_new if fresh else S, quasi=not (sums.exact_fisher and fresh))
            if fresh:
                S, se = S_new, None
            if self.minimum is not None:
                new = np.maximum(new, self.minimum)
            step = np.abs(new - theta)
            done = bool((step <= tol * np.maximum(new, 1e-300)).all())
            if settle is not None and S is not None:  # or every change far inside the component's uncertainty
                se = standard_errors(S) if se is None else se
                done |= bool((step <= settle * se).all())
            theta = new
            if done:
                break
        self._fisher, self._fisher_se = S, se
        return theta

    def _estimate_round(self, values: gtsam.Values) -> Any:
        """The re-estimation of a round of :meth:`optimize`: with the linearised re-solve for many keys (a
        drift model's track moves with the weights: iterated at poses held, the rounds would creep). Not for many
        stations of few keys: on 10,000 AX=ZB stations with noise model #1 the re-solve took 11 s of CPU instead
        of 1.6 s, and its rejection kept other stations (9,787 instead of 9,796 inliers). Many stations (more
        than ``FISHER_SCORING_LIMIT`` components x stations) whose first round did not settle: bounded Newton
        steps (``_estimate_scored``)."""
        point = self._point(values)
        if not point.columns.sparse:
            self._dense_rounds += 1
            if len(self.labels) * len(point.r) > FISHER_SCORING_LIMIT and self._dense_rounds > SCORED_AFTER:
                return self._estimate_scored(values, point)
            return self._estimate(values, inner=INNER_PER_ROUND)
        current = np.maximum(self._current(), VARIANCE_FLOOR)
        estimate = self._estimate(values, inner=INNER_RESOLVED, resolve=True)
        # The linearised re-solve can overshoot (a nonlinear model: rounds alternating between two states).
        # A round that reverses the last one's direction halves the steps of the rounds after it.
        change = np.log(estimate) - np.log(current)
        last, self._last_change = self._last_change, change
        if last is not None and float(change @ last) < -0.5 * float(np.linalg.norm(change) * np.linalg.norm(last)):
            self._damping = 0.5
        return current * np.exp(self._damping * change) if self._damping < 1.0 else estimate

    def _estimate_scored(self, values: gtsam.Values, point: Point) -> np.ndarray:
        """The rounds' re-estimation on many stations of few keys: Newton (Fisher scoring) steps at the poses
        held, bounded (:func:`~gtsam_handeye.weighting.reml.bounded_step`), until every change is within
        :data:`INNER_SE` of its standard error (at most :data:`INNER_PER_ROUND`). The multiplicative step alone
        creeps where components are nearly collinear (the robot's and the camera's rotation noise) or on their
        way to zero: measured, 10 min of a 30 Hz stream, 13-20 rounds per model, each stopped by ``rtol`` short
        of its fixed point; with these steps 1-3 (the 11 fits' 123 rounds became 25, CPU 29 -> 11.5 s)."""
        theta = (self._default_variances(np.mean(point.r**2, axis=0)) if self.variances is None
                 else np.maximum(self.variances, VARIANCE_FLOOR))
        n_other = self._other_information(values, point)
        S = None
        for _ in range(INNER_PER_ROUND):
            q, trace, S = point.sums(point.covariances(theta), n_other, True)
            assert S is not None
            new = bounded_step(theta, q, trace, S)
            if self.minimum is not None:
                new = np.maximum(new, self.minimum)
            step = np.abs(new - theta)
            theta = new
            if bool((step <= INNER_SE * standard_errors(S)).all()):
                break
        self._fisher, self._fisher_se = S, None
        return theta

    def _other_information(self, values: gtsam.Values, point: Point) -> np.ndarray | None:
        """The information about the point's coordinates from the graph's other factors: None without any,
        else (p, p), or packed in the chain layout (:meth:`~gtsam_handeye.weighting.selected.ChainLayout.pack`)
        when the other factors see only these keys, in the chain's pattern."""
        graph = self._graph
        if graph is None or len(self.indices) != len(self.terms) or graph.size() == len(self.indices):
            return None
        own = set(self.indices)
        others = [graph.at(i) for i in range(graph.size()) if i not in own and graph.at(i) is not None]
        if not others:
            return None
        packed = self._other_packed(values, point, others)
        if packed is not None:
            return packed
        p = point.columns.p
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

    @staticmethod
    def _other_packed(values: gtsam.Values, point: Point, others: list) -> np.ndarray | None:
        """The other factors' information packed in the chain layout, or None (no layout, or a factor on
        another key or outside the chain's pattern: its information must then be conditioned densely)."""
        cols = point.columns
        layout = cols.layout
        if layout is None:
            return None
        starts = {k: c.start for k, c in cols.columns.items()}
        packed = np.zeros(layout.size)
        for factor in others:
            keys = list(factor.keys())
            if any(k not in starts for k in keys):
                return None
            support = np.concatenate([np.arange(starts[k], cols.columns[k].stop) for k in keys])
            block = layout.pack_block(support)
            if block is None:
                return None
            packed += np.bincount(block.ravel(), weights=factor.linearize(values).information().ravel(),
                                  minlength=layout.size)
        return packed

    # ---- records, cost, uncertainty ----------------------------------------------------------------

    def station_moments(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per station (motion) at ``values``: the residual r (n, 6) [rad, m], its noise covariance
        ``Cov_i`` (n, 6, 6) at the current components and its Jacobian J (n, 6, p) on :meth:`columns`."""
        point = self._point(values)
        return point.r, covariances(point.Q, self._current()), point.J

    def mahalanobis(self, values: gtsam.Values) -> np.ndarray:
        """Squared whitened residual ``d_i^2 = r_i^T inv(Cov_i) r_i`` per station or motion, (n,)."""
        point = self._point(values)
        S = self._sqrt_information
        if S is None:
            S = sqrt_information(point.covariances(self._current()))
        return np.sum(np.einsum("nab,nb->na", S, point.r) ** 2, axis=1)

    def cost(self, values: gtsam.Values) -> float:
        """Sum of the squared whitened residuals (twice the hand-eye factors' GTSAM error)."""
        return float(np.sum(self.mahalanobis(values)))

    def log_likelihood(self, values: gtsam.Values) -> float:
        """Gaussian log-likelihood of the residuals at ``values`` with the current covariances."""
        point = self._point(values)
        d2, logdet = squared_distances_logdets(point.covariances(self._current()), point.r)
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
        if (self._graph is None or len(self.indices) != len(self.terms)
                or (self.robust is None and self._placed is self._sqrt_information)):  # the graph's whitening
            return self.cost(values)
        return 2.0 * float(sum(self._graph.at(i).error(values) for i in self.indices))

    def corrected_covariance(self, values: gtsam.Values, blocks: Sequence[int] = ()) -> tuple[list[int], np.ndarray]:
        """The joint covariance of the terms' keys including the estimated components' uncertainty.

        ``gtsam.Marginals`` at the estimated components, grown by
        :func:`gtsam_handeye.covariance.uncertainty.kenward_roger`; the information of the graph's other factors is
        included while :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` runs, or when the graph is
        passed through :meth:`marginals` first.

        Args:
            values: the solution (the poses of every key of the terms).
            blocks: keys whose blocks get the small-sample Wald scale of
                :func:`~gtsam_handeye.covariance.uncertainty.kenward_roger` (a NEES that averages the block's
                dimension).

        Returns:
            ``(keys, covariance)``: the keys, sorted, and their joint covariance [rad, m; a float key in its
            unit] with the block of each key at :meth:`columns` ``[key]`` (6 rows per pose, 1 per float).

        Raises:
            ValueError: too many coordinates for the dense correction (:meth:`information`).
        """
        from gtsam_handeye.covariance.uncertainty import kenward_roger

        point = self._point(values)
        N = self.information(values)
        columns = self.columns()
        return list(point.keys), kenward_roger(point.J, point.Q, self._current(), inverse_information(N),
                                               [columns[k] for k in blocks])

    def information(self, values: gtsam.Values) -> np.ndarray:
        """The information ``sum_i J_i^T inv(Cov_i) J_i`` (p, p) about the terms' keys at ``values`` (columns:
        :meth:`columns`), with the graph's other factors' while
        :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` runs. Dense: for few keys
        (:meth:`information_logdet` holds its determinant for many).

        Raises:
            ValueError: more than :data:`DENSE_COORDINATES` coordinates (a long drift model): its dense
                matrices would not fit; take ``gtsam.Marginals`` of the graph for covariances.
        """
        point = self._point(values)
        if point.columns.p > DENSE_COORDINATES:
            raise ValueError(f"the dense information of {point.columns.p} coordinates would need "
                             f"{8e-9 * len(point.r) * 6 * point.columns.p:.1f} GB for its Jacobians: use "
                             "information_logdet() for its determinant, gtsam.Marginals(graph, values) for covariances")
        W = inverse_covariances(point.covariances(self._current()))
        J = point.J
        p = J.shape[2]
        other = self._other_information(values, point)
        if other is not None and other.ndim == 1:
            other = self._other_information_dense(values, point)
        N = J.reshape(-1, p).T @ (W @ J).reshape(-1, p)
        return N if other is None else N + other

    def _other_information_dense(self, values: gtsam.Values, point: Point) -> np.ndarray:
        """The (p, p) sum of the other factors' information (they see only these keys: the packed case)."""
        graph = self._graph
        assert graph is not None
        cols = point.columns.columns
        out = np.zeros((point.columns.p, point.columns.p))
        own = set(self.indices)
        for i in range(graph.size()):
            factor = graph.at(i)
            if i in own or factor is None:
                continue
            idx = np.concatenate([np.arange(cols[k].start, cols[k].stop) for k in factor.keys()])  # noqa: SIM118
            out[np.ix_(idx, idx)] += factor.linearize(values).information()
        return out

    def information_logdet(self, values: gtsam.Values) -> tuple[float, int]:
        """``(log det N, p)`` of the information about the terms' p coordinates at ``values`` (that of
        :meth:`information`; sparse for many keys: the chain's selected inverse, never a p x p matrix)."""
        point = self._point(values)
        cov = point.covariances(self._current())
        if not point.columns.sparse:
            sign, logdet = np.linalg.slogdet(self.information(values))
            return (float(logdet) if sign > 0 else -np.inf), point.columns.p
        return point.sums.information_logdet(cov, self._other_information(values, point)), point.columns.p

    def columns(self) -> dict[int, slice]:
        """The rows / columns of each key in :meth:`corrected_covariance` (6 per pose, 1 per float)."""
        return key_columns(self._keys, self._dims)

    def marginals(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Marginals:
        """``gtsam.Marginals`` of ``graph`` at ``values``: the factors are Gaussian, no correction needed."""
        self._check_indices(graph)
        validation.check_initial(graph, values, "values")
        return gtsam.Marginals(graph, values)

    # ---- the rounds of optimize() ------------------------------------------------------------------

    def _solvers(self, params: gtsam.LevenbergMarquardtParams | None,
                 optimizer: Solver | None) -> tuple[Solver, Solver]:
        """LM as the base's, stepped from Python for graphs of many keys (:mod:`gtsam_handeye.weighting.lm`)."""
        if optimizer is not None:
            return optimizer, optimizer
        if params is not None:
            return LevenbergMarquardt(params), LevenbergMarquardt(params)
        tight = default_lm_params()
        tight.setRelativeErrorTol(self.final_tol)
        rounds = default_lm_params()
        rounds.setRelativeErrorTol(self.round_tol)
        return (_DenseSolve(self, rounds, LevenbergMarquardt(rounds)),
                _DenseSolve(self, tight, LevenbergMarquardt(tight)))

    def _dense_solvable(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> bool:
        """Whether ``graph`` holds only these factors, unit-noise and as built with the current whitening, on a
        few Pose3 keys (their Jacobians dense), and ``values`` only those keys (:class:`_DenseSolve`)."""
        if (self.robust is not None or self._placed is None or self._placed is not self._sqrt_information
                or len(self.indices) != len(self.terms) or graph.size() != len(self.terms)
                or len(self._keys) >= PYTHON_LM_KEYS or any(d != 6 for d in self._dims.values())
                or values.size() != len(self._keys) or not all(values.exists(k) for k in self._keys)):
            return False
        return not self._columns_of().sparse

    def _whitened_system(self, values: gtsam.Values) -> DenseSystem:
        """The factors' whitened residuals (6N,) at ``values`` and their Jacobian (6N, p) on :meth:`columns`
        (on demand), as the factors' callbacks give them to GTSAM."""
        point = self._point(values)
        S = self._sqrt_information
        assert S is not None
        r = (S @ point.r[:, :, None]).ravel()
        if not np.all(np.isfinite(r)):
            raise ValueError(f"hand-eye factor on keys {list(self._keys)}: non-finite residual")
        return r, lambda: (S @ point.J).reshape(len(r), point.columns.p)


    def _final_state(self, values: gtsam.Values) -> Any:
        return self._state()  # the only solve with fixed variances

    @contextlib.contextmanager
    def _solving(self, graph: gtsam.NonlinearFactorGraph) -> Iterator[None]:
        self._graph = graph  # the other factors' information enters the re-estimation
        self._last_change, self._damping, self._dense_rounds = None, 1.0, 0
        try:
            yield
        finally:
            self._graph = None


@dataclass(frozen=True)
class _DenseSolve:
    """A solve of :meth:`VarianceComponents.optimize`: GTSAM's LM on the weighting's own dense whitened system
    (:func:`~gtsam_handeye.weighting.lm.dense_optimize`: no factor callbacks) when the graph holds only its
    factors (:meth:`VarianceComponents._dense_solvable`), else ``fallback``."""

    owner: VarianceComponents
    params: gtsam.LevenbergMarquardtParams
    fallback: Solver

    def __call__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[gtsam.Values, int]:
        owner = self.owner
        if not owner._dense_solvable(graph, values):
            return self.fallback(graph, values)
        return dense_optimize(values, owner._keys, owner._whitened_system, self.params)
