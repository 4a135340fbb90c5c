"""Noise groups and their variance components: the paper's automatic weighting generalised.

Frames: see docs/frames.md. The paper re-estimates two sigmas (rotation, translation) from the residuals
between solves (Sec. III-D). Here every sensor's error is a *noise group* in the sensor's own frame, and
each group has a few variance components that are re-estimated the same way, between solves::

    group        the error it stands for                                  its map G_i to the residual
    robot_tcp    robot reading, right perturbation (tcp frame)            I
    robot_base   robot reading, left perturbation (base frame)            Ad(inv(M_i))
    camera       camera reading in the camera frame                       Ad(X) (eye-in-hand), Ad(X) Ad(inv(B_i))
                                                                          (eye-to-hand), Ad(X) for motions
    camera_target  camera reading about the target's origin, its axes     G^cam_i Ad(cam_T_target[i]) (stations)
    camera_sight   ... about the target's origin, z along the line of     G^cam_i Ad(cam_T_sight[i]) (stations)
                   sight (:mod:`gtsam_handeye.weighting.camera_maps`)
    camera_planar  PnP of a planar target of half-sizes ``shape``: its    G^cam_i Ad(cam_T_target[i]) L_i (stations)
                   covariance ``L_i L_i^T`` at the measured pose
                   (:mod:`gtsam_handeye.weighting.camera_planar`)
    drift        the camera world's random walk per step (a DriftTerm     sqrt(steps) I on the drift links, 0 on
                 between the robot-world poses of two stations)           the stations (the others: 0 on the links)
    clock        the camera stamps' jitter [s] (a StreamStationTerm:      d r_i / d t_i, the residual's rate of
                 the robot reading taken at a wrong time)                 change in time (structure "scalar")

with ``M_i`` the measured robot pose (or motion), ``B_i`` the sensor pose ``fixed_T_mounted[i]`` and X the
hand-eye. The residual of station (motion) i is the "gaussian" metric ``r_i = [phi; a]`` (6 rows: the
rotation vector and translation of ``inv(P_i) @ M_i``), and to first order

    Cov_i = sum_k theta_k Q_k,i,      Q_k,i = G_i E_k G_i^T,

with ``E_k`` the component's pattern: "isotropic" has two (the rotation block and the translation block,
theta = per-axis variance [rad^2], [m^2]), "diagonal" six (one per axis), and a camera group may use the
caller's per-station covariances (one component, theta a dimensionless scale). The factors are whitened
by ``Cov_i^(-1/2)``: a proper Gaussian negative log-likelihood, so they weigh right beside any other GTSAM
factor and ``gtsam.Marginals`` of the graph is the covariance.

Re-estimation (iterative MINQUE, the fixed point of restricted maximum likelihood; Foerstner 1979,
Koch 1999): with ``W_i = inv(Cov_i)``, the Jacobians J of the residuals with respect to the estimated
variables and C their covariance (which includes the information of every other factor of the graph),

    theta_k <- theta_k * (sum_i r_i^T W_i Q_k,i W_i r_i) / (sum_i tr(W_i Q_k,i) - tr(C sum_i J_i^T W_i Q_k,i W_i J_i)).

The denominator is the expected value of the numerator (``E[r r^T] = Cov - J C J^T``): the redundancy
correction, so that sigmas estimated from few stations are not too small. The owner of such factors in a
graph, which re-estimates the components between solves, is
:class:`gtsam_handeye.weighting.components.VarianceComponents`. For two isotropic components of
one group it is the paper's rule ``sigma^2 = mean(e^2)`` with the degrees of freedom of the fit removed.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gtsam_handeye.factors.drift_batches import DriftChainTerm, DriftStationTerm
from gtsam_handeye.factors.motion_terms import MotionCameraTerm, MotionTerm
from gtsam_handeye.factors.sequence_terms import DriftTerm, StreamStationTerm
from gtsam_handeye.factors.terms import (
    HandEyeTerm,
    RobotWorldTerm,
    StationCameraTerm,
    StationTerm,
)
from gtsam_handeye.geometry.poses import adjoint, se3_inv
from gtsam_handeye.geometry.residuals import scale_translations
from gtsam_handeye.weighting.camera_maps import TARGET_GROUPS, cam_T_target, target_group_map
from gtsam_handeye.weighting.camera_planar import planar_root

GROUPS = ("robot_tcp", "robot_base", "camera", "camera_target", "camera_sight", "camera_planar", "drift", "clock")
STRUCTURES = ("isotropic", "rotation", "axial", "diagonal", "given", "scalar", "planar")
#: Smallest variance kept per axis [rad^2 or m^2]: noise-free data must not make a covariance singular.
VARIANCE_FLOOR = 1e-24
_AXES = ("rx", "ry", "rz", "tx", "ty", "tz")
#: Every variance of a covariance is kept at least this fraction of its block's mean (see covariances()).
RELATIVE_FLOOR = 1e-6
#: From this many stations on, the stations' 6x6 Cholesky factors and inverses are computed elementwise over
#: the stations (:func:`sqrt_information`, :func:`inverse_covariances`), not by one LAPACK call each.
VECTORISED_INVERSE = 100


@dataclass(frozen=True)
class NoiseGroup:
    """One sensor's error and how its covariance is parameterised.

    Attributes:
        name: "robot_tcp", "robot_base", "camera", "camera_target", "camera_sight", "drift" or "clock" (see
            the module docstring).
        structure: "isotropic" (per-axis variance of rotation and of translation: 2 components),
            "rotation" (the rotation block only, isotropic: 1), "axial" (symmetric about the frame's z axis,
            e.g. a camera's optical axis: rotation about x/y and about z, translation along x/y and along z:
            4), "diagonal" (one per axis: 6) or "given"
            (camera only: the caller's per-station covariances times one scale), "planar" (camera_planar
            only: the predicted PnP covariance times one scale).
        shape: camera_planar only: the virtual target's half-sizes ``(sx, sy)`` [m], None for the default
            (:mod:`gtsam_handeye.weighting.camera_planar`).
    """

    name: str
    structure: str = "isotropic"
    shape: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if self.name not in GROUPS:
            raise ValueError(f"noise group must be one of {GROUPS}, got {self.name!r}")
        if self.structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        if self.structure == "given" and self.name != "camera":
            raise ValueError("only the camera group can use given per-station covariances")
        if (self.structure == "scalar") != (self.name == "clock"):
            raise ValueError("the clock group (and only it) has one scalar component: structure='scalar'")
        if (self.structure == "planar") != (self.name == "camera_planar"):
            raise ValueError("the camera_planar group (and only it) has the structure 'planar'")
        if self.shape is not None and (self.name != "camera_planar" or len(self.shape) != 2
                                       or not all(np.isfinite(s) and s > 0 for s in self.shape)):
            raise ValueError(f"shape (two positive half-sizes [m]) is for the camera_planar group only, got "
                             f"{self.shape!r} for {self.name!r}")

    def components(self) -> list[tuple[str, np.ndarray | None]]:
        """``(label, E)`` per component: E (6, 6) the pattern (read-only), None for the given covariances."""
        return list(_components(self.name, self.structure))


@functools.lru_cache(maxsize=64)
def _components(name: str, structure: str) -> tuple[tuple[str, np.ndarray | None], ...]:
    """:meth:`NoiseGroup.components` of a group, built once per group (the patterns read-only)."""
    out: list[tuple[str, np.ndarray | None]] = []
    if structure == "given":
        out.append((f"{name}.given", None))
    elif structure == "planar":  # the map carries the predicted covariance's root
        out.append((f"{name}.scale", np.eye(6)))
    elif structure == "scalar":  # the map's first column carries it
        E = np.zeros((6, 6))
        E[0, 0] = 1.0
        out.append((f"{name}.jitter", E))
    elif structure in ("isotropic", "rotation"):
        rot, tra = np.zeros((6, 6)), np.zeros((6, 6))
        rot[:3, :3] = tra[3:, 3:] = np.eye(3)
        out += [(f"{name}.rot", rot), (f"{name}.tra", tra)] if structure == "isotropic" else [(f"{name}.rot", rot)]
    elif structure == "axial":  # symmetric about the sensor's z axis (a camera's optical axis)
        for axis, axes in (("rxy", (0, 1)), ("rz", (2,)), ("txy", (3, 4)), ("tz", (5,))):
            E = np.zeros((6, 6))
            E[axes, axes] = 1.0
            out.append((f"{name}.{axis}", E))
    else:
        for j, axis in enumerate(_AXES):
            E = np.zeros((6, 6))
            E[j, j] = 1.0
            out.append((f"{name}.{axis}", E))
    for _, pattern in out:
        if pattern is not None:
            pattern.setflags(write=False)
    return tuple(out)


#: Named noise models, from the simplest. "isotropic": the robot's errors in both of its frames, as the
#: paper's noise (an isotropic translation error has the same covariance in every frame, so the base frame
#: adds only its rotation, whose lever arm moves the tcp); "tool": the tcp frame's errors symmetric about
#: the tool (flange) z axis, which the last joint turns about; "camera": the isotropic robot and camera
#: errors symmetric about the optical axis (a PnP pose is typically several times worse along it);
#: "target": the isotropic robot and the camera's isotropic errors about the target's origin (a rotation error
#: of the measured target pose turns the target about its own origin); "sight": the same about the line of
#: sight to the target's origin (rotation across / about it, translation lateral / along it: PnP);
#: "planar": the isotropic robot and the camera's PnP covariance of a planar target predicted at each
#: station's pose (its size chosen from the data); "axial": "tool" and "camera"; "anisotropic": per-axis
#: errors of every sensor in its frame.
MODELS: dict[str, tuple[NoiseGroup, ...]] = {
    "isotropic": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation")),
    "tool": (NoiseGroup("robot_tcp", "axial"), NoiseGroup("robot_base", "rotation")),
    "camera": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera", "axial")),
    "target": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera_target", "rotation")),
    "sight": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera_sight", "axial")),
    "planar": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera_planar", "planar")),
    "axial": (NoiseGroup("robot_tcp", "axial"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera", "axial")),
    "anisotropic": (NoiseGroup("robot_tcp", "diagonal"), NoiseGroup("robot_base", "diagonal"),
                    NoiseGroup("camera", "diagonal")),
}


#: The groups whose maps G_i depend on the measurements only, never on the poses of the keys.
POSE_FREE_GROUPS = ("robot_tcp", "robot_base", "drift")
#: The random walk of a drifting camera world (:class:`~gtsam_handeye.factors.sequence_terms.DriftTerm` links).
DRIFT = NoiseGroup("drift")
#: The start of a clock's jitter [s] when nothing better is known.
CLOCK_START_S = 1e-3
#: The jitter of a camera's stamps against a robot stream [s]
#: (:class:`~gtsam_handeye.factors.sequence_terms.StreamStationTerm`).
CLOCK = NoiseGroup("clock", "scalar")


def group_maps(term: HandEyeTerm, poses: dict[int, np.ndarray], camera_frame: str,
               names: Sequence[str] = GROUPS) -> dict[str, np.ndarray | None]:
    """The maps G_i (n, 6, 6) of each noise group onto the residuals of ``term`` (None: not applicable).

    Args:
        term: the hand-eye term.
        poses: the current (4, 4) pose of each of the term's keys (a scale key: its (1,) value).
        camera_frame: "mounted" (eye-in-hand: the camera is the mounted frame) or "fixed" (eye-to-hand).
        names: the groups whose maps are needed (the target-frame camera groups' are formed only when asked).
    """
    n = term.size
    maps: dict[str, np.ndarray | None] = dict.fromkeys(GROUPS)
    if isinstance(term, (DriftTerm, DriftChainTerm)):
        maps["drift"] = np.sqrt(np.atleast_1d(term.steps))[:, None, None] * np.eye(6)
        return maps
    if isinstance(term, DriftStationTerm):  # the stations' maps, each on its own robot-world pose
        base = term.base_poses([poses[k] for k in term.keys])
        return group_maps(term.stations, dict(zip(term.stations.keys, base)), camera_frame, names)
    if isinstance(term, (StationTerm, StationCameraTerm, RobotWorldTerm, StreamStationTerm)):
        measured = term.base_T_tcp
    elif isinstance(term, (MotionTerm, MotionCameraTerm)):
        measured = term.tcp_i_T_tcp_j
    else:
        raise TypeError(f"no noise groups for {type(term).__name__}")
    maps["robot_tcp"] = np.broadcast_to(np.eye(6), (n, 6, 6))
    maps["robot_base"] = adjoint(se3_inv(measured))
    if isinstance(term, StreamStationTerm):  # a stamp off by dt moves the residual by its rate times dt
        rate = term.time_jacobian([poses[k] for k in term.keys])
        maps["clock"] = np.concatenate((rate, np.zeros((n, 6, 5))), axis=2)
    if isinstance(term, RobotWorldTerm):
        tcp_T_mounted = term.tcp_T_mounted[0]
    elif isinstance(term, (StationTerm, MotionTerm, StreamStationTerm)):
        tcp_T_mounted = poses[term.hand_eye_key]
    else:
        return maps  # the camera pose is a variable: its noise lives in the caller's own factors
    ad_x = adjoint(tcp_T_mounted)
    if isinstance(term, MotionTerm):  # the camera's motions: no pose of the target per station
        maps["camera"] = np.broadcast_to(ad_x, (n, 6, 6))
        return maps
    sensor = sensor_poses(term, poses)
    camera = np.broadcast_to(ad_x, (n, 6, 6)) if camera_frame == "mounted" else ad_x @ adjoint(se3_inv(sensor))
    maps["camera"] = camera
    for name in TARGET_GROUPS:
        if name in names:
            maps[name] = target_group_map(name, camera, sensor, camera_frame)
    return maps


def sensor_poses(term: HandEyeTerm, poses: dict[int, np.ndarray]) -> np.ndarray:
    """The stations' sensor poses ``fixed_T_mounted`` (n, 4, 4) of ``term`` in metres: with a scale key, the
    translations times the scale's current value [m per sensor unit] (the camera's lever arms are metric)."""
    sensor: np.ndarray = getattr(term, "fixed_T_mounted")  # noqa: B009 (station terms only)
    scale_key = getattr(term, "scale_key", None)
    if scale_key is None:
        return sensor
    return scale_translations(sensor, float(np.ravel(poses[scale_key])[0]))


def component_matrices(
    term: HandEyeTerm,
    poses: dict[int, np.ndarray],
    groups: Sequence[NoiseGroup],
    camera_frame: str,
    camera_covariance: np.ndarray | None = None,
) -> np.ndarray:
    """``Q_k,i`` of every component k for the stations of ``term``: (K, n, 6, 6).

    Args:
        camera_covariance: (n, 6, 6) per-station camera covariances in the camera frame ([rad, m],
            rotation first) for a "given" camera group.
    """
    maps = group_maps(term, poses, camera_frame, [group.name for group in groups])
    out = []
    for group in groups:
        G = maps[group.name]
        if group.name == "camera_planar" and G is not None:  # the predicted PnP covariance's root
            G = G @ planar_root(cam_T_target(sensor_poses(term, poses), camera_frame), group.shape)
        for _, E in group.components():
            if G is None:
                out.append(np.zeros((term.size, 6, 6)))
            elif E is None:
                if camera_covariance is None:
                    raise ValueError("the 'given' camera group needs per-station camera covariances")
                out.append(G @ camera_covariance @ np.swapaxes(G, -1, -2))
            else:
                out.append(G @ E @ np.swapaxes(G, -1, -2))
    return np.array(out)


def covariances(Q: np.ndarray, variances: np.ndarray) -> np.ndarray:
    """``Cov_i = sum_k theta_k Q_k,i`` (n, 6, 6) from Q (K, n, 6, 6) and theta (K,), kept positive definite.

    A component estimated at zero may leave an axis without variance: every diagonal entry is kept at
    least :data:`RELATIVE_FLOOR` times the station's mean variance of its block (rotation or translation).
    """
    K, n = Q.shape[:2]
    cov = np.dot(variances, Q.reshape(K, n * 36))  # one product over the K
    if n < VECTORISED_INVERSE:  # a view: the diagonals by block, (n, 2, 3) (rotation, translation)
        diag = cov.reshape(n, 36)[:, ::7].reshape(n, 2, 3)
        diag += np.maximum(RELATIVE_FLOOR * (np.add.reduce(diag, axis=2, keepdims=True) / 3.0), VARIANCE_FLOOR)
    else:  # the same numbers; on many stations faster through a copy of the diagonals
        flat = cov.reshape(n, 36)[:, ::7]
        block_mean = np.add.reduce(flat.reshape(n, 2, 3), axis=2) / 3.0
        flat += np.repeat(np.maximum(RELATIVE_FLOOR * block_mean, VARIANCE_FLOOR), 3, axis=1)
    return cov.reshape(n, 6, 6)


def sqrt_information(cov: np.ndarray) -> np.ndarray:
    """``S_i`` (n, 6, 6) with ``S_i^T S_i = inv(Cov_i)`` (the inverse of the Cholesky factor).

    From :data:`VECTORISED_INVERSE` stations on, elementwise over the stations (``_cholesky_inverse``:
    about 2x faster than a LAPACK call per station on 10,000, equal to rounding).
    """
    if len(cov) < VECTORISED_INVERSE:
        return np.linalg.inv(np.linalg.cholesky(cov))
    X = _cholesky_inverse(cov)
    S = np.zeros((cov.shape[1], cov.shape[1], len(cov)))  # filled by contiguous rows, then laid out per station
    for i, row in enumerate(X):
        for j, x in enumerate(row):
            S[i, j] = x
    return np.ascontiguousarray(np.moveaxis(S, -1, 0))


def inverse_covariances(cov: np.ndarray) -> np.ndarray:
    """``W_i = inv(Cov_i)`` (n, 6, 6) of positive definite covariances: LAPACK per station for fewer than
    :data:`VECTORISED_INVERSE` stations, else ``S_i^T S_i`` elementwise over the stations
    (``_cholesky_inverse``; equal to rounding)."""
    if len(cov) < VECTORISED_INVERSE:
        return np.linalg.inv(cov)
    X, m = _cholesky_inverse(cov), cov.shape[1]
    W = np.empty((m, m, len(cov)))  # filled by contiguous rows, then laid out per station
    for a in range(m):
        for b in range(a + 1):  # (X^T X)_ab = sum_k>=a X_ka X_kb (X lower triangular, b <= a)
            w = X[a][a] * X[a][b]
            for k in range(a + 1, m):
                w = w + X[k][a] * X[k][b]
            W[a, b] = W[b, a] = w
    return np.ascontiguousarray(np.moveaxis(W, -1, 0))


def _cholesky_inverse(cov: np.ndarray) -> list[list[np.ndarray]]:
    """``X = L^-1`` of the Cholesky factors ``L L^T = Cov_i`` of positive definite (n, m, m), as the rows of its
    lower triangle, ``X[i][j]`` (n,) for j <= i: the factorisation and the forward substitution elementwise
    over the stations, on contiguous (n,) columns.

    Raises:
        numpy.linalg.LinAlgError: a covariance is not positive definite.
    """
    m = cov.shape[1]
    A = np.ascontiguousarray(np.moveaxis(cov, 0, -1))  # (m, m, n)
    L: list[list[np.ndarray]] = []
    for i in range(m):  # row i of L: L_ij = (A_ij - sum_k<j L_ik L_jk) / L_jj, then L_ii
        row: list[np.ndarray] = []
        for j in range(i + 1):
            other = L[j] if j < i else row  # L_jk for k < j (row i itself on the diagonal)
            t = A[i, j] - sum((row[k] * other[k] for k in range(j)), np.zeros(A.shape[2])) if j else A[i, j]
            if j < i:
                row.append(t / L[j][j])
                continue
            if not (t > 0).all():
                raise np.linalg.LinAlgError("Matrix is not positive definite")
            row.append(np.sqrt(t))
        L.append(row)
    X: list[list[np.ndarray]] = []
    for i in range(m):  # X_ii = 1 / L_ii, X_ij = -(sum_{j<=k<i} L_ik X_kj) / L_ii
        inv_d = 1.0 / L[i][i]
        row = [-sum((L[i][k] * X[k][j] for k in range(j, i)), np.zeros(A.shape[2])) * inv_d for j in range(i)]
        X.append([*row, inv_d])
    return X


def squared_distances_logdets(cov: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(r_i^T inv(Cov_i) r_i, log det Cov_i)``, (n,) each, of residuals r (n, 6) under covariances (n, 6, 6).

    numpy's per-station solve and determinant for fewer than :data:`VECTORISED_INVERSE` stations, else from the
    Cholesky factors' inverses elementwise over the stations (``_cholesky_inverse``; equal to rounding).
    """
    if len(cov) < VECTORISED_INVERSE:
        _, logdet = np.linalg.slogdet(cov)
        return np.einsum("na,na->n", r, np.linalg.solve(cov, r[..., None])[..., 0]), logdet
    X = _cholesky_inverse(cov)  # y = L^-1 r, |y|^2 = r^T inv(Cov) r, log det Cov = -2 sum log X_ii
    columns = np.ascontiguousarray(r.T)
    y = [sum((x * columns[j] for j, x in enumerate(row[1:], 1)), row[0] * columns[0]) for row in X]
    d2 = np.sum([yi * yi for yi in y], axis=0)
    return d2, -2.0 * np.sum([np.log(row[-1]) for row in X], axis=0)


