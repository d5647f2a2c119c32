"""The study runner: sessions, stages and trials in the virtual environment.

A subject's session is one *stage* per condition, in the order of the balanced
Latin square (:meth:`StudyDefinition.order`), separated by the protocol's rest.
Before each stage the experimenter confirms the masking checklist item; each
stage runs ``training_trials`` unrecorded-for-analysis trials and then the
recorded ones; after each stage the optional raw NASA-TLX is asked.

A trial: the robot starts at the scene's joint variables with the driven unit in
contact with a compliant obstacle, in the runtime's plant and scene
(:mod:`cathsense.study.plant`). Each step of ``dt_ms``: the plant settles at the
set-point and gives cable tensions and joint variables, the estimator turns them into a
contact estimate, the condition renders it through the one rendering policy
(:func:`cathsense.render.policy.render_torque`; glove command with the presence floor,
or −k·N on the master with its presence floor, :func:`master_torque`), the operator
senses that and moves the master, the master's rotation (frame {0}) is mapped onto the
driven unit's set-point, until the operator presses "end" (or ``trial_timeout_s``).
Recorded: completion time, the maximum contact torque (truth: moment of the contact
loads about o_(c−1); estimate: the rendered torque), whether the robot was truly free at
"end", the tip path, the fraction of steps with the condition's channel on, and the
trial's MCAP log. That is the simulated operator (:class:`SimTrialRunner`, the trial
itself in :mod:`cathsense.study.trial`, re-exported here); a person at the master runs
the trial in the runtime (:mod:`cathsense.study.human`).

Resume: the plan of every stage is a pure function of (definition, subject), and
every trial's random stream of (seed, subject, stage, trial), so a session that
was killed resumes at the first trial without a record and produces the same
trials as an uninterrupted one.
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Protocol, cast

import numpy as np

from cathsense.errors import CathsenseError
from cathsense.robot import Robot
from cathsense.study.definition import Scene, StudyDefinition
from cathsense.study.operator import Operator
from cathsense.study.store import StudyStore, trial_recorder
from cathsense.study.trial import (
    apply_master,
    master_torque,
    open_glove,
    render_settings,
    run_trial,
    truth_payload,
)

LOG_FORMAT = "mcap"  # per-trial logs through cathsense.io.recording (old folders: "jsonl")


class RestRefusedError(CathsenseError, RuntimeError):
    """The next stage would start before the protocol's rest is over."""


class ChecklistRefusedError(CathsenseError, RuntimeError):
    """The experimenter did not confirm a checklist item."""


class Experimenter(Protocol):
    """The person running the session (terminal prompts, or automatic in simulations)."""

    name: str

    def info(self, message: str) -> None: ...

    def confirm(self, message: str) -> bool: ...

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None: ...


@dataclass
class VirtualClock:
    """Simulated time in s (for synthetic studies): advanced by the runner, never waits."""

    now_s: float = 0.0

    def __call__(self) -> float:
        return self.now_s

    def advance(self, dt_s: float) -> None:
        self.now_s += dt_s


def trial_seed(study: StudyDefinition, subject: str, stage: int, trial: int) -> int:
    h = hashlib.sha256(f"{study.seed}/{subject}/{stage}/{trial}".encode()).digest()
    return int.from_bytes(h[:8], "little")


@dataclass(frozen=True)
class PlannedTrial:
    index: int  # 0-based within the stage
    scene: Scene
    training: bool


def stage_plan(study: StudyDefinition, subject: str, condition: str) -> list[PlannedTrial]:
    """Training trials (scenes in turn) then every scene ``count`` times, shuffled with a
    stream fixed by (seed, subject, condition)."""
    h = hashlib.sha256(f"{study.seed}/{subject}/{condition}/plan".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(h[:8], "little"))
    training = [study.scenes[k % len(study.scenes)] for k in range(study.training_trials)]
    recorded = [s for s in study.scenes for _ in range(s.count)]
    order = rng.permutation(len(recorded))
    plan = [PlannedTrial(k, s, True) for k, s in enumerate(training)]
    plan += [PlannedTrial(len(plan) + k, recorded[j], False) for k, j in enumerate(order)]
    return plan


# --- who runs the trials ----------------------------------------------------------------


