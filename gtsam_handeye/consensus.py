"""Consensus starting values that survive gross outliers: a scale-free sample consensus on the paper's metric.

Frames and letters: see docs/frames.md. A is the robot side, B the sensor side, X the hand-eye
``tcp_T_mounted``, Z the robot-world ``base_T_fixed``. Eye-in-hand (mounted = cam, fixed = target) and
eye-to-hand (mounted = target, fixed = cam) are the same code once the camera readings are turned into
``fixed_T_mounted`` with :func:`gtsam_handeye.fixed_T_mounted`.

:func:`consensus_axzb` works on stations (``A X = Z B``), :func:`consensus_axxb` on motions between
stations (``A X = X B``). Both return a :class:`Consensus`: the closed form refit on the inliers, which
stations (motions) are inliers, and the robust scale of their errors. No noise level is needed. Typical
use: calibrate on the inlier stations from the consensus pose::

    c = consensus_axzb(base_T_tcp, ghe.fixed_T_mounted(cam_T_target, setup))
    keep = c.station_inliers
    result = ghe.calibrate(base_T_tcp[keep], cam_T_target[keep], setup=setup,
                           initial=(c.tcp_T_mounted, c.base_T_fixed))

The algorithm (n items: stations or motions; m: the minimal set size):

1. **Minimal sets.** AX=ZB: 3 stations, fitted by Shah's closed form
   (:func:`gtsam_handeye.initialization.shah`). AX=XB: 2 motions, fitted by
   :func:`gtsam_handeye.initialization.park_martin`. A set is skipped when its relative robot rotations
   (AX=ZB: ``R_A0^T R_A1``, ``R_A0^T R_A2``; AX=XB: the two tcp motions) are nearly about one axis, i.e.
   ``sigma_min / sigma_max`` of the stacked ``R_k - I`` is below ``sin(MIN_AXIS_SPREAD_RAD / 2)`` (for two
   rotations of equal angle: axes less than 10 deg apart), or when the closed form raises ``ValueError``.
   When there are at most :data:`EXHAUSTIVE_LIMIT` distinct sets they are drawn without repetition.

2. **Score: least k-th order statistic of one scale-free length.** Each hypothesis predicts the robot
   side as the paper's metric does (``Z B X^-1`` per station, ``X B X^-1`` per motion) and gets
   ``[theta, O_tra]`` per item from :func:`gtsam_handeye.residuals.metric_errors`, all items at once. The
   two are put in one unit by a conversion length taken from the data, ``d = O_tra + L theta`` [m], with
   ``L`` the median lever arm ``(|t_A| + |t_B|) / 2`` of the items: a rotation error ``theta`` of the
   prediction moves the far frame's origin by about ``L theta``, so the two terms are displacements of
   comparable size, and the ranking does not depend on the units or on the noise level. The members of
   the minimal set count as fitted (``d = 0``: their errors say nothing about the hypothesis). The score
   is the k-th smallest ``d``, ``k = ceil(q n)`` with ``q`` the fraction of items that are clean when the
   largest tolerated number of stations, ``floor(BREAKDOWN N)`` of N, is corrupted: ``q = c / N``
   (stations; LMedS) and ``q = c (c - 1) / (N (N - 1))`` (motions, ``c`` clean stations: a motion is clean
   only if both of its stations are; 0.235 for N = 18). This order statistic is the error of the worst
   clean item as long as the corruption stays within the breakdown, and gross outliers cannot lower it.
   Above :data:`SCORE_SUBSET` items, every hypothesis is scored on one fixed random subset of that size.

3. **Trials.** Each new best score's inlier fraction ``w`` (rule 5, on the scored items) sets the trials
   needed for ``confidence``, ``log(1 - confidence) / log(1 - w^m)``, never fewer than that number at the
   design fraction ``w = q`` (52 for AX=ZB, 122 for AX=XB from 18 stations: a hypothesis from a
   contaminated set can look consistent with all items until a clean set has been drawn, since its own
   scale is large) and never more than ``max_trials``. Deterministic for a given ``rng`` seed.

4. **Selection (MSAC with the adaptive threshold).** The best-scored hypothesis fixes the scales
   ``(s_rot, s_tra)`` (rule 5); every hypothesis is then ranked by the paper's cost with these sigmas,
   ``sum_i theta_i^2 / s_rot^2 + O_tra_i^2 / s_tra^2``, an outlier counting as ``2 * 3^2`` (the most an
   inlier can cost). The k-th order statistic finds the noise level, the truncated cost then prefers the
   hypothesis that explains the most items at that level (for AX=XB, where k can be as small as 4, a few
   mutually consistent corrupted motions could otherwise win on the order statistic alone).

5. **Inliers: robust scale, 3 sigmas.** Per error, ``s = 1.4826 median(e) sqrt(6 n / (6 n - p))`` over
   the current inliers (n of them, the minimal set left out): the median turned into an RMS-equivalent
   sigma, the quantity the paper's automatic weighting estimates as ``sigma^2 = mean(e^2)``. The factor
   :data:`RMS_PER_MEDIAN` = 1.4826 is exact for a half-normal error (a Gaussian rotation angle or
   length, as in the paper's simulation) and overestimates for 3-D Gaussian vectors (1.126 would be
   exact), so it errs towards keeping clean items. ``sqrt(6 n / (6 n - p))`` corrects the residuals of
   a fit of ``p`` parameters (12 for (X, Z), 6 for X; 0 for a minimal-set hypothesis) on 6 equations
   per item. An item is an inlier when ``theta <= 3 s_rot`` **and** ``O_tra <= 3 s_tra``
   (:data:`gtsam_handeye.conventions.OUTLIER_SIGMAS`, the rule of the result's outlier flags). From the
   k items of smallest ``d``, scale and inliers are iterated to a fixed point.

6. **Refit.** The closed form is refit on all inliers and the inliers recomputed (rule 5 with the
   refit's errors), repeated until the inlier set repeats (at most :data:`_MAX_REFITS` times), so the
   returned pose is the closed form on the returned inliers. With no outliers that is the closed form
   on all data.

Breakdown: up to half of the stations for AX=ZB. For AX=XB with consecutive pairs the clean fraction of
motions depends on where the bad stations fall (7 of 18 bad stations leave 3 to 10 of 17 motions
clean); fewer than ``k`` clean motions is beyond the breakdown. ``pairs="all"`` makes it
``c (c - 1) / (N (N - 1))`` exactly, so AX=XB then also tolerates half of the stations.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from . import initialization
from .conventions import OUTLIER_SIGMAS
from .factors import motion_pairs
from .poses import se3_inv
from .residuals import metric_errors, predict_base_T_tcp, predict_tcp_motion
from .validation import as_pose_stack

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
#: Numerical floor of the robust scales, in rad and in units of the lever arm (noise-free data).
_SCALE_FLOOR = 1e-9
#: Iterations of the scale / inlier fixed point.
_MAX_SCALE_ITERATIONS = 20
#: Refits on the inliers at most, until the inlier set repeats.
_MAX_REFITS = 5
#: A trial count larger than any cap.
_UNBOUNDED = 2**62
#: Draws per requested trial before giving up on finding non-degenerate minimal sets.
_DRAWS_PER_TRIAL = 10

_I3 = np.eye(3)

Hypothesis = tuple[np.ndarray, np.ndarray]  # (tcp_T_mounted, base_T_fixed); AX=XB: (X, identity)


@dataclass(frozen=True, eq=False)
class Consensus:
    """Result of :func:`consensus_axzb` / :func:`consensus_axxb` (compare fields with numpy).

    Attributes:
        tcp_T_mounted: (4, 4) hand-eye [m] (eye-in-hand ``tcp_T_cam``), refit on the inliers by the closed
            form (Shah for AX=ZB, Park-Martin for AX=XB).
        base_T_fixed: (4, 4) robot-world [m] (eye-in-hand ``base_T_target``). AX=ZB: from the same refit;
            AX=XB: the chordal mean over the inlier stations
            (:func:`gtsam_handeye.initialization.robot_world_from_stations`).
        inliers: (n,) bool, per station (AX=ZB) or per motion in the order of ``pairs`` (AX=XB).
        station_inliers: (N,) bool per station. AX=ZB: ``inliers``; AX=XB: the stations in at least one
            inlier motion (an outlier station spoils every motion it is part of).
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
    """One consensus problem: n items, minimal sets of m, a closed form and the per-item errors."""

    n: int
    m: int
    n_params: int
    quantile: float
    lever_arm: float
    fit: Callable[[np.ndarray], Hypothesis]
    errors: Callable[[Hypothesis, np.ndarray | None], np.ndarray]
    degenerate: Callable[[np.ndarray], bool]


