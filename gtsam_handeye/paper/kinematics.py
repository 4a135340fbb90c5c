"""A 6-axis arm's robot errors where they arise: joint-encoder noise and DH errors seen through the kinematics.

The robot reports ``base_T_tcp`` computed with its *nominal* kinematic parameters from the joint angles its
encoders read; the flange is where the *true* parameters put it at the true joint angles. Per robot (one
trial) the true Denavit-Hartenberg parameters differ from the nominal ones by a fixed error per parameter
(:func:`perturbed_dh`); per station the encoders read the true angles plus white noise. The reading's
error is therefore partly systematic (a smooth function of the configuration, larger with the reach: the
same at every visit of a configuration, correlated across stations) and partly random.

Kinematics (standard DH, Craig's "distal" convention as Universal Robots publishes it): joint ``i`` turns
about ``z_{i-1}`` and

    T_i(q_i) = Rz(theta_i + q_i) @ Tz(d_i) @ Tx(a_i) @ Rx(alpha_i),   base_T_tcp(q) = T_1 @ ... @ T_6,

with the tcp the flange frame (metres, radians). :data:`UR5` and :data:`UR10` are Universal Robots'
published parameters ("DH parameters for calculations of kinematics and dynamics", Universal Robots support
article, universal-robots.com/articles/ur/application-installation/
dh-parameters-for-calculations-of-kinematics-and-dynamics/; ``theta`` offsets 0). Their zero configuration
is the arm stretched along the base's -x axis:
``base_T_tcp(0) = [[1, 0, 0, a2 + a3], [0, 0, -1, -(d4 + d6)], [0, 1, 0, d1 - d5]]``.

Stations (:func:`simulate_robot_errors`): a target on the table in front of the robot (its z axis up), a
camera on the flange (``tcp_T_cam``: optical axis within :data:`MOUNT_TILT_RAD` of the flange's z axis, offset
:data:`MOUNT_OFFSET_M`), camera poses on a cap above the target (:func:`.geometries.cap_stations`: distances
:data:`DISTANCE_RANGE_M`, tilts up to :data:`MAX_TILT_RAD`) reached by joint configurations found by inverse
kinematics (:func:`inverse_kinematics`) from random starts; the camera reads the true pose with the noise of
:mod:`.noise_cases`' camera (``Exp(e_C) @ cam_T_target``, ``e_C`` in the camera axes).

Frames and conventions: ``docs/frames.md``; ``a_T_b`` (4, 4) is the pose of frame b in frame a [m].
numpy and gtsam only (and the package's core and :mod:`.geometries`, :mod:`.noise_cases`).
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np

from gtsam_handeye.geometry.poses import se3, se3_inv, so3_exp
from gtsam_handeye.paper import geometries, noise_cases

JOINTS = 6


@dataclass(frozen=True, eq=False)
class DH:
    """Standard Denavit-Hartenberg parameters of a 6-axis arm, one entry per joint (module docstring).

    Attributes:
        name: the arm's name.
        a: (6,) link lengths along ``x_i`` [m].
        d: (6,) link offsets along ``z_{i-1}`` [m].
        alpha: (6,) link twists about ``x_i`` [rad].
        theta: (6,) joint angle offsets about ``z_{i-1}`` [rad] (added to the joint angles).
    """

    name: str
    a: np.ndarray
    d: np.ndarray
    alpha: np.ndarray
    theta: np.ndarray

    def __post_init__(self) -> None:
        for field in ("a", "d", "alpha", "theta"):
            value = np.asarray(getattr(self, field), dtype=float)
            if value.shape != (JOINTS,) or not np.all(np.isfinite(value)):
                raise ValueError(f"DH {field} must be {JOINTS} finite numbers, got {getattr(self, field)!r}")
            object.__setattr__(self, field, value)

    @property
    def reach(self) -> float:
        """An upper bound of the flange's distance from the shoulder: the sum of the link lengths [m]."""
        return float(np.sum(np.abs(self.a)) + np.sum(np.abs(self.d[1:])))


