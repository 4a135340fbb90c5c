"""Time alignment of a robot pose stream and a camera pose stream recorded on different clocks.

A robot controller stamps its ``base_T_tcp`` samples with its own clock (typically at a few hundred Hz),
a camera stamps its ``cam_T_target`` frames with another (typically at 30 Hz). Before the two streams can
be paired by stamp (:func:`gtsam_handeye.files.pairing.pair_by_stamp`), the offset between the two clocks
must be known. This module interpolates a pose stream at arbitrary times (with its body rate), computes
the angular speed of a stream, and estimates the clock offset coarsely from the cross-correlation of the
robot's and the camera's angular speeds (the angular speed is the same in every frame rigidly attached to
the moving body, so it can be compared across sensors without knowing the hand-eye transformation).

Convention: time offset d = camera clock minus robot clock [s]: a camera frame stamped t (camera clock)
was taken at robot time t - d.

Frames: see docs/frames.md (``a_T_b`` is the pose of frame b in frame a, (4, 4), metres, radians; tangent
vectors ``[omega; v]``, rotation first, right perturbation ``T @ Exp(xi)``).
"""

from __future__ import annotations

import math

import numpy as np

from gtsam_handeye.geometry.poses import rotation_angles, so3_exp_stack, so3_log_stack

__all__ = ["angular_speeds", "check_stamps", "coarse_offset", "interpolate"]

#: Shortest overlap of the two streams at any searched lag [s].
MIN_OVERLAP_S = 1.0
#: Smallest standard deviation of the robot's angular speed that can fix an offset [rad/s].
MIN_SPEED_STD = 1e-3
#: A sample interval longer than this times the stream's median interval is a gap (e.g. the target out of
#: view): its mean speed is not used and the correlation leaves the gap out. Shorter intervals (up to two
#: dropped frames in a row) give the mean speed over the interval, which is closer to the truth there than
#: the speed interpolated from the neighbouring intervals.
GAP_FACTOR = 3.5


# ----------------------------------------------------------------------------------------------------------
# Checks
# ----------------------------------------------------------------------------------------------------------


def check_stamps(stamps: np.ndarray, name: str) -> np.ndarray:
    """Check a stream's time stamps and return them as a new float array.

    Args:
        stamps: (M,) time stamps [s] of the samples of one stream, on that stream's clock.
        name: what the stamps belong to (e.g. "robot_stamps"), used in the error messages.

    Returns:
        A (M,) float64 copy of ``stamps``.

    Raises:
        ValueError: ``stamps`` is not 1-D, holds a non-finite value, has fewer than 2 entries, or is not
            strictly increasing (the message gives the first offending index).
    """
    s = np.array(stamps, dtype=float, copy=True)
    if s.ndim != 1:
        raise ValueError(f"{name}: time stamps must be a 1-D array (M,), got shape {s.shape}")
    bad = np.flatnonzero(~np.isfinite(s))
    if bad.size:
        raise ValueError(f"{name}: time stamps must be finite, but stamp {bad[0]} is {float(s[bad[0]])} "
                         f"({bad.size} non-finite stamps in all)")
    if s.size < 2:
        raise ValueError(f"{name}: at least 2 time stamps are needed, got {s.size}")
    down = np.flatnonzero(np.diff(s) <= 0.0)
    if down.size:
        i = int(down[0])
        raise ValueError(
            f"{name}: time stamps must be strictly increasing, but stamp {i + 1} ({s[i + 1]:.10g} s) is not after "
            f"stamp {i} ({s[i]:.10g} s) ({down.size} such places in all): sort the rows by time / drop duplicate stamps"
        )
    return s


def _check_poses(poses: np.ndarray, m: int, name: str) -> np.ndarray:
    """``poses`` as a new (m, 4, 4) float array; ValueError for another shape or non-finite entries."""
    T = np.array(poses, dtype=float, copy=True)
    if T.shape != (m, 4, 4):
        raise ValueError(f"{name}: expected ({m}, 4, 4) poses (one per stamp), got shape {T.shape}")
    if not np.isfinite(T).all():
        k = int(np.flatnonzero(~np.isfinite(T).all(axis=(1, 2)))[0])
        raise ValueError(f"{name}: pose {k} has a non-finite entry")
    return T


# ----------------------------------------------------------------------------------------------------------
# Interpolation and angular speed
# ----------------------------------------------------------------------------------------------------------


