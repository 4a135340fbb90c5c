"""Checks of user input, with errors that name the argument, say what is wrong and what to do.

Every public entry point (the factories, the terms, the noise models, ``calibrate()``, the weighting
owners) checks its arguments here: one mistake, one message everywhere. Nothing here modifies the
caller's data; the functions return new arrays or numbers, or raise :class:`ArgumentTypeError` (a wrong
type or dtype) or ``ValueError`` (a wrong value: shapes, NaN/inf, non-rotations, equal keys, missing
values). Whether the data determine the calibration (rotations all about one axis) is checked by
:mod:`gtsam_handeye.degeneracy`.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from typing import Any

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import PoseSequence

#: Largest accepted deviation of a rotation block from orthonormality, max |R^T R - I|.
ORTHONORMAL_TOL = 1e-6
#: Largest accepted deviation of a pose's bottom row from [0, 0, 0, 1].
BOTTOM_ROW_TOL = 1e-9
#: Below this deviation from orthonormality the message suggests re-orthonormalising (rounded poses).
_ROUNDED_TOL = 1e-3
MIN_STATIONS = 3
#: gtsam keys are unsigned 64-bit integers.
MAX_KEY = 2**64 - 1
_BOTTOM = np.array([0.0, 0.0, 0.0, 1.0])
_I3 = np.eye(3)


class ArgumentTypeError(TypeError, ValueError):
    """An argument of the wrong type or dtype (e.g. ``None`` for a noise model, complex poses).

    Both a ``TypeError`` (what it is) and a ``ValueError`` (what the functions here document and what
    callers such as the file tool catch for any bad input).
    """


def _short(value: Any) -> str:
    """``type value`` for messages, the value's repr cut to 60 characters."""
    text = repr(value)
    return f"{type(value).__name__} {text if len(text) <= 60 else text[:57] + '...'}"


# ---- poses -----------------------------------------------------------------------------------------


def _check_dtype(dtype: np.dtype, name: str) -> None:
    if dtype.kind not in "fiu":
        remedy = {"c": "poses are real: pass np.real(a) if the imaginary part is really zero",
                  "U": "parse the numbers first (e.g. gtsam_handeye.files.read_poses(path).poses)"}
        raise ArgumentTypeError(f"{name}: expected real numbers, got dtype {dtype}; "
                                + remedy.get(dtype.kind, "pass float (4, 4) matrices or gtsam.Pose3"))


def _not_poses(value: Any, name: str) -> ArgumentTypeError:
    hint = ": read the file first (gtsam_handeye.files.read_poses(path).poses)" if isinstance(value, str) else ""
    return ArgumentTypeError(f"{name}: expected a gtsam.Pose3, a (4, 4) array, or a sequence or (N, 4, 4) array "
                             f"of them, got {_short(value)}{hint}")


def _to_array(poses: Any, name: str) -> np.ndarray:
    """A float array of the poses, unchecked but for types: Pose3 -> (4, 4), sequences stacked."""
    if isinstance(poses, gtsam.Pose3):
        return np.array(poses.matrix(), dtype=float)
    if isinstance(poses, np.ndarray) or hasattr(poses, "__array__"):  # numpy, or any array library
        try:
            array = np.asarray(poses)
        except (TypeError, ValueError) as exc:
            raise ArgumentTypeError(f"{name}: could not convert {_short(poses)} to an array ({exc})") from None
        if array.dtype != object:
            _check_dtype(array.dtype, name)
            return np.array(array, dtype=float)
        if array.ndim == 0:
            raise _not_poses(poses, name)
        poses = list(array)  # an object array: its elements, as a sequence
    if isinstance(poses, (str, bytes, Mapping, set, numbers.Number)) or not isinstance(poses, Iterable):
        raise _not_poses(poses, name)
    items = [_element_array(p, f"{name}[{i}]") for i, p in enumerate(poses)]
    if len({a.shape for a in items}) > 1:
        raise ValueError(f"{name}: its elements have different shapes {sorted({a.shape for a in items})[:3]}: "
                         "give (4, 4) poses")
    return np.array(items, dtype=float) if items else np.zeros((0,))


def _element_array(pose: Any, name: str) -> np.ndarray:
    """One element of a sequence of poses as a float array (a Pose3 as (4, 4)); raise naming it otherwise."""
    if isinstance(pose, gtsam.Pose3):
        return np.array(pose.matrix(), dtype=float)
    if isinstance(pose, (str, bytes, Mapping, set)):
        raise _not_poses(pose, name)
    try:
        a = np.asarray(pose)
    except ValueError as exc:
        raise ValueError(f"{name}: not a (4, 4) array ({exc})") from None
    if a.dtype == object:
        raise _not_poses(pose, name)
    _check_dtype(a.dtype, name)
    return np.array(a, dtype=float)


