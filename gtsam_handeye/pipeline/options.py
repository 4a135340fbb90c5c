"""The options of one calibration, checked once: :class:`CalibrationOptions` and the table :data:`RULES`.

The front doors (:func:`gtsam_handeye.calibrate`, :func:`gtsam_handeye.calibrate_streams` and the file
session :func:`gtsam_handeye.files.session.calibrate_files`) build one frozen :class:`CalibrationOptions`;
building it checks every option (type and value) and then every combination against :data:`RULES`, the
one table of what is refused. A refused combination raises ``ValueError`` naming both options and what to
pass instead; no option is ever ignored. The pipeline behind the front doors reads the checked options
and their derived settings (the camera frame, the metric, the graph's keys, which pipeline) and never
checks them again. The table and what each option does: docs/options.md.

Remedies name the options in backticks (```noise='auto'```): the command line shows them as its flags
(:func:`gtsam_handeye.cli.cli_flags`).
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, TypedDict

import gtsam
import numpy as np

from gtsam_handeye.factors import keys
from gtsam_handeye.factors.factories import check_pairs, check_setup, motion_pairs
from gtsam_handeye.factors.noise import Robust, check_robust
from gtsam_handeye.geometry.poses import PoseLike
from gtsam_handeye.results import WeightingRound
from gtsam_handeye.validation import (
    ArgumentTypeError,
    as_count,
    as_pose,
    as_sigma_pair,
    check_callable,
    check_choice,
)
from gtsam_handeye.weighting import variance

FORMULATIONS = ("AX=ZB", "AX=XB", "drift", "auto")
SCALES = ("metric", "estimate")
NOISE_MODELS = ("auto", "paper", *variance.MODELS)
#: The Gaussian models that take fixed ``sigmas`` (the paper's two sigmas spread over the tcp frame's axes).
FIXED_SIGMA_MODELS = ("paper", "isotropic")
#: The models whose camera errors are written about the target (stations only: not with AX=XB motions).
STATION_MODELS = ("target", "sight", "planar")
#: The default ``pairs``: for AX=XB the motions between neighbouring stations.
DEFAULT_PAIRS = "consecutive"
#: The widest clock offset searched by ``time_offset="estimate"`` by default [s].
MAX_OFFSET_S = 0.5


class Settings(TypedDict, total=False):
    """The keyword options of :func:`gtsam_handeye.calibrate` (the fields of :class:`CalibrationOptions`)."""

    noise: str
    robust: Robust | str
    sigmas: tuple[float, float] | None
    start_sigmas: tuple[float, float] | None
    pairs: str | Sequence[tuple[int, int]]
    initial: tuple[PoseLike, PoseLike | None] | None
    max_rounds: int
    progress: Callable[[WeightingRound], None] | None
    camera_covariances: np.ndarray | None
    scale: str


class StreamSettings(Settings, total=False):
    """The keyword options of :func:`gtsam_handeye.calibrate_streams`: those of :class:`Settings` and more."""

    formulation: str
    setup: str
    max_offset: float | None


@dataclass(frozen=True, eq=False)
class CalibrationOptions:
    """Every option of one calibration, checked when built (types, values, then :data:`RULES`).

    The fields are the keyword options of :func:`gtsam_handeye.calibrate` (what each does: its docstring
    and docs/options.md) and two of :func:`gtsam_handeye.calibrate_streams`. Building raises ``ValueError``
    (:class:`~gtsam_handeye.validation.ArgumentTypeError`, also a ``TypeError``, for a wrong type) naming
    the option; a refused combination names both options and what to pass instead.

    Attributes:
        formulation: "AX=ZB", "AX=XB", "drift" or "auto".
        setup: "eye_in_hand" or "eye_to_hand".
        noise: "auto", "paper" or a name of :data:`gtsam_handeye.weighting.variance.MODELS`.
        robust: "auto", None, "huber", "cauchy" or a ``gtsam.noiseModel.mEstimator``.
        sigmas: fixed ``(sigma_rot [rad], sigma_tra [m])``, or None (estimated).
        start_sigmas: the paper's first-solve sigmas, or None.
        pairs: "consecutive", "all" or a list of station pairs ``(i, j)`` (checked against the stations
            by :meth:`motion_pairs`).
        initial: the start ``(hand_eye (4, 4), robot_world (4, 4) or None)``, or None.
        max_rounds: the most solves of a weighting, >= 1.
        progress: called with every :class:`~gtsam_handeye.results.WeightingRound`, or None.
        scale: "metric" or "estimate".
        camera_covariances: (N, 6, 6) covariances of the camera's poses (camera frame, rotation first,
            [rad^2, m^2]; checked symmetric positive definite; their count against the stations by the front
            door), or None.
        time_offset: stamped streams only (:func:`gtsam_handeye.calibrate_streams`): "estimate" or the clock
            offset [s]; None for stations paired already.
        max_offset: stamped streams with ``time_offset="estimate"``: the widest offset searched [s], or None
            (:data:`MAX_OFFSET_S`).
    """

    formulation: str = "AX=ZB"
    setup: str = "eye_in_hand"
    noise: str = "auto"
    robust: Robust | str = "auto"
    sigmas: tuple[float, float] | None = None
    start_sigmas: tuple[float, float] | None = None
    pairs: str | Sequence[tuple[int, int]] = DEFAULT_PAIRS
    initial: tuple[Any, Any] | None = None
    max_rounds: int = 20
    progress: Callable[[WeightingRound], None] | None = None
    scale: str = "metric"
    camera_covariances: np.ndarray | None = None
    time_offset: str | float | None = None
    max_offset: float | None = None

    def __post_init__(self) -> None:
        for name, value in _checked_fields(self).items():
            object.__setattr__(self, name, value)
        refuse_combinations(self)

    # ---- derived settings

    @property
    def camera_frame(self) -> str:
        """The noise model's camera frame: "mounted" (eye-in-hand) or "fixed" (eye-to-hand)."""
        return "mounted" if self.setup == "eye_in_hand" else "fixed"

    @property
    def metric(self) -> str:
        """The terms' metric: "paper" (the paper's, ``noise="paper"``) or "gaussian"."""
        return "paper" if self.noise == "paper" else "gaussian"

    @property
    def keys(self) -> keys.Keys:
        """The standalone graph's keys (:data:`gtsam_handeye.factors.keys.STANDALONE`)."""
        return keys.STANDALONE

    @property
    def kernel(self) -> Robust:
        """The robust kernel per station (motion), or None ("auto" rejects outliers instead)."""
        return None if self.robust is None or (isinstance(self.robust, str) and self.robust == "auto") else self.robust

    @property
    def rejects_outliers(self) -> bool:
        """Whether the consensus start and chi-square rejection run (``robust="auto"`` with a Gaussian model;
        with ``noise="paper"``, "auto" is the paper's estimator as published: no outlier handling)."""
        return isinstance(self.robust, str) and self.robust == "auto" and self.noise != "paper"

    @property
    def estimate_offset(self) -> bool:
        """Whether the clock offset of stamped streams is a variable (``time_offset="estimate"``)."""
        return isinstance(self.time_offset, str)

    @property
    def joint_cause(self) -> str:
        """The option that needs the joint model, as the messages name it ("" when none does)."""
        if self.scale == "estimate":
            return "`scale='estimate'`"
        if self.formulation in ("drift", "auto"):
            return f"`formulation='{self.formulation}'`"
        return "`time_offset='estimate'`" if self.estimate_offset else ""

    @property
    def pipeline(self) -> str:
        """Which pipeline calibrates: "joint" (:mod:`gtsam_handeye.pipeline.extended`: a scale, a drifting
        world, a clock offset; "auto": :mod:`gtsam_handeye.pipeline.choice`; also stamped streams with a given
        offset, AX=ZB and a Gaussian model without a kernel, whose stamps' jitter is a variance component) or "standard"
        (:mod:`gtsam_handeye.pipeline.standard`)."""
        if self.joint_cause:
            return "joint"
        stream_jitter = self.time_offset is not None and self.formulation == "AX=ZB"
        return "joint" if stream_jitter and self.noise != "paper" and self.kernel is None else "standard"

    def motion_pairs(self, n_stations: int) -> list[tuple[int, int]]:
        """The station pairs ``(i, j)`` of :attr:`pairs` among ``n_stations`` stations (checked)."""
        return motion_pairs(n_stations, self.pairs)

    def replaced(self, **changes: Any) -> CalibrationOptions:
        """A copy with ``changes``, not checked again: for the pipeline's own derived settings (e.g. the
        first, metric AX=XB solve of a drift model), which are valid by construction."""
        new = copy.copy(self)
        for name, value in changes.items():
            if name not in FIELDS:
                raise AttributeError(f"CalibrationOptions has no option {name!r}")
            object.__setattr__(new, name, value)
        return new