# --------------------------------------------------------------------------------------------------
# Public API.


def consensus_axzb(
    base_T_tcp: np.ndarray,
    fixed_T_mounted: np.ndarray,
    *,
    rng: SeedLike = 0,
    max_trials: int = 1000,
    min_trials: int | None = None,
    confidence: float = 0.999,
) -> Consensus:
    """Hand-eye and robot-world from stations (AX=ZB) by sample consensus over minimal sets of 3 stations.

    Args:
        base_T_tcp: (N, 4, 4) robot readings ``A_i`` [m], N >= 3.
        fixed_T_mounted: (N, 4, 4) sensor poses ``B_i`` [m] (eye-in-hand ``target_T_cam = inv(cam_T_target)``,
            eye-to-hand ``cam_T_target``; see :func:`gtsam_handeye.fixed_T_mounted`).
        rng: seed or generator of the minimal sets (the default 0 makes the result reproducible).
        max_trials: hard cap on the number of minimal sets fitted.
        min_trials: fit at least this many minimal sets (fewer only if there are fewer distinct sets);
            default: the number ``confidence`` needs at the design inlier fraction (module rule 3).
        confidence: stop once an all-inlier minimal set has been drawn with this probability, in (0, 1).

    Returns:
        The :class:`Consensus`; ``inliers`` and ``station_inliers`` are per station.

    Raises:
        ValueError: bad poses or lengths, fewer than 3 stations, bad options, or no minimal set whose
            rotations are not (nearly) about one axis.
    """
    A, B = _station_stacks(base_T_tcp, fixed_T_mounted)
    if len(A) < 3:
        raise ValueError(f"a consensus needs at least 3 stations (one minimal set), got {len(A)}")
    _check_options(max_trials, min_trials, confidence)
    R_A = A[:, :3, :3]

    def fit(idx: np.ndarray) -> Hypothesis:
        return initialization.shah(A[idx], B[idx])

    def errors(hyp: Hypothesis, idx: np.ndarray | None) -> np.ndarray:
        a, b = (A, B) if idx is None else (A[idx], B[idx])
        return metric_errors(predict_base_T_tcp(hyp[0], hyp[1], b), a)

    def degenerate(idx: np.ndarray) -> bool:
        return _nearly_one_axis(R_A[idx[0]].T @ R_A[idx[1:]])

    problem = _Problem(n=len(A), m=3, n_params=12, quantile=_clean_stations(len(A)) / len(A),
                       lever_arm=_lever_arm(A, B), fit=fit, errors=errors, degenerate=degenerate)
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
    :func:`gtsam_handeye.tcp_motion` and :func:`gtsam_handeye.mounted_motion`). The robot-world pose is
    the chordal mean over the stations of the inlier motions.

    Args:
        base_T_tcp: (N, 4, 4) robot readings [m].
        fixed_T_mounted: (N, 4, 4) sensor poses [m] (eye-in-hand ``inv(cam_T_target)``; see
            :func:`gtsam_handeye.fixed_T_mounted`).
        pairs: "consecutive", "all" or a list of station pairs ``(i, j)`` (:func:`gtsam_handeye.motion_pairs`).
        rng, max_trials, min_trials, confidence: as for :func:`consensus_axzb`.

    Returns:
        The :class:`Consensus`; ``inliers`` is per motion (in the order of ``pairs``), ``station_inliers``
        per station.

    Raises:
        ValueError: bad poses, lengths or pairs, fewer than 2 motions, bad options, or no pair of motions
            whose rotation axes are not (nearly) parallel.
    """
    A_st, B_st = _station_stacks(base_T_tcp, fixed_T_mounted)
    ij = np.array(motion_pairs(len(A_st), pairs), dtype=int).reshape(-1, 2)
    if len(ij) < 2:
        raise ValueError(
            f"a consensus needs at least 2 motions (one minimal set), got {len(ij)} from {len(A_st)} stations; "
            "add stations or pass more pairs"
        )
    _check_options(max_trials, min_trials, confidence)
    A = se3_inv(A_st[ij[:, 0]]) @ A_st[ij[:, 1]]
    B = se3_inv(B_st[ij[:, 0]]) @ B_st[ij[:, 1]]
    identity = np.eye(4)

    def fit(idx: np.ndarray) -> Hypothesis:
        return initialization.park_martin(A[idx], B[idx]), identity

    def errors(hyp: Hypothesis, idx: np.ndarray | None) -> np.ndarray:
        a, b = (A, B) if idx is None else (A[idx], B[idx])
        return metric_errors(predict_tcp_motion(hyp[0], b), a)

    def degenerate(idx: np.ndarray) -> bool:
        return _nearly_one_axis(A[idx, :3, :3])

    problem = _Problem(n=len(A), m=2, n_params=6, quantile=_clean_motion_fraction(len(A_st)),
                       lever_arm=_lever_arm(A, B), fit=fit, errors=errors, degenerate=degenerate)
    hyp, inliers, scale, trials = _consensus(problem, rng, max_trials, min_trials, confidence)
    stations = np.zeros(len(A_st), dtype=bool)
    stations[ij[inliers].ravel()] = True
    base_T_fixed = initialization.robot_world_from_stations(hyp[0], A_st[stations], B_st[stations])
    return Consensus(hyp[0], base_T_fixed, inliers, stations, scale, trials)


# --------------------------------------------------------------------------------------------------
# The consensus loop, shared by both formulations.


def _consensus(
    problem: _Problem, rng: SeedLike, max_trials: int, min_trials: int | None, confidence: float
) -> tuple[Hypothesis, np.ndarray, tuple[float, float], int]:
    """Module rules 1-6: the refit hypothesis, its inliers (n,) bool, their scale (rad, m) and the trials."""
    gen = rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)
    n, m = problem.n, problem.m
    scored = np.sort(gen.choice(n, SCORE_SUBSET, replace=False)) if n > SCORE_SUBSET else None
    n_scored = n if scored is None else SCORE_SUBSET
    k_scored = _order(n_scored, problem.quantile, m)

    if min_trials is None:
        min_trials = _trials_needed(problem.quantile, m, confidence)
    hypotheses: list[tuple[Hypothesis, np.ndarray, np.ndarray]] = []  # (hypothesis, set, errors on scored)
    best_score, best_scale = np.inf, np.zeros(2)
    needed = max(1, min(min_trials, max_trials))
    trials = draws = 0
    for idx in _minimal_sets(n, m, gen):
        if trials >= needed or draws >= _DRAWS_PER_TRIAL * max_trials:
            break
        draws += 1
        if problem.degenerate(idx):
            continue
        try:
            hyp = problem.fit(idx)
        except ValueError:
            continue
        trials += 1
        e = problem.errors(hyp, scored)
        hypotheses.append((hyp, idx, e))
        fitted = _members(idx, n, scored)
        d = _distance(e, problem.lever_arm, fitted)
        score = float(np.partition(d, k_scored - 1)[k_scored - 1])
        if score < best_score:  # NaN never wins
            best_score = score
            inliers, scale = _inliers(e, _smallest(d, k_scored), 0, problem.lever_arm, m, fitted)
            best_scale = np.array(scale)
            needed = max(min_trials, _trials_needed(float(inliers.mean()), m, confidence))
            needed = min(needed, max_trials)
    if not hypotheses:
        raise ValueError(
            f"no non-degenerate minimal set of {m} among {draws} drawn: the robot's rotations are (nearly) all "
            "about one axis; add stations that rotate the tool about a different axis"
        )

    # MSAC with the scale of the LkOS winner: the paper's cost, truncated at the inlier bound.
    costs = [_msac_cost(e, best_scale, _members(idx, n, scored)) for _, idx, e in hypotheses]
    best, best_idx, _ = hypotheses[int(np.argmin(costs))]

    # The best on all items, then the closed form on its inliers until the inlier set repeats.
    e = problem.errors(best, None)
    fitted = _members(best_idx, n, None)
    d = _distance(e, problem.lever_arm, fitted)
    start = _smallest(d, _order(n, problem.quantile, m))
    inliers, scale = _inliers(e, start, 0, problem.lever_arm, m, fitted)
    hyp, seen = best, [inliers]
    no_fit = np.zeros(n, dtype=bool)
    for _ in range(_MAX_REFITS):
        try:
            hyp = problem.fit(np.flatnonzero(inliers))
        except ValueError:  # the inliers alone are degenerate: keep the previous hypothesis
            break
        e = problem.errors(hyp, None)
        inliers, scale = _inliers(e, inliers, problem.n_params, problem.lever_arm, m, no_fit)
        if any(np.array_equal(inliers, s) for s in seen):
            break
        seen.append(inliers)
    return hyp, inliers, scale, trials


def _msac_cost(e: np.ndarray, scale: np.ndarray, fitted: np.ndarray) -> float:
    """The paper's cost truncated at the inlier bound (module rule 4); the ``fitted`` minimal set costs 0."""
    cost = np.sum((e / scale) ** 2, axis=1)
    outlier = np.any(e > OUTLIER_SIGMAS * scale, axis=1)
    cost[outlier] = 2.0 * OUTLIER_SIGMAS**2
    cost[fitted] = 0.0
    return float(cost.sum())


