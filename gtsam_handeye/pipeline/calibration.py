"""``calibrate()``: the standalone hand-eye calibration (Strobl & Hirzinger 2006) on top of the factors.

Frames: see docs/frames.md. Per station i the robot's reading ``base_T_tcp[i]`` and the camera's pose of
the target ``cam_T_target[i]`` (what PnP / ``cv2.solvePnP`` return):

    setup         result.hand_eye   result.robot_world
    eye_in_hand   tcp_T_cam         base_T_target
    eye_to_hand   tcp_T_target      base_T_cam

:func:`calibrate` is a front door: it builds the checked
:class:`~gtsam_handeye.pipeline.options.CalibrationOptions`, checks the stations and calls :func:`run`, the
one pipeline behind every front door (also :func:`gtsam_handeye.calibrate_streams` and the file session):
the data's diagnosis (rotations about one axis), then the standard pipeline
(:mod:`gtsam_handeye.pipeline.standard`) or the joint one (:mod:`gtsam_handeye.pipeline.extended`;
``formulation="auto"``: :mod:`gtsam_handeye.pipeline.choice`).
"""

from __future__ import annotations

import contextlib
import functools
import re
import sys
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from threadpoolctl import ThreadpoolController  # type: ignore[import-untyped]

from gtsam_handeye.degeneracy import (
    check_camera_rotations_determine,
    check_motions_determine,
    check_rotations_determine,
    rotation_spread,
)
from gtsam_handeye.factors.factories import motion_pairs, mounted_motion, tcp_motion
from gtsam_handeye.factors.keys import HAND_EYE_KEY, ROBOT_WORLD_KEY
from gtsam_handeye.factors.terms import checked_inputs
from gtsam_handeye.geometry.poses import PoseSequence
from gtsam_handeye.pipeline import choice, extended, standard
from gtsam_handeye.pipeline.joint import Stream
from gtsam_handeye.pipeline.options import (
    FORMULATIONS,
    NOISE_MODELS,
    SCALES,
    CalibrationOptions,
    Settings,
    build,
)
from gtsam_handeye.results import CalibrationResult, WeightingRound
from gtsam_handeye.validation import as_pose_stack, check_station_pair, key_name

if sys.version_info >= (3, 11):
    from typing import Unpack
elif TYPE_CHECKING:  # Python 3.10: for the type checker only (the annotations are strings)
    from typing_extensions import Unpack

__all__ = ["FORMULATIONS", "NOISE_MODELS", "SCALES", "calibrate", "run"]

#: The keyword options of :func:`calibrate` (its ``**settings``).
OPTIONS = ("formulation", "setup", *Settings.__annotations__)
#: Problems of fewer stations than this run with one BLAS thread (:func:`blas_threads`): their products are
#: small (6x6 blocks, sums over 36 N numbers) and BLAS's threads only cost, most on a busy machine (2 cores,
#: another process burning one, 88 stations: 78-112 ms with BLAS's 2 threads, 48-56 ms with one, the same
#: result to the bit; idle: alike). One thread was never slower up to the 6000 stations measured; larger
#: problems keep BLAS's threads.
SINGLE_THREAD_STATIONS = 10_000


