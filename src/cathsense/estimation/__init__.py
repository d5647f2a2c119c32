"""Sensorless contact estimation (PHYSICS.md §4b, article eqs. 18–19 and past them)."""

from cathsense.estimation.cc_model import ConstantCurvatureObservation
from cathsense.estimation.estimator import (
    BatchEstimate,
    ContactEstimate,
    ContactEstimator,
    EstimatorConfig,
    bind_observation,
    check_sample,
    dM_noise_std,
    estimate_batch,
)
from cathsense.estimation.observation import LoadSensitivity, ObservationModel
from cathsense.estimation.solve import (
    MomentSolution,
    PointSolution,
    solve_force_at_point,
    solve_point_force,
    solve_pure_moment,
)

__all__ = [
    "BatchEstimate",
    "ConstantCurvatureObservation",
    "ContactEstimate",
    "ContactEstimator",
    "EstimatorConfig",
    "LoadSensitivity",
    "MomentSolution",
    "ObservationModel",
    "PointSolution",
    "bind_observation",
    "check_sample",
    "dM_noise_std",
    "estimate_batch",
    "solve_force_at_point",
    "solve_point_force",
    "solve_pure_moment",
]