def refine(sigmas: dict[str, float], groups: Sequence[NoiseGroup], share: float = 0.1) -> np.ndarray:
    """Start values for ``groups`` from a simpler model's sigmas (e.g. per-axis from isotropic ones).

    Each component takes the variance of the closest component of the same group in ``sigmas``: the same
    label, else the axial one that contains it (``robot_tcp.rx`` from ``robot_tcp.rxy``), else the block
    (``robot_tcp.rx`` from ``robot_tcp.rot``); components of a group ``sigmas`` lacks start at ``share``
    times the largest variance of their block.
    """
    block_max = {"r": max([s**2 for k, s in sigmas.items() if ".r" in k], default=1e-6),
                 "t": max([s**2 for k, s in sigmas.items() if ".t" in k], default=1e-6)}
    out = []
    for group in groups:
        for label, E in group.components():
            if E is None:
                out.append(1.0)
                continue
            if group.structure == "scalar":  # a clock's jitter [s]
                out.append(sigmas.get(label, CLOCK_START_S) ** 2)
                continue
            block = "r" if np.trace(E[:3, :3]) > 0 else "t"
            axis = label.split(".", 1)[1]
            candidates = [label, f"{group.name}.{axis[0]}xy" if axis[1:] in ("x", "y") else label,
                          f"{group.name}.rot" if block == "r" else f"{group.name}.tra"]
            found = [sigmas[c] ** 2 for c in candidates if c in sigmas]
            out.append(found[0] if found else share * block_max[block])
    return np.array(out)


def component_labels(groups: Sequence[NoiseGroup]) -> list[str]:
    """The labels of the components of ``groups``, in order (e.g. "robot_tcp.rot")."""
    return [label for group in groups for label, _ in group.components()]