#: Universal Robots UR5 (published DH parameters, module docstring) [m, rad].
UR5 = DH("UR5", a=np.array([0.0, -0.425, -0.39225, 0.0, 0.0, 0.0]),
         d=np.array([0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823]),
         alpha=np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]), theta=np.zeros(JOINTS))
#: Universal Robots UR10 (published DH parameters, module docstring) [m, rad].
UR10 = DH("UR10", a=np.array([0.0, -0.612, -0.5723, 0.0, 0.0, 0.0]),
          d=np.array([0.1273, 0.0, 0.0, 0.163941, 0.1157, 0.0922]),
          alpha=np.array([np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0]), theta=np.zeros(JOINTS))


def link_transforms(dh: DH, q: np.ndarray) -> np.ndarray:
    """The links' transforms ``T_i(q_i) = Rz(theta_i + q_i) Tz(d_i) Tx(a_i) Rx(alpha_i)``.

    Args:
        dh: the arm's parameters.
        q: (..., 6) joint angles [rad].

    Returns:
        (..., 6, 4, 4) ``T_1 ... T_6`` (``T_i`` is ``{i-1}_T_{i}``) [m].
    """
    q = np.asarray(q, dtype=float)
    if q.shape[-1:] != (JOINTS,):
        raise ValueError(f"joint angles must have {JOINTS} entries in their last axis, got shape {q.shape}")
    th = q + dh.theta
    ct, st = np.cos(th), np.sin(th)
    ca, sa = np.broadcast_to(np.cos(dh.alpha), th.shape), np.broadcast_to(np.sin(dh.alpha), th.shape)
    T = np.zeros(th.shape + (4, 4))
    T[..., 0, 0], T[..., 0, 1], T[..., 0, 2], T[..., 0, 3] = ct, -st * ca, st * sa, dh.a * ct
    T[..., 1, 0], T[..., 1, 1], T[..., 1, 2], T[..., 1, 3] = st, ct * ca, -ct * sa, dh.a * st
    T[..., 2, 1], T[..., 2, 2], T[..., 2, 3] = sa, ca, np.broadcast_to(dh.d, th.shape)
    T[..., 3, 3] = 1.0
    return T


def forward_kinematics(dh: DH, q: np.ndarray) -> np.ndarray:
    """``base_T_tcp(q) = T_1 @ ... @ T_6`` (:func:`link_transforms`): the flange in the base.

    Args:
        dh: the arm's parameters.
        q: (6,) or (N, 6) joint angles [rad].

    Returns:
        (4, 4) or (N, 4, 4) ``base_T_tcp`` [m].
    """
    links = link_transforms(dh, q)
    out = links[..., 0, :, :]
    for i in range(1, JOINTS):
        out = out @ links[..., i, :, :]
    return out


def perturbed_dh(dh: DH, rng: np.random.Generator, length_m: tuple[float, float] = (1e-4, 5e-4),
                 angle_rad: tuple[float, float] = (float(np.deg2rad(0.01)), float(np.deg2rad(0.05)))) -> DH:
    """A robot's true parameters: each of the 24 parameters off the nominal by an error of its own.

    Every error has a magnitude uniform in the range and a random sign, drawn in the order a, d, alpha,
    theta (6 each, then 24 signs).

    Args:
        dh: the nominal parameters.
        rng: source of randomness.
        length_m: [low, high] of the errors of ``a`` and ``d`` [m].
        angle_rad: [low, high] of the errors of ``alpha`` and ``theta`` [rad].

    Returns:
        The true parameters, named ``"<name> (perturbed)"``.
    """
    magnitude = np.concatenate([rng.uniform(*length_m, size=2 * JOINTS), rng.uniform(*angle_rad, size=2 * JOINTS)])
    error = magnitude * rng.choice([-1.0, 1.0], size=4 * JOINTS)
    da, dd, dalpha, dtheta = error.reshape(4, JOINTS)
    return DH(f"{dh.name} (perturbed)", dh.a + da, dh.d + dd, dh.alpha + dalpha, dh.theta + dtheta)


