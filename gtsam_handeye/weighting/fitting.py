"""Fitting the Gaussian noise models: one model, the choice between models, and the robust pipeline.

Frames: see docs/frames.md. :func:`fit` solves one calibration graph with a
:class:`~gtsam_handeye.weighting.components.VarianceComponents` weighting; :func:`fit_auto` also tries the richer
models (the tool's axis, the camera's errors about its optical axis or about the target's origin, then per-axis
errors of every sensor) and keeps the one with the lowest
Bayesian information criterion; :func:`fit_robust` is
``robust="auto"``:

0. the plain fit on all stations is screened: no station's squared Mahalanobis distance above the
   outlier bound (more than the clean rate allows) and their lower quartile not below half of what the
   fit's redundancy predicts (outliers inflate the fitted variances: masking);
1. a sample consensus over minimal station (motion) sets (:mod:`gtsam_handeye.start.consensus`) gives a start
   that survives up to half the data being gross outliers, and a first inlier set;
2. the Gaussian model is fitted on the inliers, every station's squared Mahalanobis distance
   ``d_i^2 = r_i^T inv(S_i) r_i`` is evaluated with its predictive covariance ``S_i`` (the fitted noise
   and the fitted variables' uncertainty), and the inliers become the stations within the F bound of the
   fit's degrees of freedom (:mod:`gtsam_handeye.weighting.rejection`; chi2_6(0.999),
   :data:`~gtsam_handeye.conventions.OUTLIER_CHI2`, on many stations): an
   M-estimator with a hard-redescending weight whose scale (the variance components) is re-estimated
   from the inliers, repeated until the inlier set repeats;
3. the final fit is the maximum-likelihood solve on the inliers (with the model choice of ``noise``).

When the screen passes and the consensus keeps every station, the result is the plain fit on all
stations: clean data lose nothing. (The screen alone is not enough: outliers can pull the plain fit so
far that its own residuals do not show them.)
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import gtsam
import numpy as np

from gtsam_handeye.conventions import OUTLIER_CHI2
from gtsam_handeye.factors.callback import read_variables
from gtsam_handeye.factors.motion_terms import MotionTerm
from gtsam_handeye.factors.terms import HandEyeTerm, StationTerm
from gtsam_handeye.geometry.poses import to_pose3
from gtsam_handeye.start import consensus
from gtsam_handeye.weighting import camera_maps, camera_planar, rejection, variance
from gtsam_handeye.weighting.camera_maps import STATION_ONLY_GROUPS, TARGET_GROUPS
from gtsam_handeye.weighting.components import VarianceComponents
from gtsam_handeye.weighting.screens import (
    PRESCREEN_MARGIN,
    SCREEN_INNER,
    bic,
    screen_allowance,
    screen_model,
    shape_parameters,
)

if TYPE_CHECKING:  # the pipeline's options: read here, built and checked by the pipeline's front doors
    from gtsam_handeye.pipeline.options import CalibrationOptions

#: The per-axis model is screened on at most this many stations (evenly spread over the data).
SCREEN_SUBSET = 1000
#: A model that contains others is screened only when one of them passed its screen (forward selection:
#: "axial" is "tool" and "camera" together, and "anisotropic" contains both; an error along one axis alone
#: shows in the axial model of its sensor, half of it in the component of the two axes).
#: "sight" (the camera's errors about the line of sight to the target) refines "target" (about the target's
#: origin, isotropic) and is screened only when that passed.
#: "planar" (the PnP covariance of a planar target predicted at each station's pose) likewise refines "target".
SCREEN_AFTER: dict[str, tuple[str, ...]] = {"sight": ("target",), "planar": ("target",), "axial": ("tool", "camera"),
                                           "anisotropic": ("tool", "camera")}
#: The camera models' screens get :func:`~gtsam_handeye.weighting.screens.screen_allowance` on at most this
#: many stations (motions), where the poses held in the screen are uncertain enough to make it a loose bound
#: (measured on 10-30 stations). On more, the allowance (growing with log(rows)) let `target` and `sight` be
#: fitted on isotropic data: 10,000 stations took 2.3 s instead of 0.5 s, for the same model kept.
ALLOWANCE_MAX_STATIONS = 100
#: The margin of models with one component more than the isotropic model ("target": the camera's rotation
#: about the target's origin), whose quadratic prediction is close to the screen's end (measured on the paper's
#: noise #1, OpenCV's protocol and PnP with robot noise, 15 data sets each: every model that passed had a
#: prediction below the isotropic BIC - 2.4 and ended within 0.6 of it; a prediction above + 1 ended above it).
#: With 8 it would never stop: its BIC penalty is log(6 n) ~ 4.7.
PRESCREEN_MARGINS: dict[str, float] = {"target": 1.0}
#: Every camera group (the caller's per-station camera covariances replace them all).
CAMERA_GROUPS = ("camera", *TARGET_GROUPS)
#: A richer model is tried only when its components have at least this many residual degrees of freedom
#: each (:func:`supported`). On a real set of 7 stations (30 of them) "target" (4 components) was kept with
#: a 1-sigma 2.5x smaller than its leave-one-out spread, and "sight" (7) in 5 of its 6-station subsets,
#: each 3-4x too confident. On OpenCV's eye-to-hand protocol (10 stations, robot and camera noise) "tool"
#: (5 components, 9.6 each) was kept in 5 of 100 tests by chance, each time with a robot-world rotation error
#: 1.2-1.8x the isotropic model's (base_T_cam 1.054x the oracle, 1.036x without). With 10 per component
#: "target" needs 9 stations, "tool" 11, "camera" and "sight" 14, "axial" 17, "anisotropic" 32.
MIN_ROWS_PER_COMPONENT = 10
#: The chance of a clean station to exceed :data:`~gtsam_handeye.conventions.OUTLIER_CHI2`.
OUTLIER_RATE = 0.001
#: Rounds of the inlier / fit fixed point of the robust pipeline.
MAX_ROBUST_ROUNDS = 6
#: Lower quartile of chi-square with 6 degrees of freedom: that of d_i^2 under a correct model (before
#: the redundancy of the fit is removed).
CHI2_6_QUARTILE = 3.4546013089
#: The screen calls for the consensus when the lower quartile of d_i^2 is below this fraction of its
#: expected value (on clean data of 18 stations that happens about 5 % of the time, and the consensus
#: then finds the same stations).
MASKING_RATIO = 0.5


@dataclass
class Fit:
    """One fitted calibration graph.

    Attributes:
        weighting: the fitted weighting (its variance components, history, factors).
        graph: the graph holding its factors.
        values: the solution.
        model: the noise model's name.
        selection: BIC per candidate model when a choice was made.
        inliers: (n,) bool per station or motion of the full data: used in the fit.
    """

    weighting: VarianceComponents
    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    model: str
    selection: dict[str, float] = field(default_factory=dict)
    inliers: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))


def groups_of(model: str, options: CalibrationOptions) -> tuple[variance.NoiseGroup, ...]:
    """The noise groups of ``model``, with a given-covariance camera group when the caller has them."""
    groups = variance.MODELS[model]
    if options.camera_covariances is not None:  # the caller's covariances stand for every camera group
        groups = tuple(g for g in groups if g.name not in CAMERA_GROUPS) + (variance.NoiseGroup("camera", "given"),)
    return groups


def applicable(model: str, term: HandEyeTerm) -> bool:
    """Whether ``term`` has the maps of every group of ``model`` (the target-frame camera groups need each
    station's pose of the target: station terms only, not motions)."""
    needs_stations = any(g.name in STATION_ONLY_GROUPS for g in variance.MODELS[model])
    return not needs_stations or not isinstance(term, MotionTerm)


def supported(groups: tuple[variance.NoiseGroup, ...], term: HandEyeTerm) -> bool:
    """Whether ``term``'s stations leave every component of ``groups`` :data:`MIN_ROWS_PER_COMPONENT`
    residual degrees of freedom: ``6 n - p >= MIN_ROWS_PER_COMPONENT * K`` (n stations or motions, p fitted
    coordinates, K components)."""
    rows = 6 * term.size - sum(term.key_dims)
    return rows >= MIN_ROWS_PER_COMPONENT * (len(variance.component_labels(groups)) + shape_parameters(groups))


def _cam_T_target(term: HandEyeTerm, values: gtsam.Values, options: CalibrationOptions) -> np.ndarray:
    """The stations' cam_T_target (n, 4, 4) [m] at ``values`` (a scale key's)."""
    poses = dict(zip(term.keys, read_variables(values, term.keys, term.key_dims)))
    return camera_maps.cam_T_target(variance.sensor_poses(term, poses), options.camera_frame)


def _shaped(term: HandEyeTerm, groups: tuple[variance.NoiseGroup, ...], values: gtsam.Values,
            options: CalibrationOptions, known: dict[str, float]) -> tuple[variance.NoiseGroup, ...] | None:
    """``groups`` with a planar camera's target size chosen at the best fit so far (:func:`with_shape`; groups
    without one unchanged), or None where the planar model does not apply (a target behind a camera)."""
    if not needs_shape(groups):
        return groups
    if not camera_planar.in_front(_cam_T_target(term, values, options)):
        return None
    return with_shape(term, groups, values, options, known)


def needs_shape(groups: tuple[variance.NoiseGroup, ...]) -> bool:
    """Whether ``groups`` hold a planar camera group whose target size is still to be chosen."""
    return any(g.name == "camera_planar" and g.shape is None for g in groups)


def with_shape(term: HandEyeTerm, groups: tuple[variance.NoiseGroup, ...], values: gtsam.Values,
               options: CalibrationOptions, known: dict[str, float] | None = None) -> tuple[variance.NoiseGroup, ...]:
    """``groups`` with the planar camera group's half-sizes chosen at the poses ``values`` held
    (:func:`gtsam_handeye.weighting.camera_planar.choose_shape`: each candidate's components screened for
    :data:`~gtsam_handeye.weighting.screens.SCREEN_INNER` iterations, its log-likelihood compared);
    ``known``: sigmas to start from."""
    terms, covs = _split(term, options)
    cam = _cam_T_target(term, values, options)

    def shaped(shape: tuple[float, float]) -> tuple[variance.NoiseGroup, ...]:
        return tuple(variance.NoiseGroup(g.name, g.structure, shape) if g.name == "camera_planar" else g
                     for g in groups)

    def score(shape: tuple[float, float]) -> float:
        candidate = shaped(shape)
        screen = VarianceComponents(terms, groups=candidate, camera_frame=options.camera_frame, robust=options.kernel,
                                    camera_covariances=covs, variances=variance.refine(known or {}, candidate))
        screen.reestimate(values, inner=SCREEN_INNER, whiten=False)
        return screen.log_likelihood(values)

    return shaped(camera_planar.choose_shape(score, cam))


def _split(term: HandEyeTerm, options: CalibrationOptions) -> tuple[list[HandEyeTerm], list[np.ndarray | None]]:
    """The terms of one fit (one batched term, or one per station with a robust kernel) and their camera
    covariances."""
    cov = options.camera_covariances
    if options.kernel is None:
        return [term], [cov]
    parts = term.split()
    return list(parts), [None if cov is None else cov[k : k + 1] for k in range(len(parts))]


def fit(term: HandEyeTerm, model: str, initial: gtsam.Values, options: CalibrationOptions,
        start: np.ndarray | None = None, groups: tuple[variance.NoiseGroup, ...] | None = None) -> Fit:
    """Fit the Gaussian ``model`` to ``term`` (all its stations) from ``initial``.

    Args:
        term: the stations or motions, ``metric="gaussian"``.
        model: a name of :data:`gtsam_handeye.weighting.variance.MODELS`.
        initial: start values of the term's keys.
        options: the calibration's shared options.
        start: optional start values of the variance components.
        groups: the model's groups when the caller has chosen them (a planar camera's target size); else
            those of ``model``, a planar camera's target size chosen at the isotropic fit's solution.
    """
    if not applicable(model, term):
        raise ValueError(f"noise={model!r} models the camera's errors about the target with each station's pose of "
                         f"the target, which {type(term).__name__} does not have: use the stations (AX=ZB) or "
                         "noise='camera'")
    groups = groups or groups_of(model, options)
    if options.sigmas is not None or not any(g.name == "camera_planar" for g in groups):
        return _fit_groups(term, model, groups, initial, options, start)
    if needs_shape(groups):  # the target's size chosen at the isotropic fit's solution
        simple = fit(term, "isotropic", initial, options)
        initial, start = simple.values, None
        groups = with_shape(term, groups, initial, options, simple.weighting.sigmas_by_component)
    first = _fit_groups(term, model, groups, initial, options, start)
    # Once more at the planar fit's own solution (closer to the truth than the start's poses).
    unshaped = tuple(variance.NoiseGroup(g.name, g.structure) for g in groups)
    again = with_shape(term, unshaped, first.values, options, first.weighting.sigmas_by_component)
    if again == groups:
        return first
    return _fit_groups(term, model, again, first.values, options, first.weighting.variances)


def _fit_groups(term: HandEyeTerm, model: str, groups: tuple[variance.NoiseGroup, ...], initial: gtsam.Values,
                options: CalibrationOptions, start: np.ndarray | None) -> Fit:
    """:func:`fit` with the groups given."""
    fixed = None
    if options.sigmas is not None:  # theta's and O_tra's sigmas spread over the three axes, tcp frame
        groups = (variance.NoiseGroup("robot_tcp"),)
        fixed = np.array([options.sigmas[0] ** 2 / 3.0, options.sigmas[1] ** 2 / 3.0])
    terms, covs = _split(term, options)
    weighting = VarianceComponents(terms, groups=groups, camera_frame=options.camera_frame, robust=options.kernel,
                                   variances=fixed if fixed is not None else start, fixed=fixed is not None,
                                   camera_covariances=covs)
    graph = gtsam.NonlinearFactorGraph()  # optimize() places the factors, with the first weights from initial
    values = weighting.optimize(graph, initial, max_rounds=options.max_rounds, progress=options.progress)
    return Fit(weighting, graph, values, model, {}, np.ones(term.size, dtype=bool))


def fit_auto(term: HandEyeTerm, initial: gtsam.Values, options: CalibrationOptions,
             start: np.ndarray | None = None, simple: Fit | None = None) -> Fit:
    """The model of :data:`gtsam_handeye.weighting.variance.MODELS` with the lowest BIC, the isotropic one first.

    The rule: every richer model (but see :data:`SCREEN_AFTER`) is screened at the isotropic solution
    (its components estimated with the poses held, from the isotropic fit; on :data:`SCREEN_SUBSET`
    stations at most) and fitted only when its screened BIC is below the isotropic model's (the re-solve
    can only lower it); a screen whose first iteration predicts a BIC far above the isotropic one stops
    there (:func:`~gtsam_handeye.weighting.screens.screen_model`). Of the fitted models the one with the lowest BIC
    ``-2 log L + k log(6 n)`` is kept. ``selection`` holds each model's BIC on all stations (the screen's
    upper bound for a model that was not fitted; absent when the screen used a subset). ``start``:
    optional start values of the isotropic model's components; ``simple``: the isotropic model's fit of
    ``term`` from ``initial`` (and ``start``), when the caller has it already.
    """
    simple = simple or fit(term, "isotropic", initial, options, start=start)
    if options.sigmas is not None:
        return simple
    bic_simple = bic(simple.weighting, simple.values)
    selection = {"isotropic": bic_simple}
    # The screen: on all stations, or on an evenly spread subset of SCREEN_SUBSET of them (the models'
    # BIC on that subset: which model the data support shows long before every station is used).
    sub = None if term.size <= SCREEN_SUBSET else np.linspace(0, term.size - 1, SCREEN_SUBSET).astype(int)
    mask = np.zeros(term.size, dtype=bool)
    if sub is not None:
        mask[sub] = True
    screen_term = term if sub is None else term.select(mask)
    sub_options = options if sub is None else _with_covariance(options, mask)
    terms, covs = _split(screen_term, sub_options)
    bic_base = bic_simple  # the isotropic model's BIC on the screened stations: on all, the fit's own
    if sub is not None:
        base = VarianceComponents(terms, groups=simple.weighting.groups, camera_frame=options.camera_frame,
                                  variances=simple.weighting.variances, fixed=True, camera_covariances=covs)
        base.set_point(simple.values)
        bic_base = bic(base, simple.values)
    best, best_bic, tried = simple, bic_simple, [groups_of("isotropic", options)]
    known = dict(simple.weighting.sigmas_by_component)
    passed: set[str] = set()
    for model in variance.MODELS:
        groups = groups_of(model, options)
        if groups in tried:  # e.g. "camera" with the caller's camera covariances is the isotropic model
            continue
        if model in SCREEN_AFTER and not passed.intersection(SCREEN_AFTER[model]):
            continue
        if not applicable(model, term) or not supported(groups, term):
            continue
        tried.append(groups)
        shaped = _shaped(screen_term, groups, best.values, sub_options, known)  # a planar camera's target size
        if shaped is None:
            continue
        groups = shaped
        screen = VarianceComponents(terms, groups=groups, camera_frame=options.camera_frame, robust=options.kernel,
                                    camera_covariances=covs,
                                    variances=variance.refine(known, groups))
        allowance = (screen_allowance(len(screen.labels) - len(simple.weighting.labels), sum(t.rows for t in terms))
                     if term.size <= ALLOWANCE_MAX_STATIONS and any(g.name in CAMERA_GROUPS for g in groups) else 0.0)
        screened, complete = screen_model(screen, simple.values, bic_base,
                                          PRESCREEN_MARGINS.get(model, PRESCREEN_MARGIN) + allowance)
        if sub is None:
            selection[model] = screened  # an upper bound: the poses held
        if not complete or screened >= bic_base + allowance:  # (not complete: far from winning after its first step)
            continue
        passed.add(model)
        # Warm starts for the richer models that follow: of a screen that passed only, so that stopping a
        # screen early (a model that would not pass) changes nothing after it.
        known = {**known, **screen.sigmas_by_component}
        rich = fit(term, model, simple.values, options, start=screen.variances, groups=groups)
        selection[model] = bic(rich.weighting, rich.values)
        if selection[model] < best_bic:
            best, best_bic = rich, selection[model]
    best.selection = selection
    return best


def mahalanobis(term: HandEyeTerm, fitted: Fit, options: CalibrationOptions) -> np.ndarray:
    """``d_i^2`` (n,) of every station of ``term`` with ``fitted``'s covariances at its solution."""
    check = VarianceComponents([term], groups=fitted.weighting.groups, camera_frame=options.camera_frame,
                               variances=fitted.weighting.variances, fixed=True,
                               camera_covariances=[options.camera_covariances])
    check.set_point(fitted.values)
    return check.mahalanobis(fitted.values)


def kept(term: HandEyeTerm, fitted: Fit, options: CalibrationOptions, inliers: np.ndarray) -> np.ndarray:
    """(n,) bool: the stations of ``term`` within the outlier bound of a fit on ``inliers`` (n,) bool.

    Each station's predictive distance against the F bound of the fit's degrees of freedom
    (:mod:`gtsam_handeye.weighting.rejection`): a station left out is predicted with the fitted variables'
    uncertainty, and variances estimated from few stations widen the bound.
    """
    check = VarianceComponents([term], groups=fitted.weighting.groups, camera_frame=options.camera_frame,
                               variances=fitted.weighting.variances, fixed=True,
                               camera_covariances=[options.camera_covariances])
    check.set_point(fitted.values)
    r, cov, J = check.station_moments(fitted.values)
    n, p = int(inliers.sum()), J.shape[2]
    bound = rejection.outlier_bound(n, p, len(fitted.weighting.labels))
    if 6 * n > rejection.PLAIN_SHARE * p:  # the fitted variables' share of a station's spread is negligible
        return check.mahalanobis(fitted.values) <= bound
    C = np.linalg.pinv(fitted.weighting.information(fitted.values), hermitian=True)
    return rejection.predictive_distances(r, cov, J, C, inliers) <= bound


def fit_robust(term: HandEyeTerm, initial: gtsam.Values, options: CalibrationOptions, fixed_T_mounted: np.ndarray,
               base_T_tcp: np.ndarray, pairs: list[tuple[int, int]], plain: Fit | None = None,
               shah: tuple[np.ndarray, np.ndarray] | None = None) -> Fit:
    """``robust="auto"``: consensus start, hard-redescending M-estimation, ML on the inliers (module doc).

    Args:
        term: all stations (or motions), ``metric="gaussian"``, on the keys ``options.keys``.
        initial: the closed-form start, for the plain fit that is screened first.
        options: the calibration's options (``noise``: "auto" or a model name; no robust kernel: the
            pipeline rejects instead of down-weighting).
        fixed_T_mounted: (N, 4, 4) sensor poses; base_T_tcp: (N, 4, 4) robot readings.
        pairs: the motions' station pairs (AX=XB), empty for stations.
        plain: the plain fit of every station from ``initial`` (:func:`solve_plain`) if the caller has it.
        shah: Shah's closed form on every station (AX=ZB) if the caller has it (the consensus's refit on all).
    """
    plain = plain or solve_plain(term, initial, options)
    d2 = plain.weighting.mahalanobis(plain.values)
    redundancy = 1.0 - 12.0 / max(len(d2) * 6.0, 13.0)  # the fitted hand-eye and robot-world's share
    masked = np.quantile(d2, 0.25) < MASKING_RATIO * CHI2_6_QUARTILE * redundancy
    exceed = d2 > OUTLIER_CHI2
    # 0.1 % of clean stations exceed the bound: allow that many (and three binomial standard deviations).
    sane = not masked and exceed.sum() <= OUTLIER_RATE * len(d2) + 3.0 * np.sqrt(OUTLIER_RATE * len(d2))
    # The consensus runs in every case: outliers can pull the plain fit and inflate its variances so that
    # no statistic of its own residuals shows them (measured: 2 of 40 data sets with 20 % gross errors).
    # (AX=ZB: its search is skipped when its own screen, which that fit does not enter, shows no outlier.)
    values, inliers = _consensus(term, options, (fixed_T_mounted, base_T_tcp), pairs, shah)
    same = plain.model == ("isotropic" if options.noise == "auto" else options.noise)
    start = plain.weighting.variances if same else None
    if inliers.all():
        return plain if sane else _reject(term, plain.values, options, ~exceed, start)
    return _reject(term, values, options, inliers, start)


def _consensus(term: HandEyeTerm, options: CalibrationOptions, stations: tuple[np.ndarray, np.ndarray],
               pairs: list[tuple[int, int]], shah: tuple[np.ndarray, np.ndarray] | None,
               ) -> tuple[gtsam.Values, np.ndarray]:
    """The sample consensus's start values and inliers (n,) bool of the stations (motions) of ``term``.

    ``stations``: ``(fixed_T_mounted, base_T_tcp)``, (N, 4, 4) each; ``shah``: as :func:`fit_robust`.
    """
    fixed_T_mounted, base_T_tcp = stations
    if isinstance(term, StationTerm):
        found = consensus.consensus_axzb(base_T_tcp, fixed_T_mounted, closed_form=shah, screen=True)
    elif isinstance(term, MotionTerm):
        found = consensus.consensus_axxb(base_T_tcp, fixed_T_mounted, pairs)
    else:
        raise TypeError(f"the robust pipeline takes station or motion terms, not {type(term).__name__}")
    values = gtsam.Values()
    values.insert(options.keys.hand_eye, to_pose3(found.tcp_T_mounted))
    if isinstance(term, StationTerm):
        values.insert(options.keys.robot_world, to_pose3(found.base_T_fixed))
    return values, np.asarray(found.inliers, dtype=bool)


def _reject(term: HandEyeTerm, values: gtsam.Values, options: CalibrationOptions, inliers: np.ndarray,
            start: np.ndarray | None) -> Fit:
    """Fit on the inliers, re-test every station at chi2_6(0.999), until the inlier set repeats (up to
    :data:`OUTLIER_RATE` of the stations: on 10,000 stations the last few of 200 outliers would take a
    fit each); the ML fit last."""
    for _ in range(MAX_ROBUST_ROUNDS):
        # Two solves per round suffice: each round starts from the last one's poses and components.
        quick = _with_covariance(options, inliers).replaced(max_rounds=2, progress=None)
        model = "isotropic" if options.noise == "auto" else options.noise
        fitted = fit(term.select(inliers), model, values, quick, start=start)
        values, start = fitted.values, fitted.weighting.variances
        new = kept(term, fitted, options, inliers)
        # Settled when at most the clean stations' share of exceedances changed side (0 on few stations).
        settled = np.count_nonzero(new != inliers) <= int(OUTLIER_RATE * len(new))
        if new.sum() < 3:
            break
        inliers = new
        if settled:
            break
    if inliers.all():
        final = solve_plain(term, values, options, start)
    else:
        final = solve_plain(term.select(inliers), values, _with_covariance(options, inliers), start)
    final.inliers = inliers
    return final


def solve_plain(term: HandEyeTerm, initial: gtsam.Values, options: CalibrationOptions,
                start: np.ndarray | None = None) -> Fit:
    """The fit of ``options.noise`` ("auto": with the model choice); ``start``: components of the isotropic
    model ("auto") or of ``options.noise`` to start from."""
    if options.noise == "auto":
        return fit_auto(term, initial, options, start)
    return fit(term, options.noise, initial, options, start=start)


def _with_covariance(options: CalibrationOptions, inliers: np.ndarray) -> CalibrationOptions:
    """``options`` with the camera covariances of the inliers only."""
    if options.camera_covariances is None:
        return options
    return options.replaced(camera_covariances=options.camera_covariances[inliers])
