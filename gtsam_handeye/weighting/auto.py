"""The owner of a calibration's hand-eye factors inside any GTSAM graph, and the paper's automatic
weighting (Sec. III-D, Fig. 2).

An :class:`AutoWeighting` holds the measurements as plain data (:class:`~gtsam_handeye.factors.terms.HandEyeTerm`),
adds its factors to a ``NonlinearFactorGraph`` or an ``ISAM2`` and remembers where they went. After a
solve it re-estimates

    sigma_rot^2 = mean_i theta_i^2,    sigma_tra^2 = mean_i O_tra_i^2        (over its own factors only)

rebuilds its own factors with the new noise model and swaps them in (``graph.replace`` or ISAM2's
``removeFactorIndices``), until the ratio ``sigma_tra / sigma_rot`` has settled. Every round is recorded
in :attr:`AutoWeighting.history`. Factors of the user's graph are never touched.

With a robust kernel, the sigmas are re-estimated robustly from the medians,
``sigma^2 = median(e_i^2) / 0.4549`` (0.4549 = median of chi^2 with one degree of freedom, so that for the
paper's Gaussian error model the estimate is consistent with the mean of squares), so that outliers do
not inflate them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.noise import Robust, check_robust, metric_noise_model
from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.results import WeightingRound

#: Median of the chi-square distribution with one degree of freedom.
_CHI2_1_MEDIAN = 0.454936423119572
#: Floors of re-estimated sigmas (noise-free data give zero residuals).
SIGMA_FLOOR_ROT = 1e-12
SIGMA_FLOOR_TRA = 1e-12


def default_lm_params() -> gtsam.LevenbergMarquardtParams:
    """LM settings that reach the exact minimum of the paper's cost (tight tolerances).

    GTSAM's defaults (relative/absolute tolerance 1e-5) stop a few micrometres short; these stop when a
    step changes the cost by less than 1e-12 of itself.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-20)
    params.setMaxIterations(200)
    params.setlambdaUpperBound(1e20)
    return params