FIELDS = tuple(f.name for f in dataclasses.fields(CalibrationOptions))


def build(owner: str, allowed: Sequence[str], options: CalibrationOptions | None,
          settings: Settings | StreamSettings | dict[str, Any]) -> CalibrationOptions:
    """The checked options of a front door: ``options`` (or the defaults) with the keyword ``settings``.

    Args:
        owner: the front door's name, for the message of an unknown keyword (e.g. "calibrate").
        allowed: the options it takes as keywords.
        options: a :class:`CalibrationOptions`, or None.
        settings: keyword options; they replace those of ``options`` (checked again, all together).

    Raises:
        ArgumentTypeError: an unknown keyword, or ``options`` not a :class:`CalibrationOptions`.
        ValueError: a bad option or a refused combination.
    """
    unknown = sorted(set(settings) - set(allowed))
    if unknown:
        raise ArgumentTypeError(f"{owner}() got an unexpected keyword argument {unknown[0]!r}: its options are "
                                f"{', '.join(allowed)}")
    if options is None:
        return CalibrationOptions(**settings)
    if not isinstance(options, CalibrationOptions):
        raise ArgumentTypeError(f"options must be None or a CalibrationOptions, got {type(options).__name__}")
    return dataclasses.replace(options, **settings) if settings else options


