"""Consensus starting values that survive gross outliers: a scale-free sample consensus on the paper's metric.

Frames and letters: see docs/frames.md. A is the robot side, B the sensor side, X the hand-eye ``tcp_T_mounted``, Z
the robot-world ``base_T_fixed``. Eye-in-hand (mounted = cam, fixed = target) and eye-to-hand (mounted = target,
fixed = cam) are the same code once the camera readings are turned into ``fixed_T_mounted`` with
:func:`gtsam_handeye.fixed_T_mounted`.

:func:`consensus_axzb` works on stations (``A X = Z B``), :func:`consensus_axxb` on motions between stations
(``A X = X B``). Both return a :class:`Consensus`: the closed form refit on the inliers, which stations (motions) are
inliers, and the robust scale of their errors. No noise level is needed. Typical use: calibrate on the inlier stations
from the consensus pose::

    c = consensus_axzb(base_T_tcp, ghe.fixed_T_mounted(cam_T_target, setup))
    keep = c.station_inliers
    result = ghe.calibrate(base_T_tcp[keep], cam_T_target[keep], setup=setup,
                           initial=(c.tcp_T_mounted, c.base_T_fixed))

The algorithm (n items: stations or motions; m: the minimal set size):

1. **Minimal sets.** AX=ZB: 3 stations, fitted by Shah's closed form (:func:`gtsam_handeye.start.initialization.shah`).
   AX=XB: 2 motions, fitted by :func:`gtsam_handeye.start.initialization.park_martin`. A set is skipped when its
   relative
   robot rotations (AX=ZB: ``R_A0^T R_A1``, ``R_A0^T R_A2``; AX=XB: the two tcp motions) are nearly about one axis,
   i.e. ``sigma_min / sigma_max`` of the stacked ``R_k - I`` is below ``sin(MIN_AXIS_SPREAD_RAD / 2)`` (for two
   rotations of equal angle: axes less than 10 deg apart), or when the closed form raises ``ValueError``. When there
   are at most :data:`EXHAUSTIVE_LIMIT` distinct sets they are drawn without repetition. Sets are drawn, fitted (the
   closed forms batched, to rounding) and scored in blocks, then taken in draw order: the trials, the stop and the
   generator's state are those of one set at a time.

2. **Score: least k-th order statistic of one scale-free length.** Each hypothesis predicts the robot side as the
   paper's metric does (``Z B X^-1`` per station, ``X B X^-1`` per motion) and gets ``[theta, O_tra]`` per item
   (:func:`gtsam_handeye.geometry.residuals.metric_errors`; all hypotheses and items at once). The two are put in
   one unit by a
   length taken from the data, ``d = O_tra + L theta`` [m], with ``L`` the median lever arm ``(|t_A| + |t_B|) / 2`` of
   the items: a rotation error ``theta`` of the prediction moves the far frame's origin by about ``L theta``, so the
   two terms are displacements of comparable size, and the ranking does not depend on the units or on the noise level.
   The members of the minimal set count as fitted (``d = 0``: their errors say nothing about the hypothesis). The
   score is the k-th smallest ``d``, ``k = ceil(q n)`` with ``q`` the fraction of items that are clean when the
   largest tolerated number of stations, ``floor(BREAKDOWN N)`` of N, is corrupted: ``q = c / N`` (stations; LMedS)
   and ``q = c (c - 1) / (N (N - 1))`` (motions, ``c`` clean stations: a motion is clean only if both of its stations
   are; 0.235 for N = 18). This order statistic is the error of the worst clean item as long as the corruption stays
   within the breakdown, and gross outliers cannot lower it. Above :data:`SCORE_SUBSET` items, every hypothesis is
   scored on one fixed random subset of that size.

3. **Trials.** Each new best score's inlier fraction ``w`` (rule 5, on the scored items) sets the trials needed for
   ``confidence``, ``log(1 - confidence) / log(1 - w^m)``, never fewer than that number at the design fraction
   ``w = q`` (52 for AX=ZB, 122 for AX=XB from 18 stations: a hypothesis from a contaminated set can look consistent
   with all items until a clean set has been drawn, since its own scale is large) and never more than ``max_trials``.
   Deterministic for a given ``rng`` seed.

4. **Selection (MSAC with the adaptive threshold).** The best-scored hypothesis fixes the scales ``(s_rot, s_tra)``
   (rule 5); every hypothesis is then ranked by the paper's cost with these sigmas,
   ``sum_i theta_i^2 / s_rot^2 + O_tra_i^2 / s_tra^2``, an outlier counting as ``2 * 3^2`` (the most an inlier can
   cost). The k-th order statistic finds the noise level, the truncated cost then prefers the hypothesis that explains
   the most items at that level (for AX=XB, where k can be as small as 4, a few mutually consistent corrupted motions
   could otherwise win on the order statistic alone).

5. **Inliers: robust scale, 3 sigmas.** Per error, ``s = 1.4826 median(e) sqrt(6 n / (6 n - p))`` over the current
   inliers (n of them, the minimal set left out): the median turned into an RMS-equivalent sigma, the quantity the
   paper's automatic weighting estimates as ``sigma^2 = mean(e^2)``. The factor :data:`RMS_PER_MEDIAN` = 1.4826 is
   exact for a half-normal error (a Gaussian rotation angle or length, as in the paper's simulation) and overestimates
   for 3-D Gaussian vectors (1.126 would be exact), so it errs towards keeping clean items. ``sqrt(6 n / (6 n - p))``
   corrects the residuals of a fit of ``p`` parameters (12 for (X, Z), 6 for X; 0 for a minimal-set hypothesis) on 6
   equations per item. An item is an inlier when ``theta <= 3 s_rot`` **and** ``O_tra <= 3 s_tra``
   (:data:`gtsam_handeye.conventions.OUTLIER_SIGMAS`, the rule of the result's outlier flags). From the k items of
   smallest ``d``, scale and inliers are iterated to a fixed point.

6. **Refit.** The closed form is refit on all inliers and the inliers recomputed (rule 5 with the refit's errors),
   repeated until the inlier set repeats (at most ``_MAX_REFITS`` times), so the returned pose is the closed form
   on the returned inliers. With no outliers that is the closed form on all data.

Screen (AX=ZB, ``screen=True``): before the search, the closed form on all stations is taken when the data show no
outlier by tests that the outliers cannot mask (:func:`screen_stations`, :data:`SCREEN_SCALE_RATIO`); the result is
then the one rule 6 ends on for clean data, with ``trials`` 0. Otherwise the search runs as without the screen.

Breakdown: up to half of the stations for AX=ZB. For AX=XB with consecutive pairs the clean fraction of motions
depends on where the bad stations fall (7 of 18 bad stations leave 3 to 10 of 17 motions clean); fewer than ``k``
clean motions is beyond the breakdown. ``pairs="all"`` makes it ``c (c - 1) / (N (N - 1))`` exactly, so AX=XB then
also tolerates half of the stations.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from gtsam_handeye.conventions import OUTLIER_SIGMAS
from gtsam_handeye.factors.factories import motion_pairs
from gtsam_handeye.factors.terms import inputs_checked
from gtsam_handeye.geometry.poses import se3_inv, so3_log
from gtsam_handeye.geometry.residuals import Stations, station_errors
from gtsam_handeye.start import initialization, initialization_batch
from gtsam_handeye.start.motion_invariants import SCALE_FLOOR, median_lever_arm, screen_stations
from gtsam_handeye.validation import as_pose_stack

#: A seed (int), a ``numpy.random.Generator``, or None for fresh OS entropy.
SeedLike = int | np.random.Generator | None

#: Largest fraction of corrupted stations the score tolerates (its breakdown point).
BREAKDOWN = 0.5
#: Hypotheses are scored on a random subset of at most this many items (then the best on all).
SCORE_SUBSET = 500
#: Minimal sets whose relative rotations are closer to a single axis than this are skipped [rad].
MIN_AXIS_SPREAD_RAD = float(np.deg2rad(10.0))
#: RMS / median of a half-normal error (|N(0, sigma)|), 1 / 0.67449: the classic MAD factor.
RMS_PER_MEDIAN = 1.4826
#: Problems with at most this many minimal sets draw them without repetition.
EXHAUSTIVE_LIMIT = 5000
#: Iterations of the scale / inlier fixed point.
_MAX_SCALE_ITERATIONS = 20
#: Refits on the inliers at most, until the inlier set repeats.
_MAX_REFITS = 5
#: A trial count larger than any cap.
_UNBOUNDED = 2**62
#: Draws per requested trial before giving up on finding non-degenerate minimal sets.
_DRAWS_PER_TRIAL = 10
#: The screen (:func:`consensus_axzb`, ``screen=True``) passes only while the closed form's robust scale on all
#: stations is at most this many times the motion invariants' (:func:`.screen_stations`). For isotropic noise of
#: sigma per axis the ratio is about 1.6 (rotation: ``1.4826 median(theta) = 2.28 sigma`` over the ``sqrt(2) sigma``
#: of an angle's mismatch). Measured on bench_noise's data (default seed, 100-200 trials each): clean, 0.9-3.7
#: over both geometries and the four Gaussian cases; with 10-50 % flips or gross errors at least 6.4 (rotation),
#: 9.4 (translation).
SCREEN_SCALE_RATIO = 5.0
#: The screen runs on at most this many stations: its cost grows with the stations, the search's hardly beyond
#: :data:`SCORE_SUBSET` (measured, Gaussian cap stations: 18: 0.5 vs 3 ms; 300: 5 vs 9 ms; 1,000: 19 vs 13 ms).
SCREEN_MAX_STATIONS = SCORE_SUBSET
#: Minimal sets fitted and scored together at most (bounds a block's memory: ~0.1 MB per set and 500 scored items).
_BLOCK = 256

_I3 = np.eye(3)

SetFit = tuple[np.ndarray, np.ndarray, np.ndarray]  # X (T, 4, 4), L (T, 4, 4), ok (T,): predictions L B X^-1


@dataclass(frozen=True, eq=False)
class Consensus:
    """Result of :func:`consensus_axzb` / :func:`consensus_axxb` (compare fields with numpy).

    Attributes:
        tcp_T_mounted: (4, 4) hand-eye [m] (eye-in-hand ``tcp_T_cam``), refit on the inliers by the closed form (Shah
            for AX=ZB, Park-Martin for AX=XB).
        base_T_fixed: (4, 4) robot-world [m] (eye-in-hand ``base_T_target``). AX=ZB: from the same refit; AX=XB: the
            chordal mean over the inlier stations
            (:func:`gtsam_handeye.start.initialization.robot_world_from_stations`).
        inliers: (n,) bool, per station (AX=ZB) or per motion in the order of ``pairs`` (AX=XB).
        station_inliers: (N,) bool per station. AX=ZB: ``inliers``; AX=XB: the stations in at least one inlier motion
            (an outlier station spoils every motion it is part of).
        scale: robust RMS-equivalent scale ``(theta [rad], O_tra [m])`` of the errors on the inliers.
        trials: number of non-degenerate minimal sets fitted and scored.
    """

    tcp_T_mounted: np.ndarray
    base_T_fixed: np.ndarray
    inliers: np.ndarray
    station_inliers: np.ndarray
    scale: tuple[float, float]
    trials: int


@dataclass(frozen=True)
class _Problem:
    """Items ``A_i`` (n, 4, 4) predicted as ``L B_i X^-1``; minimal sets of m with the rotations of rule 1
    (``spread``); the closed form on some items (``fit``, raises ValueError) and on T minimal sets (``solve``)."""

    A: np.ndarray
    B: np.ndarray
    m: int
    n_params: int
    quantile: float
    lever_arm: float
    fit: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
    spread: Callable[[np.ndarray], np.ndarray]
    solve: Callable[[np.ndarray], SetFit]


def consensus_axzb(
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    *,
    rng: SeedLike = 0,
    max_trials: int = 1000,
    min_trials: int | None = None,
    confidence: float = 0.999,
    closed_form: tuple[np.ndarray, np.ndarray] | None = None,
    screen: bool = False,
) -> Consensus:
    """Hand-eye and robot-world from stations (AX=ZB) by sample consensus over minimal sets of 3 stations.

    Args:
        base_T_tcp: (N, 4, 4) robot readings ``A_i`` [m], N >= 3.
        fixed_T_mounted: (N, 4, 4) sensor poses ``B_i`` [m] (eye-in-hand ``target_T_cam = inv(cam_T_target)``,
            eye-to-hand ``cam_T_target``; see :func:`gtsam_handeye.fixed_T_mounted`).
        rng: seed or generator of the minimal sets (the default 0 makes the result reproducible).
        max_trials: hard cap on the number of minimal sets fitted.
        min_trials: fit at least this many minimal sets (fewer only if there are fewer distinct sets); default: the
            number ``confidence`` needs at the design inlier fraction (module rule 3).
        confidence: stop once an all-inlier minimal set has been drawn with this probability, in (0, 1).
        closed_form: ``shah(base_T_tcp, fixed_T_mounted, fast=True)`` (every station) if the caller has it: the refit on
            all stations (module rule 6) takes it instead of computing it again.
        screen: first test whether every station is consistent (:func:`.screen_stations`); if so the search is
            skipped and the result is the closed form on all stations, as the search ends on clean data (with
            ``trials`` 0); otherwise the search runs as without the screen. Only up to
            :data:`SCREEN_MAX_STATIONS` stations (beyond, the screen costs more than the search).

    Returns:
        The :class:`Consensus`; ``inliers`` and ``station_inliers`` are per station.

    Raises:
        ValueError: bad poses or lengths, fewer than 3 stations, bad options, or no minimal set whose rotations are
            not (nearly) about one axis.
    """
    A, B = _station_stacks(base_T_tcp, fixed_T_mounted)
    if len(A) < 3:
        raise ValueError(f"a consensus needs at least 3 stations (one minimal set), got {len(A)}")
    _check_options(max_trials, min_trials, confidence)
    R_A = A[:, :3, :3]

    def fit(idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        if closed_form is not None and len(idx) == len(A):
            return closed_form
        return initialization.shah(A[idx], B[idx], fast=True)

    problem = _Problem(A, B, 3, 12, _clean_stations(len(A)) / len(A), median_lever_arm(A, B), fit,
                       lambda sets: np.swapaxes(R_A[sets[:, :1]], 2, 3) @ R_A[sets[:, 1:]],  # R_A0^T R_Ak
                       lambda sets: initialization_batch.shah_batch(A[sets], B[sets]))
    clean = _screened(problem) if screen and len(A) <= SCREEN_MAX_STATIONS else None
    if clean is not None:
        return Consensus(clean[0][0], clean[0][1], clean[1], clean[1].copy(), clean[2], 0)
    hyp, inliers, scale, trials = _consensus(problem, rng, max_trials, min_trials, confidence)
    return Consensus(hyp[0], hyp[1], inliers, inliers.copy(), scale, trials)


def consensus_axxb(
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    pairs: str | Sequence[tuple[int, int]] = "consecutive",
    *,
    rng: SeedLike = 0,
    max_trials: int = 1000,
    min_trials: int | None = None,
    confidence: float = 0.999,
) -> Consensus:
    """Hand-eye from motions (AX=XB) by sample consensus over minimal sets of 2 motions.

    The motions are ``A_k = inv(base_T_tcp[i]) @ base_T_tcp[j]`` and
    ``B_k = inv(fixed_T_mounted[i]) @ fixed_T_mounted[j]`` for the pairs ``(i, j)`` (as
    :func:`gtsam_handeye.tcp_motion` and :func:`gtsam_handeye.mounted_motion`). The robot-world pose is the chordal
    mean over the stations of the inlier motions.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        fixed_T_mounted: (N, 4, 4) sensor poses [m] (eye-in-hand ``inv(cam_T_target)``; see
            :func:`gtsam_handeye.fixed_T_mounted`).
        pairs: "consecutive", "all" or a list of station pairs ``(i, j)`` (:func:`gtsam_handeye.motion_pairs`).
        rng, max_trials, min_trials, confidence: as for :func:`consensus_axzb`.

    Returns:
        The :class:`Consensus`; ``inliers`` is per motion (in the order of ``pairs``), ``station_inliers`` per
        station.

    Raises:
        ValueError: bad poses, lengths or pairs, fewer than 2 motions, bad options, or no pair of motions whose
            rotation axes are not (nearly) parallel.
    """
    A_st, B_st = _station_stacks(base_T_tcp, fixed_T_mounted)
    ij = np.array(motion_pairs(len(A_st), pairs), dtype=int).reshape(-1, 2)
    if len(ij) < 2:
        raise ValueError(
            f"a consensus needs at least 2 motions (one minimal set), got {len(ij)} from {len(A_st)} stations; "
            "add stations or pass more pairs"
        )
    _check_options(max_trials, min_trials, confidence)
    A, B = se3_inv(A_st[ij[:, 0]]) @ A_st[ij[:, 1]], se3_inv(B_st[ij[:, 0]]) @ B_st[ij[:, 1]]
    rotvecs, logged = np.zeros((2, len(A), 3)), np.zeros(len(A), dtype=bool)  # so3_log, as park_martin, on demand

    def solve(sets: np.ndarray) -> SetFit:
        for k in np.unique(sets[~logged[sets]]):
            rotvecs[:, k] = so3_log(A[k, :3, :3]), so3_log(B[k, :3, :3])
        logged[sets] = True
        X, ok = _park_martin_sets(A[sets], B[sets], rotvecs[0][sets], rotvecs[1][sets])
        return X, X, ok

    problem = _Problem(A, B, 2, 6, _clean_motion_fraction(len(A_st)), median_lever_arm(A, B),
                       lambda idx: (initialization.park_martin(A[idx], B[idx]),) * 2, lambda sets: A[sets][..., :3, :3],
                       solve)
    hyp, inliers, scale, trials = _consensus(problem, rng, max_trials, min_trials, confidence)
    stations = np.zeros(len(A_st), dtype=bool)
    stations[ij[inliers].ravel()] = True
    base_T_fixed = initialization.robot_world_from_stations(hyp[0], A_st[stations], B_st[stations])
    return Consensus(hyp[0], base_T_fixed, inliers, stations, scale, trials)


def _consensus(
    problem: _Problem, rng: SeedLike, max_trials: int, min_trials: int | None, confidence: float
) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, tuple[float, float], int]:
    """Module rules 1-6: the refit ``(X, L)``, its inliers (n,) bool, their scale (rad, m) and the trials."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    kept, best_scale, trials = _search(problem, gen, max_trials, min_trials, confidence)

    # MSAC with the scale of the LkOS winner: the paper's cost, truncated at the inlier bound.
    X_all, L_all, S_all, E_all, F_all = (np.concatenate(parts) for parts in zip(*kept))
    cost = np.where(np.any(E_all > OUTLIER_SIGMAS * best_scale, axis=2), 2.0 * OUTLIER_SIGMAS**2,
                    np.sum((E_all / best_scale) ** 2, axis=2))
    b = int(np.argmin(np.where(F_all, 0.0, cost).sum(axis=1)))
    hyp, inliers, scale = _refit(problem, (X_all[b], L_all[b]), S_all[b])
    return hyp, inliers, scale, trials


