"""Variables and the CustomFactor callback of the hand-eye terms (:mod:`gtsam_handeye.factors.terms`).

A term's variables are read from ``gtsam.Values`` as (4, 4) poses and (1,) floats (a scale [m per camera
unit], a clock offset [s]); a stacked Jacobian holds 6 columns per pose and 1 per float
(:func:`key_columns`). The callback (:func:`error_function`) is a closure over the term (never a bound
method: a CustomFactor holding one leaks, measured on the gtsam 4.3 wheel) with its own small cache.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import gtsam
import numpy as np

if TYPE_CHECKING:
    from gtsam_handeye.factors.terms import HandEyeTerm


#: Values that a solve created and does not modify while it runs (:func:`hold`), by id: the callbacks of a
#: drift model's batches know such a point by its object, without reading and comparing its variables.
_HELD: dict[int, gtsam.Values] = {}


def hold(values: gtsam.Values) -> gtsam.Values:
    """Mark ``values`` as unmodified until :func:`release` (for a solve that makes its own Values)."""
    _HELD[id(values)] = values
    return values


def release(values: gtsam.Values) -> None:
    """End :func:`hold` of ``values`` (it may be modified again)."""
    if _HELD.get(id(values)) is values:
        del _HELD[id(values)]


def held(values: gtsam.Values) -> bool:
    """Whether ``values`` is held (:func:`hold`): the same object means the same point."""
    return _HELD.get(id(values)) is values


def point_key(poses: Sequence[np.ndarray]) -> bytes:
    """The exact bytes of the variables ((4, 4) poses, (1,) floats): equal keys mean equal residuals (a cache key)."""
    return b"".join(np.ascontiguousarray(p, dtype=float).tobytes() for p in poses)


def key_columns(keys: Sequence[int], dims: dict[int, int]) -> dict[int, slice]:
    """The columns of each of ``keys`` (in this order) in a stacked Jacobian: 6 per pose, 1 per float."""
    starts = np.cumsum([0, *(dims[k] for k in keys)])
    return {k: slice(int(a), int(b)) for k, a, b in zip(keys, starts[:-1], starts[1:])}


def read_variables(values: gtsam.Values, keys: Sequence[int], dims: Sequence[int]) -> list[np.ndarray]:
    """The variables at ``keys``: a (4, 4) matrix per Pose3 (dimension 6), a (1,) array per float (dimension 1)."""
    return [values.atPose3(k).matrix() if d == 6 else np.array([values.atDouble(k)]) for k, d in zip(keys, dims)]


def error_function(term: HandEyeTerm, whitening: np.ndarray | None) -> Any:
    """The CustomFactor callback for ``term``: a closure over immutable data (and its own small cache).

    ``whitening`` (n, k, k), if given, multiplies each station's residual rows and Jacobian rows. The
    residuals and Jacobians come from :meth:`~.terms.HandEyeTerm.evaluate`; the whitened ones of the last point
    are kept, so that ``linearize()`` after ``error()`` at the same values (an accepted LM step) and
    ``error()`` again (the cost of a round) cost a key comparison.
    """
    if hasattr(term, "batch_evaluate"):
        return _batch_error_function(term, whitening)
    n_keys = len(term.keys)
    rows = term.rows
    n = term.size
    dims = term.key_dims
    last: dict[bytes, list[Any]] = {}

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        poses = read_variables(values, this.keys(), dims)
        point = point_key(poses)
        entry = last.get(point)
        if entry is None:
            r, J = term.evaluate(poses, point)
            if whitening is not None:
                r = np.einsum("nij,nj->ni", whitening, r.reshape(n, -1))
            r = r.reshape(rows)
            if not np.all(np.isfinite(r)):
                raise ValueError(f"hand-eye factor on keys {list(term.keys)}: non-finite residual")
            entry = [r, J, None]
            last.clear()
            last[point] = entry
        if H is not None:
            if len(H) != n_keys:
                raise RuntimeError(f"hand-eye factor: {len(H)} Jacobian slots for {n_keys} keys")
            if entry[2] is None:
                entry[2] = _whitened_jacobians(entry[1], whitening, dims, rows, n)
            for i, Ji in enumerate(entry[2]):
                H[i] = Ji
        return entry[0]

    return error


def _whitened_jacobians(J: Sequence[np.ndarray] | None, whitening: np.ndarray | None, dims: Sequence[int], rows: int,
                        n: int) -> list[np.ndarray]:
    """The (rows, d) float64 Jacobian per key (d its dimension), whitened; checked: GTSAM segfaults on a wrong one."""
    if J is None or len(J) != len(dims):
        raise RuntimeError(f"hand-eye factor: {0 if J is None else len(J)} Jacobians for {len(dims)} keys")
    out = []
    for i, (Ji, d) in enumerate(zip(J, dims)):
        Ji = np.asarray(Ji)
        if Ji.shape[-1:] != (d,) or Ji.size != rows * d or Ji.dtype != np.float64:
            raise RuntimeError(
                f"hand-eye factor: Jacobian {i} has shape {Ji.shape} ({Ji.dtype}), expected {(rows, d)}"
            )
        out.append(Ji)
    if whitening is not None:  # one stacked product per key: contiguous (n, k, d) blocks, no copies after
        out = [whitening @ Ji.reshape(n, -1, d) for Ji, d in zip(out, dims)]
    return [np.ascontiguousarray(Ji.reshape(rows, d)) for Ji, d in zip(out, dims)]


def _batch_error_function(term: Any, whitening: np.ndarray | None) -> Any:
    """The callback of a batch of a drift model (:class:`~gtsam_handeye.factors.drift_batches.SparseKeysTerm`).

    Its residuals and its Jacobians on each station's own keys come from the evaluation the batches share
    (``term.batch_evaluate``); whitening acts per station, so the compact Jacobians are whitened before
    they are spread over the factor's keys (``term.expand``), when ``linearize()`` asks for them. A point
    in held Values (:func:`hold`) is known by its object: its variables are neither read nor compared.
    """
    rows, n, dims = term.rows, term.size, term.key_dims
    last: list[Any] = [None, None, None]  # [the point's bytes or held Values, residual, [compact J, H]]

    def entry_at(this: gtsam.CustomFactor, values: gtsam.Values) -> list[Any]:
        if held(values):
            if last[0] is values:
                return last
            r, J = term.held_evaluate(values)
            point: Any = values
        else:
            poses = read_variables(values, this.keys(), dims)
            point = point_key(poses)
            if isinstance(last[0], bytes) and last[0] == point:
                return last
            r, J = term.batch_evaluate(values, poses, point)
        if whitening is not None:
            r = np.einsum("nij,nj->ni", whitening, r)
        r = r.reshape(rows)
        if not np.all(np.isfinite(r)):
            raise ValueError(f"hand-eye factor on keys {list(term.keys)[:4]}...: non-finite residual")
        last[:] = [point, r, [J, None]]
        return last

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        entry = entry_at(this, values)
        if H is not None:
            if len(H) != len(dims):
                raise RuntimeError(f"hand-eye factor: {len(H)} Jacobian slots for {len(dims)} keys")
            jacobians = entry[2]
            if jacobians[1] is None:
                J = jacobians[0] if whitening is None else [whitening @ Jk for Jk in jacobians[0]]
                jacobians[1] = _whitened_jacobians(term.expand(J), None, dims, rows, n)
            for i, Ji in enumerate(jacobians[1]):
                H[i] = Ji
        return entry[1]

    return error