@dataclass(frozen=True)
class TrialContext:
    """One trial to run: where it sits in the session and where its log goes."""

    subject: str
    stage: int
    condition: str
    planned: PlannedTrial
    n_trials: int  # in this stage, training included
    seed: int
    log_path: Path

    def settings(self, study: StudyDefinition) -> dict[str, Any]:
        """What the trial's log stores as its ``settings`` metadata."""
        return {
            "study": study.name,
            "study_sha256": study.sha256,
            "subject": self.subject,
            "stage": self.stage,
            "condition": self.condition,
            "trial": self.planned.index,
            "training": self.planned.training,
            "scene": self.planned.scene.name,
            "seed": self.seed,
        }


class TrialRunner(Protocol):
    """Runs the trials of a session: the simulated operator (:class:`SimTrialRunner`) or a
    person at the master through the runtime (:class:`cathsense.study.human.RuntimeTrials`).

    ``stage_checks`` runs before a stage starts (it may ask the experimenter and raise
    ChecklistRefusedError); its fields go into the ``stage_start`` record. ``run`` runs one
    trial, writes its MCAP log to ``ctx.log_path`` and returns the record's measured fields.
    """

    def describe(self) -> dict[str, Any]: ...

    def stage_checks(
        self, study: StudyDefinition, condition: str, experimenter: Experimenter
    ) -> dict[str, Any]: ...

    def run(self, study: StudyDefinition, robot: Robot, ctx: TrialContext) -> dict[str, Any]: ...


class SimTrialRunner:
    """The simulated operator in the runtime's plant (:func:`run_trial`), MCAP-logged."""

    def __init__(self, operator: Operator) -> None:
        self.operator = operator

    def describe(self) -> dict[str, Any]:
        return self.operator.describe()

    def stage_checks(
        self, study: StudyDefinition, condition: str, experimenter: Experimenter
    ) -> dict[str, Any]:
        return {}

    def run(self, study: StudyDefinition, robot: Robot, ctx: TrialContext) -> dict[str, Any]:
        scene = ctx.planned.scene
        settings = {
            **ctx.settings(study),
            "operator": self.operator.describe(),
            "plant": "runtime quasi-static (motor angles held, cables stretch)",
            "dt_s": study.dt_ms * 1e-3,
            "trial_timeout_s": study.trial_timeout_s,
            "feedback": asdict(study.feedback),
            "tension_noise_N": study.tension_noise_N,
            "release_debounce": study.release_debounce,
        }
        with trial_recorder(
            ctx.log_path,
            robot=robot,
            scene=asdict(scene),
            settings=settings,
            threaded=False,  # deterministic and in this thread: the trial is not real time
            flush_period_s=0.25,
        ) as rec:
            return run_trial(study, robot, scene, ctx.condition, self.operator, ctx.seed, rec)


# --- a subject's session ----------------------------------------------------------------


def as_trial_runner(operator: Operator | TrialRunner) -> TrialRunner:
    """A TrialRunner as given, or a simulated Operator wrapped in :class:`SimTrialRunner`."""
    if hasattr(operator, "stage_checks") and hasattr(operator, "run"):
        return cast(TrialRunner, operator)
    return SimTrialRunner(cast(Operator, operator))


def _stage_state(store: StudyStore, subject: str, stage: int) -> tuple[bool, bool]:
    started = bool(store.of("stage_start", subject=subject, stage=stage))
    ended = bool(store.of("stage_end", subject=subject, stage=stage))
    return started, ended