def _shape_hint(shape: tuple[int, ...]) -> str:
    if shape[-1:] == (16,):
        return ": a flat 16-vector? reshape it to (4, 4) (row-major: np.reshape(v, (-1, 4, 4)))"
    if shape[-2:] == (3, 4):
        return ": add the bottom row [0, 0, 0, 1] to each (3, 4) [R | t]"
    if len(shape) == 3 and shape[:2] == (4, 4):
        return ": is the station axis last? use np.moveaxis(a, -1, 0)"
    return ""


def as_pose_stack(
    poses: PoseSequence | Iterable | Any,
    name: str,
    labels: Sequence[str] | None = None,
    *,
    single: bool = False,
    item: str = "station",
) -> np.ndarray:
    """A checked (N, 4, 4) float copy of poses: ``gtsam.Pose3`` objects or homogeneous (4, 4) matrices.

    Args:
        poses: N poses [m], a sequence of ``gtsam.Pose3`` or (4, 4) arrays, or an (N, 4, 4) array.
        name: the argument's name (e.g. "base_T_tcp", or a file name), used in error messages.
        labels: how to name pose i in messages (e.g. "row 7"); default ``f"{item} {i}"``.
        single: also accept one pose (a ``Pose3`` or a (4, 4) array), returned as (1, 4, 4), and refuse
            an empty stack (what the factor factories take).
        item: what pose i is, for messages ("station", "motion").

    Raises:
        ArgumentTypeError: not poses at all (None, a string, objects) or not real numbers (complex, bool).
        ValueError: wrong shape, NaN/inf, bottom row not [0, 0, 0, 1], or a rotation block that is not
            orthonormal within :data:`ORTHONORMAL_TOL` with determinant +1 (the message names the first
            bad pose and by how much it is off).
    """
    T = _to_array(poses, name)
    one = single and T.shape == (4, 4)
    if one:
        T = T[None]
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        expected = "a pose (4, 4) or a stack (n, 4, 4)" if single else "shape (N, 4, 4) (N homogeneous 4x4 poses)"
        raise ValueError(f"{name}: expected {expected}, got shape {T.shape}{_shape_hint(T.shape)}")
    if single and len(T) == 0:
        raise ValueError(f"{name}: no poses given (shape {T.shape}): give at least one (4, 4) pose")
    R = T[:, :3, :3]
    if (np.isfinite(T).all() and np.abs(T[:, 3] - _BOTTOM).max(initial=0.0) <= BOTTOM_ROW_TOL
            and np.abs(np.swapaxes(R, 1, 2) @ R - _I3).max(initial=0.0) <= ORTHONORMAL_TOL
            and (np.linalg.det(R) > 0).all()):
        return T
    raise _not_rigid(T, name, (lambda i: "the pose") if one else (lambda i: labels[i]) if labels is not None
                     else (lambda i: f"{item} {i}"))


def _not_rigid(T: np.ndarray, name: str, label: Callable[[int], str]) -> ValueError:
    """The ValueError that says which pose of the stack T (n, 4, 4) is not a rigid transform and why."""
    bad = ~np.all(np.isfinite(T), axis=(1, 2))
    if bad.any():
        return ValueError(f"{name}: {label(int(np.argmax(bad)))} contains NaN or inf; remove or re-measure it")
    bottom = np.abs(T[:, 3, :] - _BOTTOM).max(axis=1)
    if (bottom > BOTTOM_ROW_TOL).any():
        i = int(np.argmax(bottom))
        return ValueError(f"{name}: {label(i)} has bottom row {T[i, 3].tolist()}, expected [0, 0, 0, 1]: pass "
                          "homogeneous 4x4 poses (maybe the matrix is transposed?)")
    R = T[:, :3, :3]
    dev = np.abs(np.swapaxes(R, 1, 2) @ R - _I3).max(axis=(1, 2))
    det = np.linalg.det(R)
    bad = (dev > ORTHONORMAL_TOL) | (det <= 0)
    i = int(np.argmax(bad))
    if det[i] <= 0:
        remedy = ("a reflection (one axis flipped, a left-handed frame): pass right-handed rotations with "
                  "det +1 (check the axis conventions of the source)")
    elif dev[i] < _ROUNDED_TOL:
        remedy = ("close to a rotation, so probably rounded: write the poses with more digits or "
                  "re-orthonormalise them (the nearest rotation U @ Vt of the SVD R = U S Vt)")
    else:
        remedy = ("pass orthonormal rotations with det +1 (check the units, the quaternion normalisation, "
                  "a scaled or transposed matrix)")
    others = int(bad.sum()) - 1
    more = f"; {others} more of the {len(T)} poses are off too" if others else ""
    return ValueError(f"{name}: the rotation of {label(i)} is not a rotation (max |R^T R - I| = {dev[i]:.2e}, "
                      f"accepted up to {ORTHONORMAL_TOL:.0e}; det = {det[i]:.6f}){more}: {remedy}")