# ---- the checks of each option ----------------------------------------------------------------------------


def _checked_fields(o: CalibrationOptions) -> dict[str, Any]:
    """Each option checked alone (type, value) and normalised, in the order of the fields."""
    check_choice(o.formulation, "formulation", FORMULATIONS)
    check_setup(o.setup)
    check_choice(o.noise, "noise", NOISE_MODELS)
    check_robust(o.robust, extra=("auto",))
    out: dict[str, Any] = {"sigmas": as_sigma_pair(o.sigmas, "sigmas"),
                           "start_sigmas": as_sigma_pair(o.start_sigmas, "start_sigmas"),
                           "pairs": check_pairs(o.pairs), "initial": _initial(o.initial),
                           "max_rounds": as_count(o.max_rounds, "max_rounds")}
    check_callable(o.progress, "progress")
    check_choice(o.scale, "scale", SCALES)
    out["camera_covariances"] = _camera_covariances(o.camera_covariances)
    out["time_offset"] = _time_offset(o.time_offset)
    if o.max_offset is not None and not (isinstance(o.max_offset, (int, float, np.floating, np.integer))
                                         and not isinstance(o.max_offset, bool) and np.isfinite(o.max_offset)
                                         and o.max_offset > 0):
        raise ValueError(f"max_offset must be a positive number of seconds, got {o.max_offset!r}")
    out["max_offset"] = None if o.max_offset is None else float(o.max_offset)
    return out


def _initial(initial: Any) -> tuple[np.ndarray, np.ndarray | None] | None:
    """The checked start ``(hand_eye (4, 4), robot_world (4, 4) or None)``, or None."""
    if initial is None:
        return None
    message = "initial must be None or a pair (hand_eye, robot_world or None) of gtsam.Pose3 or (4, 4) arrays"
    if isinstance(initial, np.ndarray) and initial.shape == (2, 4, 4):
        initial = list(initial)
    if isinstance(initial, (str, bytes, gtsam.Pose3, np.ndarray)) or not isinstance(initial, Sequence):
        raise ArgumentTypeError(f"{message}, got {type(initial).__name__}: e.g. initial=(tcp_T_cam, None)")
    if len(initial) != 2:
        raise ValueError(f"{message}, got {len(initial)} items: e.g. initial=(tcp_T_cam, None)")
    hand_eye = as_pose(initial[0], "initial[0] (the hand-eye)")
    return hand_eye, None if initial[1] is None else as_pose(initial[1], "initial[1] (the robot-world)")


