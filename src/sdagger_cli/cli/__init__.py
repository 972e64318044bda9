"""The ``sdagger`` command line: a thin Typer layer over the core modules.

Hydra overrides go as trailing arguments, e.g. ``sdagger drive --track test2 expert.v_cruise=12``.
Bad input of any kind prints one line on stderr and exits with code 2.

The commands live by what they do (:mod:`.tools`, :mod:`.evaluation`, :mod:`.experiment`,
:mod:`.grid`, :mod:`.reporting`, sharing :mod:`.options`); this module builds the app from
them, in the order ``--help`` and docs/cli.md list them, and holds the entry point
:func:`main`.
"""

from __future__ import annotations

import sys

import typer

from sdagger_cli.cli.evaluation import evaluate
from sdagger_cli.cli.experiment import run
from sdagger_cli.cli.grid import compare, demo, study
from sdagger_cli.cli.reporting import report
from sdagger_cli.cli.tools import algos, bench, drive, tracks_list, tracks_show
from sdagger_cli.environment import check_environment
from sdagger_cli.errors import RunFailed, UserInputError, escaped, os_error_line

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Interactive imitation learning for self-driving on highway-env tracks: Selective "
    "SafeDAgger and every algorithm it is compared with (`sdagger algos` lists them, from "
    "the registry).",
)
tracks_app = typer.Typer(no_args_is_help=True, help="List and show the tracks.")
app.add_typer(tracks_app, name="tracks")

tracks_app.command("list")(tracks_list)
tracks_app.command("show")(tracks_show)
app.command()(drive)
app.command()(bench)
app.command("eval")(evaluate)
app.command()(run)
app.command()(algos)
app.command()(compare)
app.command()(study)
app.command()(report)
app.command()(demo)


@app.command("cli-reference", hidden=True)
def cli_reference_command() -> None:
    """Print docs/cli.md (the command reference) on stdout."""
    print(cli_reference(), end="")


def cli_reference() -> str:
    """docs/cli.md, generated from this app's commands (tools.cli_reference)."""
    from sdagger_cli.tools.cli_reference import reference

    return reference(app, "sdagger")


def _usage_line(error) -> str:
    """A command-line usage error (an unknown option, a bad value, a missing argument) as one
    line: the command, Click's message and where the help is."""
    message = " ".join(line.strip() for line in error.format_message().splitlines()
                       if line.strip())
    ctx = getattr(error, "ctx", None)
    if ctx is None:
        return message
    command = ctx.command_path.split(" ", 1)[1] if " " in ctx.command_path else ""
    hint = f" (see {ctx.command_path} --help)"
    return f"{command}: {message}{hint}" if command else f"{message}{hint}"


def _fail(line: str, code: int) -> None:
    print(f"sdagger: error: {escaped(line)}", file=sys.stderr)
    sys.exit(code)


def main() -> None:
    """Entry point: one line and exit code 2 for any bad input, never a traceback."""
    try:
        # The environment (SDAGGER_KERNELS and the like) is checked as an override is.
        check_environment()
        code = app(standalone_mode=False)
    except typer.TyperException as error:
        # Click's usage errors: bad options and arguments.
        if type(error).__name__ == "NoArgsIsHelpError":
            sys.exit(2)  # no arguments: Typer printed the help
        _fail(_usage_line(error), error.exit_code)
    except typer.Abort:
        _fail("aborted", 1)
    except (UserInputError, RunFailed) as error:
        # 2 for bad input; 1 for a failed run, or 128 + the signal for a stopped compare.
        _fail(str(error), error.exit_code)
    except OSError as error:
        # A full disk, a read-only folder: named by errors.os_error_line.
        _fail(os_error_line(error), 2)
    sys.exit(code if isinstance(code, int) else 0)
