"""The ``planar`` camera noise model: a PnP pose's covariance predicted from the pose itself.

Frames: see docs/frames.md. A camera that finds ``cam_T_target`` by PnP of a planar target errs in a way
that changes from station to station with the target's distance and the angle it is seen at (lateral
translation ~ ``sigma_px d / f``, depth ~ ``d^2 / (f s)``, the tilts coupled with the lateral translation):
no covariance shared by the stations describes it. This model predicts each station's covariance as that
of PnP of a *virtual* planar target at the station's own measured pose: four points ``(+-sx, +-sy, 0)`` in
the target's frame (the second moments of any target centred on its origin; a chessboard's corners give
the same shape to within the estimator's spread), each projected by a pinhole of unit focal length with
unit noise per image coordinate. With ``p = R x + t`` the point in the camera and the right perturbation
``cam_T_target Exp(xi)``, ``xi = [omega; v]``::

    J_j = (1 / p_z) [[1, 0, -p_x / p_z], [0, 1, -p_y / p_z]] R [-[x_j]x, I]      (2, 6)
    S_i = (sum_j J_j^T J_j)^-1                                                 (6, 6), target frame

The group ``camera_planar`` (:data:`gtsam_handeye.weighting.camera_maps.TARGET_GROUPS`) maps ``S_i``
onto the station residual with the ``camera_target`` map: ``Q_i = G_i L_i L_i^T G_i^T``, ``L_i L_i^T = S_i``
(:func:`planar_root`). Its one variance component is the scale ``theta = 4 sigma_px^2 / (N f^2)`` of a
target of N points (dimensionless). The target's half-sizes ``(sx, sy)`` [m] are not in the poses: they are
the model's two further parameters, chosen from the data by the restricted log-likelihood at the poses of a
simpler fit (:func:`choose_shape`, a coordinate search on a log grid) and counted by the BIC. Without a
chosen shape (a ``NoiseGroup`` whose ``shape`` is None) the half-sizes are :data:`DEFAULT_SHAPE_SHARE` of
the median distance.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

#: The half-sizes of a target without a chosen shape, as a share of the stations' median distance.
DEFAULT_SHAPE_SHARE = 0.125
#: The largest half-size searched, as a share of the largest that keeps every virtual point of every station
#: in front of its camera (:func:`shape_grid_bounds`).
MAX_SHAPE_SHARE = 0.5
#: The smallest half-size searched, as a share of the median distance.
MIN_SHAPE_SHARE = 0.02
#: The coarse grid's step of the half-sizes (a factor), then the refinement's.
COARSE_STEP, FINE_STEP = 2.0**0.5, 2.0**0.25
#: Shape parameters (sx, sy) of a shaped group, counted by the BIC and the support rule.
SHAPE_PARAMETERS = 2


def virtual_points(shape: tuple[float, float]) -> np.ndarray:
    """The virtual target's points (4, 3) [m]: ``(+-sx, +-sy, 0)`` in the target frame."""
    sx, sy = shape
    return np.array([[sx, sy, 0.0], [-sx, sy, 0.0], [-sx, -sy, 0.0], [sx, -sy, 0.0]])


def projection_jacobians(cam_T_tgt: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``J`` (n, m, 2, 6): the normalised projections' Jacobians of m target points with respect to the right
    perturbation ``cam_T_target Exp(xi)`` (module docstring), at n poses (n, 4, 4) [m].

    Raises:
        ValueError: a point is not in front of a camera.
    """
    R, t = cam_T_tgt[:, :3, :3], cam_T_tgt[:, :3, 3]
    p = np.einsum("nij,mj->nmi", R, points) + t[:, None, :]
    z = p[..., 2]
    if not (z > 0).all():
        raise ValueError("a virtual target point is behind the camera: the planar model needs targets in front")
    proj = np.zeros((*z.shape, 2, 3))
    proj[..., 0, 0] = proj[..., 1, 1] = 1.0 / z
    proj[..., 0, 2], proj[..., 1, 2] = -p[..., 0] / z**2, -p[..., 1] / z**2
    local = np.zeros((len(points), 3, 6))  # d (R x + t) / d xi = R [-[x]x, I]
    x = points
    local[:, 0, 1], local[:, 0, 2] = x[:, 2], -x[:, 1]
    local[:, 1, 0], local[:, 1, 2] = -x[:, 2], x[:, 0]
    local[:, 2, 0], local[:, 2, 1] = x[:, 1], -x[:, 0]
    local[:, :, 3:] = np.eye(3)
    return np.einsum("nmab,nbc,mcd->nmad", proj, R, local)


def planar_shapes(cam_T_tgt: np.ndarray, shape: tuple[float, float]) -> np.ndarray:
    """``S_i`` (n, 6, 6): the virtual target's PnP covariance in the target frame (right tangent, rotation
    first) at each pose (n, 4, 4) [m], unit focal length and pixel noise (module docstring)."""
    J = projection_jacobians(np.asarray(cam_T_tgt, dtype=float), virtual_points(shape))
    return np.linalg.inv(np.einsum("nmai,nmaj->nij", J, J))


def planar_root(cam_T_tgt: np.ndarray, shape: tuple[float, float] | None) -> np.ndarray:
    """``L_i`` (n, 6, 6) with ``L_i L_i^T = S_i`` (:func:`planar_shapes`); ``shape`` None: the default
    half-sizes (:func:`default_shape`)."""
    poses = np.asarray(cam_T_tgt, dtype=float)
    info_shape = default_shape(poses) if shape is None else shape
    J = projection_jacobians(poses, virtual_points(info_shape))
    U = np.linalg.cholesky(np.einsum("nmai,nmaj->nij", J, J))  # info = U U^T, S = U^-T U^-1
    return np.swapaxes(np.linalg.inv(U), -1, -2)


def default_shape(cam_T_tgt: np.ndarray) -> tuple[float, float]:
    """Half-sizes [m] of :data:`DEFAULT_SHAPE_SHARE` times the poses' (n, 4, 4) median distance (at most the
    largest searched, :func:`shape_grid_bounds`)."""
    s = DEFAULT_SHAPE_SHARE * float(np.median(np.linalg.norm(np.asarray(cam_T_tgt)[:, :3, 3], axis=1)))
    if (np.asarray(cam_T_tgt)[:, 2, 3] > 0).all():  # at most the largest searched (every point in front)
        s = min(s, shape_grid_bounds(cam_T_tgt)[1])
    return (s, s)


def in_front(cam_T_tgt: np.ndarray) -> bool:
    """Whether every station's target origin is in front of its camera (``p_z > 0``) with room for a target
    of at least the smallest half-size searched (:func:`shape_grid_bounds`): the model's premise."""
    if not (np.asarray(cam_T_tgt)[:, 2, 3] > 0).all():
        return False
    low, high = shape_grid_bounds(cam_T_tgt)
    return high > low