def _search(
    problem: _Problem, gen: np.random.Generator, max_trials: int, min_trials: int | None, confidence: float
) -> tuple[list[tuple[np.ndarray, ...]], np.ndarray, int]:
    """Rules 1-5: the minimal sets in draw order, fitted and scored in blocks, until enough trials.

    Returns the trials per block ``(X, L, set, errors, fitted)``, the scale (rad, m) of the best score's
    inliers and the number of trials.
    """
    n, m, L, max_draws = len(problem.A), problem.m, problem.lever_arm, _DRAWS_PER_TRIAL * max_trials
    scored = np.sort(gen.choice(n, SCORE_SUBSET, replace=False)) if n > SCORE_SUBSET else np.arange(n)
    A_s, B_s = problem.A[scored], problem.B[scored]
    k_scored = _order(len(A_s), problem.quantile, m)
    least = _trials_needed(problem.quantile, m, confidence) if min_trials is None else min_trials
    needed = floor = max(1, min(least, max_trials))  # the trials needed never drop below the floor
    sets, rows, state = _draw_order(n, m, gen, max_draws + 1)

    def rule_3(e: np.ndarray, d: np.ndarray, fitted: np.ndarray) -> tuple[int, np.ndarray]:
        """Trials needed and scale after a new best score (rules 3 and 5), from its errors, d and fitted set."""
        inliers, scale = _inliers(e, _smallest(d, k_scored), 0, L, m, fitted)
        return min(max(least, _trials_needed(float(inliers.mean()), m, confidence)), max_trials), np.array(scale)

    kept: list[tuple[np.ndarray, ...]] = []  # per block, its trials: X, L, set, errors, fitted
    best_score, best_scale, trials, draws = np.inf, np.zeros(2), 0, 0
    pending: tuple[np.ndarray, ...] | None = None  # a new best whose rule 3 cannot matter before the floor
    while draws < min(len(sets), max_draws) and trials < needed:
        # The trials still needed, scaled by the skipped fraction so far, and a margin: usually one block.
        size = (needed - trials) * max(draws, 1) // max(trials, 1) * 17 // 16 + 4
        block = sets[draws : draws + min(size, _BLOCK)]
        ok = ~_nearly_one_axis(problem.spread(block))  # rule 1, then the closed form's refusals
        X, X_left, solved = problem.solve(block[ok])
        ok[ok], X, X_left = solved, X[solved], X_left[solved]
        valid = np.flatnonzero(ok)
        e, fitted = _errors(X, X_left, A_s, B_s), np.any(scored[:, None] == block[valid][:, None, :], axis=2)
        d = np.where(fitted, 0.0, e[..., 1] + L * e[..., 0])
        scores = np.partition(d, k_scored - 1, axis=1)[:, k_scored - 1]
        used = 0
        for good in ok:  # the sequential loop, in draw order
            if trials >= needed or draws >= max_draws:
                break
            draws, trials, used = draws + 1, trials + good, used + good
            if good and scores[used - 1] < best_score:  # NaN never wins
                best_score, pending = scores[used - 1], (e[used - 1], d[used - 1], fitted[used - 1])
            if pending is not None and trials >= floor:
                (needed, best_scale), pending = rule_3(*pending), None
        kept.append((X[:used], X_left[:used], block[valid[:used]], e[:used], fitted[:used]))
    if rows is not None:  # leave gen as drawing one set at a time (one more than used, as the loop did) would
        gen.bit_generator.state = state
        gen.integers(0, n, size=(int(rows[draws]) + 1, m))
    if not trials:
        raise ValueError(
            f"no non-degenerate minimal set of {m} among {draws} drawn: the robot's rotations are (nearly) all "
            "about one axis; add stations that rotate the tool about a different axis"
        )
    if pending is not None:
        best_scale = rule_3(*pending)[1]
    return kept, best_scale, trials