def pose_error(goal: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """(6,) ``Log(inv(goal) @ pose)`` ``[omega (rad); v (m)]`` (``gtsam.Pose3.Logmap``) of two (4, 4) poses."""
    return np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(se3_inv(goal) @ pose)), dtype=float)


def inverse_kinematics(dh: DH, goal: np.ndarray, q0: np.ndarray, iterations: int = 50,
                       tolerance: float = 1e-10) -> np.ndarray | None:
    """Joint angles whose flange is at ``goal``: damped Gauss-Newton on :func:`pose_error` from ``q0``.

    The Jacobian is the forward difference of :func:`forward_kinematics` (step 1e-7 rad), the damping
    1e-6 of its normal matrix's trace.

    Args:
        dh: the arm's parameters.
        goal: (4, 4) the wanted ``base_T_tcp`` [m].
        q0: (6,) the start [rad].
        iterations: the most Gauss-Newton steps.
        tolerance: the largest ``|pose_error|`` accepted [rad, m].

    Returns:
        (6,) joint angles wrapped to [-pi, pi) [rad], or None when the steps do not converge (out of reach,
        or a singular configuration on the way).
    """
    q = np.array(q0, dtype=float)
    step = 1e-7
    for _ in range(iterations):
        r = pose_error(goal, forward_kinematics(dh, q))
        if np.linalg.norm(r) < tolerance:
            return (q + np.pi) % (2 * np.pi) - np.pi
        shifted = q + step * np.eye(JOINTS)
        J = np.array([pose_error(goal, T) for T in forward_kinematics(dh, shifted)]).T - r[:, None]
        J /= step
        N = J.T @ J
        q = q - np.linalg.solve(N + 1e-6 * np.trace(N) / JOINTS * np.eye(JOINTS), J.T @ r)
    return None


#: The target in the base: on the table (the base's z = 0 plane) in front of the robot (the base's -x side,
#: where the arm points at its zero configuration), x and y ranges [m].
TARGET_X_RANGE_M: tuple[float, float] = (-0.65, -0.45)
#: The target's y range in the base [m] (:data:`TARGET_X_RANGE_M`).
TARGET_Y_RANGE_M: tuple[float, float] = (-0.2, 0.2)
#: Camera-to-target distances [m].
DISTANCE_RANGE_M: tuple[float, float] = (0.3, 0.8)
#: The largest tilt of the line of sight from the target normal [rad].
MAX_TILT_RAD: float = float(np.deg2rad(45.0))
#: The camera's mount on the flange: its optical axis within this angle of the flange's z axis [rad] ...
MOUNT_TILT_RAD: float = float(np.deg2rad(15.0))
#: ... and its centre this far from the flange's centre: lateral, along the flange's z axis [m].
MOUNT_OFFSET_M: tuple[float, float] = (0.08, 0.05)
#: The wrist centre (joint 5's origin) at most this share of the arm's reach from the shoulder.
MAX_REACH_SHARE: float = 0.9
#: Every joint's origin at least this high above the table (the base's z = 0 plane) [m].
MIN_HEIGHT_M: float = 0.05
#: Joint-encoder noise [rad] per joint and reading (0.015 deg).
ENCODER_STD_RAD: float = float(np.deg2rad(0.015))
#: The IK starts about a posture above the table (elbow up, the flange's z axis down) [rad] ...
HOME_Q: np.ndarray = np.array([0.0, -np.pi / 2, np.pi / 2, -np.pi / 2, -np.pi / 2, 0.0])
#: ... spread uniformly by up to this much per joint [rad].
START_SPREAD_RAD: float = 0.4


