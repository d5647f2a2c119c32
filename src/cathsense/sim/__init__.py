"""Reference simulator: geometrically exact Cosserat-rod statics of the tendon-driven robot.

Stands in for the article's FEM (PHYSICS.md §6). Pure core: numpy/numba only, no I/O.
"""

from cathsense.sim.loads import CylinderWall, Plane, PointLoad, Sphere
from cathsense.sim.model import SimOptions
from cathsense.sim.results import (
    ConvergenceError,
    FrictionState,
    ImpossibleRequestError,
    LoadReport,
    SimResult,
    SimulationError,
)
from cathsense.sim.solve import Simulator

__all__ = [
    "ConvergenceError",
    "CylinderWall",
    "FrictionState",
    "ImpossibleRequestError",
    "LoadReport",
    "Plane",
    "PointLoad",
    "SimOptions",
    "SimResult",
    "SimulationError",
    "Simulator",
    "Sphere",
]