def calibrate(
    base_T_tcp: PoseSequence,
    cam_T_target: PoseSequence,
    formulation: str | None = None,
    setup: str | None = None,
    *,
    options: CalibrationOptions | None = None,
    **settings: Unpack[Settings],
) -> CalibrationResult:
    """Hand-eye (and robot-world) calibration with automatic weighting.

    Args:
        base_T_tcp: N robot readings, sequence of ``gtsam.Pose3`` or array (N, 4, 4) [m].
        cam_T_target: N camera poses of the target, same form [m].
        formulation: "AX=ZB" (default; stations; estimates hand-eye and robot-world jointly; best when the robot's
            pose errors are independent per station), "AX=XB" (motions; best when the robot's errors
            accumulate over motions), "drift" (a camera world that drifts against the base, e.g. visual
            odometry: one robot-world pose per station linked by a random walk whose sigmas are
            re-estimated with the others; :mod:`gtsam_handeye.pipeline.extended`) or "auto" (AX=ZB, AX=XB or drift
            chosen from the data; the rule: :mod:`gtsam_handeye.pipeline.choice`; ``result.formulation_reason``
            says why). "drift" and "auto" need a Gaussian noise model and station order in time.
        setup: "eye_in_hand" (default: camera on the tcp) or "eye_to_hand" (camera fixed, target on the tcp).
        options: a :class:`~gtsam_handeye.pipeline.options.CalibrationOptions` holding the options below
            (built and checked once, e.g. to calibrate many data sets alike); the keyword options given
            replace its own.
        **settings: the keyword options (the fields of
            :class:`~gtsam_handeye.pipeline.options.CalibrationOptions`), each below. Every option given is
            used; combinations that would leave one unused or cannot hold together are refused (the table:
            docs/options.md and :data:`gtsam_handeye.pipeline.options.RULES`).
        sigmas: None for the automatic weighting (Sec. III-D), or ``(sigma_rot [rad], sigma_tra [m])`` to
            fix them: the paper's two sigmas (``noise="paper"``) or an isotropic Gaussian model of the
            robot's errors in the tcp frame, ``sigma / sqrt(3)`` per axis (``noise="isotropic"``); refused
            with the other noise models (they estimate their own).
        robust: "auto" (default): a sample consensus start that survives up to half the stations being
            gross outliers, outliers rejected at the 99.9 % chi-square level of the fitted noise model and
            a final maximum-likelihood solve on the inliers (:mod:`gtsam_handeye.weighting.fitting`); when the
            consensus finds no outlier this is the plain solve. None: no outlier handling. "huber",
            "cauchy" or a ``gtsam.noiseModel.mEstimator``: a robust kernel per station (motion). With
            ``noise="paper"``, "auto" means None (the paper's estimator as published).
        pairs: AX=XB's motions: "consecutive" (default), "all" or a list of station pairs (i, j); refused
            with AX=ZB and a metric camera (which use none). For "drift", "auto" and
            ``scale="estimate"`` the start's motions: "consecutive" then means pairs (i, i + k), k the
            smallest stride whose median rotation reaches 5 deg (:func:`gtsam_handeye.pipeline.extended.start_pairs`).
        initial: optional start ``(hand_eye, robot_world or None)``; default: the closed-form solution
            with the lowest cost among Tsai-Lenz, Park-Martin, Daniilidis (AX=XB) / Shah, linear (AX=ZB).
            AX=XB takes ``(hand_eye, None)`` (its robot-world pose follows from the hand-eye).
        max_rounds: maximum re-weighting rounds, >= 1.
        start_sigmas: ``noise="paper"`` only: ``(sigma_rot, sigma_tra)`` of the first solve (the paper's
            "arbitrary prior weighting", Fig. 2); default: re-estimated from the residuals at the start
            (what the Gaussian models always do: refused with them).
        progress: called with every :class:`WeightingRound` as it completes.
        noise: the noise model. "paper": the paper's metric (rotation angle, mean translation in both
            frames) with its two automatically weighted sigmas, exactly as published. "isotropic", "tool",
            "camera", "axial" or "anisotropic" (:data:`gtsam_handeye.weighting.variance.MODELS`): a Gaussian model
            whose variance components (the robot's errors in the tcp and base frames, isotropic, symmetric
            about the tool axis or per axis, and the camera's errors in the camera frame) are re-estimated
            between solves. "auto" (default): the model with the lowest Bayesian information criterion
            ``-2 log L + k log(6 n)`` (:func:`gtsam_handeye.weighting.fitting.fit_auto`). The reported covariances of
            the Gaussian models include the uncertainty of the estimated components (AX=ZB:
            :func:`gtsam_handeye.covariance.uncertainty.kenward_roger`).
        camera_covariances: optional (N, 6, 6) covariances of the camera's poses ``cam_T_target[i]`` in
            the camera frame (GTSAM tangent, rotation first, [rad^2, m^2]), e.g. from PnP; their common
            scale is estimated with the robot's noise (AX=ZB, a metric camera, Gaussian models, sigmas not
            fixed).
        scale: "metric" (default: the camera's translations are in metres) or "estimate" (a camera known
            up to one scale factor, e.g. monocular visual odometry: the scale [m per camera unit] is a
            variable, started from Andreff et al.'s closed form; ``result.scale``, ``result.scale_std``).

    Returns:
        A :class:`CalibrationResult`.

    Raises:
        ValueError: bad input (shapes, lengths, NaN/inf, non-rotations, fewer than 3 stations, robot or
            camera rotations all about one axis, an ``initial`` that is not a pair of rigid transforms,
            arguments of the wrong type: :class:`~gtsam_handeye.validation.ArgumentTypeError`, also a
            ``TypeError``), with a message naming the argument and saying what to change; a refused
            combination of options, naming both (docs/options.md); also data the solver finds undetermined
            (gtsam's ``RuntimeError`` never escapes: :func:`solver_error`).
            Inputs are never modified.

    Problems of fewer than :data:`SINGLE_THREAD_STATIONS` stations run with one BLAS thread
    (:func:`blas_threads`; the results are the same).
    """
    given = {"formulation": formulation, "setup": setup}
    opts = build("calibrate", OPTIONS, options, {**{k: v for k, v in given.items() if v is not None}, **settings})
    if opts.time_offset is not None or opts.max_offset is not None:
        raise ValueError("time_offset and max_offset are options of stamped streams: call calibrate_streams("
                         "robot_stamps, base_T_tcp, camera_stamps, cam_T_target, time_offset=...)")
    B, C = check_stations(base_T_tcp, cam_T_target, opts)
    return run(B, C, opts)


