"""Consensus starting values under gross outliers and planar-target flips (gtsam_handeye.start.consensus).

Data: the paper's simulated set-up (18 stations, noise model #1: 0.15 deg / 0.35 mm per frame), both
set-ups. Corruption: a fraction of the stations gets a gross random pose on the robot or on the camera
side, or (flips) the camera's view of the planar target mirrored about the line of sight. For AX=XB with
consecutive motions an outlier station spoils both of its motions, so the truth there is per motion.

Margins, stated once: "within the noise" means a hand-eye error below 0.5 deg and 5 mm (the clean closed
form's errors on these data are up to ~0.3 deg and ~4 mm), and at most 1.5x the error of the same
closed form fitted to the truly clean items only (the oracle). Flagging: recall >= 0.9 and false-positive
rate <= 10 %, both pooled over the seeds of a case.
"""

from __future__ import annotations

import time

import numpy as np
import pytest

import gtsam_handeye as ghe
from gtsam_handeye.geometry.poses import pose_difference, random_rotation, se3, se3_inv, so3_exp, so3_log
from gtsam_handeye.geometry.residuals import metric_errors, predict_base_T_tcp, predict_tcp_motion
from gtsam_handeye.paper import simulation as sim
from gtsam_handeye.start import consensus, initialization, initialization_batch, motion_invariants
from gtsam_handeye.start.consensus import Consensus, consensus_axxb, consensus_axzb
from helpers import Data, make_data

SEEDS = range(5)
MAX_ROT_RAD = np.deg2rad(0.5)
MAX_TRA_M = 5e-3
ORACLE_RATIO = 1.5
MIN_RECALL = 0.9
MAX_FALSE_POSITIVE_RATE = 0.10


# --------------------------------------------------------------------------------------------------
# Corrupted data.


def random_pose(rng: np.random.Generator, half_width_m: float) -> np.ndarray:
    """A gross outlier: Haar-random rotation, translation uniform in a cube of the given half width [m]."""
    return se3(random_rotation(rng), rng.uniform(-half_width_m, half_width_m, 3))


def flip(cam_T_target: np.ndarray) -> np.ndarray:
    """The planar-target ambiguity of PnP: the target normal mirrored about the line of sight.

    The target keeps its position ``t`` in the camera; its rotation gets the smallest rotation that takes
    the normal ``n`` (target z) to ``n' = 2 (n . v) v - n``, ``v = t / |t|``, so that it is seen at the
    same angle from the other side of the line of sight.
    """
    R, t = cam_T_target[:3, :3], cam_T_target[:3, 3]
    v = t / np.linalg.norm(t)
    n = R[:, 2]
    n_flipped = 2.0 * (n @ v) * v - n
    axis = np.cross(n, n_flipped)
    angle = np.arctan2(np.linalg.norm(axis), n @ n_flipped)
    return se3(so3_exp(angle * axis / np.linalg.norm(axis)) @ R, t)


def view_angle(cam_T_target: np.ndarray) -> np.ndarray:
    """Angle [rad] (N,) between the line of sight and the target normal per station."""
    v = cam_T_target[:, :3, 3] / np.linalg.norm(cam_T_target[:, :3, 3], axis=1, keepdims=True)
    return np.arccos(np.abs(np.sum(cam_T_target[:, :3, 2] * v, axis=1)))


