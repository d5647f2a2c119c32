"""``cathsense reproduce``: rerun the article's checks A–E and write results, report, figures."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import click
from tqdm import tqdm

from cathsense.cli.common import CLIError, emit_json
from cathsense.reproduce.runner import CHECKS, run_checks, select, write_results
from cathsense.robot import load_robot


@click.command()
@click.option(
    "--robot", "robot_name", default=None, help="Robot for every check (default: each check's own)."
)
@click.option(
    "--out", "out_dir", default="reproduce-out", show_default=True, type=click.Path(path_type=Path)
)
@click.option(
    "--checks", "checks", default="A,B,C,D,E,H,R", show_default=True, help="Comma-separated checks."
)
@click.option(
    "--jobs", default=2, show_default=True, type=click.IntRange(1, 64), help="Worker processes."
)
def reproduce(robot_name: str | None, out_dir: Path, checks: str, jobs: int) -> None:
    """Rerun the article's checks against the Cosserat reference simulator."""
    from cathsense.reproduce.figures import write_figures
    from cathsense.reproduce.report import render_report

    try:
        keys = select(checks)
    except ValueError as exc:
        raise CLIError(str(exc)) from None
    robot = load_robot(robot_name) if robot_name else None
    t0 = time.perf_counter()
    with tqdm(total=len(keys), desc="reproduce", unit="check", file=sys.stderr) as bar:

        def done(key: str, dt: float) -> None:
            bar.set_postfix_str(f"{key} {dt:.1f}s")
            bar.update(1)

        # numba compiles the kernels on a fresh install (cached after): say why it waits
        bar.set_postfix_str("loading kernels (compiled on the first run, ~30 s)")
        results = run_checks(keys, robot, jobs, done)
    elapsed = time.perf_counter() - t0
    path = write_results(results, out_dir)
    (out_dir / "report.md").write_text(render_report(results, elapsed), encoding="utf-8")
    figures = write_figures(results, out_dir)
    emit_json(
        {
            "out": str(out_dir),
            "results": str(path),
            "report": str(out_dir / "report.md"),
            "figures": [str(p) for p in figures],
            "elapsed_s": round(elapsed, 2),
            "summary": {
                k: {
                    "max_error_pct": r["max_error_pct"],
                    "article_pct": CHECKS[k][2],
                    "passed": r["passed"],
                    "scored": r["scored"],
                    **({"not_scored": r["not_scored"]} if "not_scored" in r else {}),
                }
                for k, r in results.items()
            },
        }
    )