def _minimal_sets(n: int, m: int, gen: np.random.Generator) -> Iterator[np.ndarray]:
    """Index sets (m,) of distinct items: every set once in random order when there are few, else random draws."""
    if math.comb(n, m) <= EXHAUSTIVE_LIMIT:
        combos = np.array(list(itertools.combinations(range(n), m)), dtype=int)
        yield from combos[gen.permutation(len(combos))]
        return
    while True:
        idx = gen.integers(0, n, size=m)
        if len(np.unique(idx)) == m:
            yield idx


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


def _distance(e: np.ndarray, lever_arm: float, fitted: np.ndarray) -> np.ndarray:
    """One length per item [m]: ``O_tra + L theta`` from ``e`` (n, 2) ``[theta, O_tra]``, 0 where ``fitted``."""
    d = e[:, 1] + lever_arm * e[:, 0]
    d[fitted] = 0.0
    return d


def _members(idx: np.ndarray, n: int, scored: np.ndarray | None) -> np.ndarray:
    """Mask of the minimal set ``idx`` among all n items, or among the ``scored`` ones (sorted indices)."""
    if scored is None:
        mask = np.zeros(n, dtype=bool)
        mask[idx] = True
        return mask
    return np.isin(scored, idx)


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


def _robust_scale(e: np.ndarray, n_params: int, lever_arm: float) -> np.ndarray:
    """RMS-equivalent sigmas (2,) ``[rad, m]`` of errors ``e`` (k, 2) from their medians (module rule 5)."""
    dof = 6 * len(e)
    correction = math.sqrt(dof / max(dof - n_params, 1)) if n_params else 1.0
    s = RMS_PER_MEDIAN * np.median(e, axis=0) * correction
    return np.maximum(s, _SCALE_FLOOR * np.array([1.0, lever_arm]))