def as_pose(pose: Any, name: str) -> np.ndarray:
    """One checked rigid transform as a new (4, 4) float array (see :func:`as_pose_stack`)."""
    T = as_pose_stack(pose, name, single=True)
    if len(T) != 1:
        raise ValueError(f"{name}: expected one pose (4, 4) or gtsam.Pose3, got {len(T)} poses")
    return T[0]


def check_same_count(stacks: Mapping[str, np.ndarray], item: str = "station") -> None:
    """Raise ValueError unless the named (n, 4, 4) stacks hold the same number of poses."""
    sizes = [(name, len(stack)) for name, stack in stacks.items()]
    if len({n for _, n in sizes}) > 1:
        listed = f"{sizes[0][0]} has {sizes[0][1]} poses but " + ", ".join(f"{name} has {n}" for name, n in sizes[1:])
        raise ValueError(
            f"{listed}: they must hold the same number of poses, one of each per {item} in the same order (to "
            f"use one pose for every {item}, repeat it: np.repeat(T[None], n, axis=0))"
        )


def check_station_pair(base_T_tcp: np.ndarray, cam_T_target: np.ndarray) -> None:
    """Raise ValueError unless both stacks have the same length N >= 3."""
    if len(base_T_tcp) != len(cam_T_target):
        raise ValueError(
            f"base_T_tcp has {len(base_T_tcp)} stations but cam_T_target has {len(cam_T_target)}: "
            "give one robot pose and one camera pose per station, in the same order"
        )
    if len(base_T_tcp) < MIN_STATIONS:
        raise ValueError(
            f"{len(base_T_tcp)} stations given, at least {MIN_STATIONS} are needed (two motions with "
            "non-parallel rotation axes); 10 or more are recommended"
        )


# ---- keys, values, graphs, noise models --------------------------------------------------------------


def key_name(key: int) -> str:
    """A key as gtsam prints it: ``x1`` for a symbol, else the integer."""
    return str(gtsam.DefaultKeyFormatter(key))


def as_key(key: Any, name: str) -> int:
    """A gtsam key as a Python int: an integer in [0, 2**64) or a ``gtsam.Symbol``; raise otherwise."""
    if isinstance(key, gtsam.Symbol):
        return int(key.key())
    if isinstance(key, (bool, np.bool_)) or not isinstance(key, (int, np.integer)):
        raise ArgumentTypeError(
            f"{name} must be a gtsam key, an integer such as gtsam.symbol('x', 0) or X(0) from "
            f"gtsam.symbol_shorthand, got {_short(key)}"
        )
    if not 0 <= int(key) <= MAX_KEY:
        raise ValueError(f"{name} = {int(key)} is not a gtsam key: keys are integers in [0, 2**64); "
                         "use gtsam.symbol('x', 0) or X(0)")
    return int(key)


def check_distinct_keys(keys: Mapping[str, int]) -> None:
    """Raise ValueError when two of the named keys are equal: each is its own variable."""
    seen: dict[int, str] = {}
    for name, key in keys.items():
        if key in seen:
            raise ValueError(
                f"{seen[key]} and {name} are the same key {key_name(key)}: they are different variables, give "
                "each its own key (e.g. X(0) for the hand-eye, Z(0) for the robot-world, C(i) for camera poses)"
            )
        seen[key] = name


def check_values(values: Any, keys: Mapping[str, int], name: str = "values", scalars: Collection[str] = ()) -> None:
    """Raise unless ``values`` is a ``gtsam.Values`` holding a ``Pose3`` at every named key (a float at ``scalars``).

    Args:
        values: what the caller passed.
        keys: ``{role: key}``, e.g. ``{"robot_world_key": Z(0)}``, for the message.
        name: the argument's name.
        scalars: the roles whose variable is a float (e.g. "scale_key"), not a pose.
    """
    if not isinstance(values, gtsam.Values):
        raise ArgumentTypeError(f"{name} must be a gtsam.Values holding the poses, got {_short(values)}")
    missing = [f"{role} {key_name(k)}" for role, k in keys.items() if not values.exists(k)]
    if missing:
        floats = any(role in scalars for role, k in keys.items() if not values.exists(k))
        what = "a gtsam.Pose3 (values.insert(key, pose)) or a float (scale, offset: values.insert(key, 1.0))" \
            if floats else "a gtsam.Pose3 (values.insert(key, pose))"
        raise ValueError(f"{name} has no value for {', '.join(missing)}: insert {what} for each before evaluating")
    for role, k in keys.items():
        try:
            values.atDouble(k) if role in scalars else values.atPose3(k)
        except RuntimeError:
            what = "a float (values.insert(key, 1.0))" if role in scalars else "a gtsam.Pose3"
            raise ArgumentTypeError(f"{name}: {role} {key_name(k)} holds a value that is not {what}: "
                                    f"insert it as {what}") from None