def corrupt(data: Data, fraction: float, seed: int, kind: str = "gross") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(base_T_tcp, cam_T_target, bad)``: ``round(fraction N)`` stations corrupted, ``bad`` (N,) marks them.

    "gross": each bad station's robot pose or camera pose (equally likely) is replaced by a random pose.
    "flip": the camera poses of bad stations are flipped (:func:`flip`), chosen among the stations seen
    more than 10 deg off the normal (seen head-on, a flip changes nothing).
    """
    rng = np.random.default_rng(seed)
    base_T_tcp, cam_T_target = data.base_T_tcp.copy(), data.cam_T_target.copy()
    n = len(base_T_tcp)
    count = round(fraction * n)
    if kind == "flip":
        candidates = np.flatnonzero(view_angle(cam_T_target) > np.deg2rad(10.0))
        bad_idx = rng.choice(candidates, count, replace=False)
        for i in bad_idx:
            cam_T_target[i] = flip(cam_T_target[i])
    else:
        bad_idx = rng.choice(n, count, replace=False)
        for i in bad_idx:
            if rng.random() < 0.5:
                base_T_tcp[i] = random_pose(rng, 0.8)
            else:
                cam_T_target[i] = random_pose(rng, 0.5)
    bad = np.zeros(n, dtype=bool)
    bad[bad_idx] = True
    return base_T_tcp, cam_T_target, bad


def run(formulation: str, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray, **kwargs) -> Consensus:
    if formulation == "AX=ZB":
        return consensus_axzb(base_T_tcp, fixed_T_mounted, **kwargs)
    return consensus_axxb(base_T_tcp, fixed_T_mounted, **kwargs)


def consecutive_motions(base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return se3_inv(base_T_tcp[:-1]) @ base_T_tcp[1:], se3_inv(fixed_T_mounted[:-1]) @ fixed_T_mounted[1:]


def oracle(formulation: str, base_T_tcp: np.ndarray, fixed_T_mounted: np.ndarray, clean: np.ndarray) -> np.ndarray:
    """The closed form (Shah / Park-Martin) on the truly clean stations / motions only: tcp_T_mounted."""
    if formulation == "AX=ZB":
        return initialization.shah(base_T_tcp[clean], fixed_T_mounted[clean])[0]
    A, B = consecutive_motions(base_T_tcp, fixed_T_mounted)
    return initialization.park_martin(A[clean], B[clean])


# --------------------------------------------------------------------------------------------------
# Accuracy and flagging.


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_without_outliers_every_item_is_an_inlier_and_the_fit_is_the_closed_form(
    formulation: str, setup_name: str
) -> None:
    for seed in SEEDS:
        data = make_data(setup_name, seed, 1)
        B = ghe.fixed_T_mounted(data.cam_T_target, setup_name)
        c = run(formulation, data.base_T_tcp, B)
        assert c.inliers.all() and c.station_inliers.all()
        if formulation == "AX=ZB":
            X, Z = initialization.shah(data.base_T_tcp, B)
            np.testing.assert_allclose(c.base_T_fixed, Z, atol=1e-9)
        else:
            X = initialization.park_martin(*consecutive_motions(data.base_T_tcp, B))
        np.testing.assert_allclose(c.tcp_T_mounted, X, atol=1e-9)


@pytest.mark.parametrize(("kind", "fraction"), [("gross", 0.2), ("gross", 0.4), ("flip", 0.3)])
@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_recovers_the_truth_and_flags_the_corrupted_items(
    formulation: str, kind: str, fraction: float, setup_name: str
) -> None:
    flagged = corrupted = false_positives = clean_total = 0
    for seed in SEEDS:
        data = make_data(setup_name, seed, 1)
        base_T_tcp, cam_T_target, bad_stations = corrupt(data, fraction, 100 + seed, kind)
        B = ghe.fixed_T_mounted(cam_T_target, setup_name)
        bad = bad_stations if formulation == "AX=ZB" else bad_stations[:-1] | bad_stations[1:]
        assert (~bad).sum() >= 4  # within the breakdown of these seeds (AX=XB: k = 4 of 17 motions)
        c = run(formulation, base_T_tcp, B)

        rot, tra = pose_difference(c.tcp_T_mounted, data.hand_eye)
        rot_oracle, tra_oracle = pose_difference(oracle(formulation, base_T_tcp, B, ~bad), data.hand_eye)
        assert rot < MAX_ROT_RAD and tra < MAX_TRA_M, (seed, np.rad2deg(rot), tra)
        assert rot <= ORACLE_RATIO * rot_oracle + 1e-9 and tra <= ORACLE_RATIO * tra_oracle + 1e-9, seed
        rot_z, tra_z = pose_difference(c.base_T_fixed, data.robot_world)
        assert rot_z < 2 * MAX_ROT_RAD and tra_z < 2 * MAX_TRA_M, (seed, np.rad2deg(rot_z), tra_z)
        assert not c.station_inliers[bad_stations].any(), seed  # every corrupted station is dropped

        flagged += int((~c.inliers & bad).sum())
        corrupted += int(bad.sum())
        false_positives += int((~c.inliers & ~bad).sum())
        clean_total += int((~bad).sum())
    assert flagged / corrupted >= MIN_RECALL
    assert false_positives / clean_total <= MAX_FALSE_POSITIVE_RATE


def test_flip_mirrors_the_normal_about_the_line_of_sight() -> None:
    data = make_data("eye_in_hand", 0, 0)
    i = int(np.argmax(view_angle(data.cam_T_target)))
    T, F = data.cam_T_target[i], flip(data.cam_T_target[i])
    v = T[:3, 3] / np.linalg.norm(T[:3, 3])
    np.testing.assert_allclose(F[:3, 3], T[:3, 3])
    np.testing.assert_allclose(F[:3, 2], 2 * (T[:3, 2] @ v) * v - T[:3, 2], atol=1e-12)
    assert view_angle(F[None])[0] == pytest.approx(view_angle(T[None])[0])
    assert np.rad2deg(view_angle(T[None])[0]) > 40  # a gross rotation error: twice the view angle


def test_scale_is_the_rms_error_of_the_clean_fit() -> None:
    """The robust scale estimates sqrt(mean(e^2)) of the closed form's errors, the paper's sigma (within 2x)."""
    for seed in SEEDS:
        data = make_data("eye_in_hand", seed, 1)
        base_T_tcp, cam_T_target, bad = corrupt(data, 0.3, 200 + seed)
        B = ghe.fixed_T_mounted(cam_T_target, "eye_in_hand")
        c = consensus_axzb(base_T_tcp, B)
        X, Z = initialization.shah(base_T_tcp[~bad], B[~bad])
        rms = np.sqrt(np.mean(metric_errors(predict_base_T_tcp(X, Z, B[~bad]), base_T_tcp[~bad]) ** 2, axis=0))
        ratio = np.array(c.scale) / rms
        assert np.all((ratio > 0.5) & (ratio < 2.0)), (seed, ratio)


def test_axxb_with_all_pairs_tolerates_half_of_the_stations() -> None:
    """Half the stations bad: 36 of 153 motions clean, exactly the design fraction of all pairs."""
    data = make_data("eye_in_hand", 1, 1)
    base_T_tcp, cam_T_target, bad = corrupt(data, 0.5, 7)
    B = ghe.fixed_T_mounted(cam_T_target, "eye_in_hand")
    c = consensus_axxb(base_T_tcp, B, pairs="all")
    rot, tra = pose_difference(c.tcp_T_mounted, data.hand_eye)
    assert rot < MAX_ROT_RAD and tra < MAX_TRA_M
    np.testing.assert_array_equal(c.station_inliers, ~bad)


def test_axzb_tolerates_half_of_the_stations() -> None:
    data = make_data("eye_in_hand", 3, 1)
    base_T_tcp, cam_T_target, bad = corrupt(data, 0.5, 8)
    c = consensus_axzb(base_T_tcp, ghe.fixed_T_mounted(cam_T_target, "eye_in_hand"))
    rot, tra = pose_difference(c.tcp_T_mounted, data.hand_eye)
    assert rot < MAX_ROT_RAD and tra < MAX_TRA_M
    np.testing.assert_array_equal(c.inliers, ~bad)


# --------------------------------------------------------------------------------------------------
# The batched minimal solves and errors are the per-set closed forms and metric.


def random_sets(rng: np.random.Generator, count: int, k: int) -> tuple[np.ndarray, np.ndarray]:
    """``count`` sets of k stations ``(A, B)``, each (count, k, 4, 4): a third consistent with a random (X, Z) up to
    0.2 deg / 1 mm of noise, a third with unrelated sensor poses, a third consistent but with rotations off
    orthonormal by ~1e-9 (shah_batch hands those to shah)."""
    A = np.array([[random_pose(rng, 0.5) for _ in range(k)] for _ in range(count)])
    X, Z = random_pose(rng, 0.3), random_pose(rng, 0.6)
    B = se3_inv(Z) @ A @ X
    for i, j in np.ndindex(count, k):
        noise = se3(so3_exp(rng.normal(0.0, np.deg2rad(0.2), 3)), rng.normal(0.0, 1e-3, 3))
        B[i, j] = random_pose(rng, 0.5) if i % 3 == 1 else B[i, j] @ noise
        if i % 3 == 2:
            B[i, j, :3, :3] += rng.normal(0.0, 1e-9, (3, 3))
    return A, B


@pytest.mark.parametrize("k", [3, 5])
def test_shah_batch_is_shah_on_every_set(k: int, monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(40 + k)
    A, B = random_sets(rng, 90, k)
    about_z = np.array([se3(so3_exp(np.array([0.0, 0.0, a])), rng.uniform(-0.3, 0.3, 3)) for a in np.linspace(0, 3, k)])
    A[-1], B[-1] = A[-1, 0] @ about_z, about_z  # all about one axis: shah refuses
    A[0, :, :3, :3], B[0, :, :3, :3] = A[0, 0, :3, :3], B[0, 0, :3, :3]  # one orientation, moved: shah refuses
    calls: list[int] = []
    with monkeypatch.context() as patch:
        shah = initialization.shah
        patch.setattr(initialization, "shah", lambda a, b: calls.append(1) or shah(a, b))
        X, Z, ok = initialization_batch.shah_batch(A, B)
    assert len(calls) == 31  # only the rotations off orthonormal and the refused sets are left to shah itself
    for i in range(len(A)):
        try:
            X_i, Z_i = initialization.shah(A[i], B[i])
        except ValueError:
            assert not ok[i] and np.array_equal(X[i], np.eye(4)), i
            continue
        assert ok[i], i
        np.testing.assert_allclose(X[i], X_i, rtol=0, atol=1e-9, err_msg=str(i))
        np.testing.assert_allclose(Z[i], Z_i, rtol=0, atol=1e-9, err_msg=str(i))
    assert not ok[0] and not ok[-1] and ok[1:-1].all()


def test_park_martin_sets_are_park_martin_on_every_pair_of_motions(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(41)
    A_st, B_st = random_sets(rng, 120, 3)
    A, B = se3_inv(A_st[:, :1]) @ A_st[:, 1:], se3_inv(B_st[:, :1]) @ B_st[:, 1:]  # 2 motions per set
    B[0, 1] = B[0, 0]  # the same sensor motion twice: M of rank 1, park_martin refuses
    A[1, :, :3, :3] = B[1, :, :3, :3] = np.eye(3)  # pure translations: no rotation, park_martin refuses
    spread = ~consensus._nearly_one_axis(A[..., :3, :3])  # module rule 1, which the batch relies on
    A, B = A[spread], B[spread]
    log = np.vectorize(so3_log, signature="(3,3)->(3)")
    calls: list[int] = []
    with monkeypatch.context() as patch:
        park_martin = initialization.park_martin
        patch.setattr(initialization, "park_martin", lambda a, b: calls.append(1) or park_martin(a, b))
        X, ok = consensus._park_martin_sets(A, B, log(A[..., :3, :3]), log(B[..., :3, :3]))
    assert len(calls) == 2  # the refused sets
    for i in range(len(A)):
        try:
            X_i = initialization.park_martin(A[i], B[i])
        except ValueError:
            assert not ok[i], i
            continue
        assert ok[i], i
        np.testing.assert_allclose(X[i], X_i, rtol=0, atol=1e-9, err_msg=str(i))
    assert not ok[:2].any() and ok[2:].all()


def test_batched_errors_are_the_papers_metric() -> None:
    rng = np.random.default_rng(42)
    A, B = random_sets(rng, 1, 30)
    X, L = random_sets(rng, 1, 7)
    e = consensus._errors(X[0], L[0], A[0], B[0])
    for t in range(7):
        np.testing.assert_allclose(e[t], metric_errors(predict_base_T_tcp(X[0, t], L[0, t], B[0]), A[0]), atol=1e-12)
        np.testing.assert_allclose(consensus._errors(X[0, t:t + 1], X[0, t:t + 1], A[0], B[0])[0],
                                   metric_errors(predict_tcp_motion(X[0, t], B[0]), A[0]), atol=1e-12)


@pytest.mark.parametrize(("n", "m"), [(40, 3), (150, 2)])
def test_random_sets_are_drawn_as_one_at_a_time(n: int, m: int) -> None:
    """Blocks of rows are the stream of one row per draw; the generator is left where one-by-one drawing leaves it."""
    gen, ref = np.random.default_rng(7), np.random.default_rng(7)
    sets, rows, state = consensus._draw_order(n, m, gen, 300)
    one_by_one = []
    while len(one_by_one) < 300:
        idx = ref.integers(0, n, size=m)
        if len(np.unique(idx)) == m:
            one_by_one.append(idx)
    np.testing.assert_array_equal(sets[:300], one_by_one)
    gen.bit_generator.state = state
    gen.integers(0, n, size=(rows[299] + 1, m))
    assert gen.bit_generator.state == ref.bit_generator.state


# --------------------------------------------------------------------------------------------------
# Determinism, trials, speed.


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_deterministic_for_a_seed(formulation: str) -> None:
    data = make_data("eye_in_hand", 2, 1)
    base_T_tcp, cam_T_target, _ = corrupt(data, 0.4, 9)
    B = ghe.fixed_T_mounted(cam_T_target, "eye_in_hand")
    a = run(formulation, base_T_tcp, B, rng=5)
    b = run(formulation, base_T_tcp, B, rng=np.random.default_rng(5))
    for field in ("tcp_T_mounted", "base_T_fixed", "inliers", "station_inliers"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert (a.scale, a.trials) == (b.scale, b.trials)
    other = run(formulation, base_T_tcp, B, rng=6)  # other minimal sets, the same consensus
    np.testing.assert_array_equal(other.inliers, a.inliers)
    np.testing.assert_allclose(other.tcp_T_mounted, a.tcp_T_mounted, atol=1e-12)


def test_trials_adapt_to_the_inlier_ratio_and_respect_the_caps() -> None:
    data = make_data("eye_in_hand", 0, 1)
    B = ghe.fixed_T_mounted(data.cam_T_target, "eye_in_hand")
    # The default floor: log(1 - 0.999) / log(1 - 0.5^3) = 51.7 -> 52 minimal sets of 3 stations.
    assert consensus_axzb(data.base_T_tcp, B).trials == 52
    # Without the floor, all-inlier data stop as soon as the first hypothesis shows w = 1.
    assert consensus_axzb(data.base_T_tcp, B, min_trials=0).trials == 1
    assert consensus_axzb(data.base_T_tcp, B, max_trials=7).trials == 7
    # Three stations are a single minimal set.
    assert consensus_axzb(data.base_T_tcp[:3], B[:3]).trials == 1


def big_data(n: int, fraction: float, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """n random stations of the paper's working volume, model-#1 noise, ``fraction`` gross outliers."""
    rng = np.random.default_rng(seed)
    tcp_T_cam, base_T_target = sim.random_hand_eye(rng), sim.random_hand_eye(rng)
    target_T_cam = sim.verification_stations(rng, n)
    base_T_tcp = sim.simulate_stations(rng, tcp_T_cam, base_T_target, target_T_cam, 1)
    bad = rng.random(n) < fraction
    for i in np.flatnonzero(bad):
        if rng.random() < 0.5:
            base_T_tcp[i] = random_pose(rng, 0.8)
        else:
            target_T_cam[i] = random_pose(rng, 0.5)
    return base_T_tcp, target_T_cam, tcp_T_cam, bad


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_ten_thousand_stations_well_under_a_second(formulation: str) -> None:
    base_T_tcp, target_T_cam, tcp_T_cam, bad = big_data(10_000, 0.4, 11)
    run(formulation, base_T_tcp[:30], target_T_cam[:30])  # warm-up (imports, caches)
    start = time.perf_counter()
    c = run(formulation, base_T_tcp, target_T_cam)
    elapsed = time.perf_counter() - start
    assert elapsed < 1.0  # typically 0.04-0.1 s
    rot, tra = pose_difference(c.tcp_T_mounted, tcp_T_cam)
    assert rot < np.deg2rad(0.05) and tra < 0.5e-3  # 6,000 clean stations average the noise down
    truth = bad if formulation == "AX=ZB" else bad[:-1] | bad[1:]
    assert (~c.inliers & truth).sum() / truth.sum() >= MIN_RECALL
    assert (~c.inliers & ~truth).sum() / (~truth).sum() <= 0.01


