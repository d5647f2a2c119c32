"""The article's checks A–E (PHYSICS.md §6) against the Cosserat reference simulator.

Every check compares the fast model or the estimator with an independent
reference solve; nothing here is fitted to the cases. Each function returns a
JSON-ready dict: ``max_error_pct``, ``cases`` (inputs, truth, estimate) and any
extra summaries.

C and D hold each unit's cable lengths, as a position-controlled robot does
(PHYSICS.md §4; :mod:`cathsense.reproduce.holds`). Their estimators:

- ``eq19``: the article's bare −ΔM_c (eq. 19), mapped to frame {0};
- ``cc-mean``: the linear constant-curvature mean-form solve (no torsion);
- ``rod`` (scored): the same hypotheses on the estimator's nonlinear rod model with
  torsion (:mod:`cathsense.estimation.rod_model`), written from PHYSICS.md and
  sharing no code with the reference.

The checks live one idea to a module (:mod:`.check_ab`, :mod:`.check_cd`, :mod:`.check_e`,
:mod:`.finding`) with their shared pieces in :mod:`._common`; this module keeps the names
importable from where they always were.
"""

from __future__ import annotations

from cathsense.reproduce._common import (
    CD_TENSION_NOISE_N,
    HEADLINE,
    MODELS,
    NMM,
    ROD_ELEMENTS,
    Progress,
)
from cathsense.reproduce.check_ab import check_A, check_B
from cathsense.reproduce.check_cd import (
    C_CONFIGS_DEG,
    C_MAGNITUDES_NMM,
    D_BETAS_DEG,
    D_MAGNITUDES_NMM,
    check_C_force,
    check_C_moment,
    check_D_force,
    check_D_moment,
)
from cathsense.reproduce.check_e import (
    E_PHASES,
    E_PRETENSION_N,
    E_RAMP_NMM,
    E_READS,
    check_E,
)
from cathsense.reproduce.finding import finding_mean_form

__all__ = [
    "CD_TENSION_NOISE_N",
    "C_CONFIGS_DEG",
    "C_MAGNITUDES_NMM",
    "D_BETAS_DEG",
    "D_MAGNITUDES_NMM",
    "E_PHASES",
    "E_PRETENSION_N",
    "E_RAMP_NMM",
    "E_READS",
    "HEADLINE",
    "MODELS",
    "NMM",
    "ROD_ELEMENTS",
    "Progress",
    "check_A",
    "check_B",
    "check_C_force",
    "check_C_moment",
    "check_D_force",
    "check_D_moment",
    "check_E",
    "finding_mean_form",
]