def check_graph(graph: Any, name: str = "graph") -> None:
    """Raise ArgumentTypeError unless ``graph`` is a ``gtsam.NonlinearFactorGraph``."""
    if not isinstance(graph, gtsam.NonlinearFactorGraph):
        raise ArgumentTypeError(f"{name} must be a gtsam.NonlinearFactorGraph, got {_short(graph)}")


def check_initial(graph: gtsam.NonlinearFactorGraph, values: Any, name: str = "initial") -> None:
    """Raise unless ``values`` is a ``gtsam.Values`` with a value for every key of ``graph``."""
    if not isinstance(values, gtsam.Values):
        raise ArgumentTypeError(f"{name} must be a gtsam.Values with a value for every variable, got {_short(values)}")
    missing = [key_name(k) for k in graph.keyVector() if not values.exists(k)]
    if missing:
        more = f" and {len(missing) - 5} more" if len(missing) > 5 else ""
        raise ValueError(f"{name} has no value for {', '.join(missing[:5])}{more}, used by factors of the graph: "
                         "insert an initial value for every variable")


def check_noise_model(noise_model: Any, rows: int, owner: str, hint: str, name: str = "noise_model") -> None:
    """Raise unless ``noise_model`` is a gtsam noise model of ``rows`` rows.

    Args:
        noise_model: what the caller passed.
        rows: the rows the factor needs.
        owner: what needs them, e.g. "the StationTerm", for the message.
        hint: what to pass instead, e.g. "use metric_noise_model(..., n=18)".
        name: the argument's name.
    """
    if not isinstance(noise_model, gtsam.noiseModel.Base):
        raise ArgumentTypeError(f"{name} must be a gtsam noise model, got {_short(noise_model)}: {hint}")
    if noise_model.dim() != rows:
        raise ValueError(f"noise model has {noise_model.dim()} rows, {owner} needs {rows}: {hint}")


# ---- numbers, options ---------------------------------------------------------------------------------


def as_real(value: Any, name: str) -> float:
    """A real number as a float (not bool, complex or a string); raise ArgumentTypeError otherwise."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ArgumentTypeError(f"{name} must be a real number, got {_short(value)}")
    return float(value)


def as_positive(value: Any, name: str, unit: str = "") -> float:
    """A positive finite number as a float; raise naming ``name`` otherwise."""
    x = as_real(value, name)
    if not (np.isfinite(x) and x > 0):
        raise ValueError(f"{name} must be a positive finite number{f' [{unit}]' if unit else ''}, got {value!r}")
    return x


def as_count(value: Any, name: str, minimum: int = 1) -> int:
    """An integer >= ``minimum`` as an int (not bool or float); raise naming ``name`` otherwise."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
        raise ArgumentTypeError(f"{name} must be an integer >= {minimum}, got {_short(value)}")
    if value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {int(value)}")
    return int(value)


def check_choice(value: Any, name: str, choices: Sequence[str]) -> str:
    """``value`` if it is one of the strings ``choices``; raise ``"{name} must be one of ..."`` otherwise."""
    if not isinstance(value, str):
        raise ArgumentTypeError(f"{name} must be one of {tuple(choices)}, got {_short(value)}")
    if value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def as_sigma_pair(pair: Any, name: str) -> tuple[float, float] | None:
    """None, or ``(sigma_rot [rad], sigma_tra [m])`` as two positive floats; raise naming ``name``."""
    if pair is None:
        return None
    message = f"{name} must be None or (sigma_rot_rad, sigma_tra_m), both > 0, got {pair!r}"
    if isinstance(pair, (str, bytes, Mapping)) or not isinstance(pair, (Sequence, np.ndarray)):
        raise ArgumentTypeError(message)
    if len(pair) != 2:
        raise ValueError(message)
    try:
        rot, tra = (as_positive(s, name) for s in pair)
    except ArgumentTypeError:
        raise ArgumentTypeError(message) from None
    except ValueError:
        raise ValueError(message) from None
    return rot, tra


def check_callable(value: Any, name: str) -> None:
    """Raise ArgumentTypeError unless ``value`` is None or callable."""
    if value is not None and not callable(value):
        raise ArgumentTypeError(f"{name} must be None or a function, got {_short(value)}")