# --------------------------------------------------------------------------------------------------
# Refusals.


@pytest.mark.parametrize("formulation", ["AX=ZB", "AX=XB"])
def test_refuses_stations_of_a_single_orientation(formulation: str) -> None:
    """Translations only: rule 1 cannot see it (no rotation at all), every closed form refuses its minimal set."""
    rng = np.random.default_rng(3)
    base_T_tcp = np.array([se3(np.eye(3), rng.uniform(-0.5, 0.5, 3)) for _ in range(8)])
    with pytest.raises(ValueError, match="about one axis"):
        run(formulation, base_T_tcp, base_T_tcp @ random_pose(rng, 0.3))


def test_refuses_too_little_or_degenerate_data() -> None:
    data = make_data("eye_in_hand", 0, 1)
    A, B = data.base_T_tcp, ghe.fixed_T_mounted(data.cam_T_target, "eye_in_hand")
    with pytest.raises(ValueError, match="at least 3 stations"):
        consensus_axzb(A[:2], B[:2])
    with pytest.raises(ValueError, match="at least 2 motions"):
        consensus_axxb(A[:2], B[:2])
    with pytest.raises(ValueError, match="same order"):
        consensus_axzb(A, B[:-1])
    with pytest.raises(ValueError, match="confidence"):
        consensus_axzb(A, B, confidence=1.0)
    with pytest.raises(ValueError, match="max_trials"):
        consensus_axxb(A, B, max_trials=0)
    # Every rotation about one axis (tcp z): no minimal set determines the calibration.
    rng = np.random.default_rng(0)
    about_z = np.array([se3(so3_exp(np.array([0.0, 0.0, a])), rng.uniform(-0.3, 0.3, 3)) for a in np.linspace(0, 2, 8)])
    one_axis = A[0] @ about_z
    fixed = se3_inv(data.robot_world) @ one_axis @ data.hand_eye
    with pytest.raises(ValueError, match="about one axis"):
        consensus_axzb(one_axis, fixed)
    with pytest.raises(ValueError, match="about one axis"):
        consensus_axxb(one_axis, fixed)


