"""A drift model's stations and random-walk links in batches: one factor of a few stations each.

Frames and the model: :mod:`gtsam_handeye.factors.sequence_terms` (:class:`~.DriftTerm`, a link between the
robot-world poses of two stations) and :mod:`gtsam_handeye.pipeline.joint`. A drift model holds a
robot-world pose ``base_T_fixed`` per station: thousands of keys for a recording. Its terms:

* :class:`DriftStationTerm`: AX=ZB stations, each on its own robot-world pose;
* :class:`DriftChainTerm`: the random-walk links of a chain of robot-world poses.

Each of their stations depends on a few of the term's keys (:meth:`SparseKeysTerm.station_keys`: the
hand-eye, its robot-world pose, the scale; a link its two poses): the re-estimation works on those columns
only (:mod:`gtsam_handeye.weighting.selected`). :func:`drift_terms` cuts the stations into factors of
:data:`DRIFT_BATCH` stations: GTSAM's elimination cliques stay small, and the factors of one model share one
numpy evaluation of all its stations per linearisation point (:meth:`SparseKeysTerm.batch_evaluate`: the
first factor evaluated at a point evaluates every station, the others take their slice), so that LM's cost
per factor is a key comparison, not a Python evaluation.
"""

from __future__ import annotations

from abc import abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.callback import point_key, read_variables
from gtsam_handeye.factors.sequence_terms import StreamStationTerm, walk_residual
from gtsam_handeye.factors.terms import HandEyeTerm, Jacobians, StationTerm

#: Stations (or links) per factor (:func:`drift_terms`): GTSAM's elimination grows with the square of a
#: factor's keys, the per-factor Python callback shrinks with their number (measured, 3,000 stations: 4 to
#: 8 per factor is the fastest elimination).
DRIFT_BATCH = 8


#: Linearisation points whose compact evaluation a :class:`SparseKeysTerm` remembers.
_REMEMBERED_COMPACT = 3


