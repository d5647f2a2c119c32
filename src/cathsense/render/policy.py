"""The one rendering policy: which torque an estimate puts on the glove or the master.

Pure code, used by the runtime loop, the study and ``cathsense estimate`` alike.
:func:`render_torque` maps a :class:`cathsense.estimation.ContactEstimate` to a
:class:`RenderedTorque` (frame {0}, N·m) and says what kind of value it is:

* ``"observable"`` — the contact is on unit c ≥ 2 and the point-force solve succeeded:
  the torque of the contact about o_(c−1) (PHYSICS.md §4b), the quantity the study's
  truth measures.
* ``"bound"`` — the torque about o_(c−1) is not observable (c = 1, or no point solve):
  twice the article's reading, 2·N̂. Why two: with the cable lengths held, a point force
  at arc fraction σ on a straight unit reads N̂ = (σ/2)·τ, τ its torque about o_(c−1)
  (the mean form of eq. 17: (1/L)∫₀^{σL} F·(σL − s) ds = F·σ²L/2 against τ = F·σL), and a
  pure moment at the end disk reads N̂ = τ. So τ = (2/σ)·N̂ for a point contact: 2·N̂ is
  the smallest torque consistent with the reading under the point-contact hypothesis —
  exact for a contact at the end disk (σ = 1), never above the truth of a point contact,
  and at most twice the truth of a pure moment. No finite factor bounds every point
  contact (2/σ grows without limit as the point nears o_(c−1) for a fixed reading), so a
  contact nearer the base is still rendered low, by 1/σ; the value is flagged as a bound,
  not an estimate. (On a curved unit the factor σ/2 is approximate.)
* ``"blend"`` — the point solve has a torque about o_(c−1) but does not determine it
  (σ's std above :attr:`~cathsense.estimation.EstimatorConfig.point_rel_std_max` of σ, a
  light touch): the two above, blended linearly in σ's relative std from all "observable"
  at ``BLEND_REL_STD[0]`` to all "bound" at ``BLEND_REL_STD[1]``, so that a contact
  whose point becomes determined as it presses harder does not flip the glove between
  the two values tick by tick.
* ``"article"`` — the article's torque itself, only when asked for (``conservative=False``).
* ``"none"`` — no contact: zero.

**Presence on the master** (torque feedback): :func:`with_presence_floor` raises a torque
below ``floor_Nm`` to that norm along its own direction (the last direction shown where
it is tiny, else +x of {0}), so that while a contact is reported the master renders at
least a perceivable torque, as the glove renders at least its threshold plus a margin
(:mod:`cathsense.render.vibrotactile`). No contact: nothing is raised.

A non-finite torque from the estimator is never passed on: it renders zero (kind
``"none"``), as the glove's renderer would (all-off).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from cathsense.util.types import FloatArray

TorqueKind = Literal["observable", "blend", "article", "bound", "none"]
TORQUE_KINDS: tuple[str, ...] = ("observable", "blend", "article", "bound", "none")
#: σ's relative std (contact_s_std / contact_s) where the blend starts and ends: the
#: estimator's default ``point_rel_std_max``, and twice it
BLEND_REL_STD = (0.1, 0.2)
#: τ ≥ BOUND_FACTOR · N̂ for a point contact at σ ≤ 1 (module docstring)
BOUND_FACTOR = 2.0


@dataclass(frozen=True)
class RenderedTorque:
    """What the glove and the master render for one estimate.

    torque_base_Nm: (3,) N·m in frame {0}, always finite; kind: see the module
    docstring; unit: the contacted unit (1-based, 0 = none).
    """

    torque_base_Nm: FloatArray
    kind: TorqueKind
    unit: int

    def __post_init__(self) -> None:
        arr = np.array(self.torque_base_Nm, dtype=np.float64)
        if arr.shape != (3,) or not np.all(np.isfinite(arr)):
            raise ValueError(f"torque_base_Nm: must be a finite (3,) vector (got {arr!r})")
        if self.kind not in TORQUE_KINDS:
            raise ValueError(f"kind: must be one of {TORQUE_KINDS} (got {self.kind!r})")
        arr.setflags(write=False)
        object.__setattr__(self, "torque_base_Nm", arr)

    @property
    def is_bound(self) -> bool:
        return self.kind == "bound"


_NONE = RenderedTorque(np.zeros(3), "none", 0)


def render_torque_fields(
    unit: int,
    torque_base: Any,
    observable: bool,
    torque_origin_base: Any | None,
    conservative: bool = True,
    rel_std: float | None = None,
) -> RenderedTorque:
    """:func:`render_torque` on the fields of an estimate (for batch arrays and logs).

    unit: contacted unit (1-based, 0 = none); torque_base: (3,) the article's torque in
    {0}; torque_origin_base: (3,) or None, the point solve's torque about o_(c−1) in
    {0}; observable: whether it is determined; rel_std: σ's relative std
    (contact_s_std / contact_s), for the blend where it is not (None: no blend).
    """
    c = int(unit)
    if c <= 0:
        return _NONE
    tq = None if torque_origin_base is None else np.asarray(torque_origin_base, np.float64)
    if tq is not None and not (tq.shape == (3,) and np.all(np.isfinite(tq))):
        tq = None
    if observable and tq is not None:
        return RenderedTorque(tq, "observable", c)
    art = np.asarray(torque_base, dtype=np.float64)
    if art.shape != (3,) or not np.all(np.isfinite(art)):
        return RenderedTorque(np.zeros(3), "none", c)
    other = RenderedTorque(BOUND_FACTOR * art, "bound", c) if conservative else None
    if other is None:
        other = RenderedTorque(art, "article", c)
    lo, hi = BLEND_REL_STD
    if tq is None or rel_std is None or not rel_std < hi:  # also NaN: no blend
        return other
    w = min((hi - rel_std) / (hi - lo), 1.0)
    return RenderedTorque(w * tq + (1.0 - w) * other.torque_base_Nm, "blend", c)


def _rel_std(s: Any, s_std: Any) -> float | None:
    if s is None or s_std is None or not (float(s) > 0 and math.isfinite(float(s_std))):
        return None
    return float(s_std) / float(s)


def render_torque(est: Any, conservative: bool = True) -> RenderedTorque:
    """The torque to render for ``est`` (a :class:`~cathsense.estimation.ContactEstimate`
    or anything with its fields): see the module docstring."""
    return render_torque_fields(
        est.contact_unit, est.torque_base, bool(est.observable), est.torque_origin_base,
        conservative, _rel_std(est.contact_s, est.contact_s_std),
    )  # fmt: skip


def render_torques(batch: Any, conservative: bool = True) -> tuple[FloatArray, list[str]]:
    """:func:`render_torque` over a :class:`~cathsense.estimation.BatchEstimate` of T
    samples: torques (T, 3) N·m in {0} and their kinds (T,)."""
    n = int(batch.t_s.shape[0])
    out = np.zeros((n, 3))
    kinds: list[str] = []
    for k in range(n):
        r = render_torque_fields(
            int(batch.contact_unit[k]),
            batch.torque_base[k],
            bool(batch.observable[k]),
            batch.torque_origin_base[k],  # NaN where there is no point solve
            conservative,
            _rel_std(batch.contact_s[k], batch.contact_s_std[k]),
        )
        out[k] = r.torque_base_Nm
        kinds.append(r.kind)
    return out, kinds


#: below this norm (N·m) a torque's direction is numerical noise
TINY_Nm = 1e-9


def with_presence_floor(
    torque_base_Nm: Any, floor_Nm: float, previous_dir: Any | None = None
) -> tuple[FloatArray, FloatArray]:
    """(torque (3,), its unit direction (3,)): ``torque_base_Nm`` raised to norm
    ``floor_Nm`` (≥ 0) where below it, along its direction, or ``previous_dir`` (else +x)
    where it is tiny (< TINY_Nm). Call it only while a contact is reported."""
    if not (math.isfinite(floor_Nm) and floor_Nm >= 0):
        raise ValueError(f"floor_Nm: must be finite and >= 0 (got {floor_Nm})")
    tq = np.asarray(torque_base_Nm, dtype=np.float64)
    if tq.shape != (3,) or not np.all(np.isfinite(tq)):
        raise ValueError("torque_base_Nm: must be a finite (3,) vector")
    norm = float(np.linalg.norm(tq))
    if norm >= TINY_Nm:
        u = tq / norm
    elif previous_dir is not None:
        u = np.asarray(previous_dir, dtype=np.float64)
    else:
        u = np.array([1.0, 0.0, 0.0])
    if norm >= floor_Nm:
        return tq.copy(), u
    return floor_Nm * u, u


RENDER_COLUMNS = ("torque_render_base_x_Nm", "torque_render_base_y_Nm", "torque_render_base_z_Nm")


def append_render_columns(csv_text: str, batch: Any) -> str:
    """The estimate CSV ``csv_text`` (one row per sample of ``batch``) with the rendered
    torque (``torque_render_base_{x,y,z}_Nm``) and its ``torque_kind`` appended."""
    rows = list(csv.reader(io.StringIO(csv_text)))
    torques, kinds = render_torques(batch)
    if len(rows) != len(kinds) + 1:
        raise ValueError(f"csv_text: {len(rows) - 1} rows for {len(kinds)} samples")
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow([*rows[0], *RENDER_COLUMNS, "torque_kind"])
    for row, tq, kind in zip(rows[1:], torques, kinds, strict=True):
        w.writerow([*row, *(repr(float(v)) if math.isfinite(v) else "" for v in tq), kind])
    return out.getvalue()
