"""The article's checks A–E (PHYSICS.md §6) against the Cosserat reference simulator.

Every check compares the fast model or the estimator with an independent
reference solve; nothing here is fitted to the cases. Each function returns a
JSON-ready dict: ``max_error_pct``, ``cases`` (inputs, truth, estimate) and any
extra summaries.

C and D hold each unit's cable lengths, as a position-controlled robot does, and score
three estimators (eq. 19, ``cc-mean`` and the scored ``rod``: :mod:`.check_cd`).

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
