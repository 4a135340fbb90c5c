"""What the Gaussian re-estimation needs at one linearisation point, stacked over the stations of all terms.

Frames: see docs/frames.md; the model: :mod:`gtsam_handeye.weighting.variance`. A weighting
(:class:`~gtsam_handeye.weighting.components.VarianceComponents`) holds the columns of its keys once
(:class:`Columns`: which coordinates each station sees) and, per linearisation point, a :class:`Point`:
the stations' residuals, their Jacobians on their own columns, the component matrices and the
re-estimation's :class:`~gtsam_handeye.weighting.reml.RemlSums`. Up to
:data:`~gtsam_handeye.weighting.reml.SPARSE_COLUMNS` coordinates the sums work on the dense Jacobians
(the exact Fisher matrix; AX=ZB has 12); above (a drift model's pose per station), on each station's own
columns, with the covariance blocks from the selected inverse of the chain
(:class:`~gtsam_handeye.weighting.selected.ChainLayout`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from gtsam_handeye.factors.callback import key_columns, point_key
from gtsam_handeye.factors.drift_batches import SparseKeysTerm
from gtsam_handeye.factors.terms import HandEyeTerm
from gtsam_handeye.weighting.reml import SPARSE_COLUMNS, RemlSums
from gtsam_handeye.weighting.selected import ChainLayout
from gtsam_handeye.weighting.variance import (
    POSE_FREE_GROUPS,
    NoiseGroup,
    component_matrices,
    covariances,
)

#: The covariances a point remembers (:meth:`Point.covariances`).
_REMEMBERED_COVARIANCES = 3


def _roles(term: HandEyeTerm) -> tuple[np.ndarray, tuple[int, ...]]:
    """(n, c) the keys each station of ``term`` sees, and the roles' dimensions."""
    if isinstance(term, SparseKeysTerm):
        return term.station_keys(), term.role_dims()
    keys = np.array(term.keys, dtype=np.uint64)
    return np.broadcast_to(keys, (term.size, len(keys))), term.key_dims