def _camera_covariances(covariances: Any) -> np.ndarray | None:
    """Checked (N, 6, 6) camera covariances (a new read-only array), or None; N is checked by the front door."""
    if covariances is None:
        return None
    given = None if isinstance(covariances, (str, bytes)) else np.asarray(covariances)
    if given is None or given.dtype.kind not in "fiu":
        raise ArgumentTypeError("camera_covariances must be a real array of shape (N, 6, 6), got "
                                f"{type(covariances).__name__}" + ("" if given is None else f" of dtype {given.dtype}"))
    cov = np.array(given, dtype=float)
    if cov.ndim != 3 or cov.shape[1:] != (6, 6) or not np.all(np.isfinite(cov)):
        raise ValueError(f"camera_covariances must be finite, one 6x6 per station: shape (N, 6, 6), got {cov.shape}")
    if np.abs(cov - np.swapaxes(cov, 1, 2)).max(initial=0.0) > 1e-9 * max(np.abs(cov).max(initial=0.0), 1e-300):
        raise ValueError("camera_covariances must be symmetric")
    bad = np.flatnonzero(np.linalg.eigvalsh(cov)[:, 0] <= 0) if len(cov) else np.zeros(0, dtype=int)
    if bad.size:
        raise ValueError(f"camera_covariances of station {int(bad[0])} is not positive definite: give a covariance "
                         "(rotation first, rad^2 and m^2) with positive variances")
    cov.setflags(write=False)
    return cov


def _time_offset(time_offset: Any) -> str | float | None:
    """None, "estimate" or a finite offset [s]; raise ValueError for anything else."""
    if time_offset is None or (isinstance(time_offset, str) and time_offset == "estimate"):
        return time_offset
    if isinstance(time_offset, str):
        raise ValueError(f"time_offset must be 'estimate' or the offset in seconds, got {time_offset!r}")
    if isinstance(time_offset, bool) or not isinstance(time_offset, (int, float, np.floating, np.integer)):
        raise ValueError(f"time_offset must be 'estimate' or the offset in seconds, got {type(time_offset).__name__}")
    if not np.isfinite(time_offset):
        raise ValueError(f"time_offset must be finite, got {time_offset!r}")
    return float(time_offset)


# ---- the table of refused combinations ------------------------------------------------------------------


@dataclass(frozen=True)
class Rule:
    """One refused combination of two options.

    Attributes:
        options: the two options, as the table names them.
        refused: the combination refused, in words (the row of docs/options.md).
        applies: whether checked options hold the combination.
        message: the ``ValueError``'s text; ``{cause}`` is the option that needs the joint model
            (:attr:`CalibrationOptions.joint_cause`), ``{noise}`` the noise model.
    """

    options: tuple[str, str]
    refused: str
    applies: Callable[[CalibrationOptions], bool]
    message: str


def _given(value: Any) -> bool:
    return value is not None