# --------------------------------------------------------------------------------------------------
# The screen (screen=True): the search skipped on clean data, run as before otherwise.


def test_screen_skips_the_search_on_clean_data_with_the_searchs_result(setup_name: str) -> None:
    """Clean data: the screen passes (on most data sets: it may refuse, never wrongly) with the search's result."""
    skipped = 0
    for seed in range(10):
        data = make_data(setup_name, seed, 1)
        B = ghe.fixed_T_mounted(data.cam_T_target, setup_name)
        full, screened = consensus_axzb(data.base_T_tcp, B), consensus_axzb(data.base_T_tcp, B, screen=True)
        assert full.trials > 0 and screened.trials in (0, full.trials), seed
        skipped += screened.trials == 0
        np.testing.assert_array_equal(screened.inliers, full.inliers)
        np.testing.assert_array_equal(screened.station_inliers, full.station_inliers)
        np.testing.assert_array_equal(screened.tcp_T_mounted, full.tcp_T_mounted)
        np.testing.assert_array_equal(screened.base_T_fixed, full.base_T_fixed)
        assert screened.scale == full.scale
    assert skipped >= 8


@pytest.mark.parametrize(("kind", "fraction"), [("gross", 1 / 18), ("flip", 0.4), ("gross", 0.4), ("flip", 0.5)])
def test_screen_runs_the_search_when_stations_are_corrupted(kind: str, fraction: float) -> None:
    """One gross outlier, or many flips / gross errors (which pull the closed form on all stations far enough that
    its own errors do not show them): the search runs, as without the screen, and finds them."""
    for seed in SEEDS:
        data = make_data("eye_in_hand", seed, 1)
        base_T_tcp, cam_T_target, bad = corrupt(data, fraction, 300 + seed, kind)
        B = ghe.fixed_T_mounted(cam_T_target, "eye_in_hand")
        full, screened = consensus_axzb(base_T_tcp, B), consensus_axzb(base_T_tcp, B, screen=True)
        assert screened.trials == full.trials > 0, seed
        np.testing.assert_array_equal(screened.inliers, full.inliers)
        np.testing.assert_array_equal(screened.tcp_T_mounted, full.tcp_T_mounted)
        if fraction < 0.5:
            assert not screened.inliers[bad].any(), seed


