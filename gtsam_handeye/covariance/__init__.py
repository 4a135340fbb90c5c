"""Uncertainty of the estimate: sandwich, Kenward-Roger, jackknife and AX=XB overlap covariances."""
