"""Centralized centroid MPC (paper §IV-D) solved with scipy SLSQP; see ``mpc/centroid_mpc.py``."""

from mpc.centroid_mpc import CentroidMPC
from mpc.condensed import block_matrix, body_velocity, pairwise_distances, prediction_matrices, step
from mpc.config import MPCConfig

__all__ = ["CentroidMPC", "MPCConfig", "block_matrix", "body_velocity", "pairwise_distances", "prediction_matrices",
           "step"]
