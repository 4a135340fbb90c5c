"""The owner of a calibration's hand-eye factors inside any GTSAM graph: the base of every re-weighting.

A :class:`FactorWeighting` holds the measurements as plain data (:class:`~gtsam_handeye.factors.terms.HandEyeTerm`),
adds its factors to a ``NonlinearFactorGraph`` or an ``ISAM2`` and remembers where they went. Between solves
it re-estimates its noise parameters from its own factors' residuals, rebuilds its own factors with them and
swaps them in (``graph.replace`` or ISAM2's ``removeFactorIndices``); factors of the user's graph are never
touched. Every round is recorded in :attr:`FactorWeighting.history`.

The two noise models are its subclasses: :class:`gtsam_handeye.weighting.auto.AutoWeighting` (the paper's
two sigmas, Sec. III-D) and :class:`gtsam_handeye.weighting.components.VarianceComponents` (the Gaussian
model's variance components). They share :meth:`FactorWeighting.optimize` and differ in what they
re-estimate (the hooks ``_state``, ``_estimate``, ``_set_state``, ``_settled``, ``_round``).
"""

from __future__ import annotations

import contextlib
from abc import ABC, abstractmethod
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import KW_ONLY, dataclass, field
from typing import Any, ClassVar

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.noise import Robust, check_robust
from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.results import WeightingRound

