"""The calibration pipeline and its front ends: calibrate(), the joint models, calibrate_streams()."""