@dataclass(frozen=True, eq=False)
class RobotErrorData:
    """One robot's stations: the readings through the nominal kinematics and the truth.

    Attributes:
        base_T_tcp: (N, 4, 4) robot readings: the nominal kinematics at the encoders' angles [m].
        cam_T_target: (N, 4, 4) camera readings of the target (with the camera's noise) [m].
        tcp_T_cam: (4, 4) the true hand-eye [m].
        base_T_target: (4, 4) the true robot-world [m].
        base_T_tcp_true: (N, 4, 4) the true flange poses (the true kinematics at the true angles) [m].
        q: (N, 6) the true joint angles [rad]; q_read: (N, 6) the encoders' readings of them [rad].
        nominal: the nominal parameters; true: the robot's true parameters.
    """

    base_T_tcp: np.ndarray
    cam_T_target: np.ndarray
    tcp_T_cam: np.ndarray
    base_T_target: np.ndarray
    base_T_tcp_true: np.ndarray
    q: np.ndarray
    q_read: np.ndarray
    nominal: DH
    true: DH


def camera_mount(rng: np.random.Generator) -> np.ndarray:
    """A camera on the flange, ``tcp_T_cam`` (4, 4) [m]: a turn about the flange's z axis (uniform), a tilt
    of its optical axis (uniform in area up to :data:`MOUNT_TILT_RAD`, uniform azimuth), the centre
    :data:`MOUNT_OFFSET_M` off the flange's (lateral in a uniform direction, and along z)."""
    spin, cos_tilt = rng.uniform(0.0, 2 * np.pi), rng.uniform(np.cos(MOUNT_TILT_RAD), 1.0)
    azimuth, direction = rng.uniform(0.0, 2 * np.pi), rng.uniform(0.0, 2 * np.pi)
    tilt_axis = np.array([np.cos(azimuth), np.sin(azimuth), 0.0])
    R = so3_exp(tilt_axis * np.arccos(cos_tilt)) @ so3_exp(np.array([0.0, 0.0, spin]))
    lateral, along = MOUNT_OFFSET_M
    return se3(R, np.array([lateral * np.cos(direction), lateral * np.sin(direction), along]))


def table_target(rng: np.random.Generator) -> np.ndarray:
    """The target on the table, ``base_T_target`` (4, 4) [m]: its z axis up, turned uniformly about it, at x and
    y uniform in :data:`TARGET_X_RANGE_M` and :data:`TARGET_Y_RANGE_M`, z = 0."""
    spin = rng.uniform(0.0, 2 * np.pi)
    return se3(so3_exp(np.array([0.0, 0.0, spin])), np.array([rng.uniform(*TARGET_X_RANGE_M),
                                                               rng.uniform(*TARGET_Y_RANGE_M), 0.0]))


def reachable_configuration(dh: DH, goal: np.ndarray, rng: np.random.Generator, attempts: int = 8) -> np.ndarray | None:
    """Joint angles (6,) [rad] reaching ``goal`` (``base_T_tcp``, (4, 4) [m]) from random starts about
    :data:`HOME_Q` (spread :data:`START_SPREAD_RAD`), with the wrist centre within :data:`MAX_REACH_SHARE` of
    the reach, every joint :data:`MIN_HEIGHT_M` above the table and the upper arm above the horizontal; None
    when no start of ``attempts`` converges to such a configuration."""
    for _ in range(attempts):
        q = inverse_kinematics(dh, goal, HOME_Q + rng.uniform(-START_SPREAD_RAD, START_SPREAD_RAD, JOINTS))
        if q is not None and _plausible(dh, q):
            return q
    return None


def _plausible(dh: DH, q: np.ndarray) -> bool:
    """Whether a configuration is one an arm above a table takes (:func:`reachable_configuration`)."""
    origins, T = [], np.eye(4)
    for link in link_transforms(dh, q):
        T = T @ link
        origins.append(T[:3, 3])
    shoulder = np.array([0.0, 0.0, dh.d[0]])
    wrist = origins[JOINTS - 2]
    return bool(np.linalg.norm(wrist - shoulder) <= MAX_REACH_SHARE * dh.reach
                and min(o[2] for o in origins[1:]) >= MIN_HEIGHT_M and -np.pi < q[1] < 0.0)


