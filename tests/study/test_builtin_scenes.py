"""The built-in study's scenes work in the running system: in a held trial in the runtime's
plant (the 1 kHz loop, a scripted master that holds the start) the glove is on for at least
90 % of the ticks, and the study's own trial loop (same plant and scene) agrees."""

from __future__ import annotations

from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from cathsense.robot import load_robot
from cathsense.study.definition import load_study
from cathsense.study.human import RuntimeTrials, TrialMonitor
from cathsense.study.operator import Action, Cue
from cathsense.study.runner import TrialContext, run_trial, stage_plan

ROBOT = load_robot("article-3unit")
STUDY = load_study(str(resources.files("cathsense.study") / "builtin" / "disengage.toml"))
HELD_S = 3.0


class Holder:
    """An operator who holds the master still and presses "end" after HELD_S."""

    def begin_trial(self, condition: str, seed: int) -> None:
        pass

    def step(self, cue: Cue, dt_s: float) -> Action:
        return Action(np.zeros(3), end=cue.t_s >= HELD_S)

    def describe(self) -> dict[str, Any]:
        return {"model": "holder"}


@pytest.mark.parametrize("scene", STUDY.scenes, ids=[s.name for s in STUDY.scenes])
def test_dry_run_of_a_held_trial_keeps_the_glove_on(scene: Any, tmp_path: Path) -> None:
    a, b = scene.q_deg[scene.contact_unit - 1]
    script = tmp_path / "hold.csv"
    script.write_text(
        f"t_s,mode,unit,alpha_deg,beta_deg\n0,joint,{scene.contact_unit},{a},{b}\n"
        f"{HELD_S + 1},joint,{scene.contact_unit},{a},{b}\n"
    )

    def end_when_held(m: TrialMonitor) -> None:
        if m.t_s >= HELD_S:
            m.end.press("test")

    runner = RuntimeTrials(
        master="script",
        script=script,
        realtime=False,
        view=False,
        terminal_end=False,
        rate_Hz=1000.0,
        on_tick=end_when_held,
    )
    plan = [p for p in stage_plan(STUDY, "S01", "vibrotactile") if p.scene == scene]
    ctx = TrialContext("S01", 1, "vibrotactile", plan[0], 1, 5, tmp_path / "t.mcap")
    rec = runner.run(STUDY, ROBOT, ctx)
    assert rec["free_at_end"] is False  # held in the tissue throughout
    assert rec["feedback_on_fraction"] >= 0.9, rec


@pytest.mark.parametrize("condition", ["vibrotactile", "torque"])
@pytest.mark.parametrize("scene", STUDY.scenes, ids=[s.name for s in STUDY.scenes])
def test_study_trial_held_in_the_runtime_plant_keeps_the_feedback_on(
    scene: Any, condition: str
) -> None:
    rec = run_trial(STUDY, ROBOT, scene, condition, Holder(), 3)
    assert rec["ended_by"] == "end" and rec["free_at_end"] is False
    assert rec["feedback_on_fraction"] >= 0.9, rec
    # the rendered torque about o_(c−1) reads the truth (contact on unit 2 or 3)
    assert rec["max_torque_est_Nmm"] == pytest.approx(rec["max_torque_truth_Nmm"], rel=0.1)