def run_subject(
    study: StudyDefinition,
    robot: Robot,
    store: StudyStore,
    subject: str,
    operator: Operator | TrialRunner,
    experimenter: Experimenter,
    clock: Callable[[], float] = time.time,
    override_rest: bool = False,
    on_trial: Callable[[dict[str, Any]], None] | None = None,
) -> str:
    """Run (or resume) ``subject``'s session as far as the protocol allows.

    ``operator``: a simulated :class:`Operator` (run in the runtime's plant) or any
    :class:`TrialRunner` (e.g. a person at the master through the runtime).

    Returns "done" when every stage is complete, or "rest" when the next stage must
    wait for the rest (a wall clock is never slept on; a :class:`VirtualClock` is
    advanced through the rest). Raises RestRefusedError when a stage would start early
    without ``override_rest``, ChecklistRefusedError when the masking is not confirmed.
    """
    runner = as_trial_runner(operator)
    order = study.order(subject)
    virtual = isinstance(clock, VirtualClock)
    for stage, condition in enumerate(order, start=1):
        started, ended = _stage_state(store, subject, stage)
        if ended:
            continue
        if not started:
            rest_elapsed = None
            if stage > 1:
                prev_end = store.of("stage_end", subject=subject, stage=stage - 1)[-1]
                rest_elapsed = (clock() - prev_end["clock_s"]) / 60.0
                if rest_elapsed < study.rest_min:
                    if virtual:
                        assert isinstance(clock, VirtualClock)
                        clock.advance((study.rest_min - rest_elapsed) * 60.0)
                        rest_elapsed = study.rest_min
                    elif override_rest:
                        store.append(
                            "rest_override",
                            {
                                "subject": subject,
                                "stage": stage,
                                "rest_elapsed_min": round(rest_elapsed, 3),
                                "rest_required_min": study.rest_min,
                                "by": experimenter.name,
                            },
                        )
                        experimenter.info(
                            f"rest override recorded: {rest_elapsed:.1f} of {study.rest_min:g} min"
                        )
                    else:
                        wait = study.rest_min - rest_elapsed
                        raise RestRefusedError(
                            f"subject {subject}: stage {stage} ({condition}) needs a rest of "
                            f"{study.rest_min:g} min after stage {stage - 1}; "
                            f"{rest_elapsed:.1f} min have passed, {wait:.1f} min to go "
                            "(--override-rest starts now and records the override)"
                        )
            experimenter.info(f"subject {subject}: stage {stage} of {len(order)}: {condition}")
            if not experimenter.confirm(f"Masking in place ({study.masking})?"):
                raise ChecklistRefusedError(
                    f"subject {subject}: masking ({study.masking}) not confirmed; stage not started"
                )
            checks = runner.stage_checks(study, condition, experimenter)
            store.append(
                "stage_start",
                {
                    "subject": subject,
                    "stage": stage,
                    "condition": condition,
                    "order": list(order),
                    "clock_s": clock(),
                    "clock": "virtual" if virtual else "wall",
                    "masking_confirmed": True,
                    "confirmed_by": experimenter.name,
                    "rest_elapsed_min": rest_elapsed,
                    "operator": runner.describe(),
                    **checks,
                },
            )
        done = {r["trial"] for r in store.of("trial", subject=subject, stage=stage)}
        plan = stage_plan(study, subject, condition)
        for pt in plan:
            if pt.index in done:
                continue
            seed = trial_seed(study, subject, stage, pt.index)
            name = f"{subject}_stage{stage}_trial{pt.index:03d}.{LOG_FORMAT}"
            path = store.logs / name
            ctx = TrialContext(subject, stage, condition, pt, len(plan), seed, path)
            result = runner.run(study, robot, ctx)
            if virtual:
                assert isinstance(clock, VirtualClock)
                clock.advance(result["completion_time_s"] + 10.0)  # reset between trials
            rec = store.append(
                "trial",
                {
                    "subject": subject,
                    "stage": stage,
                    "condition": condition,
                    "trial": pt.index,
                    "training": pt.training,
                    "scene": pt.scene.name,
                    "contact_unit": pt.scene.contact_unit,
                    "seed": seed,
                    **result,
                    "log": f"logs/{name}",
                    "log_format": LOG_FORMAT,
                    "log_sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                    "clock_s": clock(),
                },
            )
            if on_trial is not None:
                on_trial(rec)
        if study.tlx and not store.of("tlx", subject=subject, stage=stage):
            scores = experimenter.tlx(subject, condition)
            store.append(
                "tlx",
                {
                    "subject": subject,
                    "stage": stage,
                    "condition": condition,
                    "raw": scores,
                    "skipped": scores is None,
                },
            )
        store.append("stage_end", {"subject": subject, "stage": stage, "clock_s": clock()})
        if stage < len(order) and not virtual and not override_rest and study.rest_min > 0:
            experimenter.info(
                f"subject {subject}: stage {stage} done; rest {study.rest_min:g} min, then "
                "run the same command again to start the next stage"
            )
            return "rest"
    return "done"


TLX_SCALES = ("mental", "physical", "temporal", "performance", "effort", "frustration")


__all__ = [
    "LOG_FORMAT",
    "TLX_SCALES",
    "ChecklistRefusedError",
    "Experimenter",
    "PlannedTrial",
    "RestRefusedError",
    "SimTrialRunner",
    "TrialContext",
    "TrialRunner",
    "VirtualClock",
    "apply_master",
    "as_trial_runner",
    "master_torque",
    "open_glove",
    "render_settings",
    "run_subject",
    "run_trial",
    "stage_plan",
    "trial_seed",
    "truth_payload",
]