def station_configurations(dh: DH, tcp_T_cam: np.ndarray, base_T_target: np.ndarray, n: int,
                           rng: np.random.Generator, max_draws: int = 50) -> np.ndarray:
    """``n`` joint configurations (n, 6) [rad] whose camera looks at the target from the cap of
    :data:`DISTANCE_RANGE_M` and :data:`MAX_TILT_RAD` (:func:`.geometries.cap_stations`, roll +-180 deg),
    each drawn until the arm reaches it (:func:`reachable_configuration`, with ``dh``).

    Raises:
        RuntimeError: ``max_draws`` draws in a row are out of reach.
    """
    out = np.empty((n, JOINTS))
    for k in range(n):
        for _ in range(max_draws):
            target_T_cam = geometries.cap_stations(rng, 1, DISTANCE_RANGE_M, MAX_TILT_RAD, (-np.pi, np.pi))[0]
            q = reachable_configuration(dh, base_T_target @ target_T_cam @ se3_inv(tcp_T_cam), rng)
            if q is not None:
                out[k] = q
                break
        else:
            raise RuntimeError(f"no reachable station in {max_draws} draws: move the target closer to the robot")
    return out


def visiting_order(q: np.ndarray) -> np.ndarray:
    """The order a robot program visits configurations in: a nearest-neighbour tour in joint space (Euclidean,
    [rad]) from the first.

    Args:
        q: (N, 6) joint angles [rad].

    Returns:
        (N,) a permutation of ``range(N)`` starting with 0.
    """
    left = list(range(1, len(q)))
    order = [0]
    while left:
        gaps = np.linalg.norm(q[left] - q[order[-1]], axis=1)
        order.append(left.pop(int(np.argmin(gaps))))
    return np.array(order)


def simulate_robot_errors(rng: np.random.Generator, n: int = 20, arm: DH = UR10, dh_errors: bool = True,
                          encoder_std_rad: float = ENCODER_STD_RAD, camera_cov: np.ndarray | None = None,
                          ordered: bool = True) -> RobotErrorData:
    """One robot's calibration data with robot errors from the kinematics (module docstring).

    Draws, in this order: the true parameters (:func:`perturbed_dh`, when ``dh_errors``), ``tcp_T_cam``
    (:func:`camera_mount`), ``base_T_target`` (:func:`table_target`), the stations' joint angles
    (:func:`station_configurations`, then put in :func:`visiting_order`), the encoder noise (n, 6), then the
    camera noise (:func:`.noise_cases.sample_noise`).

    Args:
        rng: source of randomness.
        n: number of stations.
        arm: the nominal parameters (the robot's own reckoning).
        dh_errors: perturb the true parameters (else the true kinematics is the nominal).
        encoder_std_rad: the encoders' noise per joint [rad].
        camera_cov: (6, 6) camera covariance in the camera axes ``[omega (rad^2); v (m^2)]``; None: the
            camera of :mod:`.noise_cases` (0.05 deg; 0.2, 0.2, 0.8 mm).
        ordered: the stations in the order a program visits them (:func:`visiting_order`: neighbouring
            stations have similar configurations, so similar systematic errors), else in the order drawn.

    Returns:
        The stations and the truth.
    """
    true = perturbed_dh(arm, rng) if dh_errors else arm
    tcp_T_cam, base_T_target = camera_mount(rng), table_target(rng)
    q = station_configurations(true, tcp_T_cam, base_T_target, n, rng)
    if ordered:
        q = q[visiting_order(q)]
    q_read = q + encoder_std_rad * rng.standard_normal(q.shape)
    base_T_tcp_true = forward_kinematics(true, q)
    cam_T_target = se3_inv(tcp_T_cam) @ se3_inv(base_T_tcp_true) @ base_T_target
    cov = noise_cases.diagonal_covariance(noise_cases.CAMERA_ROT_STD_RAD, np.array(noise_cases.CAMERA_TRA_STD_M)) \
        if camera_cov is None else np.asarray(camera_cov, dtype=float)
    noise = noise_cases.sample_noise(rng, np.broadcast_to(cov, (n, 6, 6)))
    return RobotErrorData(forward_kinematics(arm, q_read), noise_cases.perturb_camera(cam_T_target, noise), tcp_T_cam,
                          base_T_target, base_T_tcp_true, q, q_read, arm, true)
