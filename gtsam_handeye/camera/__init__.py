"""The camera: what its measurements tell about its poses of the target.

:mod:`gtsam_handeye.camera.pnp`: the covariance of a PnP pose from its corners (pinhole, OpenCV's distortion),
in the frame ``calibrate(..., camera_covariances=...)`` takes, and a Gauss-Newton refinement of the pose.
numpy and gtsam only (OpenCV is not needed: give the detected corners and the pose).
"""

from gtsam_handeye.camera.pnp import (
    PnpEstimate,
    pnp_covariance,
    pnp_covariances,
    pnp_pose_and_covariance,
    project_points,
)

__all__ = ["PnpEstimate", "pnp_covariance", "pnp_covariances", "pnp_pose_and_covariance", "project_points"]