def _screened(problem: _Problem) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, tuple[float, float]] | None:
    """The screen of :func:`consensus_axzb` (``screen=True``): the closed form on every station, its inliers (all)
    and their scale (module rule 5, as the refit of rule 6 ends on them) when every station is consistent, else
    None (the search must run).

    Three tests, all needed: (1) the closed form on all stations has every station within the inlier bounds of
    its own errors' robust scale (rule 5 from all stations: the refit's fixed point); (2) every station agrees
    with the others by the invariants of their motions, which no fit enters (:func:`.screen_stations`); (3) that
    robust scale is at most :data:`SCREEN_SCALE_RATIO` times the invariants' (outliers that pull the closed form
    far enough to hide in its residuals, e.g. many planar flips, inflate its scale; the invariants' scale
    comes from the motions between clean stations).
    """
    n = len(problem.A)
    try:
        hyp = problem.fit(np.arange(n))
    except ValueError:
        return None
    e = station_errors(hyp[0], hyp[1], Stations.of(problem.A, problem.B))
    everything, no_fit = np.ones(n, dtype=bool), np.zeros(n, dtype=bool)
    inliers, scale = _inliers(e, everything, problem.n_params, problem.lever_arm, problem.m, no_fit)
    if not inliers.all():
        return None
    agree, sigma = screen_stations(problem.A, problem.B, problem.lever_arm)
    if not agree.all() or not (np.array(scale) <= SCREEN_SCALE_RATIO * sigma).all():
        return None
    return hyp, inliers, scale


