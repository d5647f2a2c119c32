"""The ``cathsense`` command: a lazy click group so each subcommand imports only what it needs."""

from __future__ import annotations

import importlib
import importlib.util
import os
import sys
from typing import Any

import click

# name -> "module:attribute"; each subcommand lives in its own module under cathsense.cli.
COMMANDS: dict[str, str] = {
    "robot": "cathsense.cli.robot_cmd:robot",
    "fk": "cathsense.cli.kin_cmd:fk",
    "ik": "cathsense.cli.kin_cmd:ik",
    "cables": "cathsense.cli.kin_cmd:cables",
    "plot": "cathsense.cli.plot_cmd:plot",
    "run": "cathsense.cli.run_cmd:run",
    "estimate": "cathsense.cli.estimate_cmd:estimate",
    "simulate": "cathsense.cli.simulate_cmd:simulate",
    "reproduce": "cathsense.cli.reproduce_cmd:reproduce",
    "glove": "cathsense.cli.glove_cmd:glove",
    "demo": "cathsense.cli.demo_cmd:demo",
    "log": "cathsense.cli.log_cmd:log",
    "study": "cathsense.cli.study_cmd:study",
    "calibrate": "cathsense.cli.estimate_cmd:calibrate",
    "sweep": "cathsense.cli.sweep_cmd:sweep",
}


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(name for name in COMMANDS if self._available(name))

    @staticmethod
    def _available(name: str) -> bool:
        module = COMMANDS[name].split(":")[0]
        return importlib.util.find_spec(module) is not None

    def get_command(self, ctx: click.Context, cmd_name: str) -> click.Command | None:
        target = COMMANDS.get(cmd_name)
        if target is None or not self._available(cmd_name):
            return None
        module, attr = target.split(":")
        cmd: click.Command = getattr(importlib.import_module(module), attr)
        return cmd


@click.group(cls=LazyGroup)
@click.version_option(package_name="cathsense")
def cli() -> None:
    """cathsense: sensorless contact estimation for tendon-driven catheter robots."""


def main(argv: list[str] | None = None) -> Any:
    """Entry point: every expected error prints one line and exits 2; a bug says it is one.

    Expected errors are click's usage errors, any :class:`~cathsense.errors.CathsenseError`
    (a bad file or value, a device that failed, a solve that did not converge; the CLI's
    own :class:`~cathsense.cli.common.CLIError` is one) and ``OSError`` (a path, port or
    permission the user named). Anything else is a bug in cathsense: one line with the
    exception's type, exit 1, and ``CATHSENSE_DEBUG=1`` re-raises it with its traceback.
    """
    from cathsense.errors import CathsenseError

    try:
        return cli.main(args=argv, standalone_mode=False)
    except click.exceptions.Abort as exc:
        from cathsense.cli.signals import Terminated

        if isinstance(exc.__cause__, Terminated):
            click.echo("Terminated.", err=True)
            sys.exit(Terminated.exit_code)
        click.echo("Aborted.", err=True)
        sys.exit(130)
    except click.ClickException as exc:
        click.echo(f"error: {exc.format_message()}", err=True)
        sys.exit(exc.exit_code)
    except (CathsenseError, OSError) as exc:
        if os.environ.get("CATHSENSE_DEBUG"):
            raise
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        sys.exit(130)
    except Exception as exc:  # a bug: one line, never a traceback unless asked for
        if os.environ.get("CATHSENSE_DEBUG"):
            raise
        name = type(exc).__name__
        click.echo(
            f"error: {name}: {exc} (a bug in cathsense; CATHSENSE_DEBUG=1 shows details)",
            err=True,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()