#: The refused combinations, checked in this order; every other combination is valid and every option
#: given is used (docs/options.md says how).
RULES: tuple[Rule, ...] = (
    Rule(("noise", "scale / formulation / time_offset"),
         "noise='paper' with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'",
         lambda o: bool(o.joint_cause) and o.noise == "paper",
         "{cause} needs a Gaussian noise model (its variance components are estimated with the other "
         "unknowns): pass `noise='auto'` (or a model name), not `noise='paper'`"),
    Rule(("robust", "scale / formulation / time_offset"),
         "a robust kernel with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'",
         lambda o: bool(o.joint_cause) and o.kernel is not None,
         "{cause} rejects outliers itself: pass `robust='auto'` (or `robust=None`), not a robust kernel"),
    Rule(("sigmas", "scale / formulation / time_offset"),
         "sigmas with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'",
         lambda o: bool(o.joint_cause) and _given(o.sigmas),
         "sigmas are not used with {cause}: its noise model is estimated with the other unknowns; leave out "
         "`sigmas=...`"),
    Rule(("start_sigmas", "noise"),
         "start_sigmas with a Gaussian noise model (any noise but 'paper')",
         lambda o: _given(o.start_sigmas) and o.noise != "paper",
         "start_sigmas are the first weights of the paper's automatic weighting (`noise='paper'`); the Gaussian "
         "model `noise='{noise}'` starts from the residuals at the closed-form start: leave out `start_sigmas=...`, "
         "or pass `noise='paper'`"),
    Rule(("start_sigmas", "sigmas"),
         "start_sigmas with sigmas",
         lambda o: _given(o.start_sigmas) and _given(o.sigmas),
         "sigmas fix the weighting, start_sigmas start its re-estimation: pass one of them, not both"),
    Rule(("sigmas", "noise"),
         "sigmas with a noise model other than 'paper' or 'isotropic'",
         lambda o: _given(o.sigmas) and o.noise not in FIXED_SIGMA_MODELS,
         "sigmas fix the paper's two sigmas (`noise='paper'`) or the robot's isotropic errors in the tcp frame "
         "(`noise='isotropic'`), while `noise='{noise}'` estimates its own: pass `noise='paper'` or "
         "`noise='isotropic'` with sigmas, or leave out `sigmas=...`"),
    Rule(("camera_covariances", "scale / formulation / time_offset"),
         "camera_covariances with scale='estimate', formulation 'drift' or 'auto', or stamped streams",
         lambda o: _given(o.camera_covariances) and (bool(o.joint_cause) or o.time_offset is not None),
         "camera covariances are used by AX=ZB with a metric camera and paired stations: leave out "
         "`camera_covariances=...`, or pass `formulation='AX=ZB'` and `scale='metric'` (stations paired by "
         "stamp, no `time_offset=...`)"),
    Rule(("camera_covariances", "formulation"),
         "camera_covariances with formulation='AX=XB'",
         lambda o: _given(o.camera_covariances) and o.formulation == "AX=XB",
         "camera covariances (in the Gaussian noise models) are used by the AX=ZB formulation only: pass "
         "`formulation='AX=ZB'`, or leave out `camera_covariances=...`"),
    Rule(("noise", "formulation"),
         "noise='target' or 'sight' with formulation='AX=XB'",
         lambda o: o.noise in STATION_MODELS and o.formulation == "AX=XB",
         "`noise='{noise}'` models the camera's errors about the target with each station's pose of the target, "
         "which the AX=XB motions do not have: pass `formulation='AX=ZB'`, or `noise='auto'` / `noise='camera'`"),
    Rule(("camera_covariances", "noise"),
         "camera_covariances with noise='paper'",
         lambda o: _given(o.camera_covariances) and o.noise == "paper",
         "the paper's noise model takes no camera covariances: pass `noise='auto'` (or a Gaussian model such as "
         "'isotropic'), or leave out `camera_covariances=...`"),
    Rule(("camera_covariances", "sigmas"),
         "camera_covariances with sigmas",
         lambda o: _given(o.camera_covariances) and _given(o.sigmas),
         "the camera covariances' common scale is estimated with the robot's noise, which sigmas fix: leave out "
         "`sigmas=...`, or `camera_covariances=...`"),
    Rule(("initial", "scale / formulation / time_offset"),
         "initial with scale='estimate', formulation 'drift' or 'auto', or time_offset='estimate'",
         lambda o: bool(o.joint_cause) and _given(o.initial),
         "initial is not used with {cause}: its start is a closed form with the scale and the standard "
         "calibration; leave out `initial=...`"),
    Rule(("initial", "formulation"),
         "a robot-world start initial=(hand_eye, robot_world) with formulation='AX=XB'",
         lambda o: o.initial is not None and o.initial[1] is not None and o.formulation == "AX=XB",
         "`formulation='AX=XB'` estimates the robot-world pose after the hand-eye, from every station: pass "
         "initial=(hand_eye, None)"),
    Rule(("pairs", "formulation"),
         "pairs other than 'consecutive' with formulation='AX=ZB' and a metric camera",
         lambda o: o.pairs != DEFAULT_PAIRS and o.formulation == "AX=ZB" and o.scale == "metric",
         "pairs choose the motions of AX=XB (and the start of `scale='estimate'`, 'drift' and 'auto'); AX=ZB with "
         "a metric camera uses the stations alone: pass `formulation='AX=XB'`, or leave out `pairs=...`"),
    Rule(("time_offset", "formulation"),
         "time_offset='estimate' with formulation='AX=XB'",
         lambda o: o.estimate_offset and o.formulation == "AX=XB",
         "`time_offset='estimate'` refines the offset with the stations: pass `formulation='AX=ZB'`, 'drift' or "
         "'auto', or give the offset (`time_offset=0.05`)"),
    Rule(("max_offset", "time_offset"),
         "max_offset without time_offset='estimate'",
         lambda o: _given(o.max_offset) and not o.estimate_offset,
         "`max_offset=...` bounds the search of `time_offset='estimate'`; with the offset given nothing is "
         "searched: leave out `max_offset=...`, or pass `time_offset='estimate'`"),
)


def refuse_combinations(options: CalibrationOptions, also_given: Sequence[str] = ()) -> None:
    """Raise ``ValueError`` for the first rule of :data:`RULES` that ``options`` hold.

    ``also_given``: options to take as given although they are not yet (e.g. the file session's camera
    covariances, refused before their file is read).
    """
    if also_given:
        placeholder = {"camera_covariances": np.zeros((0, 6, 6))}
        options = options.replaced(**{name: placeholder.get(name, True) for name in also_given})
    for rule in RULES:
        if rule.applies(options):
            raise ValueError(rule.message.format(cause=options.joint_cause, noise=options.noise))