def interpolate(
    stamps: np.ndarray, poses: np.ndarray, query: np.ndarray, *, extrapolate: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """Interpolate a pose stream at query times, with the body rate of the interpolated motion.

    Between the two samples bracketing a query time, the rotation follows the geodesic (SLERP,
    ``R_a @ Exp(u * Log(R_a^T R_b))``, u the fraction of the interval) and the translation the straight
    line, as :func:`gtsam_handeye.files.pairing.interpolate_pose`. A query equal to a sample stamp uses the
    segment starting there (the last sample the last segment); the pose there is the sample itself.
    With ``extrapolate=True``, a query before the first (after the last) stamp continues the first (last)
    segment's motion (same geodesic and line, same rates): for queries a little outside the stream, e.g.
    while an estimated clock offset moves them; without it such queries are refused.

    Args:
        stamps: (M,) strictly increasing sample times [s], M >= 2.
        poses: (M, 4, 4) sampled poses ``a_T_b`` (translation in metres), one per stamp.
        query: (n,) times [s] at which to interpolate, each within ``[stamps[0], stamps[-1]]`` unless
            ``extrapolate``.
        extrapolate: continue the end segments beyond the stamp range instead of refusing such queries.

    Returns:
        ``(poses, rates)``: the interpolated poses (n, 4, 4), and their time derivatives as right-tangent
        (body) rates (n, 6) ``[omega (rad/s); v (m/s)]``, so that ``d/dt T(t) = T(t) @ hat(rates)``:
        ``omega = Log(R_a^T R_b) / (t_b - t_a)`` and ``v = R(t)^T (p_b - p_a) / (t_b - t_a)``.

    Raises:
        ValueError: bad stamps (see :func:`check_stamps`), poses of the wrong shape or non-finite, a query
            not 1-D or non-finite, or queries outside the stamp range (without ``extrapolate``).
    """
    s = check_stamps(stamps, "stamps")
    T = _check_poses(poses, s.size, "poses")
    q = np.atleast_1d(np.asarray(query, dtype=float))
    if q.ndim != 1:
        raise ValueError(f"query: expected a 1-D array (n,) of times, got shape {q.shape}")
    if not np.isfinite(q).all():
        raise ValueError(f"query: {int(np.count_nonzero(~np.isfinite(q)))} query times are not finite")
    outside = (q < s[0]) | (q > s[-1])
    if outside.any() and not extrapolate:
        raise ValueError(
            f"{int(np.count_nonzero(outside))} of {q.size} query times lie outside the stamp range "
            f"[{s[0]:.10g}, {s[-1]:.10g}] s (earliest query {q.min():.10g} s, latest {q.max():.10g} s): "
            "query only times inside the recorded stream (or pass extrapolate=True to continue its end segments)"
        )
    j = np.clip(np.searchsorted(s, q, side="right") - 1, 0, s.size - 2)  # s[j] <= q < s[j + 1]
    ta, tb = s[j], s[j + 1]
    dt = tb - ta
    u = (q - ta) / dt
    if not extrapolate:
        u = np.clip(u, 0.0, 1.0)  # rounding only
    Ra, Rb = T[j, :3, :3], T[j + 1, :3, :3]
    pa, pb = T[j, :3, 3], T[j + 1, :3, 3]
    phi = so3_log_stack(np.swapaxes(Ra, 1, 2) @ Rb)  # (n, 3) body rotation over the segment
    R = Ra @ so3_exp_stack(u[:, None] * phi)
    out = np.zeros((q.size, 4, 4))
    out[:, :3, :3] = R
    out[:, :3, 3] = (1.0 - u)[:, None] * pa + u[:, None] * pb
    out[:, 3, 3] = 1.0
    last = q == s[-1]
    out[last] = T[-1]  # exactly the last sample (u = 1 would give it only to rounding)
    out[last, 3] = (0.0, 0.0, 0.0, 1.0)
    rates = np.empty((q.size, 6))
    rates[:, :3] = phi / dt[:, None]
    rates[:, 3:] = np.einsum("nji,nj->ni", out[:, :3, :3], (pb - pa) / dt[:, None])
    return out, rates


def angular_speeds(stamps: np.ndarray, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean angular speed of a pose stream between consecutive samples.

    The rotation angle of ``R_i^T R_{i+1}`` is the same for every frame rigidly attached to the moving body
    (the relative rotations of the tcp and of a camera on it are conjugate), and for the pose of a fixed
    object seen from the moving body; so the angular speeds of the robot's and the camera's streams can be
    compared directly.

    Args:
        stamps: (M,) strictly increasing sample times [s], M >= 2.
        poses: (M, 4, 4) sampled poses (only the rotation blocks are used).

    Returns:
        ``(mid_stamps, speeds)``: the midpoints ``(t_i + t_{i+1}) / 2`` (M - 1,) [s] and the angle of
        ``R_i^T R_{i+1}`` divided by ``t_{i+1} - t_i`` (M - 1,) [rad/s].

    Raises:
        ValueError: bad stamps (see :func:`check_stamps`), or poses of the wrong shape or non-finite.
    """
    s = check_stamps(stamps, "stamps")
    T = _check_poses(poses, s.size, "poses")
    R = T[:, :3, :3]
    rel = np.swapaxes(R[:-1], 1, 2) @ R[1:]
    return 0.5 * (s[:-1] + s[1:]), rotation_angles(rel) / np.diff(s)


# ----------------------------------------------------------------------------------------------------------
# Coarse clock offset
# ----------------------------------------------------------------------------------------------------------


def _speed_signal(stamps: np.ndarray, poses: np.ndarray, h: float) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """A stream's angular speed resampled at the grid times ``k * h``.

    Args:
        stamps: (M,) strictly increasing stamps [s].
        poses: (M, 4, 4) poses.
        h: grid step [s].

    Returns:
        ``(k0, values, valid, speeds)``: the index of the first grid time, the speeds linearly interpolated at
        the grid times ``(k0 + i) * h`` (K,) [rad/s], which of them are usable (K,) (False across a gap),
        and the mean speeds of the intervals that are not gaps [rad/s].
    """
    t, w = angular_speeds(stamps, poses)
    dt = np.diff(stamps)
    keep = dt <= GAP_FACTOR * np.median(dt)
    t, w = t[keep], w[keep]
    if t.size < 2:
        return 0, np.empty(0), np.zeros(0, dtype=bool), w
    k0 = math.ceil(t[0] / h)
    k1 = math.floor(t[-1] / h)
    grid = np.arange(k0, max(k1, k0 - 1) + 1) * h
    values = np.interp(grid, t, w)
    # grid times between two kept midpoints that enclose a gap are not interpolated across
    i = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, t.size - 2)
    gap_between = np.concatenate([[False], np.cumsum(~keep)])  # gaps before each interval
    idx = np.flatnonzero(keep)
    valid = gap_between[idx[i + 1]] == gap_between[idx[i] + 1]
    return k0, values, valid, w


def coarse_offset(
    robot_stamps: np.ndarray,
    base_T_tcp: np.ndarray,
    camera_stamps: np.ndarray,
    cam_T_target: np.ndarray,
    max_offset: float = 0.5,
    resolution: float = 1e-3,
) -> float:
    """Clock offset d (camera clock minus robot clock) from the cross-correlation of the angular speeds.

    The robot's and the camera's angular speeds between consecutive samples (:func:`angular_speeds`) are
    resampled linearly on a uniform grid of step ``resolution``. An interval spanning a few dropped camera
    frames gives the mean speed over it; a longer gap (an interval over 3.5 times the median, e.g. the
    target out of view) is left out of the correlation rather than interpolated across. For every lag d on
    the grid in ``[-max_offset, max_offset]``, the robot speed at time s is compared with the camera speed
    at s + d by the normalised cross-correlation over their overlap (mean and scale removed per lag); the
    best lag on the grid is refined by a parabola through its correlation and its two neighbours'.

    ``cam_T_target`` is the pose of a fixed target in the camera: its rotation between two frames has the
    angle of the camera's own rotation, which is used directly; the hand-eye transformation is not needed.
    The result is coarse: camera stamp jitter limits it (with 2 ms jitter at 30 Hz, about 1 ms rms over
    a few seconds of motion, worse when the angular speed varies little).

    Args:
        robot_stamps: (N,) strictly increasing robot stamps [s] (robot clock).
        base_T_tcp: (N, 4, 4) tcp poses in the robot base, metres.
        camera_stamps: (M,) strictly increasing camera stamps [s] (camera clock); gaps (dropped frames) and
            jitter are allowed.
        cam_T_target: (M, 4, 4) target poses in the camera, metres.
        max_offset: largest |d| searched [s], > 0.
        resolution: grid step of the resampled signals and of the searched lags [s], > 0.

    Returns:
        The offset d [s]: a camera frame stamped t was taken at robot time t - d.

    Raises:
        ValueError: bad stamps or poses; a non-positive ``max_offset`` or ``resolution`` (or ``max_offset <
            resolution``); streams overlapping for less than 1 s at some searched lag; too little variation of
            the robot's angular speed (std < 1e-3 rad/s); a camera speed that does not vary; the best lag at
            the end of the search range (the offset may lie outside it).
    """
    if not (math.isfinite(resolution) and resolution > 0.0):
        raise ValueError(f"resolution must be a positive number of seconds, got {resolution!r}")
    if not (math.isfinite(max_offset) and max_offset > 0.0):
        raise ValueError(f"max_offset must be a positive number of seconds, got {max_offset!r}")
    n_lags = math.floor(max_offset / resolution + 1e-9)
    if n_lags < 1:
        raise ValueError(f"max_offset ({max_offset!r} s) must be at least the resolution ({resolution!r} s)")
    rs = check_stamps(robot_stamps, "robot_stamps")
    cs = check_stamps(camera_stamps, "camera_stamps")
    Tr = _check_poses(base_T_tcp, rs.size, "base_T_tcp")
    Tc = _check_poses(cam_T_target, cs.size, "cam_T_target")
    origin = rs[0]  # seconds since the first robot stamp, on both clocks (d is unchanged)
    kr, r, vr, rw = _speed_signal(rs - origin, Tr, resolution)
    kc, c, vc, _ = _speed_signal(cs - origin, Tc, resolution)

    lags = np.arange(-n_lags, n_lags + 1)
    # lag L compares r[i] (time (kr + i) h) with c[i + m] (time (kr + i + L) h), m = kr + L - kc;
    # every sum over the overlap is a cross-correlation sum_i a[i] b[i + m], computed by FFT.
    m = kr + lags - kc
    n_fft = 1 << int(r.size + c.size).bit_length()
    a1, b1 = vr.astype(float), vc.astype(float)
    r = np.where(vr, r - (r[vr].mean() if vr.any() else 0.0), 0.0)  # centred: no cancellation in the sums
    c = np.where(vc, c - (c[vc].mean() if vc.any() else 0.0), 0.0)
    fa = np.fft.rfft(np.stack([a1, r, r * r]), n_fft)
    fb = np.fft.rfft(np.stack([b1, c, c * c]), n_fft)
    pairs = np.stack([np.conj(fa[0]) * fb[0], np.conj(fa[1]) * fb[0], np.conj(fa[2]) * fb[0],
                      np.conj(fa[0]) * fb[1], np.conj(fa[0]) * fb[2], np.conj(fa[1]) * fb[1]])
    sums = np.fft.irfft(pairs, n_fft)[:, m % n_fft]
    count = np.rint(sums[0])
    s_r, s_rr, s_c, s_cc, s_rc = sums[1:]

    overlap = count * resolution
    if overlap.min() < MIN_OVERLAP_S:
        k = int(np.argmin(overlap))
        raise ValueError(
            f"the robot stamps span [{rs[0]:.10g}, {rs[-1]:.10g}] s and the camera stamps [{cs[0]:.10g}, "
            f"{cs[-1]:.10g}] s: "
            f"at the offset {lags[k] * resolution:+.4g} s their angular speeds overlap for only {overlap[k]:.4g} s "
            f"(gaps left out), at least {MIN_OVERLAP_S:g} s is needed at every searched offset: record both streams "
            "over the same, longer motion, or pass a smaller max_offset (`max_offset=...`)"
        )
    std = float(np.std(rw))
    if std < MIN_SPEED_STD:
        raise ValueError(
            f"the robot's angular speed hardly varies (std {std:.3g} rad/s < {MIN_SPEED_STD:g} rad/s; static or "
            "constant-speed motion): the clock offset cannot be found from it; the robot must change its speed "
            "during the recording (accelerate and decelerate, e.g. a back-and-forth rotation)"
        )
    with np.errstate(divide="ignore", invalid="ignore"):
        n = np.maximum(count, 1.0)
        cov = s_rc - s_r * s_c / n
        var = (s_rr - s_r * s_r / n) * (s_cc - s_c * s_c / n)
        ncc = np.where(var > 1e-12 * np.maximum(s_rr * s_cc, 1e-300), cov / np.sqrt(var), -np.inf)
    best = int(np.argmax(ncc))
    if not np.isfinite(ncc[best]):
        raise ValueError("the camera's angular speed does not vary: the clock offset cannot be found "
                         "(is the camera stream of the same motion as the robot's?)")
    if best in (0, lags.size - 1):
        raise ValueError(
            f"the angular speeds correlate best at the end of the searched range (offset "
            f"{lags[best] * resolution:+.4g} s, max_offset {max_offset:g} s): the true offset may lie outside; "
            "pass a larger max_offset (`max_offset=...`)"
        )
    y0, y1, y2 = ncc[best - 1], ncc[best], ncc[best + 1]
    curv = y0 - 2.0 * y1 + y2
    delta = float(np.clip(0.5 * (y0 - y2) / curv, -0.5, 0.5)) if curv < 0.0 else 0.0
    return float((lags[best] + delta) * resolution)