def check_stations(base_T_tcp: PoseSequence, cam_T_target: PoseSequence,
                   options: CalibrationOptions) -> tuple[np.ndarray, np.ndarray]:
    """The checked (n, 4, 4) stacks (new arrays) of paired stations, also against ``options`` (the camera
    covariances' count, the indices of ``pairs``)."""
    B = as_pose_stack(base_T_tcp, "base_T_tcp")
    C = as_pose_stack(cam_T_target, "cam_T_target")
    check_station_pair(B, C)
    cov = options.camera_covariances
    if cov is not None and len(cov) != len(B):
        raise ValueError(f"camera_covariances must be finite, one 6x6 per station: shape ({len(B)}, 6, 6), got "
                         f"{cov.shape}")
    if not isinstance(options.pairs, str):
        motion_pairs(len(B), options.pairs)
    return B, C


def diagnose(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions,
             pairs: Sequence[tuple[int, int]] | None = None) -> list[str]:
    """The data's warnings; raise ``ValueError`` for data that do not determine the calibration.

    Degenerate data are diagnosed here, before gtsam would stop on an "indeterminate linear system": robot
    or camera rotations all about one axis, and the AX=XB motions of ``pairs`` (default: those of
    ``options`` when the formulation is AX=XB).
    """
    spread = rotation_spread(base_T_tcp)  # the robot's, for both checks
    warnings = check_rotations_determine(base_T_tcp, spread)
    warnings += check_camera_rotations_determine(cam_T_target, base_T_tcp, spread[0])
    if pairs is None and options.formulation == "AX=XB":
        pairs = options.motion_pairs(len(base_T_tcp))
    if pairs:
        i, j = np.array(pairs).T
        check_motions_determine(tcp_motion(base_T_tcp[i], base_T_tcp[j]),
                                mounted_motion(cam_T_target[i], cam_T_target[j], options.setup))
    return warnings


class _Reporter:
    """The user's progress callback, run with the checks of user code restored; says if it raised."""

    def __init__(self, progress: Callable[[WeightingRound], None]) -> None:
        self.progress = progress
        self.raising = False

    def __call__(self, rnd: WeightingRound) -> None:
        self.raising = True
        with checked_inputs(False):
            self.progress(rnd)
        self.raising = False