def shape_grid_bounds(cam_T_tgt: np.ndarray) -> tuple[float, float]:
    """The smallest and largest half-size searched [m]: :data:`MIN_SHAPE_SHARE` of the median distance, and
    :data:`MAX_SHAPE_SHARE` of the largest square target whose points stay in front of every camera
    (``p_z = t_z + sx R_20 + sy R_21 > 0`` at every corner)."""
    poses = np.asarray(cam_T_tgt)
    d = np.linalg.norm(poses[:, :3, 3], axis=1)
    reach = np.abs(poses[:, 2, 0]) + np.abs(poses[:, 2, 1])
    room = np.where(reach > 0, poses[:, 2, 3] / np.maximum(reach, 1e-300), np.inf)
    return MIN_SHAPE_SHARE * float(np.median(d)), MAX_SHAPE_SHARE * float(min(room.min(), d.max()))


def choose_shape(score: Callable[[tuple[float, float]], float], cam_T_tgt: np.ndarray) -> tuple[float, float]:
    """The half-sizes ``(sx, sy)`` [m] of the largest ``score`` (a log-likelihood) by coordinate search.

    A target square in size on a grid of factor :data:`COARSE_STEP` between :func:`shape_grid_bounds`, then
    its aspect ``sx / sy`` on the same factors (area kept), then both refined by :data:`FINE_STEP` until no
    step gains. Deterministic; about 20-30 evaluations of ``score``.

    Args:
        score: the restricted log-likelihood of a shape (higher is better).
        cam_T_tgt: (n, 4, 4) the camera's poses of the target [m].

    Raises:
        ValueError: a station's target is not in front of its camera.
    """
    if not in_front(cam_T_tgt):
        raise ValueError("the planar camera model needs every station's target in front of its camera, seen at "
                         "less than 90 deg from its normal (cam_T_target's z translation > 0): check the camera "
                         "poses' direction, or use another noise model")
    low, high = shape_grid_bounds(cam_T_tgt)
    seen: dict[tuple[float, float], float] = {}

    def value(shape: tuple[float, float]) -> float:
        key = (round(shape[0], 12), round(shape[1], 12))
        if key not in seen:
            inside = low * 0.999 <= min(shape) and max(shape) <= high * 1.001
            seen[key] = score(shape) if inside else -np.inf
        return seen[key]

    sizes = low * COARSE_STEP ** np.arange(int(np.floor(np.log(high / low) / np.log(COARSE_STEP))) + 1)
    best = max(((float(s), float(s)) for s in sizes), key=value)
    aspects = COARSE_STEP ** np.arange(-4, 5)
    best = max(((best[0] * a**0.5, best[1] / a**0.5) for a in aspects), key=value)
    return _refine(best, value)


def _refine(best: tuple[float, float], value: Callable[[tuple[float, float]], float]) -> tuple[float, float]:
    """Steps of :data:`FINE_STEP` on each half-size while one gains."""
    for _ in range(20):
        moves: Sequence[tuple[float, float]] = [(best[0] * f, best[1]) for f in (FINE_STEP, 1 / FINE_STEP)] + [
            (best[0], best[1] * f) for f in (FINE_STEP, 1 / FINE_STEP)]
        step = max(moves, key=value)
        if value(step) <= value(best):
            return best
        best = step
    return best