def evaluate(term: HandEyeTerm, poses: Sequence[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
    """A term's residuals (n, 6) and its Jacobians (n, 6, d) per role (``_roles``), remembered."""
    if isinstance(term, SparseKeysTerm):
        r, J = term.evaluate_compact(list(poses))
    else:
        r, J = term.evaluate(list(poses))
    n = term.size
    return r.reshape(n, 6), [Jk.reshape(n, 6, -1) for Jk in J]


class Columns:
    """The coordinates of a weighting's keys and the columns each of its stations sees.

    Attributes:
        keys: the terms' keys, sorted; the coordinates are their tangents in this order (6 per pose, 1
            per float): ``columns``.
        p: the number of coordinates.
        support: (N, m) the columns of each station of all terms, in term order (``p`` for padding).
    """

    def __init__(self, terms: Sequence[HandEyeTerm]) -> None:
        dims = {k: d for t in terms for k, d in zip(t.keys, t.key_dims)}
        self.keys = sorted(dims)
        self.dims = np.array([dims[k] for k in self.keys])
        self.columns = key_columns(self.keys, dims)
        self.p = int(self.dims.sum())
        sorted_keys = np.array(self.keys, dtype=np.uint64)
        starts = np.concatenate(([0], np.cumsum(self.dims)))
        blocks = []
        for term in terms:
            if isinstance(term, SparseKeysTerm):
                station_keys, role_dims = _roles(term)
                first = starts[np.searchsorted(sorted_keys, station_keys)]  # (n, c)
                blocks.append(np.concatenate([first[:, c, None] + np.arange(d) for c, d in enumerate(role_dims)],
                                             axis=1))
            else:  # every station sees the term's keys: one row for all
                first = starts[np.searchsorted(sorted_keys, np.array(term.keys, dtype=np.uint64))]
                row = np.concatenate([a + np.arange(d) for a, d in zip(first, term.key_dims)])
                blocks.append(np.broadcast_to(row, (term.size, len(row))))
        self.widths = [b.shape[1] for b in blocks]
        m = max(self.widths)
        self.support = np.concatenate([b if b.shape[1] == m else
                                       np.pad(b, ((0, 0), (0, m - b.shape[1])), constant_values=self.p)
                                       for b in blocks])
        #: Whether every station sees every column, in order (e.g. AX=ZB's hand-eye and robot-world): the
        #: Jacobians on the stations' own columns are then those on all columns.
        self.dense = m == self.p and bool((self.support == np.arange(self.p)).all())

    @property
    def sparse(self) -> bool:
        """Whether the sums work on each station's own columns (more than ``SPARSE_COLUMNS`` coordinates)."""
        return self.p > SPARSE_COLUMNS

    @cached_property
    def layout(self) -> ChainLayout | None:
        """The chain layout of the stations' columns (None: not a chain, or not sparse)."""
        return ChainLayout.detect(self.support, self.dims, self.p) if self.sparse else None


class Point:
    """Everything the re-estimation needs at one linearisation point, over the stations of all terms.

    N is the number of stations (or motions, links) of all terms, in term order; K the number of
    components; m the widest station's columns (:attr:`Columns.support`).

    Attributes:
        columns: the weighting's :class:`Columns`.
        r: (N, 6) unwhitened residuals ``[phi; a]`` [rad, m] (read-only).
        Jc: (N, 6, m) their Jacobians on each station's own columns (GTSAM's right tangent; zero at the
            padding).
        J: (N, 6, p) the same on all p columns (formed on demand).
        Q: (K, N, 6, 6) the component matrices ``Q_k,i`` (:func:`~gtsam_handeye.weighting.variance.component_matrices`).
    """

    def __init__(self, terms: Sequence[HandEyeTerm], poses: dict[int, np.ndarray], groups: Sequence[NoiseGroup],
                 camera_frame: str, camera_covariances: Sequence[np.ndarray | None], columns: Columns) -> None:
        self.columns = columns
        self.keys = columns.keys
        self._terms, self._poses = terms, poses
        self._groups, self._camera_frame, self._camera_covariances = groups, camera_frame, camera_covariances
        self._r: np.ndarray | None = None
        self._Jc: np.ndarray | None = None
        self._Q: np.ndarray | None = None
        self._sums: RemlSums | None = None
        self._covariances: dict[bytes, np.ndarray] = {}

    @property
    def r(self) -> np.ndarray:
        if self._r is None:
            self._evaluate()
        assert self._r is not None
        return self._r

    @property
    def Jc(self) -> np.ndarray:
        if self._Jc is None:
            self._evaluate()
        assert self._Jc is not None
        return self._Jc

    @cached_property
    def J(self) -> np.ndarray:
        if self.columns.dense:
            return self.Jc
        support = self.columns.support
        J = np.zeros((len(support), 6, self.columns.p + 1))
        np.put_along_axis(J, np.broadcast_to(support[:, None, :], self.Jc.shape), self.Jc, axis=2)
        J = J[:, :, :-1]
        J.setflags(write=False)
        return J

    @property
    def Q(self) -> np.ndarray:
        if self._Q is None:
            Qs = [self._blocks(t, c) for t, c in zip(self._terms, self._camera_covariances)]
            self._Q = Qs[0] if len(Qs) == 1 else np.concatenate(Qs, axis=1)
        return self._Q

    def _blocks(self, term: HandEyeTerm, camera_covariance: np.ndarray | None) -> np.ndarray:
        """:func:`~gtsam_handeye.weighting.variance.component_matrices` of one term: the pose-free groups' once per
        term, the others' once per term and point (the model screens at one solution share them; not the
        caller's given camera covariances)."""
        groups, frame = tuple(self._groups), self._camera_frame
        if all(group.name in POSE_FREE_GROUPS for group in groups):
            return term.remember(("component_matrices", groups, frame), _PoseFreeBlocks(term, groups, frame))
        point = point_key([self._poses[k] for k in term.keys])
        blocks = []
        for group in groups:
            if group.name in POSE_FREE_GROUPS:
                blocks.append(term.remember(("component_matrices", (group,), frame),
                                            _PoseFreeBlocks(term, (group,), frame)))
            elif group.structure == "given":
                blocks.append(component_matrices(term, self._poses, [group], frame, camera_covariance))
            else:
                blocks.append(term.remember_at(point, ("component_matrices", group, frame),
                                               _PoseBlocks(term, self._poses, group, frame)))
        return blocks[0] if len(blocks) == 1 else np.concatenate(blocks)

    def covariances(self, theta: np.ndarray) -> np.ndarray:
        """:func:`~gtsam_handeye.weighting.variance.covariances` (N, 6, 6) at the components ``theta`` (K,),
        read-only, remembered for the last few ``theta`` (a step's sums and the likelihood after it share them)."""
        theta = np.asarray(theta, dtype=float)
        key = theta.tobytes()
        cov = self._covariances.get(key)
        if cov is None:
            cov = covariances(self.Q, theta)
            cov.setflags(write=False)
            while len(self._covariances) >= _REMEMBERED_COVARIANCES:
                self._covariances.pop(next(iter(self._covariances)))
            self._covariances[key] = cov
        return cov

    @property
    def sums(self) -> RemlSums:
        """The re-estimation's sums at this point (:class:`~gtsam_handeye.weighting.reml.RemlSums`)."""
        if self._sums is None:
            cols = self.columns
            if cols.sparse:
                self._sums = RemlSums(self.r, self.Jc, self.Q, support=cols.support, p=cols.p, layout=cols.layout)
            else:
                self._sums = RemlSums(self.r, self.J, self.Q)
        return self._sums

    def _evaluate(self) -> None:
        support = self.columns.support
        n = len(support)
        if len(self._terms) == 1 and self.columns.widths[0] == support.shape[1]:  # one term: its own rows
            rt, H = evaluate(self._terms[0], [self._poses[k] for k in self._terms[0].keys])
            Jc = H[0] if len(H) == 1 else np.concatenate(H, axis=2)
            rt.setflags(write=False)
            Jc.setflags(write=False)
            self._r, self._Jc = rt, Jc  # (views of) the term's remembered evaluation
            return
        r = np.empty((n, 6))
        Jc = np.zeros((n, 6, support.shape[1]))
        start = 0
        for term, width in zip(self._terms, self.columns.widths):
            rt, H = evaluate(term, [self._poses[k] for k in term.keys])
            stop = start + term.size
            r[start:stop] = rt
            Jc[start:stop, :, :width] = H[0] if len(H) == 1 else np.concatenate(H, axis=2)
            start = stop
        r.setflags(write=False)
        Jc.setflags(write=False)
        self._r, self._Jc = r, Jc


@dataclass(frozen=True)
class _PoseFreeBlocks:
    """``component_matrices`` (read-only) of groups whose maps do not depend on the poses."""

    term: HandEyeTerm
    groups: tuple[NoiseGroup, ...]
    camera_frame: str

    def __call__(self) -> np.ndarray:
        poses = {k: np.eye(4) for k in self.term.keys}  # unused by these groups' maps
        Q = component_matrices(self.term, poses, self.groups, self.camera_frame)
        Q.setflags(write=False)
        return Q


@dataclass(frozen=True)
class _PoseBlocks:
    """``component_matrices`` (read-only) of one group at the poses of the term's keys."""

    term: HandEyeTerm
    poses: dict[int, np.ndarray]
    group: NoiseGroup
    camera_frame: str

    def __call__(self) -> np.ndarray:
        Q = component_matrices(self.term, self.poses, [self.group], self.camera_frame)
        Q.setflags(write=False)
        return Q