#: ``f(graph, values) -> (values, iterations)``: one solve of a whole graph.
Solver = Callable[[gtsam.NonlinearFactorGraph, gtsam.Values], tuple[gtsam.Values, int]]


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
class FactorWeighting(ABC):
    """Hand-eye factors placed in a graph or an ISAM2, whose noise model is re-estimated between solves.

    Args:
        terms: the factors as data, from the ``*_term`` functions of :mod:`gtsam_handeye.factors.factories`.
        fixed: keep the given noise parameters (no re-weighting; keyword only).
        robust: None, "huber", "cauchy" or a ``gtsam.noiseModel.mEstimator`` around the noise model
            (keyword only).
    """

    terms: Sequence[HandEyeTerm]
    _: KW_ONLY
    fixed: bool = False
    robust: Robust = None
    history: list[WeightingRound] = field(default_factory=list)
    indices: list[int] = field(default_factory=list)
    #: Whether the last :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` saw the noise parameters settle
    #: (always True when they are fixed).
    converged: bool = True

    #: Default ``rtol`` of :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize`.
    default_rtol: ClassVar[float] = 1e-3
    #: LM relative error tolerance of the rounds while the weights still move (default LM settings only).
    round_tol: ClassVar[float] = 1e-8
    #: LM relative error tolerance of the solve whose result
    #: :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` returns (default LM settings).
    final_tol: ClassVar[float] = 1e-12
    #: Whether :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize` ends with one more solve at the
    #: settled weights (else the last round's solve is the result; with fixed weights there is always exactly
    #: one solve).
    final_solve: ClassVar[bool] = True

    def __post_init__(self) -> None:
        self.terms = check_terms(self.terms, type(self).__name__)
        check_robust(self.robust)

    # ---- what a noise model defines --------------------------------------------------------------

    @abstractmethod
    def _factors(self) -> Sequence[gtsam.NonlinearFactor]:
        """The factors of :attr:`terms`, in order, with the current noise parameters."""

    @abstractmethod
    def cost(self, values: gtsam.Values) -> float:
        """The cost of these factors' residuals at ``values`` with the current noise parameters."""

    @abstractmethod
    def marginals(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> gtsam.Marginals:
        """``gtsam.Marginals`` of ``graph`` (holding these factors) at ``values``."""

    @abstractmethod
    def _state(self) -> Any:
        """The current noise parameters."""

    @abstractmethod
    def _estimate(self, values: gtsam.Values) -> Any:
        """Noise parameters re-estimated from the residuals at ``values``."""

    @abstractmethod
    def _set_state(self, state: Any, values: gtsam.Values) -> None:
        """Adopt re-estimated parameters (``values``: where they were estimated)."""

    @abstractmethod
    def _settled(self, old: Any, new: Any, rtol: float) -> bool:
        """Whether the re-weighting has settled between the parameters ``old`` and ``new``."""

    @abstractmethod
    def _round(self, values: gtsam.Values, iterations: int | None, new: Any) -> WeightingRound:
        """The record of a solve at ``values`` (before the parameters ``new`` are adopted)."""

    def _estimate_round(self, values: gtsam.Values) -> Any:
        """The re-estimate between two solves of :meth:`optimize` (by default ``_estimate``)."""
        return self._estimate(values)

    def _final_state(self, values: gtsam.Values) -> Any:
        """The parameters recorded with the final solve of :meth:`optimize` (by default re-estimated)."""
        return self._estimate(values)

    @contextlib.contextmanager
    def _solving(self, graph: gtsam.NonlinearFactorGraph) -> Iterator[None]:
        """The context of one :meth:`optimize` on ``graph`` (nothing by default)."""
        yield

    # ---- building and placing the factors ------------------------------------------------------

    def graph(self) -> gtsam.NonlinearFactorGraph:
        """A new graph holding only the hand-eye factors, with the current weights (to ``push_back``)."""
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
        self._placed_factors()
        return list(self.indices)

    def replace_in(self, graph: gtsam.NonlinearFactorGraph) -> None:
        """Swap the factors at :attr:`indices` for new ones with the current weights; nothing else changes."""
        self._check_indices(graph)
        for i, factor in zip(self.indices, self._factors()):
            graph.replace(i, factor)
        self._placed_factors()

    def _placed_factors(self) -> None:
        """Called when the factors with the current noise parameters are placed in a graph (:meth:`add_to`,
        :meth:`replace_in`): nothing by default."""
        return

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

    def errors(self, values: gtsam.Values) -> np.ndarray:
        """The paper's metrics of every station or motion at ``values``: (n, 2), [theta rad, O_tra m]."""
        return np.concatenate([term.errors(values) for term in self.terms], axis=0)

    def _record(self, values: gtsam.Values, iterations: int | None, new: Any) -> WeightingRound:
        rnd = self._round(values, iterations, new)
        self.history.append(rnd)
        return rnd

    # ---- batch solving ----------------------------------------------------------------------------

    def optimize(
        self,
        graph: gtsam.NonlinearFactorGraph,
        initial: gtsam.Values,
        params: gtsam.LevenbergMarquardtParams | None = None,
        max_rounds: int = 20,
        rtol: float | None = None,
        progress: Callable[[WeightingRound], None] | None = None,
        *,
        sigmas_from_initial: bool = True,
        optimizer: Solver | None = None,
    ) -> gtsam.Values:
        """Solve ``graph`` (which holds these factors, see :meth:`add_to`) with automatic re-weighting.

        Each round solves the whole graph, records a :class:`~gtsam_handeye.results.WeightingRound`,
        re-estimates the noise parameters from the hand-eye residuals (the graph's other factors are
        never touched) and swaps the hand-eye factors, until the parameters change by less than ``rtol``
        (each noise model says what it compares: :class:`~gtsam_handeye.weighting.auto.AutoWeighting` the
        ratio ``sigma_tra / sigma_rot``, :class:`~gtsam_handeye.weighting.components.VarianceComponents`
        every component's sigma). With :attr:`final_solve` (AutoWeighting) one last, tightly converged
        solve with the settled weights follows (also recorded): its result is the exact minimum of the cost
        with those weights; otherwise the last round's solve is returned. With fixed weights there is
        just one solve.

        Args:
            graph: the user's graph, holding these factors at :attr:`indices` (added if not yet).
            initial: initial values of every variable of ``graph``; not modified.
            params: LM parameters of every solve (default: :func:`default_lm_params` with a relative
                tolerance of :attr:`round_tol` for the rounds and :attr:`final_tol` for the final solve).
            max_rounds: maximum number of re-weighting rounds (solves before the final one).
            rtol: relative change at which the weighting counts as settled (default :attr:`default_rtol`:
                1e-3 for AutoWeighting, 1e-2 for VarianceComponents).
            progress: called with each recorded round (e.g. to show progress on long calibrations).
            sigmas_from_initial: first re-estimate the noise parameters from the residuals at ``initial``
                (a good closed-form start gives a good first weighting); with False the first solve uses
                the given ones. Unused when they are fixed.
            optimizer: optional ``f(graph, values) -> (values, iterations)`` used for every solve instead
                of LM (e.g. Dogleg); ``params`` must then be None.

        Returns:
            The solution of the final solve.

        Raises:
            ValueError: bad arguments (e.g. ``initial`` without a value for a key of ``graph``), named.
        """
        rtol = self.default_rtol if rtol is None else rtol
        check_solve_arguments(graph, initial, max_rounds, rtol, progress, params)
        validation.check_callable(optimizer, "optimizer")
        if optimizer is not None and params is not None:
            raise ValueError("optimize() takes params (LM settings) or optimizer (a solve function), not both")
        # In a graph of nothing else, the first weights come from the start alone: the factors are then placed
        # once, with them, not placed and swapped at once (the same factors).
        place_weighted = (len(self.indices) != len(self.terms) and graph.size() == 0 and not self.fixed
                          and sigmas_from_initial and all(initial.exists(k) for t in self.terms for k in t.keys))
        if len(self.indices) != len(self.terms) and not place_weighted:
            self.add_to(graph)
        validation.check_initial(graph, initial)
        step, final = self._solvers(params, optimizer)
        with self._solving(graph):
            values = initial
            self.converged = self.fixed
            if place_weighted:
                self._set_state(self._estimate_round(initial), initial)
                self.add_to(graph)
            if not self.fixed:
                rounds = _Rounds(max_rounds, rtol, progress, sigmas_from_initial and not place_weighted)
                values = self._reweight(graph, initial, step, rounds)
            if self.fixed or self.final_solve:
                values, iterations = final(graph, values)
                rnd = self._record(values, iterations, self._final_state(values))
                if progress:
                    progress(rnd)
            return values

    def _solvers(self, params: gtsam.LevenbergMarquardtParams | None,
                 optimizer: Solver | None) -> tuple[Solver, Solver]:
        """The solves of the rounds and of the final solve."""
        if optimizer is not None:
            return optimizer, optimizer
        if params is not None:
            given = _LM(params)
            return given, given
        return _LM(_lm_params(self.round_tol)), _LM(_lm_params(self.final_tol))

    def _reweight(self, graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values, step: Solver,
                  rounds: _Rounds) -> gtsam.Values:
        """The re-weighting rounds of :meth:`optimize`: solve, record, re-estimate, swap; until settled."""
        values = initial
        if rounds.from_initial:
            self._set_state(self._estimate_round(initial), initial)
            self.replace_in(graph)
        self.converged = False
        for _ in range(rounds.max_rounds):
            values, iterations = step(graph, values)
            new = self._estimate_round(values)
            rnd = self._record(values, iterations, new)
            if rounds.progress:
                rounds.progress(rnd)
            self.converged = self._settled(self._state(), new, rounds.rtol)
            self._set_state(new, values)
            self.replace_in(graph)
            if self.converged:
                break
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
        """Record the current ISAM2 estimate, re-estimate the weights and swap the hand-eye factors in ISAM2.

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
        new = self._estimate(estimate)
        rnd = self._record(estimate, None, new)
        if not self.fixed:
            self._set_state(new, estimate)
            result = isam.update(self.graph(), gtsam.Values(), gtsam.KeyVector(self.indices))
            self.indices = list(result.getNewFactorsIndices())
        for _ in range(relinearize_steps):
            isam.update()
        return rnd


@dataclass(frozen=True)
class _Rounds:
    """The settings of :meth:`FactorWeighting.optimize`'s re-weighting rounds."""

    max_rounds: int
    rtol: float
    progress: Callable[[WeightingRound], None] | None
    from_initial: bool


@dataclass(frozen=True)
class _LM:
    """A Levenberg-Marquardt solve with fixed settings, as a :data:`Solver`."""

    params: gtsam.LevenbergMarquardtParams

    def __call__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[gtsam.Values, int]:
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, self.params)
        result = optimizer.optimize()
        return result, int(optimizer.iterations())


def _lm_params(relative_tol: float) -> gtsam.LevenbergMarquardtParams:
    params = default_lm_params()
    params.setRelativeErrorTol(relative_tol)
    return params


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
    """Check the common arguments of :meth:`FactorWeighting.optimize` (before the factors are added)."""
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
