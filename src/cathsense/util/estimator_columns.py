"""The column names of the estimator's input table (no imports: ``log export`` names its
columns without loading the estimator, whose kernels import numba, ~1 s).

:mod:`cathsense.estimation.logcsv` (the estimator's CSV contract) reads and writes
these; ``cathsense log export`` writes them (i = unit 1…N from the base, j = cable 1…3).
"""

from __future__ import annotations


def input_columns(n_units: int, joints: bool = True, tensions: bool = True) -> list[str]:
    """``t_s``, then per unit ``alpha_u{i}_rad``, ``beta_u{i}_rad`` (``joints``) or
    ``motor_angle_u{i}_c{j}_rad``, then per unit ``tension_u{i}_c{j}_N`` (``tensions``)
    or ``motor_torque_u{i}_c{j}_Nm``."""
    cols = ["t_s"]
    for i in range(1, n_units + 1):
        if joints:
            cols += [f"alpha_u{i}_rad", f"beta_u{i}_rad"]
        else:
            cols += [f"motor_angle_u{i}_c{j}_rad" for j in (1, 2, 3)]
    for i in range(1, n_units + 1):
        if tensions:
            cols += [f"tension_u{i}_c{j}_N" for j in (1, 2, 3)]
        else:
            cols += [f"motor_torque_u{i}_c{j}_Nm" for j in (1, 2, 3)]
    return cols


__all__ = ["input_columns"]
