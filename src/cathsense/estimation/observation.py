"""The observation-model interface (PHYSICS.md §4b): S = −A·w.

An observation model answers one question: with the joint variables held, how do
the cable driving moments M_k change per unit external load at a point of the
backbone? Every model (the constant-curvature mean form, the base-evaluated form
of the article, the linearised Cosserat rod) serves the estimator through this
one interface, so models can be swapped in one place.

Conventions (binding for all implementations):
- ``unit`` is a 0-based unit index (unit 1 of PHYSICS.md is index 0).
- ``sigma`` is the arc fraction of that unit, 0 = base disk, 1 = end disk.
- The load (force F in N, moment N in N·m) is expressed in the base frame {0}.
- M_k is the 2-vector r_k Σ_j T_kj (−sin φ_kj, cos φ_kj) of unit k's cables
  (PHYSICS.md §4), the same in every non-twisting cross-section frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class LoadSensitivity:
    """Linear map from a point load to the change of every unit's driving moment.

    dM_dF: (N, 2, 3): ΔM_k (N·m) per N of force in frame {0}.
    dM_dN: (N, 2, 3): ΔM_k (N·m) per N·m of moment in frame {0}.
    """

    dM_dF: FloatArray
    dM_dN: FloatArray

    def apply(self, force: FloatArray, moment: FloatArray) -> FloatArray:
        """ΔM for a load ``force`` (3,) and ``moment`` (3,), shape (N, 2)."""
        return self.dM_dF @ np.asarray(force) + self.dM_dN @ np.asarray(moment)


@runtime_checkable
class ObservationModel(Protocol):
    """Anything that can linearise the cable moments about a held configuration."""

    @property
    def name(self) -> str:
        """A short label of the model, e.g. "cc-mean"."""
        ...

    def sensitivity(self, q: FloatArray, unit: int, sigma: float) -> LoadSensitivity:
        """Sensitivity of ΔM (N, 2) to a load at arc fraction ``sigma`` of ``unit``.

        q: (N, 2) joint variables (α_i, β_i) in rad, held while the load acts.
        """
        ...
