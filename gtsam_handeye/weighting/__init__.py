"""Re-estimated weights: the paper's automatic weighting and the Gaussian variance components."""
