"""The batch result: :class:`BatchEstimate`, a log's estimates as arrays.

Filled either by the compiled batch loop or from per-sample :class:`ContactEstimate`
values (:meth:`BatchEstimate.from_estimates`); :func:`.estimator.estimate_batch` picks
the way. :mod:`.estimator` re-exports it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from cathsense.estimation.estimate_types import ContactEstimate
from cathsense.util.types import FloatArray


@dataclass(frozen=True)
class BatchEstimate:
    """Estimates over T samples, as arrays: see :class:`ContactEstimate` for meanings.

    Shapes: t_s, valid, contact_unit, observable, contact_s, contact_s_std (T,);
    dM (T, N, 2); torque_local (T, 2); torque_base, force_base,
    torque_origin_base (T, 3). The point solve's entries are NaN where it has none (here
    only, so that a writer can leave them empty); ``observable`` says where they are
    determined.
    """

    t_s: FloatArray
    valid: NDArray[np.bool_]
    contact_unit: NDArray[np.int64]
    dM: FloatArray
    torque_local: FloatArray
    torque_base: FloatArray
    observable: NDArray[np.bool_]
    force_base: FloatArray
    contact_s: FloatArray
    contact_s_std: FloatArray
    torque_origin_base: FloatArray
    friction_uncertain: NDArray[np.bool_] | None = None  # (T,), only with friction
    model_status: NDArray[np.str_] | None = None  # (T,) ContactEstimate.model_status

    @classmethod
    def from_estimates(
        cls, estimates: Sequence[ContactEstimate], n_units: int, friction: bool
    ) -> BatchEstimate:
        """Per-sample estimates (T of them) as arrays; ``friction_uncertain`` only with
        ``friction`` (compensation on)."""
        n_t = len(estimates)
        out = cls(
            t_s=np.array([e.t_s for e in estimates], dtype=float),
            valid=np.array([e.valid for e in estimates], dtype=bool),
            contact_unit=np.array([e.contact_unit for e in estimates], dtype=np.int64),
            dM=np.zeros((n_t, n_units, 2)),
            torque_local=np.zeros((n_t, 2)),
            torque_base=np.zeros((n_t, 3)),
            observable=np.array([e.observable for e in estimates], dtype=bool),
            force_base=np.full((n_t, 3), np.nan),
            contact_s=np.full(n_t, np.nan),
            contact_s_std=np.full(n_t, np.nan),
            torque_origin_base=np.full((n_t, 3), np.nan),
            friction_uncertain=(
                np.array([e.friction_uncertain for e in estimates], dtype=bool)
                if friction
                else None
            ),
            model_status=np.array([e.model_status for e in estimates], dtype=str),
        )
        for k, e in enumerate(estimates):
            out.dM[k] = e.dM
            out.torque_local[k] = e.torque_local
            out.torque_base[k] = e.torque_base
            if e.force_base is not None:
                assert e.torque_origin_base is not None
                out.force_base[k] = e.force_base
                out.contact_s[k] = e.contact_s
                out.contact_s_std[k] = e.contact_s_std
                out.torque_origin_base[k] = e.torque_origin_base
        return out
