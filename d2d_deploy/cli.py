"""The `d2d-deploy` command line: one short driver; each command lives in d2d_deploy/commands/.

The toolchain's commands (quantize, report, codegen, verify) are listed after those a task
package registers through d2d_deploy.plugins (d2d_drone: info, synth, train, evaluate).
Commands are imported only when invoked, so `d2d-deploy report` does not pay for torch.
User errors (D2DError) and flag errors (click's usage errors) print as one line `error: ...`
and exit 2; a verification mismatch (VerificationError) prints its report line and exits 1.
No tracebacks for either. Without torch (the `torch` extra) report, codegen and verify work;
the commands that need it say so.
"""
from __future__ import annotations

import importlib
import sys

import click

from d2d_deploy import plugins
from d2d_deploy.deps import missing_torch
from d2d_deploy.errors import D2DError, VerificationError

# command name -> module under d2d_deploy.commands defining a click command of that name,
# in pipeline order (the order `--help` lists them, after the task's commands).
COMMANDS = ("quantize", "report", "codegen", "verify")


class LazyGroup(click.Group):
    def list_commands(self, ctx: click.Context) -> list[str]:
        return [*plugins.commands(), *COMMANDS]

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        try:
            if name in COMMANDS:
                return getattr(importlib.import_module(f"d2d_deploy.commands.{name}"), name)
            task_command = plugins.commands().get(name)
            return task_command.load() if task_command is not None else None
        except ModuleNotFoundError as exc:
            if exc.name != "torch":
                raise
            return needs_torch_command(name)


def needs_torch_command(name: str) -> click.Command:
    """Stands in for a command whose module imports torch when torch is not installed."""
    def refuse(**_):
        raise missing_torch(name)
    return click.Command(name, callback=refuse, help="(needs torch: pip install 'd2d-deploy[torch]')",
                         context_settings={"ignore_unknown_options": True, "allow_extra_args": True})


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="d2d-deploy")
def cli() -> None:
    """PyTorch CNN -> int8 C for the GAP8, verified bit-exactly layer by layer."""


def main() -> None:
    try:
        cli.main(standalone_mode=False)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    except click.ClickException as exc:  # bad flag / bad value: the user's error, one line, exit 2
        ctx = getattr(exc, "ctx", None)
        where = f"{ctx.command_path}: " if ctx is not None else ""
        hint = f" (see {ctx.command_path} --help)" if ctx is not None else ""
        message = " ".join(exc.format_message().split())
        click.echo(f"error: {where}{message}{hint}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(130)
    except D2DError as exc:
        click.echo(f"error: {exc}", err=True)
        sys.exit(exc.exit_code)
    except ModuleNotFoundError as exc:  # a command that imports torch when it runs (quantize)
        if exc.name != "torch":
            raise
        error = missing_torch(next((arg for arg in sys.argv[1:] if arg in (*plugins.commands(), *COMMANDS)), "COMMAND"))
        click.echo(f"error: {error}", err=True)
        sys.exit(error.exit_code)
    except VerificationError as exc:
        click.echo(f"MISMATCH: {exc}", err=True)
        sys.exit(exc.exit_code)
