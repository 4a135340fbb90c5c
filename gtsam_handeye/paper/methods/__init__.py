"""The seven calibration methods compared by Strobl & Hirzinger (IROS 2006, Sec. IV), behind one registry.

Every method is a :class:`~.common.MethodFunction` on eye-in-hand data, robot pose first::

    f(base_T_tcp (N, 4, 4), cam_T_target (N, 4, 4), ratio=None) -> MethodResult

and returns the hand-eye ``tcp_T_cam`` and the robot-world ``base_T_target`` [m]. Each is registered in
:data:`METHODS` as a :class:`~.common.Method` (name, function, formulation, weighting).

Letters. Frames and the ``a_T_b`` convention: ``docs/frames.md``. In this package (and every docstring
of :mod:`gtsam_handeye.paper`) A is the robot side, ``base_T_tcp[i]`` or the tcp motion
``tcp_i_T_tcp_j``; B the sensor side, ``fixed_T_mounted[i]`` (here ``target_T_cam[i]``) or the mounted
frame's motion (here ``cam_i_T_cam_j``); X the hand-eye ``tcp_T_cam``; Z the robot-world
``base_T_target``; the loops read::

    A_i X = Z B_i:   base_T_tcp[i] @ tcp_T_cam = base_T_target @ target_T_cam[i]
    A_k X = X B_k:   tcp_i_T_tcp_j @ tcp_T_cam = tcp_T_cam @ cam_i_T_cam_j

The paper, and the papers of the baselines it cites, write the loop inverted: their A_i =
``target_T_cam[i]``, B_i = ``base_T_tcp[i]``, X = ``cam_T_tcp``, Z = ``target_T_base`` (the motions
likewise: A = ``cam_i_T_cam_j``, B = ``tcp_i_T_tcp_j``). The methods' docstrings quote the papers' costs
in this package's letters and frame names.

The AX = XB methods use the N - 1 consecutive motions (i, i + 1), as the paper's sums do
(:func:`~.common.consecutive_motions`), and report ``base_T_target`` as the chordal mean over the
stations (:func:`~.common.axxb_result`), the same for all of them.

Methods (:data:`METHODS`, in the paper's order; upper case AX=ZB, lower case AX=XB), by family:

    name  form   module           ratio=None             what
    SE    AX=ZB  metric           automatic              the paper's metric on SE(3), gtsam_handeye.calibrate
    FN    AX=ZB  horaud_dornaika  lambda1 = lambda2 = 1  Dornaika & Horaud 1998, Frobenius norms + penalties
    LI    AX=ZB  linear           - (unweighted)         linear quaternion solution in rotation, then translation
    se    AX=XB  metric           automatic              the paper's metric on SE(3), gtsam_handeye.calibrate
    nl    AX=XB  horaud_dornaika  the paper's policy     Horaud & Dornaika 1995, quaternion + penalty
    dq    AX=XB  linear           - (unweighted)         Daniilidis 1999, dual quaternions
    li    AX=XB  linear           - (unweighted)         Tsai & Lenz 1989, linear LS in rotation, then translation

``ratio`` is the rotation/translation weighting of the weighted methods (``Method.weighted``), the
position/orientation precision ratio ``sigma_tra / sigma_rot`` [m/rad] of the paper's Sec. III-C, each
in the method's own sense; None selects each method's default (``Method.default_weighting``). The
unweighted methods have no weighting to set and raise ``ValueError`` for any ``ratio`` other than None.

All methods use numpy (and GTSAM for SE/se), never modify their inputs, and raise ``ValueError`` for bad
input (shapes, NaN/inf, non-rotations, fewer than 3 stations, rotations all about one axis) or a bad
``ratio``. OpenCV's solvers are registered in the same form in :mod:`gtsam_handeye.paper.opencv`.

Reference: K. H. Strobl, G. Hirzinger, "Optimal hand-eye calibration", IEEE/RSJ IROS 2006; Sec. III a-d
for the baselines' metrics, Sec. IV for the comparison.
"""

from __future__ import annotations

from gtsam_handeye.paper.methods.common import (
    FORMULATIONS,
    Method,
    MethodFunction,
    MethodResult,
)
from gtsam_handeye.paper.methods.horaud_dornaika import FN, nl, nl_policy_ratio
from gtsam_handeye.paper.methods.linear import LI, dq, li
from gtsam_handeye.paper.methods.metric import SE, se

#: The seven methods by the paper's names, in the paper's order (Figs. 3-7, Table I).
METHODS: dict[str, Method] = {
    m.name: m
    for m in (
        Method("SE", SE, "AX=ZB", weighted=True, default_weighting="automatic",
               reference="Strobl & Hirzinger 2006"),
        Method("FN", FN, "AX=ZB", weighted=True, default_weighting="lambda1 = lambda2 = 1",
               reference="Dornaika & Horaud 1998"),
        Method("LI", LI, "AX=ZB", weighted=False, reference="Zhuang, Roth & Sudhakar 1994"),
        Method("se", se, "AX=XB", weighted=True, default_weighting="automatic",
               reference="Strobl & Hirzinger 2006"),
        Method("nl", nl, "AX=XB", weighted=True, default_weighting="the paper's policy",
               reference="Horaud & Dornaika 1995"),
        Method("dq", dq, "AX=XB", weighted=False, reference="Daniilidis 1999"),
        Method("li", li, "AX=XB", weighted=False, reference="Tsai & Lenz 1989"),
    )
}

__all__ = [
    "FN",
    "FORMULATIONS",
    "LI",
    "METHODS",
    "SE",
    "Method",
    "MethodFunction",
    "MethodResult",
    "dq",
    "li",
    "nl",
    "nl_policy_ratio",
    "se",
]
