"""Levenberg-Marquardt for graphs of many keys, with the values held by Python.

GTSAM's optimizers keep their current values in C++; each Python callback of a ``gtsam.CustomFactor`` then
receives a *copy* of all of them (pybind11 copies a ``const Values&`` it does not know; a ``Values`` made
in Python is passed as it is). The cost of a linearisation grows as factors x keys: measured on the gtsam
4.3 wheel, 3,000 one-key CustomFactors over 3,000 keys: ``graph.linearize(values)`` 0.03 s, one Gauss-
Newton or LM iteration 3.2 s (10,000: 0.09 s and 67 s). :func:`optimize` runs GTSAM's own LM algorithm
(``LevenbergMarquardtOptimizer``: the same damping ``lambda I``, lambda policy, model-fidelity test and
stopping rules, the ordering COLAMD of the graph) step by step from Python, so that every linearisation
and error evaluation sees a Python-held ``Values``: the cost is linear in the factors again.
:class:`LevenbergMarquardt` is a solver of :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize`
that uses GTSAM's optimizer for few keys (as before, to the bit) and :func:`optimize` for many.
:func:`dense_optimize` is the same algorithm on a dense whitened system that the caller evaluates itself
(a weighting whose graph holds only its own factors on a few poses: no callbacks, no factor graphs).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.factors.callback import hold, release

#: From this many keys on, :class:`LevenbergMarquardt` steps from Python (:func:`optimize`).
PYTHON_LM_KEYS = 32
#: GTSAM's ``LevenbergMarquardtParams.minModelFidelity`` (not exposed in Python).
MIN_MODEL_FIDELITY = 1e-3


def _damped(linear: gtsam.GaussianFactorGraph, dims: dict[int, int], lam: float) -> gtsam.GaussianFactorGraph:
    """``linear`` with the prior ``sqrt(lambda) I`` on every variable (GTSAM's LM without diagonal damping)."""
    damped = gtsam.GaussianFactorGraph()
    damped.push_back(linear)
    models = {d: gtsam.noiseModel.Isotropic.Sigma(d, 1.0 / np.sqrt(lam)) for d in set(dims.values())}
    eye = {d: np.eye(d) for d in models}
    zero = {d: np.zeros(d) for d in models}
    for key, d in dims.items():
        damped.push_back(gtsam.JacobianFactor(key, eye[d], zero[d], models[d]))
    return damped


def _converged(params: gtsam.LevenbergMarquardtParams, current: float, new: float) -> bool:
    """GTSAM's ``checkConvergence`` (an increase of the error stops too)."""
    decrease = current - new
    relative = decrease / current if current != 0 else decrease
    return (relative <= params.getRelativeErrorTol() or decrease <= params.getAbsoluteErrorTol()
            or new <= params.getErrorTol() or decrease < 0.0)


@dataclass
class _State:
    values: gtsam.Values
    error: float
    lam: float
    iterations: int = 0


def _damping(state: _State | _DenseState, params: gtsam.LevenbergMarquardtParams, accepted: bool,
             stop: bool) -> bool:
    """GTSAM's lambda schedule after one trial step: whether the iteration ends (lambda lowered after an
    accepted step, raised after a rejected one until its upper bound)."""
    if accepted:
        state.lam = max(params.getlambdaLowerBound(), state.lam / params.getlambdaFactor())
        state.iterations += 1
        return True
    if stop:
        return True
    state.lam *= params.getlambdaFactor()
    return state.lam >= params.getlambdaUpperBound()


def _iterate(graph: gtsam.NonlinearFactorGraph, state: _State, params: gtsam.LevenbergMarquardtParams,
             ordering: gtsam.Ordering, dims: dict[int, int]) -> None:
    """One LM iteration (GTSAM's ``iterate``: linearise, then raise lambda until a step is accepted)."""
    linear = graph.linearize(state.values)
    while True:
        try:
            delta = _damped(linear, dims, state.lam).optimize(ordering)
        except RuntimeError:  # an indeterminant system: more damping
            delta = None
        stop, accepted = False, False
        if delta is not None:
            old_linear = linear.error(gtsam.VectorValues.Zero(delta))
            linear_change = old_linear - linear.error(delta)
            if linear_change >= 0:
                new_values = hold(state.values.retract(delta))
                new_error = graph.error(new_values)
                change = state.error - new_error
                if linear_change > np.finfo(float).eps * old_linear:
                    accepted = change / linear_change > MIN_MODEL_FIDELITY
                stop = abs(change) < params.getRelativeErrorTol() * state.error
        if delta is not None and linear_change >= 0 and not accepted:
            release(new_values)
        if accepted:
            release(state.values)
            state.values, state.error = new_values, new_error
        if _damping(state, params, accepted, stop):
            return


def optimize(graph: gtsam.NonlinearFactorGraph, initial: gtsam.Values,
             params: gtsam.LevenbergMarquardtParams) -> tuple[gtsam.Values, int]:
    """GTSAM's Levenberg-Marquardt (fixed lambda factor, no diagonal damping) stepped from Python.

    Args:
        graph: the graph to solve.
        initial: the start (not modified).
        params: the settings read: relative, absolute and error tolerances, maximum iterations, lambda's
            initial value, factor and bounds.

    Returns:
        ``(values, iterations)``: the solution and the number of accepted steps.
    """
    values = hold(gtsam.Values(initial))  # held: the factors may know each point by its Values object
    state = _State(values, graph.error(values), params.getlambdaInitial())
    try:
        if state.error <= params.getErrorTol() or params.getMaxIterations() <= 0:
            return state.values, 0
        ordering = gtsam.Ordering.ColamdNonlinearFactorGraph(graph)
        zero = values.zeroVectors()
        dims = {k: len(zero.at(k)) for k in values.keys()}  # noqa: SIM118 (a gtsam.Values, not a dict)
        while True:
            current = state.error
            _iterate(graph, state, params, ordering, dims)
            if (state.iterations >= params.getMaxIterations() or _converged(params, current, state.error)
                    or not np.isfinite(current)):
                return state.values, state.iterations
    finally:
        release(state.values)  # the caller's now: it may modify it


#: A dense whitened system at a point: ``(r, jacobian)``, the whitened residuals (m,) and a function giving their
#: Jacobian (m, p) on the tangents of the poses (6 columns each, GTSAM's right tangent, rotation first).
DenseSystem = tuple[np.ndarray, Callable[[], np.ndarray]]


def dense_optimize(initial: gtsam.Values, keys: Sequence[int], system: Callable[[gtsam.Values], DenseSystem],
                   params: gtsam.LevenbergMarquardtParams) -> tuple[gtsam.Values, int]:
    """GTSAM's Levenberg-Marquardt (as :func:`optimize`) on the cost ``|r|^2 / 2`` of a dense system.

    For a graph of unit-noise factors on the Pose3 ``keys`` alone, whose whitened residuals and Jacobians the
    caller evaluates (``system(values)``): the steps ``(J^T J + lambda I) d = -J^T r``, retracted on each pose
    as GTSAM's ``Values.retract``; the lambda policy, model-fidelity test and stopping rules of
    ``LevenbergMarquardtOptimizer``. Its iterates equal GTSAM's up to rounding.

    Args:
        initial: the start: a Pose3 at each of ``keys`` (and nothing else; not modified).
        keys: the poses, in the order of the Jacobian's columns.
        system: the whitened system at a point.
        params: the settings read, as :func:`optimize`.

    Returns:
        ``(values, iterations)``: the solution and the number of accepted steps.
    """
    state = _DenseState(initial, *system(initial), params.getlambdaInitial())
    if state.error <= params.getErrorTol() or params.getMaxIterations() <= 0:
        return gtsam.Values(initial), 0
    while True:
        current = state.error
        _dense_iterate(state, keys, system, params)
        if (state.iterations >= params.getMaxIterations() or _converged(params, current, state.error)
                or not np.isfinite(current)):
            return gtsam.Values(state.values) if state.values is initial else state.values, state.iterations


class _DenseState:
    """The current point of :func:`dense_optimize`."""

    def __init__(self, values: gtsam.Values, r: np.ndarray, jacobian: Callable[[], np.ndarray], lam: float) -> None:
        self.values, self.r, self.jacobian, self.lam = values, r, jacobian, lam
        self.error = 0.5 * float(r @ r)
        self.iterations = 0


def _dense_iterate(state: _DenseState, keys: Sequence[int], system: Callable[[gtsam.Values], DenseSystem],
                   params: gtsam.LevenbergMarquardtParams) -> None:
    """One LM iteration of :func:`dense_optimize` (:func:`_iterate` on the dense system)."""
    J, r = state.jacobian(), state.r
    H, g = J.T @ J, J.T @ r
    diagonal = np.diag(H).copy()
    old_linear = 0.5 * float(r @ r)
    while True:
        np.fill_diagonal(H, diagonal + state.lam)  # H + lambda I
        try:
            delta = -np.linalg.solve(H, g)
        except np.linalg.LinAlgError:  # an indeterminant system: more damping
            delta = None
        stop, accepted, new = False, False, None
        if delta is not None and np.isfinite(delta).all():
            e = J @ delta + r
            linear_change = old_linear - 0.5 * float(e @ e)
            if linear_change >= 0:
                values = gtsam.Values()
                for i, key in enumerate(keys):
                    values.insert(key, state.values.atPose3(key).retract(delta[6 * i : 6 * i + 6]))
                new = (values, *system(values))
                new_error = 0.5 * float(new[1] @ new[1])
                change = state.error - new_error
                if linear_change > np.finfo(float).eps * old_linear:
                    accepted = change / linear_change > MIN_MODEL_FIDELITY
                stop = abs(change) < params.getRelativeErrorTol() * state.error
        accepted = accepted and new is not None
        if accepted and new is not None:
            state.values, state.r, state.jacobian = new
            state.error = new_error
        if _damping(state, params, accepted, stop):
            return


@dataclass(frozen=True)
class LevenbergMarquardt:
    """A solve of :meth:`~gtsam_handeye.weighting.base.FactorWeighting.optimize`: GTSAM's LM for fewer than
    :data:`PYTHON_LM_KEYS` keys, the same algorithm stepped from Python (:func:`optimize`) for more."""

    params: gtsam.LevenbergMarquardtParams

    def __call__(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> tuple[gtsam.Values, int]:
        if values.size() >= PYTHON_LM_KEYS and not self.params.getDiagonalDamping() and \
                self.params.getUseFixedLambdaFactor():
            return optimize(graph, values, self.params)
        optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, self.params)
        return optimizer.optimize(), int(optimizer.iterations())
