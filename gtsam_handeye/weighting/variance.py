"""Noise groups and their variance components: the paper's automatic weighting generalised.

Frames: see docs/frames.md. The paper re-estimates two sigmas (rotation, translation) from the residuals
between solves (Sec. III-D). Here every sensor's error is a *noise group* in the sensor's own frame, and
each group has a few variance components that are re-estimated the same way, between solves::

    group        the error it stands for                                  its map G_i to the residual
    robot_tcp    robot reading, right perturbation (tcp frame)            I
    robot_base   robot reading, left perturbation (base frame)            Ad(inv(M_i))
    camera       camera reading in the camera frame                       Ad(X) (eye-in-hand), Ad(X) Ad(inv(B_i))
                                                                          (eye-to-hand), Ad(X) for motions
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
from gtsam_handeye.weighting.selected import ChainLayout

GROUPS = ("robot_tcp", "robot_base", "camera", "drift", "clock")
STRUCTURES = ("isotropic", "rotation", "axial", "diagonal", "given", "scalar")
#: Smallest variance kept per axis [rad^2 or m^2]: noise-free data must not make a covariance singular.
VARIANCE_FLOOR = 1e-24
_AXES = ("rx", "ry", "rz", "tx", "ty", "tz")
#: Fisher scoring (its K x K matrix costs K^2 n) is used up to this many components x stations; above,
#: the multiplicative step alone (many stations make the estimate precise in few steps anyway).
FISHER_SCORING_LIMIT = 20_000
#: Above this many estimated coordinates p (e.g. a drift model's robot-world pose per station) the sums use
#: each station's own columns (its keys) only: the information is summed from each station's blocks and
#: the covariance C gathered per station (C itself is one p x p inverse).
SPARSE_COLUMNS = 60
#: Every variance of a covariance is kept at least this fraction of its block's mean (see covariances()).
RELATIVE_FLOOR = 1e-6
#: From this many stations on, the stations' 6x6 Cholesky factors and inverses are computed elementwise over
#: the stations (:func:`sqrt_information`, :func:`inverse_covariances`), not by one LAPACK call each.
VECTORISED_INVERSE = 100


@dataclass(frozen=True)
class NoiseGroup:
    """One sensor's error and how its covariance is parameterised.

    Attributes:
        name: "robot_tcp", "robot_base", "camera" or "drift" (see the module docstring).
        structure: "isotropic" (per-axis variance of rotation and of translation: 2 components),
            "rotation" (the rotation block only, isotropic: 1), "axial" (symmetric about the frame's z axis,
            e.g. a camera's optical axis: rotation about x/y and about z, translation along x/y and along z:
            4), "diagonal" (one per axis: 6) or "given"
            (camera only: the caller's per-station covariances times one scale).
    """

    name: str
    structure: str = "isotropic"

    def __post_init__(self) -> None:
        if self.name not in GROUPS:
            raise ValueError(f"noise group must be one of {GROUPS}, got {self.name!r}")
        if self.structure not in STRUCTURES:
            raise ValueError(f"structure must be one of {STRUCTURES}, got {self.structure!r}")
        if self.structure == "given" and self.name != "camera":
            raise ValueError("only the camera group can use given per-station covariances")
        if (self.structure == "scalar") != (self.name == "clock"):
            raise ValueError("the clock group (and only it) has one scalar component: structure='scalar'")

    def components(self) -> list[tuple[str, np.ndarray | None]]:
        """``(label, E)`` per component: E (6, 6) the pattern (read-only), None for the given covariances."""
        return list(_components(self.name, self.structure))


@functools.lru_cache(maxsize=64)
def _components(name: str, structure: str) -> tuple[tuple[str, np.ndarray | None], ...]:
    """:meth:`NoiseGroup.components` of a group, built once per group (the patterns read-only)."""
    out: list[tuple[str, np.ndarray | None]] = []
    if structure == "given":
        out.append((f"{name}.given", None))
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
#: "axial": both; "anisotropic": per-axis errors of every sensor in its frame.
MODELS: dict[str, tuple[NoiseGroup, ...]] = {
    "isotropic": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation")),
    "tool": (NoiseGroup("robot_tcp", "axial"), NoiseGroup("robot_base", "rotation")),
    "camera": (NoiseGroup("robot_tcp"), NoiseGroup("robot_base", "rotation"), NoiseGroup("camera", "axial")),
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


def group_maps(term: HandEyeTerm, poses: dict[int, np.ndarray], camera_frame: str) -> dict[str, np.ndarray | None]:
    """The maps G_i (n, 6, 6) of each noise group onto the residuals of ``term`` (None: not applicable).

    Args:
        term: the hand-eye term.
        poses: the current (4, 4) pose of each of the term's keys.
        camera_frame: "mounted" (eye-in-hand: the camera is the mounted frame) or "fixed" (eye-to-hand).
    """
    n = term.size
    if isinstance(term, (DriftTerm, DriftChainTerm)):
        walk = np.sqrt(np.atleast_1d(term.steps))[:, None, None] * np.eye(6)
        return {"robot_tcp": None, "robot_base": None, "camera": None, "drift": walk, "clock": None}
    if isinstance(term, DriftStationTerm):  # the stations' maps, each on its own robot-world pose
        base = term.base_poses([poses[k] for k in term.keys])
        return group_maps(term.stations, dict(zip(term.stations.keys, base)), camera_frame)
    if isinstance(term, (StationTerm, StationCameraTerm, RobotWorldTerm, StreamStationTerm)):
        measured = term.base_T_tcp
    elif isinstance(term, (MotionTerm, MotionCameraTerm)):
        measured = term.tcp_i_T_tcp_j
    else:
        raise TypeError(f"no noise groups for {type(term).__name__}")
    maps: dict[str, np.ndarray | None] = {
        "robot_tcp": np.broadcast_to(np.eye(6), (n, 6, 6)),
        "robot_base": adjoint(se3_inv(measured)),
        "camera": None,
        "drift": None,
        "clock": None,
    }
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
    if isinstance(term, MotionTerm) or camera_frame == "mounted":
        maps["camera"] = np.broadcast_to(ad_x, (n, 6, 6))
    else:
        maps["camera"] = ad_x @ adjoint(se3_inv(term.fixed_T_mounted))
    return maps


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
    maps = group_maps(term, poses, camera_frame)
    out = []
    for group in groups:
        G = maps[group.name]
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


def scoring_step(theta: np.ndarray, q: np.ndarray, trace: np.ndarray, S: np.ndarray | None,
                 quasi: bool = False) -> np.ndarray:
    """One step of the fixed point ``q_k = tr(P Q_k)``: Fisher scoring when it is safe, else multiplicative.

    Fisher scoring (restricted ML's Newton step, ``S theta = q``) converges in a few steps but can
    overshoot when components are nearly collinear (per-axis robot and camera errors); it is taken only
    when every component stays within a factor 10 of its current value. The multiplicative step
    ``theta_k q_k / tr(P Q_k)`` has the same fixed point and always stays positive. ``quasi``: S is an
    approximation of the Fisher matrix (:class:`RemlSums` on each station's columns); the step is then
    ``theta + S^-1 (q - trace)``, whose fixed point is q = trace whatever the approximation.
    """
    newton = None
    if S is not None:
        try:
            newton = theta + np.linalg.solve(S, q - trace) if quasi else np.linalg.solve(S, q)
        except np.linalg.LinAlgError:
            newton = None
    if (newton is not None and np.isfinite(newton).all() and (newton > 0.1 * theta).all()
            and (newton < 10.0 * theta).all()):
        return np.maximum(newton, VARIANCE_FLOOR)
    step = np.where(trace > 0, theta * q / np.maximum(trace, 1e-300), theta)
    return np.maximum(step, VARIANCE_FLOOR)


def inverse_information(N: np.ndarray, symmetrise: bool = True) -> np.ndarray:
    """Inverse of a symmetric information matrix; the pseudo-inverse when it is singular (an undetermined
    direction). ``symmetrise``: return ``(C + C^T) / 2`` (the re-estimation's sums take C as it is)."""
    try:
        out = np.linalg.inv(N)
    except np.linalg.LinAlgError:
        out = np.linalg.pinv(N, hermitian=True)
    return 0.5 * (out + out.T) if symmetrise else out


class RemlSums:
    """The sums of one step of the variance-component fixed point (module docstring) at one point.

    With ``W_i = inv(Cov_i)``, ``C = inv(n_other + sum_i J_i^T W_i J_i)`` and ``P = W - W J C J^T W`` (the
    projected weight, 6N x 6N; only its diagonal blocks ``P_i = W_i - V_i``, ``V_i = U_i C U_i^T``,
    ``U_i = W_i J_i``, are formed):

        q_k = sum_i r_i^T W_i Q_k,i W_i r_i,      trace_k = tr(P Q_k) = sum_i tr(P_i Q_k,i),
        S_kl = tr(P Q_k P Q_l) = sum_i tr((W_i - 2 V_i) Q_k,i W_i Q_l,i) + tr(C A_k C A_l),

    ``A_k = sum_i U_i^T Q_k,i U_i``: the Fisher information of the components is S/2 (restricted ML).
    The residuals, Jacobians and component matrices are fixed at construction (one linearisation point);
    each call takes the covariances of the current components. Work per call: N 6x6 inverses and a few
    batched products over all N stations at once (none per station or per term): O(K N p^2), with S
    O(K^2 N) more.

    Args:
        r: (N, 6) residuals [rad, m].
        J: (N, 6, p) their Jacobians with respect to the p estimated tangent coordinates; with ``support``,
            (N, 6, m) each station's Jacobian on its own m columns.
        Q: (K, N, 6, 6) component matrices (:func:`component_matrices`), symmetric.
        support: None, or (N, m) the columns of each station (``p`` for padding, whose Jacobian is zero).
        p: the number of coordinates (needed with ``support``).
        layout: with ``support``: the chain layout of the columns
            (:class:`~gtsam_handeye.weighting.selected.ChainLayout`), or None.

    The sparse form: with ``support`` (or more than :data:`SPARSE_COLUMNS` coordinates of which each
    station sees a few: then found from J), only each station's block of C is used. With a ``layout`` they
    come from the selected inverse of the information summed from the stations' (m, m) blocks (sparse:
    never a p x p matrix); without, from the dense inverse. S's ``tr(C A_k C A_l)`` (O(K p^3) densely) is
    then summed over the pairs of each station with itself (``exact_fisher`` false: the step is the
    quasi-Newton one of :func:`scoring_step`, whose fixed point is unchanged).
    """

    def __init__(self, r: np.ndarray, J: np.ndarray, Q: np.ndarray, support: np.ndarray | None = None,
                 p: int | None = None, layout: ChainLayout | None = None) -> None:
        self.K, self.n = Q.shape[0], Q.shape[1]
        self.p = J.shape[2] if support is None else int(p if p is not None else support.max())
        self.Q = Q
        self.Qf_t = Q.reshape(self.K, self.n * 36).T
        self.support = support
        self.layout = layout if support is not None else None
        if support is None and self.p > SPARSE_COLUMNS:  # each station's columns (padded with the zero column p)
            live = np.any(J != 0.0, axis=1)  # (N, p)
            m = int(live.sum(axis=1).max())
            if 3 * m < self.p:
                order = np.argsort(~live, axis=1, kind="stable")[:, :m]
                self.support = np.where(np.take_along_axis(live, order, axis=1), order, self.p)
                J = np.concatenate((J, np.zeros((self.n, 6, 1))), axis=2)
                J = np.take_along_axis(J, self.support[:, None, :], axis=2)  # (N, 6, m)
        self.width = J.shape[2]
        self.exact_fisher = self.support is None
        self.cols = np.concatenate((J, r[:, :, None]), axis=2)  # [J | r]: W [J | r] = [U | W r]
        self.J_t = self.cols.reshape(self.n * 6, self.width + 1)[:, :self.width].T  # (p, 6N)
        #: log det of the information at the last call's covariances.
        self.logdet = float("nan")
        self._buffers: dict[str, np.ndarray] = {}
        #: The last call's key and sums on few stations without other information (a screen's prediction and
        #: its next iteration ask for the same sums).
        self._last: tuple[tuple[bytes, bool], tuple[np.ndarray, np.ndarray, np.ndarray | None]] | None = None

    def _scatter(self, blocks: np.ndarray) -> np.ndarray:
        """The (p + 1, p + 1) sum of the stations' (n, m, m) blocks at their columns (:attr:`support`)."""
        assert self.support is not None
        size = self.p + 1
        flat = (self.support[:, :, None] * size + self.support[:, None, :]).ravel()
        return np.bincount(flat, weights=blocks.ravel(), minlength=size * size).reshape(size, size)

    def _own_covariance(self, blocks: np.ndarray, n_other: np.ndarray | None, rhs: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray | None]:
        """Each station's (m, m) block of C, and ``C rhs`` (None without ``rhs``), from the stations'
        information blocks (n, m, m) and ``n_other``.

        ``n_other``: None, (p, p) dense, or packed in the :attr:`layout` (its selected inverse is used
        unless ``n_other`` is dense).
        """
        assert self.support is not None
        if self.layout is not None and (n_other is None or n_other.ndim == 1):
            packed = self.layout.pack(blocks)
            if n_other is not None:
                packed += n_other
            try:
                C_own, x, self.logdet = self.layout.covariance_blocks(packed, rhs)
                return C_own, x
            except np.linalg.LinAlgError:  # a direction without information: the pseudo-inverse below
                pass
        p, idx = self.p, self.support
        N = self._scatter(blocks)[:p, :p]
        if n_other is not None and n_other.ndim == 2:
            N = N + n_other
        elif n_other is not None:
            raise ValueError("a packed n_other needs the chain layout")
        C = np.zeros((p + 1, p + 1))  # with the zero row and column of the padding
        C[:p, :p] = inverse_information(N, symmetrise=False)
        sign, logdet = np.linalg.slogdet(N)
        self.logdet = float(logdet) if sign > 0 else -np.inf
        return C[idx[:, :, None], idx[:, None, :]], None if rhs is None else C[:p, :p] @ rhs

    def _work(self, name: str, shape: tuple[int, ...]) -> np.ndarray:
        """A workspace array of ``shape`` for one call's temporaries, reused by the next call (on many stations
        fresh multi-megabyte arrays cost as much in page faults as the products that fill them)."""
        buffer = self._buffers.get(name)
        if buffer is None or buffer.shape != shape:
            buffer = self._buffers[name] = np.empty(shape)
        return buffer

    def _fitted(self, U: np.ndarray, C: np.ndarray) -> np.ndarray:
        """``V_i = U_i C U_i^T`` (n, 6, 6) (C (w, w) shared, or (n, w, w) per station), in the workspace."""
        UC = np.matmul(U, C, out=self._work("UC", U.shape))
        return np.matmul(UC, np.swapaxes(U, -1, -2), out=self._work("V", (self.n, 6, 6)))

    def gradient(self, cov: np.ndarray) -> np.ndarray:
        """``g = sum_i J_i^T W_i r_i`` (p,): the gradient of half the stations' cost at the covariances ``cov``."""
        W = inverse_covariances(cov)
        return self._gradient(W @ self.cols[:, :, :self.width])

    def _gradient(self, U: np.ndarray) -> np.ndarray:
        g = np.swapaxes(U, -1, -2) @ self.cols[:, :, self.width, None]  # (n, w, 1): U_i^T r_i
        if self.support is None:
            return g.sum(axis=0)[:, 0]
        return np.bincount(self.support.ravel(), weights=g.ravel(), minlength=self.p + 1)[:self.p]

    def information_logdet(self, cov: np.ndarray, n_other: np.ndarray | None) -> float:
        """``log det N`` of the information ``n_other + sum_i J_i^T W_i J_i`` at the covariances ``cov``."""
        W = inverse_covariances(cov)
        U = W @ self.cols[:, :, :self.width]
        if self.support is not None:
            self._own_covariance(np.swapaxes(self.cols[:, :, :self.width], -1, -2) @ U, n_other)
            return self.logdet
        sign, logdet = np.linalg.slogdet(self.J_t @ U.reshape(self.n * 6, self.width) + (
            0.0 if n_other is None else n_other))
        return float(logdet) if sign > 0 else -np.inf

    def __call__(self, cov: np.ndarray, n_other: np.ndarray | None, scoring: bool,
                 shift_from: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """``(q, trace, S)``: (K,), (K,) and (K, K) (None unless ``scoring``) at the covariances ``cov``.

        Args:
            cov: (N, 6, 6) the covariances at the current components (:func:`covariances`).
            n_other: information about the same coordinates from other factors: None, (p, p), or packed in
                the :attr:`layout` (:meth:`~gtsam_handeye.weighting.selected.ChainLayout.pack`).
            scoring: also form S.
            shift_from: None (q from the residuals as they are), or the :meth:`gradient` ``g_0`` at the
                covariances the point was solved with: q then takes the residuals of the linearised
                re-solve at ``cov``, ``r_i + J_i dx`` with ``dx = -C (g - g_0)`` (the Gauss-Newton step the
                changed weights ask for; zero at a solution with these weights): each step is then the
                restricted-likelihood step of the linearised model, not one at poses held fixed.
        """
        cached = n_other is None and shift_from is None and self.n < VECTORISED_INVERSE
        key = (cov.tobytes(), scoring) if cached else None
        if key is not None and self._last is not None and self._last[0] == key:
            return self._last[1]
        out = self._sums(cov, n_other, scoring, shift_from)
        if key is not None:
            self._last = (key, out)
        return out

    def _sums(self, cov: np.ndarray, n_other: np.ndarray | None, scoring: bool,
              shift_from: np.ndarray | None) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        """:meth:`__call__` computed."""
        K, n, Q = self.K, self.n, self.Q
        w = self.width
        W = inverse_covariances(cov)
        WC = np.matmul(W, self.cols, out=self._work("WC", (n, 6, w + 1)))  # [U | W r]
        U = WC[:, :, :w]
        Wr = WC[:, :, w]
        rhs = None if shift_from is None else self._gradient(U) - shift_from
        if self.support is not None:  # N summed from each station's own blocks, C's blocks per station
            C_own, dx = self._own_covariance(np.swapaxes(self.cols[:, :, :w], -1, -2) @ U, n_other, rhs)
            V = self._fitted(U, C_own)
            if dx is not None:  # W (r + J dx) = W r + U dx at each station's columns
                Wr = Wr - (U @ np.append(dx, 0.0)[self.support][:, :, None])[:, :, 0]
        else:
            U_flat = WC.reshape(n * 6, w + 1)[:, :w]
            N = self.J_t @ U_flat
            C = inverse_information(N if n_other is None else n_other + N, symmetrise=False)
            V = self._fitted(U, C)  # (n, 6, 6): the fitted part of W
            if rhs is not None:
                Wr = Wr - U @ (C @ rhs)
        Y = self._work("Y", (2, n, 6, 6))
        np.multiply(Wr[:, :, None], Wr[:, None, :], out=Y[0])
        np.subtract(W, V, out=Y[1])  # P_i = W_i - V_i
        q, trace = Y.reshape(2, n * 36) @ self.Qf_t  # (K,) each: <Q_k, Wr Wr^T>, <Q_k, P> = tr(P Q_k)
        if not scoring:
            return q, trace, None
        if self.support is None:
            return q, trace, fisher_matrix(W, V, Q, U, C, Y[1])
        # sum_i tr((W - 2V) Q_k W Q_l) as in fisher_matrix, tr(C A_k C A_l) over the pairs of a station with itself
        S = (np.subtract(Y[1], V)[None] @ Q).reshape(K, n * 36) @ (Q @ W[None]).reshape(K, n * 36).T
        CB = C_own[None] @ (np.swapaxes(U, -1, -2)[None] @ (Q @ U[None]))  # (K, n, m, m)
        return q, trace, S + CB.reshape(K, -1) @ np.swapaxes(CB, -1, -2).reshape(K, -1).T


def fisher_matrix(W: np.ndarray, V: np.ndarray, Q: np.ndarray, U: np.ndarray, C: np.ndarray,
                  P: np.ndarray | None = None) -> np.ndarray:
    """``S_kl = tr(P Q_k P Q_l)``, the restricted likelihood's information of the components (times 2).

    ``P = W - W J C J^T W``; with ``V_i = U_i C U_i^T`` and ``A_k = sum_i U_i^T Q_k,i U_i``:

        S_kl = sum_i tr((W_i - 2 V_i) Q_k,i W_i Q_l,i) + tr(C A_k C A_l).

    Args:
        W: (n, 6, 6) the weights ``inv(Cov_i)``.
        V: (n, 6, 6) ``U_i C U_i^T``.
        Q: (K, n, 6, 6) the component matrices.
        U: (n, 6, p) ``W_i J_i``.
        C: (p, p) the covariance of the p coordinates (it may include other factors' information).
        P: optional (n, 6, 6) ``W - V`` when the caller has it.

    Returns:
        (K, K).
    """
    K, n, p = Q.shape[0], Q.shape[1], U.shape[2]
    # sum_i tr((W - 2V) Q_k W Q_l) = <(W - 2V) Q_k, (W Q_l)^T> and (W Q_l)^T = Q_l W (both symmetric).
    S = (np.subtract(W - V if P is None else P, V)[None] @ Q).reshape(K, n * 36) @ (Q @ W[None]).reshape(K, n * 36).T
    QU = Q @ U[None]  # (K, n, 6, p)
    CA = C @ (U.reshape(n * 6, p).T @ QU.reshape(K, n * 6, p))  # (K, p, p): C A_k
    return S + CA.reshape(K, -1) @ np.swapaxes(CA, -1, -2).reshape(K, -1).T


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