class SparseKeysTerm(HandEyeTerm):
    """A term of many keys whose stations each depend on a few of them (a drift model's batches).

    Besides :meth:`residual` (one Jacobian (n, k, d) per key, zero outside the rows of the stations that
    see the key), it gives the compact form the re-estimation works on: per station its own keys
    (:meth:`station_keys`, (n, c)) and one Jacobian (n, k, d) per such *role* (:meth:`evaluate_compact`).
    """

    @abstractmethod
    def station_keys(self) -> np.ndarray:
        """(n, c) the keys station i depends on, one column per role (the same role: the same dimension)."""

    @abstractmethod
    def role_dims(self) -> tuple[int, ...]:
        """The tangent dimension of each role (column of :meth:`station_keys`): 6 for a pose, 1 for a float."""

    @abstractmethod
    def compact_residual(self, poses: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """Residuals (n, k) and one Jacobian (n, k, d) per role at the keys' poses (order of :attr:`keys`)."""

    def evaluate_compact(self, poses: list[np.ndarray], point: bytes | None = None
                         ) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`compact_residual`, remembered for the last points (read-only arrays)."""
        point = point_key(poses) if point is None else point
        cache = self.__dict__.setdefault("_compact", {})
        hit = cache.pop(point, None)
        if hit is None:
            r, J = self.compact_residual(poses)
            for a in (r, *J):
                a.setflags(write=False)
            hit = (r, J)
            while len(cache) >= _REMEMBERED_COMPACT:
                cache.pop(next(iter(cache)))
        cache[point] = hit
        return hit

    # ---- the evaluation shared by the batches of one model ---------------------------------------

    #: Keys before the robot-world keys in :attr:`keys` (the hand-eye of a station term).
    _HEAD: int = 0
    parent: SparseKeysTerm | None
    first: int

    @property
    def robot_world_count(self) -> int:
        """The number of robot-world keys (the keys after the first ``_HEAD``)."""
        return len(self.robot_world_keys)  # type: ignore[attr-defined]

    def batch_evaluate(self, values: gtsam.Values, poses: list[np.ndarray], point: bytes
                       ) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`evaluate_compact` at ``values``, from the evaluation of all of :attr:`parent`'s stations.

        The first batch evaluated at a point evaluates the parent (every station, reading all its keys from
        ``values``); the other batches at that point take their rows. Without a parent, or when ``values``
        lacks one of its keys, the batch is evaluated alone.
        """
        parent = self.parent
        if parent is None:
            return self.evaluate_compact(poses, point)
        hit = parent._rows_of(self, point)
        if hit is None:
            try:
                everything = read_variables(values, parent.keys, parent.key_dims)
            except (RuntimeError, AttributeError, TypeError):
                return self.evaluate_compact(poses, point)
            parent.full_evaluation(everything)
            hit = parent._rows_of(self, point)
        return hit if hit is not None else self.evaluate_compact(poses, point)

    def held_evaluate(self, values: gtsam.Values) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`batch_evaluate` at held Values (:func:`~gtsam_handeye.factors.callback.hold`): the parent's
        evaluation at that very object, if it has one, is taken without reading the batch's variables."""
        parent = self.parent
        if parent is not None:
            for entry in reversed(parent.__dict__.get("_full", ())):
                if any(v is values for v in entry[5]):
                    return self._rows(entry)
        poses = read_variables(values, self.keys, self.key_dims)
        point = point_key(poses)
        hit = self.batch_evaluate(values, poses, point)
        if parent is not None:
            for entry in reversed(parent.__dict__.get("_full", ())):
                if self._matches(entry, point):
                    entry[5].append(values)  # a reference: the object cannot be another point while held
                    break
        return hit

    def full_evaluation(self, poses: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`evaluate_compact` of this (parent) term, remembered with the bytes of its keys' values for
        the batches' look-ups."""
        h, nz = self._HEAD, self.robot_world_count
        head, tail = point_key(poses[:h]), point_key(poses[h + nz:])
        z = np.ascontiguousarray(np.stack(poses[h:h + nz]), dtype=float).tobytes()
        cache = self.__dict__.setdefault("_full", [])
        for entry in cache:
            if entry[0] == head and entry[2] == tail and entry[1] == z:
                return entry[3], entry[4]
        r, J = self.compact_residual(poses)
        for a in (r, *J):
            a.setflags(write=False)
        cache.append((head, z, tail, r, J, []))
        if len(cache) > _REMEMBERED_COMPACT:
            cache.pop(0)
        return r, J

    def _matches(self, entry: tuple[Any, ...], point: bytes) -> bool:
        a, nz, size = self.first, self.robot_world_count, 128  # bytes of a (4, 4) float64 pose
        return bool(point == entry[0] + entry[1][a * size:(a + nz) * size] + entry[2])

    def _rows(self, entry: tuple[Any, ...]) -> tuple[np.ndarray, list[np.ndarray]]:
        rows = slice(self.first, self.first + self.size)
        return entry[3][rows], [Jk[rows] for Jk in entry[4]]

    def _rows_of(self, batch: SparseKeysTerm, point: bytes) -> tuple[np.ndarray, list[np.ndarray]] | None:
        """``batch``'s rows of a remembered full evaluation whose keys' values are those of ``point``."""
        for entry in reversed(self.__dict__.get("_full", ())):
            if batch._matches(entry, point):
                return batch._rows(entry)
        return None

    # ---- the per-key form ---------------------------------------------------------------------------

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        if not jacobians:
            return self._plain_residual(poses), None
        r, J = self.evaluate_compact(poses)
        return r, self.expand(J)

    def _plain_residual(self, poses: list[np.ndarray]) -> np.ndarray:
        return self.compact_residual(poses)[0]

    def expand(self, compact: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The Jacobian (n, k, d) per key of :attr:`keys` from the compact one per role."""
        n, k = self.size, compact[0].shape[1]
        by_dim, key_slots, role_slots = self.remember("expand_plan", self._expand_plan)
        stacks = {d: np.zeros((count, n, k, d)) for d, count in by_dim.items()}
        rows = np.arange(n)
        for d, (slots, J) in zip(self.role_dims(), zip(role_slots, compact)):
            stacks[d][slots, rows] = J  # a station's roles are distinct keys: no entry is written twice
        return [stacks[d][slot] for d, slot in key_slots]

    def _expand_plan(self) -> tuple[dict[int, int], list[tuple[int, int]], list[np.ndarray]]:
        """(keys per dimension, (dimension, slot) of each key, each role's slot per station)."""
        by_dim: dict[int, int] = {}
        key_slots, where = [], {}
        for key, d in zip(self.keys, self.key_dims):
            key_slots.append((d, by_dim.setdefault(d, 0)))
            where[key] = by_dim[d]
            by_dim[d] += 1
        role_slots = [np.array([where[int(key)] for key in role]) for role in self.station_keys().T]
        return by_dim, key_slots, role_slots

    def __getstate__(self) -> dict[str, Any]:
        """The term's data without its remembered evaluations."""
        return {k: v for k, v in super().__getstate__().items() if k not in ("_compact", "_full")}

    def poses_at(self, values: gtsam.Values) -> list[np.ndarray]:
        try:
            return super().poses_at(values)
        except (RuntimeError, AttributeError, TypeError):
            for key, dim in zip(self.keys, self.key_dims):
                if not values.exists(key) or (dim == 6) != isinstance(_value(values, key), gtsam.Pose3):
                    raise ValueError(f"values has no {'Pose3' if dim == 6 else 'float'} at key "
                                     f"{validation.key_name(key)} of the {type(self).__name__}") from None
            raise

    def split(self) -> list[Any]:
        raise ValueError(f"a {type(self).__name__} is built in batches by drift_terms(): split its data instead")

    def with_metric(self, metric: str) -> Any:
        if metric != "gaussian":
            raise ValueError(f"{type(self).__name__} has the 'gaussian' metric only, got {metric!r}")
        return self


def _value(values: gtsam.Values, key: int) -> Any:
    try:
        return values.atPose3(key)
    except RuntimeError:
        return None


@dataclass(frozen=True, eq=False)
class DriftStationTerm(SparseKeysTerm):
    """AX=ZB stations of a drifting world in one factor: station i on its own robot-world pose.

    The stations' data, hand-eye, scale and clock-offset keys are those of ``stations`` (a
    :class:`~gtsam_handeye.factors.terms.StationTerm` or :class:`StreamStationTerm`, "gaussian"; its own
    ``robot_world_key`` is not used); station i's ``base_T_fixed`` is the variable at ``robot_world_keys[i]``.

    Attributes:
        stations: the n stations.
        robot_world_keys: n keys, one Pose3 ``base_T_fixed`` per station.
    """

    stations: StationTerm | StreamStationTerm
    robot_world_keys: tuple[int, ...]
    #: The term of all the model's stations this batch is a part of (:meth:`batch_evaluate`), or None.
    parent: DriftStationTerm | None = field(default=None, repr=False)
    #: The parent's station at which this batch starts.
    first: int = 0
    _HEAD = 1

    def __post_init__(self) -> None:
        if not isinstance(self.stations, (StationTerm, StreamStationTerm)) or self.stations.metric != "gaussian":
            raise ValueError("DriftStationTerm needs a 'gaussian' StationTerm or StreamStationTerm as its stations")
        keys = tuple(validation.as_key(k, "robot_world_keys") for k in self.robot_world_keys)
        if len(keys) != self.stations.size:
            raise ValueError(f"robot_world_keys has {len(keys)} keys for {self.stations.size} stations: give one "
                             "robot-world key per station")
        object.__setattr__(self, "robot_world_keys", keys)
        other = self.stations.keys
        validation.check_distinct_keys({"hand_eye_key": other[0], **{f"robot_world_keys[{i}]": k for i, k in
                                                                      enumerate(keys)},
                                        **{f"key {i}": k for i, k in enumerate(other[2:], 2)}})
        super().__post_init__()

    @property
    def metric(self) -> str:  # type: ignore[override]
        return "gaussian"

    @property
    def size(self) -> int:
        return self.stations.size

    @property
    def keys(self) -> tuple[int, ...]:
        other = self.stations.keys
        return (other[0], *self.robot_world_keys, *other[2:])

    @property
    def key_dims(self) -> tuple[int, ...]:
        return (6, *(6,) * self.size, *self.stations.key_dims[2:])

    def station_keys(self) -> np.ndarray:
        out = np.empty((self.size, len(self.stations.keys)), dtype=np.uint64)
        out[:] = np.array(self.stations.keys, dtype=np.uint64)
        out[:, 1] = np.array(self.robot_world_keys, dtype=np.uint64)
        return out

    def role_dims(self) -> tuple[int, ...]:
        return self.stations.key_dims

    def base_poses(self, poses: Sequence[np.ndarray]) -> list[np.ndarray]:
        """The variables in the order of ``stations.keys``, the robot-world poses as one (n, 4, 4) stack."""
        n = self.size
        return [poses[0], np.stack(poses[1:1 + n]), *poses[1 + n:]]

    def compact_residual(self, poses: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        r, H = self.stations.residual(self.base_poses(poses), True)
        assert H is not None
        return r, [np.asarray(h, dtype=float) for h in H]

    def _plain_residual(self, poses: list[np.ndarray]) -> np.ndarray:
        return self.stations.residual(self.base_poses(poses), False)[0]

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        return self.stations.predict(self.base_poses(poses))

    def select(self, mask: np.ndarray) -> DriftStationTerm:
        mask = np.asarray(mask, dtype=bool)
        keys = [k for k, keep in zip(self.robot_world_keys, mask) if keep]
        return DriftStationTerm(self.stations.select(mask), tuple(keys))  # on its own: no parent


@dataclass(frozen=True, eq=False)
class DriftChainTerm(SparseKeysTerm):
    """The random-walk links of a chain of robot-world poses in one factor: link i joins keys i and i + 1.

    Link i is a :class:`~.DriftTerm` between ``robot_world_keys[i]`` and ``robot_world_keys[i + 1]`` with
    ``steps[i]``: the residual ``[phi; a]`` of ``inv(base_T_fixed_i) @ base_T_fixed_i+1`` (its translation in
    sensor units with a scale key).

    Attributes:
        robot_world_keys: n + 1 keys of Pose3 ``base_T_fixed``, in chain order.
        steps: (n,) the random walk's length of each link (> 0).
        metric: "gaussian" (the only one).
        scale_key: None, or the key of the sensor's scale s [m per sensor unit].
    """

    robot_world_keys: tuple[int, ...]
    steps: np.ndarray
    metric: str = "gaussian"
    scale_key: int | None = None
    #: The term of all the model's links this batch is a part of (:meth:`batch_evaluate`), or None.
    parent: DriftChainTerm | None = field(default=None, repr=False)
    #: The parent's link at which this batch starts.
    first: int = 0

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.metric != "gaussian":
            raise ValueError(f"DriftChainTerm needs metric='gaussian' (a Gaussian random walk), got {self.metric!r}")
        keys = tuple(validation.as_key(k, "robot_world_keys") for k in self.robot_world_keys)
        if len(keys) < 2:
            raise ValueError(f"robot_world_keys must hold at least 2 keys (one link), got {len(keys)}")
        named = {f"robot_world_keys[{i}]": k for i, k in enumerate(keys)}
        validation.check_distinct_keys(named if self.scale_key is None else {**named, "scale_key": self.scale_key})
        object.__setattr__(self, "robot_world_keys", keys)
        steps = np.array(self.steps, dtype=float).reshape(-1)
        if steps.shape != (len(keys) - 1,) or not np.all(np.isfinite(steps)) or not np.all(steps > 0):
            raise ValueError(f"steps must be {len(keys) - 1} positive numbers (frames or seconds per link), got "
                             f"{np.shape(self.steps)}")
        steps.setflags(write=False)
        object.__setattr__(self, "steps", steps)

    @property
    def size(self) -> int:
        return len(self.robot_world_keys) - 1

    @property
    def keys(self) -> tuple[int, ...]:
        keys = self.robot_world_keys
        return keys if self.scale_key is None else (*keys, self.scale_key)

    @property
    def key_dims(self) -> tuple[int, ...]:
        return (6,) * len(self.robot_world_keys) + (() if self.scale_key is None else (1,))

    def station_keys(self) -> np.ndarray:
        z = np.array(self.robot_world_keys, dtype=np.uint64)
        cols = [z[:-1], z[1:]] + ([] if self.scale_key is None else [np.full(self.size, self.scale_key, np.uint64)])
        return np.stack(cols, axis=1)

    def role_dims(self) -> tuple[int, ...]:
        return (6, 6) if self.scale_key is None else (6, 6, 1)

    def _split_poses(self, poses: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray, float | None]:
        n = self.size
        Z = np.stack(poses[:n + 1])
        return Z[:-1], Z[1:], None if self.scale_key is None else float(np.ravel(poses[n + 1])[0])

    def compact_residual(self, poses: list[np.ndarray]) -> tuple[np.ndarray, list[np.ndarray]]:
        r, J = walk_residual(*self._split_poses(poses), True)
        assert J is not None
        return r, J

    def _plain_residual(self, poses: list[np.ndarray]) -> np.ndarray:
        return walk_residual(*self._split_poses(poses), False)[0]

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        Zi, Zj, _ = self._split_poses(poses)
        return Zi, Zj

    def select(self, mask: np.ndarray) -> DriftChainTerm:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.size,) or not mask.all():
            raise ValueError("the links of a DriftChainTerm form a chain: mask must keep every link")
        return self


def drift_terms(stations: StationTerm | StreamStationTerm, robot_world_keys: Sequence[int], steps: np.ndarray,
                scale_key: int | None = None, batch: int = DRIFT_BATCH
                ) -> tuple[list[DriftStationTerm], list[DriftChainTerm]]:
    """The stations and random-walk links of a drift model, in factors of ``batch`` stations (links) each.

    Args:
        stations: the n stations ("gaussian"; their ``robot_world_key`` is not used).
        robot_world_keys: n keys, station i's robot-world pose.
        steps: (n - 1,) the walk's length between neighbouring stations.
        scale_key: the links' scale key (None: the walk in metres).
        batch: stations (and links) per factor.

    Returns:
        ``(station_terms, link_terms)``: link term c joins the last robot-world key of station term c to the
        first of station term c + 1.
    """
    keys = list(robot_world_keys)
    n = len(keys)
    batch = validation.as_count(batch, "batch")
    starts = range(0, n, batch)
    every_station = DriftStationTerm(stations, tuple(keys))
    station_terms = []
    for a in starts:
        mask = np.zeros(n, dtype=bool)
        mask[a:a + batch] = True
        station_terms.append(DriftStationTerm(stations.select(mask), tuple(keys[a:a + batch]), every_station, a))
    steps = np.asarray(steps, dtype=float)
    if n < 2:
        return station_terms, []
    every_link = DriftChainTerm(tuple(keys), steps, scale_key=scale_key)
    links = [DriftChainTerm(tuple(keys[a:min(a + batch, n - 1) + 1]), steps[a:min(a + batch, n - 1)],
                            scale_key=scale_key, parent=every_link, first=a) for a in starts if a < n - 1]
    return station_terms, links