def _inliers(
    e: np.ndarray, start: np.ndarray, n_params: int, lever_arm: float, m: int, fitted: np.ndarray
) -> tuple[np.ndarray, tuple[float, float]]:
    """Fixed point of (scale from the inliers, inliers within OUTLIER_SIGMAS scales), from ``start`` (n,).

    Args:
        e: (n, 2) errors ``[theta (rad), O_tra (m)]``.
        start: (n,) bool, the first inlier set.
        n_params: parameters fitted to the inliers (0 for a minimal-set hypothesis), see :func:`_robust_scale`.
        lever_arm: the conversion length [m] (only for the numerical floor of the scale).
        m: minimal set size; the iteration stops before the set shrinks below it.
        fitted: (n,) bool, the minimal set the hypothesis was fitted to: inliers, but left out of the scale.

    Returns:
        ``(inliers (n,) bool, (s_rot [rad], s_tra [m]))``.
    """

    def scale(mask: np.ndarray) -> np.ndarray:
        free = mask & ~fitted
        return _robust_scale(e[free] if free.any() else e[mask], n_params, lever_arm)

    mask, s = start, scale(start)
    for _ in range(_MAX_SCALE_ITERATIONS):
        new = np.all(e <= OUTLIER_SIGMAS * s, axis=1) | fitted
        if new.sum() < m or np.array_equal(new, mask):
            break
        mask, s = new, scale(new)
    return mask, (float(s[0]), float(s[1]))


# --------------------------------------------------------------------------------------------------
# Geometry helpers.


def _nearly_one_axis(R: np.ndarray) -> bool:
    """Whether rotations (k, 3, 3) are (nearly) about one axis: sigma_min / sigma_max of stacked ``R - I``."""
    s = np.linalg.svd((R - _I3).reshape(-1, 3), compute_uv=False)
    return bool(s[2] < math.sin(MIN_AXIS_SPREAD_RAD / 2.0) * s[0])


def _lever_arm(A: np.ndarray, B: np.ndarray) -> float:
    """Conversion length L [m]: the median of ``(|t_A| + |t_B|) / 2`` over the items (1 m if all are 0)."""
    L = float(np.median(0.5 * (np.linalg.norm(A[:, :3, 3], axis=1) + np.linalg.norm(B[:, :3, 3], axis=1))))
    return L if L > 0.0 else 1.0


def _station_stacks(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Checked (N, 4, 4) copies of both stacks, of equal length."""
    A = as_pose_stack(base_T_tcp, "base_T_tcp")
    B = as_pose_stack(fixed_T_mounted, "fixed_T_mounted")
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


