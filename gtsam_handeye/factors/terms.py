"""Hand-eye factors as typed data: one frozen dataclass per factor kind.

Frames: see docs/frames.md. ``mounted`` is the sensor frame the tcp carries (cam eye-in-hand, target
eye-to-hand), ``fixed`` the frame fixed in the base (target eye-in-hand, cam eye-to-hand). Every term
holds its graph keys and its measurements by their frame names, as read-only float copies
(``(n, 4, 4)`` stacks for batched measurements), and can

* build its ``gtsam.CustomFactor`` (:meth:`HandEyeTerm.factor`): a closure over the term, never a
  subclass of CustomFactor (a bound-method callback leaks; measured on the gtsam 4.3 wheel);
* evaluate the paper's metrics at given values (:meth:`HandEyeTerm.errors`).

A term of n stations or motions is one factor of 9n rows (one numpy evaluation per linearisation);
:meth:`HandEyeTerm.split` gives one term per station, e.g. for a robust kernel on each.

Terms compare and hash by identity (``eq=False``): two terms with equal data are still two factors.

Here: the base :class:`HandEyeTerm`, the checked inputs (:func:`checked_inputs`, :func:`pose_stack`) and
the station (AX=ZB) terms :class:`StationTerm`, :class:`StationCameraTerm`, :class:`RobotWorldTerm`; the
motion (AX=XB) terms are in :mod:`gtsam_handeye.factors.motion_terms`, the terms with a drift or a clock
in :mod:`gtsam_handeye.factors.sequence_terms`.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import functools
from abc import ABC, abstractmethod
from collections.abc import Callable, Hashable, Iterator, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import gtsam
import numpy as np

from gtsam_handeye import validation
from gtsam_handeye.factors.callback import error_function, point_key, read_variables
from gtsam_handeye.geometry import residuals
from gtsam_handeye.geometry.poses import PoseLike

#: A term's own type (what ``split``, ``select`` and ``with_metric`` return).
TermT = TypeVar("TermT", bound="HandEyeTerm")
#: The roles of keys whose variable is a float (``values.insert(key, 1.0)``), not a Pose3: a camera's scale
#: [m per camera unit] and a clock offset [s]; their Jacobian blocks have one column.
SCALAR_KEYS = ("scale_key", "offset_key")
Jacobians = list[np.ndarray] | None
#: Linearisation points whose residuals and Jacobians a term remembers (:meth:`HandEyeTerm.evaluate`): the
#: current LM point and its trial steps.
_REMEMBERED_POINTS = 3


#: What a term computes from its data and keeps (:meth:`HandEyeTerm.evaluate`, :meth:`HandEyeTerm.remember`, the
#: stations' layout and the errors at the last point of :class:`StationTerm`): left out of its pickles.
_NOT_PICKLED = ("_evaluated", "_remembered", "_remembered_at", "_stations", "_errors")


#: True while library code builds terms from pose stacks it has checked already (:func:`checked_inputs`).
_CHECKED_INPUTS: contextvars.ContextVar[bool] = contextvars.ContextVar("gtsam_handeye_checked_inputs", default=False)


@contextlib.contextmanager
def checked_inputs(checked: bool = True) -> Iterator[None]:
    """Within the context, :func:`pose_stack` (and so every term and factory) takes its poses as checked.

    For library code only, whose stacks come from :func:`gtsam_handeye.validation.as_pose_stack` or from
    rigid operations on such (inverses, products, slices): the pipeline checks its inputs once, at its
    front door, and builds every term inside this context. ``checked=False`` restores the checks (e.g.
    around a user's callback). The setting is per thread (a ``contextvars.ContextVar``).
    """
    token = _CHECKED_INPUTS.set(checked)
    try:
        yield
    finally:
        _CHECKED_INPUTS.reset(token)


def inputs_checked() -> bool:
    """Whether the caller runs inside :func:`checked_inputs` (library code on stacks checked already)."""
    return _CHECKED_INPUTS.get()


def read_only(stack: np.ndarray) -> np.ndarray:
    """``stack`` made read-only (the terms hold their measurements read-only)."""
    stack.setflags(write=False)
    return stack


#: The former name of :func:`read_only`.
mark_checked = read_only


def pose_stack(poses: PoseLike | Sequence[PoseLike], name: str, item: str = "station") -> np.ndarray:
    """A read-only (n, 4, 4) float array of one pose or of a sequence / stack of poses, checked.

    A new array, unless inside :func:`checked_inputs`, where a read-only float (n, 4, 4) array is taken
    as it is (already checked by the caller) and any other is copied without the rigidity check.

    Args:
        poses: a ``gtsam.Pose3``, a (4, 4) array, a sequence of either, or an (n, 4, 4) array [m].
        name: the argument's name, for the error message.
        item: what pose i is ("station", "motion"), for the error message.

    Raises:
        ValueError: the poses do not form a non-empty (n, 4, 4) stack of rigid transforms (NaN, not a
            rotation, ...; :func:`gtsam_handeye.validation.as_pose_stack`);
            :class:`~gtsam_handeye.validation.ArgumentTypeError` for input that is not poses at all.
    """
    if inputs_checked() and isinstance(poses, np.ndarray) and poses.dtype == float and poses.ndim == 3:
        return poses if not poses.flags.writeable else read_only(np.array(poses))
    return read_only(validation.as_pose_stack(poses, name, single=True, item=item))


class HandEyeTerm(ABC):
    """Base of the term kinds: what every hand-eye factor can do.

    Subclasses are frozen dataclasses; ``_BATCHED`` names their (n, 4, 4) measurement fields (split
    per station), ``_SINGLE`` their single-pose fields (held as (1, 4, 4), shared by all stations).
    """

    _BATCHED: ClassVar[tuple[str, ...]] = ()
    _SINGLE: ClassVar[tuple[str, ...]] = ()
    #: Per-station fields that are not poses (e.g. stamps (n,)): split and selected with the stations.
    _PER_STATION: ClassVar[tuple[str, ...]] = ()
    #: Whether the term may hold more than one station or motion (false when a camera pose is a key).
    _MAY_BATCH: ClassVar[bool] = True
    metric: str

    def __post_init__(self) -> None:
        keys = {name: validation.as_key(key, name) for name, key in self._named_keys().items()}
        validation.check_distinct_keys(keys)
        for name, key in keys.items():
            object.__setattr__(self, name, key)
        validation.check_choice(self.metric, "metric", residuals.METRICS)
        item = "motion" if any("_i_T_" in name for name in self._BATCHED) else "station"
        for name in self._BATCHED + self._SINGLE:
            object.__setattr__(self, name, pose_stack(getattr(self, name), name, item))
        for name in self._SINGLE:
            if len(getattr(self, name)) != 1:
                raise ValueError(f"{name}: expected one pose (4, 4), got {len(getattr(self, name))}: {name} is "
                                 f"one pose shared by every {item}")
        validation.check_same_count({name: getattr(self, name) for name in self._BATCHED}, item)
        if not self._MAY_BATCH and self.size != 1:
            camera_keys = " and ".join(name for name in keys if name.startswith("camera"))
            raise ValueError(
                f"{self._BATCHED[0]}: expected one pose, got {self.size}: {type(self).__name__} holds one {item} "
                f"(its {camera_keys} is a variable of that {item}): build one factor per {item}"
            )

    @property
    @abstractmethod
    def keys(self) -> tuple[int, ...]:
        """The factor's keys, in the order of its Jacobians."""

    def _named_keys(self) -> dict[str, Any]:
        """``{field name: key}`` of the key fields in use (an optional key left at None is not used)."""
        fields = dataclasses.fields(self)  # type: ignore[arg-type]
        return {f.name: getattr(self, f.name) for f in fields
                if f.name.endswith("_key") and not (getattr(self, f.name) is None
                                                    and (f.default is None or f.name in SCALAR_KEYS))}

    @property
    def key_dims(self) -> tuple[int, ...]:
        """The tangent dimension of each key in :attr:`keys`: 6 for a Pose3, 1 for a float (:data:`SCALAR_KEYS`)."""
        dims = self.__dict__.get("_key_dims")
        if dims is None:  # the keys of a frozen term never change: found once
            role = {key: name for name, key in self._named_keys().items()}
            dims = self.__dict__["_key_dims"] = tuple(1 if role[k] in SCALAR_KEYS else 6 for k in self.keys)
        return dims

    @abstractmethod
    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        """Residuals (n, 9) and, when asked, one (n, 9, d) Jacobian per key, at the keys' poses (4, 4) (floats: (1,)).

        d is the key's tangent dimension (:attr:`key_dims`): 6 for a pose, 1 for a float.
        """

    @abstractmethod
    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """The model's predictions and the measured robot poses, (n, 4, 4) each, at the keys' poses."""

    def evaluate(self, poses: list[np.ndarray], point: bytes | None = None) -> tuple[np.ndarray, list[np.ndarray]]:
        """:meth:`residual` with the Jacobians at the keys' poses (4, 4), remembered for the last points.

        One linearisation point is evaluated once for all its users: a factor's ``error()`` (which keeps
        the Jacobians for the ``linearize()`` that usually follows at an accepted step), the re-estimation
        of a noise model and its whitening. The residuals are those of :meth:`residual` to the bit.

        Args:
            poses: the (4, 4) pose of each key, in the order of :attr:`keys` [m].
            point: ``point_key(poses)`` if the caller has it already.

        Returns:
            ``(r, J)``: the residuals (n, k) and one Jacobian (n, k, d) per key (k rows per station, d from
            :attr:`key_dims`), read-only.
        """
        point = point_key(poses) if point is None else point
        cache = self.__dict__.setdefault("_evaluated", {})
        hit = cache.pop(point, None)  # re-inserted below: the most recently used point comes last
        if hit is None:
            r, J = self.residual(poses, True)
            if J is None:
                raise RuntimeError(f"{type(self).__name__}.residual gave no Jacobians")
            hit = (r, list(J))
            for a in (hit[0], *hit[1]):
                if isinstance(a, np.ndarray):
                    a.setflags(write=False)
            while len(cache) >= _REMEMBERED_POINTS:
                cache.pop(next(iter(cache)))
        cache[point] = hit
        return hit

    def remember(self, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()``, computed once per term and ``key``: for what depends on the measurements alone
        (e.g. the noise model's pose-free component matrices). Not pickled."""
        memo = self.__dict__.setdefault("_remembered", {})
        if key not in memo:
            memo[key] = compute()
        return memo[key]

    def remember_at(self, point: bytes, key: Hashable, compute: Callable[[], Any]) -> Any:
        """``compute()`` at one point of the keys (``point``: its :func:`~.callback.point_key`), computed once per
        term, point and ``key`` and remembered for the last points (e.g. the component matrices that the
        noise models' screens at one solution share). Not pickled."""
        cache = self.__dict__.setdefault("_remembered_at", {})
        memo = cache.pop(point, None)  # re-inserted below: the most recently used point comes last
        if memo is None:
            memo = {}
            while len(cache) >= _REMEMBERED_POINTS:
                cache.pop(next(iter(cache)))
        cache[point] = memo
        if key not in memo:
            memo[key] = compute()
        return memo[key]

    def __getstate__(self) -> dict[str, Any]:
        """The term's data without its remembered evaluations (pickles stay small)."""
        return {k: v for k, v in self.__dict__.items() if k not in _NOT_PICKLED}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)

    @property
    def size(self) -> int:
        """Number of stations or motions n in this term."""
        return len(getattr(self, self._BATCHED[0]))

    def split(self: TermT) -> list[TermT]:
        """One term per station or motion (e.g. for a robust kernel on each), on the same keys."""
        fields = self._BATCHED + self._PER_STATION
        with checked_inputs():  # slices of this term's checked stacks
            return [dataclasses.replace(self, **{name: getattr(self, name)[k : k + 1]  # type: ignore[type-var]
                                                 for name in fields})
                    for k in range(self.size)]

    def select(self: TermT, mask: np.ndarray) -> TermT:
        """The same term with only the stations or motions where the (n,) bool ``mask`` is true."""
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.size,) or not mask.any():
            raise ValueError(f"mask must be (n,) = ({self.size},) booleans with at least one true, got {mask.shape}")
        with checked_inputs():  # a selection of this term's checked stacks
            return dataclasses.replace(self, **{name: getattr(self, name)[mask]  # type: ignore[type-var]
                                                for name in self._BATCHED + self._PER_STATION})

    def with_metric(self: TermT, metric: str) -> TermT:
        """The same term with another metric ("paper" or "rms")."""
        return dataclasses.replace(self, metric=metric)  # type: ignore[type-var]

    @property
    def rows(self) -> int:
        """Rows of the factor: 9 per station or motion (6 for the "gaussian" metric)."""
        return residuals.METRIC_ROWS[self.metric] * self.size

    def factor(
        self, noise_model: gtsam.noiseModel.Base, sqrt_information: np.ndarray | None = None
    ) -> gtsam.CustomFactor:
        """A new ``gtsam.CustomFactor`` for this term.

        Args:
            noise_model: a noise model of :attr:`rows` rows (e.g. ``metric_noise_model(..., n=size)``).
            sqrt_information: optional (n, k, k) per-station square roots of the information matrix,
                ``S_i^T S_i = inv(Cov_i)`` with k rows per station: the residual of station i is whitened
                to ``S_i r_i`` inside the factor (one batched factor whose stations have different
                covariances); ``noise_model`` is then usually ``noiseModel.Unit.Create(rows)``.
        """
        rows = self.rows
        hint = (f"use metric_noise_model(sigma_rot, sigma_tra, n={self.size})" if self.metric != "gaussian" else
                f"e.g. gtsam.noiseModel.Unit.Create({rows}) with sqrt_information")
        validation.check_noise_model(noise_model, rows, f"the {type(self).__name__}", hint)
        whitening = None
        if sqrt_information is not None:
            k = residuals.METRIC_ROWS[self.metric]
            given = np.asarray(sqrt_information) if not isinstance(sqrt_information, str) else None
            if given is None or given.dtype.kind not in "fiu":
                raise validation.ArgumentTypeError(
                    f"sqrt_information must be a real array of shape {(self.size, k, k)}, got "
                    f"{type(sqrt_information).__name__}" + ("" if given is None else f" of dtype {given.dtype}"))
            whitening = np.array(given, dtype=float)
            if whitening.shape != (self.size, k, k) or not np.all(np.isfinite(whitening)):
                raise ValueError(
                    f"sqrt_information must be a finite array of shape {(self.size, k, k)}, got {whitening.shape}"
                )
            whitening.setflags(write=False)
        return gtsam.CustomFactor(noise_model, list(self.keys), error_function(self, whitening))

    def predicted_and_measured(self, values: gtsam.Values) -> tuple[np.ndarray, np.ndarray]:
        """The model's predictions and the measurements, (n, 4, 4) each, at ``values``.

        Raises:
            ValueError: ``values`` holds no Pose3 at one of :attr:`keys` (the message names it).
        """
        return self.predict(self.poses_at(values))

    def poses_at(self, values: gtsam.Values) -> list[np.ndarray]:
        """The (4, 4) pose (a (1,) array for a float key) of each key at ``values``.

        Raises:
            ValueError: ``values`` lacks a key or holds the wrong type there (the message names it).
        """
        try:
            return read_variables(values, self.keys, self.key_dims)
        except (RuntimeError, AttributeError, TypeError):  # say which key, instead of gtsam's RuntimeError
            validation.check_values(values, self._named_keys(), scalars=SCALAR_KEYS)
            raise

    def errors(self, values: gtsam.Values) -> np.ndarray:
        """The paper's metrics at ``values``: (n, 2) array of ``[theta (rad), O_tra (m)]``."""
        return residuals.metric_errors(*self.predicted_and_measured(values))


@dataclass(frozen=True, eq=False)
class StationTerm(HandEyeTerm):
    """AX=ZB stations on (hand-eye ``tcp_T_mounted``, robot-world ``base_T_fixed``, optionally a scale s).

    Loop ``base_T_tcp[i] @ tcp_T_mounted = base_T_fixed @ S(fixed_T_mounted[i])``, with ``S(T)`` the pose
    T whose translation is times s (a sensor known up to scale, e.g. monocular visual odometry; without
    ``scale_key`` S is the identity).

    Attributes:
        hand_eye_key: key of ``tcp_T_mounted`` (a Pose3).
        robot_world_key: key of ``base_T_fixed`` (a Pose3).
        base_T_tcp: robot readings (n, 4, 4) [m].
        fixed_T_mounted: the sensor's poses (n, 4, 4) [m, or sensor units with a scale]
            (eye-in-hand ``inv(cam_T_target[i])``).
        metric: "paper", "rms" or "gaussian".
        scale_key: None, or the key of the scale s [m per sensor unit] (a float variable).
    """

    hand_eye_key: int
    robot_world_key: int
    base_T_tcp: np.ndarray
    fixed_T_mounted: np.ndarray
    metric: str = "paper"
    scale_key: int | None = None
    _BATCHED: ClassVar[tuple[str, ...]] = ("base_T_tcp", "fixed_T_mounted")

    @property
    def keys(self) -> tuple[int, ...]:
        keys = (self.hand_eye_key, self.robot_world_key)
        return keys if self.scale_key is None else (*keys, self.scale_key)

    @functools.cached_property
    def _stations(self) -> residuals.Stations:
        """The stations in the layout of the fast "gaussian" residual (pose-free: built once, not pickled)."""
        return residuals.Stations.of(self.base_T_tcp, self.fixed_T_mounted)

    def _sensor(self, poses: list[np.ndarray]) -> np.ndarray:
        """The sensor's poses in metres: scaled by the scale variable when there is one."""
        if self.scale_key is None:
            return self.fixed_T_mounted
        return residuals.scale_translations(self.fixed_T_mounted, float(poses[2][0]))

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        tcp_T_mounted, base_T_fixed = poses[:2]
        if self.metric == "gaussian" and np.ndim(base_T_fixed) == 2:  # one robot-world pose (a drift: a stack)
            stations = (self._stations if self.scale_key is None
                        else residuals.Stations.of(self.base_T_tcp, self._sensor(poses)))
            r, H = residuals.gaussian_station_residual(tcp_T_mounted, base_T_fixed, stations, jacobians,
                                                       sensor=self.scale_key is not None)
        else:
            r, H = residuals.station_residual(
                tcp_T_mounted, base_T_fixed, self.base_T_tcp, self._sensor(poses), jacobians, self.metric
            )
        if H is None:
            return r, None
        if self.scale_key is None:
            return r, H[:2]
        return r, [H[0], H[1], residuals.scale_jacobian(H[2], self.fixed_T_mounted)]

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        tcp_T_mounted, base_T_fixed = poses[:2]
        return residuals.predict_base_T_tcp(tcp_T_mounted, base_T_fixed, self._sensor(poses)), self.base_T_tcp

    def errors(self, values: gtsam.Values) -> np.ndarray:
        if self.metric != "gaussian":  # the paper's estimator: its own metric_errors, to the bit
            return super().errors(values)
        poses = self.poses_at(values)
        point = point_key(poses)
        last = self.__dict__.get("_errors")
        if last is not None and last[0] == point:  # e.g. a weighting's last round and the result, at one solution
            return last[1].copy()
        stations = self._stations if self.scale_key is None else residuals.Stations.of(self.base_T_tcp,
                                                                                        self._sensor(poses))
        errors = residuals.station_errors(poses[0], poses[1], stations)
        self.__dict__["_errors"] = (point, errors.copy())
        return errors


@dataclass(frozen=True, eq=False)
class StationCameraTerm(HandEyeTerm):
    """One AX=ZB station whose sensor pose ``fixed_T_mounted`` is a variable (e.g. a visual-odometry pose).

    Attributes:
        hand_eye_key: key of ``tcp_T_mounted``.
        robot_world_key: key of ``base_T_fixed`` (with a VO map as the fixed frame: ``base_T_world``).
        camera_key: key of this station's ``fixed_T_mounted`` (eye-in-hand ``world_T_cam``).
        base_T_tcp: the robot reading (1, 4, 4) [m].
        metric: "paper" or "rms".
    """

    hand_eye_key: int
    robot_world_key: int
    camera_key: int
    base_T_tcp: np.ndarray
    metric: str = "paper"
    _BATCHED: ClassVar[tuple[str, ...]] = ("base_T_tcp",)
    _MAY_BATCH: ClassVar[bool] = False

    @property
    def keys(self) -> tuple[int, ...]:
        return (self.hand_eye_key, self.robot_world_key, self.camera_key)

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        tcp_T_mounted, base_T_fixed, fixed_T_mounted = poses
        return residuals.station_residual(
            tcp_T_mounted, base_T_fixed, self.base_T_tcp, fixed_T_mounted[None], jacobians, self.metric
        )

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        tcp_T_mounted, base_T_fixed, fixed_T_mounted = poses
        return residuals.predict_base_T_tcp(tcp_T_mounted, base_T_fixed, fixed_T_mounted[None]), self.base_T_tcp


@dataclass(frozen=True, eq=False)
class RobotWorldTerm(HandEyeTerm):
    """AX=ZB stations on the robot-world pose alone, the hand-eye held fixed (after an AX=XB solve).

    Attributes:
        robot_world_key: key of ``base_T_fixed``.
        tcp_T_mounted: the fixed hand-eye pose (1, 4, 4) [m].
        base_T_tcp: robot readings (n, 4, 4) [m].
        fixed_T_mounted: the sensor's poses (n, 4, 4) [m].
        metric: "paper" or "rms".
    """

    robot_world_key: int
    tcp_T_mounted: np.ndarray
    base_T_tcp: np.ndarray
    fixed_T_mounted: np.ndarray
    metric: str = "paper"
    _BATCHED: ClassVar[tuple[str, ...]] = ("base_T_tcp", "fixed_T_mounted")
    _SINGLE: ClassVar[tuple[str, ...]] = ("tcp_T_mounted",)

    @property
    def keys(self) -> tuple[int, ...]:
        return (self.robot_world_key,)

    def residual(self, poses: list[np.ndarray], jacobians: bool) -> tuple[np.ndarray, Jacobians]:
        r, H = residuals.station_residual(
            self.tcp_T_mounted[0], poses[0], self.base_T_tcp, self.fixed_T_mounted, jacobians, self.metric
        )
        return r, ([H[1]] if H is not None else None)

    def predict(self, poses: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        predicted = residuals.predict_base_T_tcp(self.tcp_T_mounted[0], poses[0], self.fixed_T_mounted)
        return predicted, self.base_T_tcp
