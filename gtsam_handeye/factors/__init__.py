"""The hand-eye factors: typed terms, their CustomFactor callback, noise models and factories."""
