"""The ``ikpipe`` command line: parse options, call the library, write files.

Every command maps :class:`~ikpipe.errors.IkpipeError` to a one-line message on
stderr and exit code 2; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations

import functools
import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from .errors import IkpipeError

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Learned inverse kinematics: sample, train, eval, export, report.")
err_console = Console(stderr=True)


@app.callback()
def main() -> None:
    """Learned inverse kinematics: sample, train, eval, export, report."""


def user_errors_exit_2(command):
    """Decorator: print an IkpipeError as one line on stderr and exit 2."""
    @functools.wraps(command)
    def wrapper(*args, **kwargs):
        try:
            return command(*args, **kwargs)
        except IkpipeError as exc:
            err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
            raise typer.Exit(code=2) from None
    return wrapper


def progress_bar(description: str) -> Progress:
    """A rich progress bar on stderr (stdout stays clean for pipes); hidden when not a terminal."""
    return Progress(TextColumn(description), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                    console=err_console, transient=True, disable=not sys.stderr.isatty())


def parse_fractions(text: str, what: str) -> tuple[float, ...]:
    """``"0.7,0.15,0.15"`` → (0.7, 0.15, 0.15); IkpipeError on anything else."""
    try:
        return tuple(float(part) for part in text.split(","))
    except ValueError:
        raise IkpipeError(f"{what} must be comma-separated numbers such as 0.7,0.15,0.15, got {text!r}") from None


@app.command()
@user_errors_exit_2
def sample(
    robot: Annotated[str, typer.Argument(help="Bundled robot name (planar3r, titan2, wam7) or path to a robot YAML file.")],
    out: Annotated[Path, typer.Option("--out", help="Output HDF5 file.")],
    n: Annotated[int, typer.Option("--n", help="Number of configurations (including the two corners).")] = 10_002,
    seed: Annotated[int, typer.Option(help="Random seed.")] = 0,
    damping: Annotated[float, typer.Option(help="DLS damping λ (length unit of the robot).")] = 0.01,
    sampler: Annotated[str, typer.Option(help="uniform or sobol.")] = "uniform",
    split: Annotated[str, typer.Option(help="train,val,test fractions summing to 1.")] = "0.7,0.15,0.15",
    corners: Annotated[bool, typer.Option(help="Include the all-minimum and all-maximum configurations (thesis §5.2.1).")] = True,
):
    """Sample joint space within the limits and label it with DLS pseudo-inverses (HDF5)."""
    from .dataset import sample as sample_dataset
    from .kinematics import load_robot

    arm = load_robot(robot)
    fractions = parse_fractions(split, "--split")
    with progress_bar(f"sampling {arm.name}") as bar:
        task = bar.add_task("sample", total=n)
        sample_dataset(arm, out, n=n, seed=seed, damping=damping, sampler=sampler, split=fractions,
                       corners=corners, progress=lambda done, total: bar.update(task, completed=done))
    err_console.print(f"wrote {out} ({n} configurations of {arm.name})", highlight=False)
