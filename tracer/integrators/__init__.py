"""Integrators: Whitted ray tree (radiance) and primary-hit AOVs."""
