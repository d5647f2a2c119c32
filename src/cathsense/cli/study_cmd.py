"""``cathsense study``: run, simulate and analyse the disengagement user study (issue 8)."""

from __future__ import annotations

import hashlib
import re
from importlib import resources
from pathlib import Path
from typing import Any

import click

from cathsense.cli.common import CLIError, emit_json

BUILTIN_STUDY = "disengage"


class TerminalExperimenter:
    """Prompts on the terminal; ``yes`` confirms checklist items and skips the TLX."""

    def __init__(self, yes: bool) -> None:
        self.yes = yes
        self.name = "experimenter (--yes)" if yes else "experimenter"

    def info(self, message: str) -> None:
        click.echo(message, err=True)

    def confirm(self, message: str) -> bool:
        if self.yes:
            click.echo(f"{message} [confirmed by --yes]", err=True)
            return True
        return bool(click.confirm(message, default=False, err=True))

    def wait(self, message: str) -> None:
        """Block until the experimenter presses Enter (not with ``--yes``)."""
        if self.yes:
            click.echo(f"{message} [started by --yes]", err=True)
            return
        click.prompt(message, default="", show_default=False, err=True, prompt_suffix=" ")

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None:
        from cathsense.study.runner import TLX_SCALES

        if self.yes:
            return None
        click.echo(f"Raw NASA-TLX for {subject}, {condition} (0–100; Enter skips)", err=True)
        out: dict[str, float] = {}
        for scale in TLX_SCALES:
            raw = click.prompt(f"  {scale}", default="", show_default=False, err=True)
            if raw == "":
                return None
            try:
                v = float(raw)
            except ValueError:
                raise CLIError(f"TLX {scale}: {raw!r} is not a number") from None
            if not 0 <= v <= 100:
                raise CLIError(f"TLX {scale}: must lie in 0..100 (got {v})")
            out[scale] = v
        return out


class AutoExperimenter:
    """The synthetic study's experimenter: confirms the checklist, records no TLX."""

    name = "automatic (simulated study)"

    def info(self, message: str) -> None:
        pass

    def confirm(self, message: str) -> bool:
        return True

    def tlx(self, subject: str, condition: str) -> dict[str, float] | None:
        return None


def _sim_operator(seed: int, subject: str) -> Any:
    import numpy as np

    from cathsense.study.operator import SimulatedOperator, sample_params

    h = hashlib.sha256(f"operator/{seed}/{subject}".encode()).digest()
    rng = np.random.default_rng(int.from_bytes(h[:8], "little"))
    return SimulatedOperator(sample_params(rng), subject)


def _open_store(folder: Path, text: str, sha: str, repair: bool) -> Any:
    from cathsense.study.store import StoreCorruptError, StudyStore, quarantine_partial_last

    store = StudyStore(folder)
    store.init(text, sha)
    try:
        store.records()
    except StoreCorruptError as exc:
        if not (repair and exc.partial_last):
            raise CLIError(str(exc)) from None
        side = quarantine_partial_last(store.path)
        click.echo(f"{store.path}:{exc.line}: partial last line moved to {side}", err=True)
        store = StudyStore(folder)
        store.records()
    return store


@click.group()
def study() -> None:
    """The disengagement user study: torque feedback vs vibrotactile (check F)."""


