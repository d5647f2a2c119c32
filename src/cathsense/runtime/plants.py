"""Plants for the ``sim`` robot backend over the project's models, with scene obstacles.

Both implement :class:`cathsense.devices.robot.plant.Plant` (``tensions(motor_rad) ->
(tensions_N (N, 3), q (N, 2))``) and are registered there on import of this module as
``quasistatic`` and ``cosserat``. Both also answer :meth:`view` (backbone samples and the
contact forces, ground truth for the live view and tests). This module holds the
registrations and re-exports the classes: the plants in the caller's thread are in
:mod:`cathsense.runtime.plant_cores`, those in a worker process in
:mod:`cathsense.runtime.plant_process`.

- :class:`QuasiStaticPlant` (fast, in the caller's thread): the backbone is a chain of
  circular arcs (PHYSICS.md §2). Each obstacle pushes on each unit at that unit's deepest
  point with a penalty force k·depth along the obstacle's normal; the cables balance the
  loads with the mean-form tensions of :class:`cathsense.statics.QuasiStaticModel`
  (eq. 17). The motors hold motor angles, not joint variables: the cables stretch under
  their tension (T·ℓ/EA), so a contact pushes the robot back. The joint variables solve
  q = joints_from_motor_angles(θ, T(q)) by Broyden's method from the previous call's
  answer: at least ``iterations`` per call, more (up to ``max_iterations``) until the step
  is below ``tolerance_rad``, and the finite-difference Jacobian again when the residual
  grows (a contact made or lost between calls). Every answer is then the balance at its
  motor angles, also when they jump (a starved worker), never a transient of the solver.
- :class:`CosseratPlant` (the reference simulator, Cosserat rod with compliant obstacles,
  ``Simulator.solve_motors``): 2–5 ms per warm solve, so it runs in a worker **process**
  (its compiled kernels hold the GIL, which would stall a 1 kHz loop in a thread). Every
  ``tensions`` call posts the latest motor angles and returns the newest finished solve;
  the first call blocks until the first solve is done. A solve that fails (no convergence,
  a slack cable) keeps the previous answer and is counted in ``failures``.
"""

from __future__ import annotations

from cathsense.devices.robot.plant import register_plant
from cathsense.runtime.plant_cores import CosseratCore, PlantView, QuasiStaticPlant
from cathsense.runtime.plant_process import CosseratPlant, ProcessPlant

register_plant("quasistatic", "cathsense.runtime.plant_cores:QuasiStaticPlant")
register_plant("cosserat", "cathsense.runtime.plant_process:CosseratPlant")
register_plant("quasistatic-process", "cathsense.runtime.plant_process:ProcessPlant")

__all__ = ["CosseratCore", "CosseratPlant", "PlantView", "ProcessPlant", "QuasiStaticPlant"]
