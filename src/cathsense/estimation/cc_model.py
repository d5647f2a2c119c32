"""Constant-curvature observation models: the mean form (eq. 17) and the article's base form.

With the joint variables held, a load changes the cumulative cable moments by
S_i = Σ_{k≥i} ΔM_k = −Q_i (PHYSICS.md §4b); ΔM_k = S_k − S_(k+1).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from cathsense._kernels import mean as mk
from cathsense.estimation.observation import LoadSensitivity
from cathsense.kinematics import forward, uv_from_q
from cathsense.robot import Robot
from cathsense.statics.quasistatic import GL_NODES, GL_WEIGHTS, LoadForm, form_code
from cathsense.util.types import FloatArray


def cumulative_to_unit_axis0(G: FloatArray) -> FloatArray:
    """ΔM-sensitivity from S-sensitivity along the unit axis 0: (N, ...) → (N, ...)."""
    out = G.copy()
    out[:-1] -= G[1:]
    return out


@dataclass(frozen=True)
class ConstantCurvatureObservation:
    """Observation model from constant-curvature geometry, without torsion.

    form="mean" is the position-control balance of PHYSICS.md §4 (eq. 17);
    form="base" is the article's base-evaluated simplification.
    """

    robot: Robot
    form: LoadForm = "mean"
    name: str = field(default="")

    def __post_init__(self) -> None:
        form_code(self.form)
        if not self.name:
            object.__setattr__(self, "name", f"cc-{self.form}")

    def sensitivity(self, q: FloatArray, unit: int, sigma: float) -> LoadSensitivity:
        q = np.asarray(q, dtype=float)
        return self.sensitivity_frames(forward(self.robot, q), uv_from_q(q), unit, sigma)

    def sensitivity_frames(
        self, frames: FloatArray, uv: FloatArray, unit: int, sigma: float
    ) -> LoadSensitivity:
        """As :meth:`sensitivity`, reusing frames (N + 1, 4, 4) and uv (N, 2) of q."""
        if not 0 <= unit < self.robot.n_units:
            raise ValueError(f"unit {unit} outside 0…{self.robot.n_units - 1}")
        GF, GN = mk.load_sensitivity(
            frames,
            np.ascontiguousarray(uv),
            self.robot.lengths,
            int(unit),
            float(sigma),
            form_code(self.form),
            GL_NODES,
            GL_WEIGHTS,
        )
        return LoadSensitivity(cumulative_to_unit_axis0(-GF), cumulative_to_unit_axis0(-GN))