@study.command()
@click.argument("study_file", type=click.Path(path_type=Path))
@click.option("--subject", required=True, help="Pseudonymous subject ID, e.g. S01.")
@click.option(
    "--out",
    "out_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Study data folder (default: <study name>-data beside the file).",
)
@click.option(
    "--override-rest", is_flag=True, help="Start the next stage before the rest is over (recorded)."
)
@click.option("--yes", is_flag=True, help="Confirm checklist items without asking; skip TLX.")
@click.option(
    "--operator",
    type=click.Choice(["sim", "master"]),
    default="sim",
    show_default=True,
    help="Who is at the master: the simulated operator, or a person through the runtime.",
)
@click.option("--operator-seed", type=int, default=0, show_default=True)
@click.option(
    "--master-device",
    type=click.Choice(["web", "touch", "gamepad", "spacemouse", "script"]),
    default="web",
    show_default=True,
    help="With --operator master: the device (web = the browser view's controls; "
    "script = a scripted operator for dry runs, 'end' when the script is done).",
)
@click.option(
    "--script",
    "script_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Master script (CSV) for --master-device script.",
)
@click.option(
    "--plant",
    type=click.Choice(["quasistatic", "cosserat"]),
    default="quasistatic",
    show_default=True,
    help="With --operator master: the sim plant.",
)
@click.option("--rate", "rate_hz", type=float, default=1000.0, show_default=True)
@click.option("--no-view", is_flag=True, help="With --operator master: no browser view.")
@click.option("--host", default="127.0.0.1", show_default=True, help="Browser view address.")
@click.option("--port", type=int, default=8080, show_default=True, help="Browser view port.")
@click.option(
    "--virtual-time",
    is_flag=True,
    help="With --master-device script: run on a virtual clock (dry runs, CI).",
)
@click.option("--watchdog-ms", type=float, default=50.0, show_default=True)
@click.option(
    "--repair-partial",
    is_flag=True,
    help="Move a partial last record to a side file (recorded), then continue.",
)
def run(
    study_file: Path,
    subject: str,
    out_dir: Path | None,
    override_rest: bool,
    yes: bool,
    operator: str,
    operator_seed: int,
    master_device: str,
    script_path: Path | None,
    plant: str,
    rate_hz: float,
    no_view: bool,
    host: str,
    port: int,
    virtual_time: bool,
    watchdog_ms: float,
    repair_partial: bool,
) -> None:
    """Run (or resume) one subject's session of STUDY_FILE.

    With --operator master each trial runs in the teleoperation runtime: the subject
    drives the robot in the browser view (or a hardware master) and presses "End" there,
    or Enter in this terminal; the experimenter starts each trial with Enter.
    """
    from cathsense.robot import load_robot
    from cathsense.study.definition import check_subject_id, load_study, resolve_robot_path
    from cathsense.study.runner import ChecklistRefusedError, RestRefusedError, run_subject

    if problem := check_subject_id(subject):
        raise CLIError(f"--subject: {problem}")
    definition = load_study(study_file)
    if subject not in definition.subjects:
        raise CLIError(f"--subject: {subject} is not listed in {study_file}")
    if operator == "sim":
        for flag, given in (("--script", script_path is not None), ("--no-view", no_view)):
            if given:
                raise CLIError(f"{flag}: only with --operator master")
    if master_device == "script" and script_path is None:
        raise CLIError("--master-device script: give --script FILE")
    if script_path is not None and master_device != "script":
        raise CLIError("--script: only with --master-device script")
    if script_path is not None and not script_path.is_file():
        raise CLIError(f"--script: {script_path}: no such file")
    if virtual_time and master_device != "script":
        raise CLIError(
            "--virtual-time: only with --master-device script (a person needs real time)"
        )
    if not (rate_hz > 0 and watchdog_ms > 0):
        raise CLIError("--rate and --watchdog-ms: must be > 0")
    folder = out_dir or study_file.parent / f"{definition.name}-data"
    store = _open_store(
        folder, study_file.read_text(encoding="utf-8"), definition.sha256, repair_partial
    )
    robot = load_robot(resolve_robot_path(definition))
    exp = TerminalExperimenter(yes)
    if not definition.balanced:
        exp.info(
            f"warning: {len(definition.subjects)} subjects do not fill the Latin square evenly"
        )

    def show(rec: dict[str, Any]) -> None:
        exp.info(
            f"  trial {rec['trial']} ({'training' if rec['training'] else rec['scene']}): "
            f"{rec['completion_time_s']:.2f} s, max torque {rec['max_torque_truth_Nmm']:.1f} N·mm, "
            f"{'free' if rec['free_at_end'] else 'STILL IN CONTACT'} at {rec['ended_by']}"
            + (
                f", feedback on {rec['feedback_on_fraction']:.0%} of ticks"
                if "feedback_on_fraction" in rec
                else ""
            )
        )
        if rec.get("feedback_on_fraction") == 0.0:
            exp.info("  warning: the condition's feedback never switched on in this trial")

    who: Any
    if operator == "master":
        import sys

        from cathsense.study.human import RuntimeTrials

        who = RuntimeTrials(
            master=master_device,
            script=script_path,
            plant=plant,
            rate_Hz=rate_hz,
            realtime=not virtual_time,
            view=not no_view,
            host=host,
            port=port,
            terminal_end=sys.stdin.isatty(),
            experimenter=exp,
            watchdog_s=watchdog_ms * 1e-3,
        )
    else:
        who = _sim_operator(operator_seed, subject)
    from cathsense.study.human import TrialAbortedError

    try:
        status = run_subject(
            definition,
            robot,
            store,
            subject,
            who,
            exp,
            override_rest=override_rest,
            on_trial=show,
        )
    except (RestRefusedError, ChecklistRefusedError, TrialAbortedError) as exc:
        raise CLIError(str(exc)) from None
    except ValueError as exc:  # e.g. a scene that starts out of contact in the runtime plant
        raise CLIError(str(exc)) from None
    click.echo(f"{subject}: {status}; data in {folder}")