def test_screen_stations_motion_invariants_ignore_the_calibration_and_flag_an_outlier() -> None:
    """The invariants of conjugate motions agree for any (X, Z): noise-free stations all agree (scales at the
    floor), and a station with a wrong camera pose is the one that does not."""
    rng = np.random.default_rng(5)
    A = np.array([random_pose(rng, 0.5) for _ in range(12)])
    X, Z = random_pose(rng, 0.3), random_pose(rng, 0.6)
    B = se3_inv(Z) @ A @ X
    agree, sigma = motion_invariants.screen_stations(A, B)
    assert agree.all() and np.all(sigma < 1e-8)
    noisy = B @ np.array([se3(so3_exp(rng.normal(0.0, 1e-3, 3)), rng.normal(0.0, 1e-3, 3)) for _ in range(12)])
    noisy[4] = noisy[4] @ se3(so3_exp(np.array([0.0, 0.3, 0.0])), np.array([0.05, 0.0, 0.0]))
    agree, sigma = motion_invariants.screen_stations(A, noisy)
    np.testing.assert_array_equal(agree, np.arange(12) != 4)
    assert np.all((sigma > 1e-4) & (sigma < 1e-2))


def test_screen_is_not_run_on_many_stations(monkeypatch: pytest.MonkeyPatch) -> None:
    """Above SCREEN_MAX_STATIONS the search runs (it scores a subset: cheaper than the screen there)."""
    data = make_data("eye_in_hand", 0, 1)
    B = ghe.fixed_T_mounted(data.cam_T_target, "eye_in_hand")
    monkeypatch.setattr(consensus, "SCREEN_MAX_STATIONS", len(B) - 1)
    assert consensus_axzb(data.base_T_tcp, B, screen=True).trials == consensus_axzb(data.base_T_tcp, B).trials > 0