def _refit(problem: _Problem, hyp: tuple[np.ndarray, np.ndarray],
           fitted_set: np.ndarray) -> tuple[tuple[np.ndarray, np.ndarray], np.ndarray, tuple[float, float]]:
    """Rule 6: the hypothesis fitted to ``fitted_set`` scored on all items, then the closed form on its inliers
    until the inlier set repeats; the refit, its inliers and their scale."""
    n, m, L = len(problem.A), problem.m, problem.lever_arm
    items = Stations.of(problem.A, problem.B)  # the errors of P = L B X^-1 against A, as station_errors computes
    e = station_errors(hyp[0], hyp[1], items)
    fitted = np.any(np.arange(n)[:, None] == fitted_set, axis=1)
    start = _smallest(np.where(fitted, 0.0, e[:, 1] + L * e[:, 0]), _order(n, problem.quantile, m))
    inliers, scale = _inliers(e, start, 0, L, m, fitted)
    seen, no_fit = [inliers], np.zeros(n, dtype=bool)
    for _ in range(_MAX_REFITS):
        try:
            hyp = problem.fit(np.flatnonzero(inliers))
        except ValueError:  # the inliers alone are degenerate: keep the previous hypothesis
            break
        e = station_errors(hyp[0], hyp[1], items)
        inliers, scale = _inliers(e, inliers, problem.n_params, L, m, no_fit)
        if any(np.array_equal(inliers, s) for s in seen):
            break
        seen.append(inliers)
    return hyp, inliers, scale


