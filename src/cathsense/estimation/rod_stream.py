"""A stream of contact estimates refined on the rod model every N-th in-contact sample.

The rod solve (:func:`cathsense.estimation.rod_solve.refine_estimate`) takes 10–80 ms;
offline over a long log, refining every sample may be too slow, so ``every`` thins it.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from cathsense.estimation.estimator import ContactEstimate, dM_noise_std
from cathsense.estimation.rod_model import RodModel
from cathsense.estimation.rod_solve import refine_estimate
from cathsense.robot import Robot

FloatArray = NDArray[np.float64]


class StreamRefiner:
    """Re-solves in-contact estimates on the rod model, every ``every``-th one.

    Between two refinements the last refined solution (torques, force, σ) is held on
    each in-contact sample, while dM, χ², validity and the contacted unit stay the
    sample's own. A change of the contacted unit (or of ``observable``) refines at once;
    a sample out of contact restarts the cadence. Where the last refinement failed
    (``refine_estimate`` kept the linear values), the samples until the next one report
    their own linear values. An invalid sample repeats the last valid output, as the
    streaming estimator holds its last valid estimate.
    """

    def __init__(self, robot: Robot, tension_noise_N: float, every: int) -> None:
        self.model = RodModel(robot)
        self.std = dM_noise_std(robot, tension_noise_N)
        self.every = every
        self.refined = 0  # rod solves that replaced the linear values
        self.failed = 0  # rod solves that kept them
        self._held: ContactEstimate | None = None  # the last refinement's result
        self._held_ok = False
        self._since = 0  # in-contact samples since the last refinement
        self._last: ContactEstimate | None = None  # the last valid sample's output

    def __call__(self, e: ContactEstimate, q: FloatArray, tensions: FloatArray) -> ContactEstimate:
        if not e.valid:
            return e if self._last is None else replace(self._last, t_s=e.t_s, valid=False)
        out = self._step(e, q, tensions)
        self._last = out
        return out

    def _step(self, e: ContactEstimate, q: FloatArray, tensions: FloatArray) -> ContactEstimate:
        if e.contact_unit == 0:
            self._held = None
            return e
        h = self._held
        same = h is not None and (h.contact_unit, h.observable) == (e.contact_unit, e.observable)
        if h is not None and same and self._since + 1 < self.every:
            self._since += 1
            if not self._held_ok:
                return e
            return replace(
                e,
                torque_local=h.torque_local,
                torque_base=h.torque_base,
                force_base=h.force_base,
                contact_s=h.contact_s,
                contact_s_std=h.contact_s_std,
                torque_origin_base=h.torque_origin_base,
            )
        r = refine_estimate(self.model, e, q, tensions, self.std)
        self._held, self._held_ok, self._since = r, r is not e, 0
        if r is e:
            self.failed += 1
        else:
            self.refined += 1
        return r