def run(base_T_tcp: np.ndarray, cam_T_target: np.ndarray, options: CalibrationOptions, stream: Stream | None = None,
        warnings: Sequence[str] = ()) -> CalibrationResult:
    """The pipeline on checked inputs: diagnosis, then the standard or the joint pipeline (``options.pipeline``).

    Every term is built inside :func:`~gtsam_handeye.factors.terms.checked_inputs` (the inputs were checked
    by the front door), with one BLAS thread for small problems (:func:`blas_threads`).

    Args:
        base_T_tcp: (n, 4, 4) robot readings [m], checked (with a stream: interpolated at the camera stamps
            less the start offset).
        cam_T_target: (n, 4, 4) the camera's poses of the target [m, or camera units with a scale], checked.
        options: the checked options.
        stream: the robot stream and camera stamps (stamped streams), or None.
        warnings: more warnings for the result (e.g. the camera frames left out of a stream).

    Raises:
        ValueError: undetermined data (:func:`diagnose`), or a solver failure (:func:`solver_error`).
    """
    found = diagnose(base_T_tcp, cam_T_target, options) + list(warnings)
    reporter = None if options.progress is None else _Reporter(options.progress)
    if reporter is not None:
        options = options.replaced(progress=reporter)
    with blas_threads(len(base_T_tcp)), checked_inputs():
        try:
            if options.pipeline == "joint":
                joint = choice.solve if options.formulation == "auto" else extended.solve
                return joint(base_T_tcp, cam_T_target, options, stream, found)
            result = standard.solve(base_T_tcp, cam_T_target, options, found).result
            return result if stream is None else extended.amend(result, "", None, (stream.offset, 0.0))
        except RuntimeError as exc:
            if reporter is not None and reporter.raising:  # the caller's own error, from its progress callback
                raise
            raise solver_error(exc) from exc


@functools.lru_cache(maxsize=1)
def _threadpools() -> ThreadpoolController:
    """The process's thread pools (BLAS), found once: a lookup costs ~0.6 ms, a limit through it ~10 us."""
    return ThreadpoolController()


def blas_threads(n_stations: int) -> contextlib.AbstractContextManager[Any]:
    """A context with one BLAS thread for fewer than :data:`SINGLE_THREAD_STATIONS` stations, else a no-op.

    ``threadpoolctl``'s limit of the BLAS libraries loaded when the package first calibrated (numpy's); the
    previous limits come back on exit. The limit is process-wide: other threads' BLAS calls share it
    while a small calibration runs.
    """
    if n_stations >= SINGLE_THREAD_STATIONS:
        return contextlib.nullcontext()
    return _threadpools().limit(limits=1, user_api="blas")


def solver_error(exc: RuntimeError) -> ValueError:
    """The ``ValueError`` that :func:`calibrate` raises for a ``RuntimeError`` of the solver (gtsam's).

    gtsam stops on an "indeterminate linear system" when the data leave a variable undetermined; the
    message says which variable, the likely causes and what to do.
    """
    text = " ".join(str(exc).split())
    todo = ("add stations rotated about different axes (by 20 degrees or more), check that robot and camera "
            "poses are paired per station and follow the conventions (docs/frames.md: base_T_tcp, cam_T_target, "
            "metres), or pass `robust=None` to see every station's residual")
    if "ndeterminant" in text or "ndeterminate" in text:
        found = re.search(r"Symbol: (\w+)", text)
        names = {key_name(HAND_EYE_KEY): "the hand-eye pose", key_name(ROBOT_WORLD_KEY): "the robot-world pose"}
        which = names.get(found.group(1) if found else "", "the calibration")
        return ValueError(
            f"the data do not determine {which}: the solver found an indeterminate linear system (the stations' "
            "rotations are nearly all about one axis, the camera poses do not follow the robot's, or too few "
            f"stations were kept as inliers); {todo}"
        )
    return ValueError(f"the solver failed on these data ({type(exc).__name__}: {text[:300]}); {todo}")