def _draw_order(n: int, m: int, gen: np.random.Generator, count: int) -> tuple[np.ndarray, np.ndarray | None, Any]:
    """The minimal sets (., m) in draw order: all, or at least ``count`` random ones, the rows of
    ``gen.integers(0, n, (r, m))`` without a repeated item; then their rows and ``gen``'s state before (else None)."""
    if math.comb(n, m) <= EXHAUSTIVE_LIMIT:
        return _combinations(n, m)[gen.permutation(math.comb(n, m))], None, {}
    state, raw, rows = gen.bit_generator.state, np.zeros((0, m), dtype=int), np.zeros(0, dtype=int)
    while len(rows) < count:
        raw = np.concatenate([raw, gen.integers(0, n, size=(count + count // 8 + 16, m))])  # the stream of row draws
        rows = np.flatnonzero(np.all([raw[:, i] != raw[:, j] for i, j in itertools.combinations(range(m), 2)], 0))
    return raw[rows], rows, state


@functools.lru_cache(maxsize=8)
def _combinations(n: int, m: int) -> np.ndarray:
    """All index sets (C(n, m), m) in the order of ``itertools.combinations`` (read only: cached)."""
    out = np.fromiter(itertools.chain.from_iterable(itertools.combinations(range(n), m)), int, math.comb(n, m) * m)
    out.flags.writeable = False
    return out.reshape(-1, m)


def _park_martin_sets(A: np.ndarray, B: np.ndarray, alpha: np.ndarray, beta: np.ndarray) -> tuple[np.ndarray, ...]:
    """:func:`~gtsam_handeye.start.initialization.park_martin` on T sets of motions (T, k, 4, 4): X (T, 4, 4), ok (T,).

    ``alpha``, ``beta`` (T, k, 3): the ``so3_log``. Near park_martin's rank tests (``|cof M|^2 <= 3e-9 |M|^4``, as
    ``e_0 e_1 >= |cof M|^2 / 3`` for the eigenvalues of ``M^T M``; ill-conditioned translations) park_martin decides.
    """
    M_t = np.einsum("tki,tkj->tij", alpha, beta)  # M^T = sum alpha beta^T
    cof = np.cross(M_t[:, :, [0, 1, 2]], M_t[:, :, [1, 2, 0]], axis=1)
    U, _, Vt = np.linalg.svd(M_t)  # R_X: the nearest rotation to M^T
    U[..., :, 2] *= np.sign(np.linalg.det(U @ Vt))[..., None]
    X, ok = np.tile(np.eye(4), (len(A), 1, 1)), np.ones(len(A), dtype=bool)
    X[:, :3, :3], C = U @ Vt, (A[..., :3, :3] - _I3).reshape(len(A), 3 * A.shape[1], 3)
    d = (B[..., :3, 3] @ X[:, :3, :3].transpose(0, 2, 1) - A[..., :3, 3]).reshape(len(A), 3 * A.shape[1])
    X[:, :3, 3], well = initialization_batch.lstsq_stack(C, d)
    for i in np.flatnonzero(~well | (np.sum(cof**2, axis=(1, 2)) <= 3e-9 * np.sum(M_t**2, axis=(1, 2)) ** 2)):
        try:
            X[i] = initialization.park_martin(A[i], B[i])
        except ValueError:
            X[i], ok[i] = np.eye(4), False
    return X, ok


def _errors(X: np.ndarray, L: np.ndarray, A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """:func:`~gtsam_handeye.geometry.residuals.metric_errors` (T, n, 2) of ``P = L_t B_i X_t^-1`` against ``A_i``,
    all pairs.

    X, L (T, 4, 4) (AX=ZB: L = Z; AX=XB: L = X), A, B (n, 4, 4). Each term is bilinear in a hypothesis and an item:
    theta is the angle of ``(R_L R_B)^T R_A R_X`` (conjugate to ``E = P^-1 A``), ``t_E``, ``t_G`` rotated by R_L, R_X.
    """
    T, n = len(X), len(A)
    R_X, R_L, R_A, R_B = X[:, :3, :3], L[:, :3, :3], A[:, :3, :3], B[:, :3, :3]
    y, w = np.einsum("tji,tj->ti", R_X, X[:, :3, 3]), np.einsum("tji,tj->ti", R_L, L[:, :3, 3])  # R^T t
    hyp, items = np.einsum("tjl,tmq->tqjlm", R_L, R_X), np.einsum("ijm,ilp->jlmpi", R_A, R_B)
    W = (hyp.reshape(T, 3, 27) @ items.reshape(27, 3 * n)).reshape(T, 3, 3, n)  # [t, q, p, i] = W_pq
    sin = 0.5 * np.sqrt((W[:, 1, 2] - W[:, 2, 1]) ** 2 + (W[:, 2, 0] - W[:, 0, 2]) ** 2 + (W[:, 0, 1] - W[:, 1, 0])**2)
    theta = np.arctan2(sin, 0.5 * (W[:, 0, 0] + W[:, 1, 1] + W[:, 2, 2] - 1.0))
    t_E = (R_L.transpose(0, 2, 1) @ A[:, :3, 3].T - B[:, :3, 3].T - w[:, :, None]  # R_L^T (t_A - t_P), (T, 3, n)
           + (y @ R_B.transpose(2, 1, 0).reshape(3, 3 * n)).reshape(T, 3, n))
    t_G = (np.einsum("ilp,il->pi", R_B, B[:, :3, 3]) - y[:, :, None] - R_X.transpose(0, 2, 1) @ np.einsum(
        "ijm,ij->mi", R_A, A[:, :3, 3]) + (w @ R_B.transpose(1, 2, 0).reshape(3, 3 * n)).reshape(T, 3, n))  # R_X^T
    o_tra = 0.5 * (np.sqrt(np.einsum("tci,tci->ti", t_E, t_E)) + np.sqrt(np.einsum("tci,tci->ti", t_G, t_G)))
    return np.stack((theta, o_tra), axis=-1)


def _clean_stations(n_stations: int) -> int:
    """Clean stations when the largest tolerated number, ``floor(BREAKDOWN n)``, is corrupted."""
    return n_stations - math.floor(BREAKDOWN * n_stations)


def _clean_motion_fraction(n_stations: int) -> float:
    """Expected fraction of clean motions then, ``c (c - 1) / (n (n - 1))``, for any pairs (module rule 2)."""
    c = _clean_stations(n_stations)
    return c * (c - 1) / (n_stations * (n_stations - 1))


def _order(n: int, quantile: float, m: int) -> int:
    """The order statistic k (1-based) of the score: ``ceil(quantile n)``, at least m + 1, at most n."""
    return min(n, max(m + 1, math.ceil(quantile * n)))


def _smallest(d: np.ndarray, k: int) -> np.ndarray:
    """Mask (n,) of the k smallest entries of d."""
    mask = np.zeros(len(d), dtype=bool)
    mask[np.argpartition(d, k - 1)[:k]] = True
    return mask


def _trials_needed(inlier_fraction: float, m: int, confidence: float) -> int:
    """Minimal sets needed to draw one all-inlier set with probability ``confidence``."""
    p_good = inlier_fraction**m
    if p_good <= 0.0:
        return _UNBOUNDED
    if p_good >= 1.0:
        return 1
    return max(1, math.ceil(math.log(1.0 - confidence) / math.log1p(-p_good)))


def _inliers(e: np.ndarray, start: np.ndarray, n_params: int, lever_arm: float, m: int,
             fitted: np.ndarray) -> tuple[np.ndarray, tuple[float, float]]:
    """``(inliers (n,) bool, (s_rot [rad], s_tra [m]))``: the fixed point of (scale from the inliers, inliers within
    OUTLIER_SIGMAS scales) from ``start`` (n,) for errors ``e`` (n, 2) ``[theta, O_tra]`` (rule 5). ``n_params``: of
    the fit (0 for a minimal set), ``lever_arm``: for the scale's floor, ``m``: the inliers never drop below m,
    ``fitted`` (n,): the minimal set, an inlier but left out of the scale."""

    def scale(mask: np.ndarray) -> np.ndarray:
        """RMS-equivalent sigmas (2,) ``[rad, m]`` from the medians of the inliers' errors (module rule 5)."""
        free = e[mask & ~fitted] if np.any(mask & ~fitted) else e[mask]
        dof = 6 * len(free)
        median = np.sort(free, axis=0)[[(len(free) - 1) // 2, len(free) // 2]].mean(axis=0)  # as np.median, faster
        s = RMS_PER_MEDIAN * median * (math.sqrt(dof / max(dof - n_params, 1)) if n_params else 1.0)
        return np.maximum(s, SCALE_FLOOR * np.array([1.0, lever_arm]))

    mask, s = start, scale(start)
    for _ in range(_MAX_SCALE_ITERATIONS):
        new = np.all(e <= OUTLIER_SIGMAS * s, axis=1) | fitted
        if new.sum() < m or np.array_equal(new, mask):
            break
        mask, s = new, scale(new)
    return mask, (float(s[0]), float(s[1]))


def _nearly_one_axis(R: np.ndarray) -> np.ndarray:
    """Whether rotations (T, j, 3, 3) are (nearly) about one axis, per stack: sigma_min / sigma_max of ``R - I``.

    The squared singular values are the eigenvalues of ``G = sum_k (R_k - I)^T (R_k - I)``, that is
    ``2 j I - sum_k (R_k + R_k^T)``, here in closed form (the trigonometric roots of its characteristic cubic,
    all T at once: no SVD per set).
    """
    S = R.sum(axis=1)
    G = 2.0 * R.shape[1] * _I3 - S - np.swapaxes(S, 1, 2)
    g01, g02, g12 = G[:, 0, 1], G[:, 0, 2], G[:, 1, 2]
    q = (G[:, 0, 0] + G[:, 1, 1] + G[:, 2, 2]) / 3.0
    d0, d1, d2 = G[:, 0, 0] - q, G[:, 1, 1] - q, G[:, 2, 2] - q
    p = np.sqrt((d0 * d0 + d1 * d1 + d2 * d2 + 2.0 * (g01 * g01 + g02 * g02 + g12 * g12)) / 6.0)
    det = d0 * (d1 * d2 - g12 * g12) - g01 * (g01 * d2 - g12 * g02) + g02 * (g01 * g12 - d1 * g02)  # det(G - q I)
    phi = np.arccos(np.clip(0.5 * det / np.where(p > 0, p, 1.0) ** 3, -1.0, 1.0)) / 3.0
    lam_max, lam_min = q + 2.0 * p * np.cos(phi), q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    return lam_min < math.sin(MIN_AXIS_SPREAD_RAD / 2.0) ** 2 * lam_max


def _station_stacks(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Both stacks (N, 4, 4), of equal length: checked copies, or the stacks themselves (only read) when the
    caller checked them (:func:`~gtsam_handeye.factors.terms.checked_inputs`)."""
    given = ((base_T_tcp, "base_T_tcp"), (fixed_T_mounted, "fixed_T_mounted"))
    A, B = (T if inputs_checked() and isinstance(T, np.ndarray) and T.dtype == float and T.ndim == 3
            else as_pose_stack(T, name) for T, name in given)
    if len(A) != len(B):
        raise ValueError(
            f"base_T_tcp has {len(A)} stations but fixed_T_mounted has {len(B)}: give one robot pose and one "
            "sensor pose per station, in the same order"
        )
    return A, B


def _check_options(max_trials: int, min_trials: int | None, confidence: float) -> None:
    """Raise ValueError for a trial cap below 1, a negative minimum, or a confidence outside (0, 1)."""
    if max_trials < 1:
        raise ValueError(f"max_trials must be at least 1, got {max_trials}")
    if min_trials is not None and min_trials < 0:
        raise ValueError(f"min_trials must be at least 0, got {min_trials}")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence must lie in (0, 1), got {confidence}")


