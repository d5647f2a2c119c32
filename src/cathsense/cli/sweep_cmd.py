"""``cathsense sweep``: Monte Carlo robustness sweeps (docs/sweep.md)."""

from __future__ import annotations

from pathlib import Path

import click

from cathsense.cli.common import CLIError


@click.command()
@click.argument("sweep_file", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--jobs", type=int, default=None, help="Local worker processes [default: all cores].")
@click.option(
    "--scheduler", default=None, help="Dask scheduler address, e.g. tcp://HOST:8786 (extra 'dask')."
)
@click.option(
    "--out",
    "out_dir",
    type=click.Path(file_okay=False, path_type=Path),
    default=None,
    help="Output directory [default: ./<sweep file stem>-sweep]. A rerun resumes it.",
)
@click.option("--no-report", is_flag=True, help="Only compute results.csv.")
@click.option("--progress/--no-progress", default=True, help="Show a progress bar on stderr.")
def sweep(
    sweep_file: Path,
    jobs: int | None,
    scheduler: str | None,
    out_dir: Path | None,
    no_report: bool,
    progress: bool,
) -> None:
    """Run the sweep SWEEP_FILE: simulate every case, estimate, record errors, report."""
    from cathsense.sweep.executor import make_executor
    from cathsense.sweep.runner import run_sweep
    from cathsense.sweep.spec import load_sweep

    spec = load_sweep(sweep_file)
    if jobs is not None and scheduler is not None:
        raise CLIError("--jobs and --scheduler: give one, not both")
    if jobs is not None and jobs < 1:
        raise CLIError(f"--jobs: must be >= 1 (got {jobs})")
    out = out_dir if out_dir is not None else Path(f"{sweep_file.stem}-sweep")
    try:
        executor = make_executor(jobs, scheduler)
    except RuntimeError as exc:
        raise CLIError(str(exc)) from None
    try:
        run = run_sweep(spec, out, executor, progress=progress)
    finally:
        executor.close()
    where = f"Dask at {scheduler}" if scheduler else "local"
    if run.computed:
        info = (
            f"{run.cases} cases ({run.skipped} already done, {run.computed} computed in "
            f"{run.seconds:.1f} s, {run.cases_per_s:.1f} cases/s on {run.workers} {where} workers)"
        )
    else:
        info = f"{run.cases} cases (all {run.skipped} already done, nothing to compute)"
    click.echo(info)
    click.echo(f"results: {run.results}")
    if not no_report:
        from cathsense.sweep.report import write_report

        title = f"{sweep_file.name} on {spec.robot.name}"
        write_report(run.results, out, title=title, run_info=f"Last run: {info}.")
        click.echo(f"report: {out / 'report.md'}")