@dataclass
class AutoWeighting:
    """The hand-eye factors of one calibration, their noise model and its automatic re-weighting.

    Args:
        terms: the factors as data, from the ``*_term`` functions of :mod:`gtsam_handeye.factors.factories`.
        sigmas: ``(sigma_rot [rad], sigma_tra [m])`` to start from; with ``fixed=True`` they are kept.
        fixed: keep the given sigmas (no re-weighting).
        robust: None, "huber", "cauchy" or a ``gtsam.noiseModel.mEstimator`` around the noise model.
    """

    terms: Sequence[HandEyeTerm]
    sigmas: tuple[float, float] = (1e-3, 1e-3)
    fixed: bool = False
    robust: Robust = None
    history: list[WeightingRound] = field(default_factory=list)
    indices: list[int] = field(default_factory=list)
    #: Whether the last :meth:`optimize` saw the ratio settle (always True with fixed sigmas).
    converged: bool = True

    def __post_init__(self) -> None:
        self.terms = check_terms(self.terms, type(self).__name__)
        sigmas = validation.as_sigma_pair(self.sigmas, "sigmas")
        if sigmas is None:
            raise validation.ArgumentTypeError("sigmas must be (sigma_rot_rad, sigma_tra_m), both > 0, got None")
        self.sigmas = sigmas
        check_robust(self.robust)
        self._factors()  # validates the term sizes now

    # ---- building and placing the factors ------------------------------------------------------

    def noise_model(self, n: int = 1) -> gtsam.noiseModel.Base:
        """The current noise model of a hand-eye factor of n stations or motions (9n rows)."""
        return metric_noise_model(*self.sigmas, self.robust, n)

    def _factors(self) -> list[gtsam.CustomFactor]:
        noise = {n: self.noise_model(n) for n in {term.size for term in self.terms}}
        return [term.factor(noise[term.size]) for term in self.terms]

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """A new graph holding only the hand-eye factors, with the current sigmas (to ``push_back``)."""
        graph = gtsam.NonlinearFactorGraph()
        for factor in self._factors():
            graph.add(factor)
        return graph

    def add_to(self, graph: gtsam.NonlinearFactorGraph) -> list[int]:
        """Append the hand-eye factors to ``graph`` and remember their indices (returned)."""
        validation.check_graph(graph)
        start = graph.size()
        graph.push_back(self.graph())
        self.indices = list(range(start, graph.size()))
        return list(self.indices)

    def replace_in(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """Swap the factors at :attr:`indices` for new ones with the current sigmas; nothing else changes."""
        self._check_indices(graph)
        for i, factor in zip(self.indices, self._factors()):
            graph.replace(i, factor)

    def _check_indices(self, graph: gtsam.NonlinearFactorGraph) -> None:
        validation.check_graph(graph)
        if len(self.indices) != len(self.terms):
            raise RuntimeError("the hand-eye factors are not in this graph yet: call add_to(graph) first")
        for i, term in zip(self.indices, self.terms):
            if i >= graph.size() or graph.at(i) is None or tuple(graph.at(i).keys()) != term.keys:
                raise RuntimeError(
                    f"factor {i} of the graph is not the hand-eye factor on keys {term.keys}: the graph was "
                    "reordered or factors were removed after add_to(); call add_to() on the graph again"
                )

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

    def errors(self, values: gtsam.Values) -> np.ndarray:
        """The paper's metrics of every station or motion at ``values``: (n, 2), [theta rad, O_tra m]."""
        return np.concatenate([term.errors(values) for term in self.terms], axis=0)

    def estimate_sigmas(self, values: gtsam.Values) -> tuple[float, float]:
        """Sigmas re-estimated from the residuals at ``values`` (Sec. III-D; robustly with a kernel)."""
        e2 = self.errors(values) ** 2
        scale = np.median(e2, axis=0) / _CHI2_1_MEDIAN if self.robust is not None else np.mean(e2, axis=0)
        return max(float(np.sqrt(scale[0])), SIGMA_FLOOR_ROT), max(float(np.sqrt(scale[1])), SIGMA_FLOOR_TRA)

    def cost(self, values: gtsam.Values) -> float:
        """The paper's cost ``sum_i theta_i^2/sigma_rot^2 + O_tra_i^2/sigma_tra^2`` with the current sigmas."""
        e2 = self.errors(values) ** 2
        return float(np.sum(e2[:, 0]) / self.sigmas[0] ** 2 + np.sum(e2[:, 1]) / self.sigmas[1] ** 2)

    # ---- the state the weighting re-estimates (overridden by other noise models) ---------------------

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

    def _record(self, values: gtsam.Values, iterations: int | None) -> tuple[WeightingRound, Any]:
        new = self._estimate(values)
        rnd = self._round(values, iterations, new)
        self.history.append(rnd)
        return rnd, new

    # ---- batch solving ----------------------------------------------------------------------------

    def optimize(
        self,
        graph: gtsam.NonlinearFactorGraph,
        initial: gtsam.Values,
        params: gtsam.LevenbergMarquardtParams | None = None,
        max_rounds: int = 20,
        rtol: float = 1e-3,
        sigmas_from_initial: bool = True,
        optimizer: Callable[[gtsam.NonlinearFactorGraph, gtsam.Values], tuple[gtsam.Values, int]] | None = None,
        round_tol: float = 1e-8,
        progress: Callable[[WeightingRound], None] | None = None,
    ) -> gtsam.Values:
        """Solve ``graph`` (which holds these factors, see :meth:`add_to`) with automatic re-weighting.

        Each round solves the whole graph, records a :class:`WeightingRound`, re-estimates the sigmas
        from the hand-eye residuals and swaps the hand-eye factors. When the ratio ``sigma_tra/sigma_rot``
        changes by less than ``rtol`` (relative), one last, tightly converged solve with the settled sigmas
        follows (also recorded): its result is the exact minimum of the paper's cost with those sigmas.
        With fixed sigmas there is just that one solve.

        Args:
            graph: the user's graph, holding these factors at :attr:`indices` (added if not yet).
            initial: initial values of every variable of ``graph``; not modified.
            params: LM parameters of the final solve (default :func:`default_lm_params`).
            max_rounds: maximum number of re-weighting rounds before the final solve.
            rtol: relative change of the ratio at which the weighting counts as settled.
            sigmas_from_initial: first re-estimate the sigmas from the residuals at ``initial`` (a good
                closed-form start gives a good first weighting); ignored when the sigmas are fixed.
            optimizer: optional ``f(graph, values) -> (values, iterations)`` used for every solve instead
                of LM (e.g. Dogleg); ``params`` and ``round_tol`` are then unused.
            round_tol: LM relative error tolerance of the intermediate rounds (the sigmas still move, so
                they need not be solved to the last digit).
            progress: called with each recorded round (e.g. to show progress on long calibrations).

        Returns:
            The solution of the final solve.

        Raises:
            ValueError: bad arguments (e.g. ``initial`` without a value for a key of ``graph``), named.
        """
        check_solve_arguments(graph, initial, max_rounds, rtol, progress, params)
        validation.check_callable(optimizer, "optimizer")
        round_tol = validation.as_positive(round_tol, "round_tol")
        if len(self.indices) != len(self.terms):
            self.add_to(graph)
        validation.check_initial(graph, initial)
        final = optimizer or (lambda g, v: _lm(g, v, params or default_lm_params()))
        values = initial
        if not self.fixed:
            if sigmas_from_initial:
                self._set_state(self._estimate(initial), initial)
                self.replace_in(graph)
            if optimizer is None and params is None:
                loose = default_lm_params()
                loose.setRelativeErrorTol(round_tol)
                step = lambda g, v: _lm(g, v, loose)
            else:
                step = final
            self.converged = False
            for _ in range(max_rounds):
                values, iterations = step(graph, values)
                rnd, new = self._record(values, iterations)
                if progress:
                    progress(rnd)
                self.converged = self._settled(self._state(), new, rtol)
                self._set_state(new, values)
                self.replace_in(graph)
                if self.converged:
                    break
        values, iterations = final(graph, values)
        rnd, _ = self._record(values, iterations)
        if progress:
            progress(rnd)
        return values

    # ---- ISAM2 ------------------------------------------------------------------------------------

    def update_isam2(
        self,
        isam: gtsam.ISAM2,
        new_values: gtsam.Values | None = None,
        other_factors: gtsam.NonlinearFactorGraph | None = None,
    ) -> gtsam.ISAM2Result:
        """Add the hand-eye factors (and optionally other new factors) to ``isam`` in one update.

        The hand-eye factors go first, so that their ISAM2 indices are known and can be swapped later.
        """
        _check_isam2(isam)
        if other_factors is not None:
            validation.check_graph(other_factors, "other_factors")
        if new_values is not None and not isinstance(new_values, gtsam.Values):
            raise validation.ArgumentTypeError(
                f"new_values must be None or a gtsam.Values, got {type(new_values).__name__}")
        graph = self.graph()
        if other_factors is not None:
            graph.push_back(other_factors)
        result = isam.update(graph, new_values if new_values is not None else gtsam.Values())
        self.indices = list(result.getNewFactorsIndices())[: len(self.terms)]
        return result

    def reweight_isam2(self, isam: gtsam.ISAM2, relinearize_steps: int = 0) -> WeightingRound:
        """Record the current ISAM2 estimate, re-estimate the sigmas and swap the hand-eye factors in ISAM2.

        The old factors are removed with ``removeFactorIndices`` in the same update that adds the new ones.

        Args:
            isam: the ISAM2 holding these factors (see :meth:`update_isam2`).
            relinearize_steps: extra ``isam.update()`` calls after the swap.
        """
        _check_isam2(isam)
        relinearize_steps = validation.as_count(relinearize_steps, "relinearize_steps", 0)
        if len(self.indices) != len(self.terms):
            raise RuntimeError("the hand-eye factors are not in this ISAM2 yet: call update_isam2() first")
        estimate = isam.calculateEstimate()
        rnd, new = self._record(estimate, None)
        if not self.fixed:
            self._set_state(new, estimate)
            result = isam.update(self.graph(), gtsam.Values(), gtsam.KeyVector(self.indices))
            self.indices = list(result.getNewFactorsIndices())
        for _ in range(relinearize_steps):
            isam.update()
        return rnd


def check_terms(terms: Any, owner: str) -> tuple[HandEyeTerm, ...]:
    """``terms`` as a tuple of :class:`HandEyeTerm`, at least one; raise naming the bad one otherwise."""
    if isinstance(terms, HandEyeTerm):
        terms = [terms]
    if isinstance(terms, (str, bytes)) or not isinstance(terms, Iterable):
        raise validation.ArgumentTypeError(f"terms must be a list of hand-eye terms (station_term(...) & co.), got "
                                           f"{type(terms).__name__}")
    out = tuple(terms)
    if not out:
        raise ValueError(f"{owner} needs at least one term")
    for i, term in enumerate(out):
        if not isinstance(term, HandEyeTerm):
            raise validation.ArgumentTypeError(
                f"terms[{i}] must be a hand-eye term (from station_term(), motion_term() & co.; not a factor), got "
                f"{type(term).__name__}")
    return out


def check_solve_arguments(graph: Any, initial: Any, max_rounds: Any, rtol: Any, progress: Any, params: Any) -> None:
    """Check the common arguments of the owners' ``optimize()`` (before the factors are added)."""
    validation.check_graph(graph)
    if not isinstance(initial, gtsam.Values):
        raise validation.ArgumentTypeError(f"initial must be a gtsam.Values, got {type(initial).__name__}")
    validation.as_count(max_rounds, "max_rounds", 0)
    validation.as_positive(rtol, "rtol")
    validation.check_callable(progress, "progress")
    if params is not None and not isinstance(params, gtsam.LevenbergMarquardtParams):
        raise validation.ArgumentTypeError(f"params must be None or gtsam.LevenbergMarquardtParams, got "
                                           f"{type(params).__name__}")


def _check_isam2(isam: Any) -> None:
    if not isinstance(isam, gtsam.ISAM2):
        raise validation.ArgumentTypeError(f"isam must be a gtsam.ISAM2, got {type(isam).__name__}")


def _lm(
    graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, params: gtsam.LevenbergMarquardtParams
) -> tuple[gtsam.Values, int]:
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    result = optimizer.optimize()
    return result, int(optimizer.iterations())
