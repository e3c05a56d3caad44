"""Trajectories: object-pose paths, optimisation and time parametrisation."""
