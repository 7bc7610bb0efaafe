"""What every ``ikpipe`` command shares (:mod:`ikpipe.cli` holds the commands): the Typer app, the
argument and option types, the one error path of every command (:func:`command`), progress output
and the robot of a ROBOT argument."""

from __future__ import annotations

import functools
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from .errors import IkpipeError
from .fileio import forced
from .interrupts import install as install_signal_handlers, raise_if_interrupted

RobotArgument = Annotated[str, typer.Argument(
    help="Bundled robot name, path to a robot YAML file, or a URDF file (.urdf; see --base, --tip).")]
BaseOption = Annotated[str | None, typer.Option("--base", help="URDF only: the chain's base link (default: the root link).")]
TipOption = Annotated[str | None, typer.Option("--tip", help="URDF only: the chain's tip link (default: the only leaf link).")]
TaskOption = Annotated[str | None, typer.Option("--task", help="URDF only: task rows, comma-separated from x,y,z,wx,wy,wz (default: all six).")]
LengthUnitOption = Annotated[str | None, typer.Option("--length-unit", help="URDF only: the robot's length unit, m, cm, mm, inch or ft (URDF lengths are metres; default m).")]
ModelOption = Annotated[Path | None, typer.Option("--model", help="Model folder written by `ikpipe train` (OUT/model).")]
FamilyArgument = Annotated[str, typer.Argument(
    help="Model family of --model: mlp, rbf, grnn, anfis or fuzzy_ga (the exact DLS reference: eval-dls, export-dls).")]
OutFolderOption = Annotated[Path, typer.Option("--out", help="Output folder (what it holds: see the command's help).")]
ForceOption = Annotated[bool, typer.Option(
    "--force", help="Overwrite an existing output that ikpipe did not write (a file without its mark); never a "
                    "device, FIFO or socket.")]
ParamsOption = Annotated[Path | None, typer.Option(
    "--params", help="params.yaml whose section for this command gives its settings (default: ./params.yaml if it exists).")]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Learned inverse kinematics: sample, train, eval, export, report.")
err_console = Console(stderr=True)


_debug = {"traceback": False}
"""Set by ``--debug``: an internal error shows its traceback instead of writing it to a file."""


@app.callback()
def main(debug: Annotated[bool, typer.Option("--debug", help="On an internal error (a bug) show the full "
                                             "traceback instead of writing it to a file.")] = False) -> None:
    """Learned inverse kinematics: sample, train, eval, export, report."""
    _debug["traceback"] = debug
    install_signal_handlers()   # SIGTERM/SIGHUP end every command through its cleanup, exit 128 + signal


def one_line(text: str) -> str:
    """``text`` as one line of rich markup, its own markup escaped."""
    return escape(" ".join(str(text).split()))


def command(name: str | None = None):
    """Decorator: register an ``ikpipe`` command with the one error path of every command (and its
    ``force`` parameter, ``--force``, applied to every output it writes: :func:`ikpipe.fileio.forced`): an
    IkpipeError → its message as one line on stderr, exit 2; KeyboardInterrupt → one line, exit 130;
    any other exception (a bug) → one line naming its type, message and the file its traceback was
    written to, exit 1 (with ``--debug`` the traceback on stderr instead)."""
    def register(function):
        @functools.wraps(function)
        def wrapper(*args, **kwargs):
            try:
                with forced(kwargs.get("force", False)):
                    result = function(*args, **kwargs)
                raise_if_interrupted()   # a signal whose exception Python discarded still ends the command
                return result
            except IkpipeError as exc:
                err_console.print(f"[bold red]error:[/] {one_line(exc)}", highlight=False, soft_wrap=True)
                raise typer.Exit(code=2) from None
            except KeyboardInterrupt:
                err_console.print("[bold red]interrupted[/] (Ctrl-C)", highlight=False, soft_wrap=True)
                raise typer.Exit(code=130) from None
            except (typer.Exit, typer.Abort, typer.TyperException):
                raise   # typer's own exits and usage errors
            except Exception as exc:
                # after a signal, an error of the cleanup (e.g. MLflow removing a temporary folder its
                # copying thread still fills) is the signal's: exit 128 + signal, not a bug
                raise_if_interrupted()
                _report_internal_error(exc)
                raise typer.Exit(code=1) from None
        return app.command(name)(wrapper)
    return register


def _report_internal_error(exc: Exception) -> None:
    """The line (and the traceback file, or with --debug the traceback) of a bug."""
    text = "".join(traceback.format_exception(exc))
    what = f"internal error (a bug): {type(exc).__name__}: {exc}"
    if _debug["traceback"]:
        sys.stderr.write(text)
        err_console.print(f"[bold red]{one_line(what)}[/]", highlight=False, soft_wrap=True)
        return
    try:
        with tempfile.NamedTemporaryFile("w", encoding="utf-8", prefix="ikpipe-traceback-", suffix=".txt",
                                         delete=False) as file:
            file.write(text)
        where = f"traceback written to {file.name} (or rerun with ikpipe --debug)"
    except OSError as write_error:   # nowhere to write it: show it
        sys.stderr.write(text)
        where = f"traceback above (it could not be written to a file: {write_error})"
    err_console.print(f"[bold red]{one_line(what)}[/]; {escape(where)}", highlight=False, soft_wrap=True)


def progress_bar(description: str) -> Progress:
    """A rich progress bar on stderr (stdout stays clean for pipes); hidden when not a terminal."""
    return Progress(TextColumn(description), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=err_console, transient=True, disable=not sys.stderr.isatty())


def stage_lines(prefix: str):
    """A stage's ``progress``: each line on stderr after ``prefix``."""
    return lambda text: err_console.print(f"{prefix}: {text}", highlight=False)


def parse_fractions(text: str, what: str) -> tuple[float, ...]:
    """``"0.7,0.15,0.15"`` → (0.7, 0.15, 0.15); IkpipeError on anything else."""
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise IkpipeError(f"{what} must be comma-separated numbers such as 0.7,0.15,0.15, got {text!r}") from None



def load_arm(robot: str, base: str | None = None, tip: str | None = None, task: str | None = None,
             length_unit: str | None = None, name: str | None = None):
    """The robot of a command's ROBOT argument and URDF options (:func:`ikpipe.kinematics.load_robot`)."""
    from .kinematics import load_robot

    options = {key: value for key, value in (("base", base), ("tip", tip), ("length_unit", length_unit),
                                             ("name", name)) if value is not None}
    if task is not None:
        options["task"] = [row.strip() for row in task.split(",")]
    return load_robot(robot, **options)