@study.command()
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the statistics as JSON.")
def analyze(folder: Path, as_json: bool) -> None:
    """Analyse a study data FOLDER: writes report.md, fig14.png and analysis.json there."""
    from cathsense.study.analysis import run_analysis
    from cathsense.study.store import StoreCorruptError

    if not (folder / "records.jsonl").is_file():
        raise CLIError(f"{folder}: no records.jsonl (not a study data folder)")
    try:
        result = run_analysis(folder)
    except StoreCorruptError as exc:
        raise CLIError(str(exc)) from None
    if as_json:
        emit_json(result)
        return
    _summary(result, folder)


def _summary(result: dict[str, Any], folder: Path) -> None:
    click.echo(f"subjects: {result['n_subjects']}")
    for m, e in result["metrics"].items():
        if not e:
            continue
        t, v, p = e["torque"], e["vibrotactile"], e["paired"]
        click.echo(
            f"{m}: torque {t['mean']:.2f} ± {t['sd']:.2f}, vibrotactile {v['mean']:.2f} ± "
            f"{v['sd']:.2f}; {p['test']} p = {p.get('p', float('nan')):.3g}"
        )
    click.echo(f"report: {folder / 'report.md'}")


def builtin_study_text(subjects: int, seed: int) -> str:
    """The built-in study with ``subjects`` subjects and trial-order ``seed``."""
    text = (resources.files("cathsense.study") / "builtin" / f"{BUILTIN_STUDY}.toml").read_text(
        encoding="utf-8"
    )
    text, n1 = re.subn(r"(?m)^count = \d+", f"count = {subjects}", text, count=1)
    text, n2 = re.subn(r"(?m)^seed = \d+", f"seed = {seed}", text, count=1)
    assert n1 == 1 and n2 == 1, "built-in study template changed"
    return text


@study.command()
@click.option("--subjects", type=click.IntRange(1, 999), default=24, show_default=True)
@click.option("--seed", type=click.IntRange(0), default=0, show_default=True)
@click.option("--out", "out_dir", type=click.Path(path_type=Path), required=True)
@click.option(
    "--study",
    "study_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Study TOML (default: the built-in disengagement study).",
)
@click.option("--no-analyze", is_flag=True)
def simulate(
    subjects: int, seed: int, out_dir: Path, study_file: Path | None, no_analyze: bool
) -> None:
    """A synthetic study: simulated operators through the same runner, store and analysis."""
    from cathsense.robot import load_robot
    from cathsense.study.analysis import run_analysis
    from cathsense.study.definition import parse_study, resolve_robot_path
    from cathsense.study.runner import VirtualClock, run_subject

    if study_file is None:
        text = builtin_study_text(subjects, seed)
        source = str(out_dir / "study.toml")
    else:
        text = study_file.read_text(encoding="utf-8")
        source = str(study_file)
    definition = parse_study(text, source)
    store = _open_store(out_dir, text, definition.sha256, repair=False)
    robot = load_robot(resolve_robot_path(definition))
    for k, sid in enumerate(definition.subjects):
        clock = VirtualClock(k * 86400.0)
        last = store.of("stage_end", subject=sid)
        if last:
            clock.now_s = max(r["clock_s"] for r in last)
        run_subject(
            definition, robot, store, sid, _sim_operator(seed, sid), AutoExperimenter(), clock=clock
        )
        click.echo(f"{sid} done", err=True)
    if not no_analyze:
        _summary(run_analysis(out_dir), out_dir)
