"""The ``ikpipe`` command line: parse options, show progress, call a stage (:mod:`ikpipe.stages`).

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

RobotArgument = Annotated[str, typer.Argument(help="Bundled robot name or path to a robot YAML file.")]
ModelOption = Annotated[Path | None, typer.Option("--model", help="Model folder written by `ikpipe train` (OUT/model).")]

app = typer.Typer(add_completion=False, no_args_is_help=True, pretty_exceptions_enable=False,
                  help="Learned inverse kinematics: sample, train, eval, export, report.")
err_console = Console(stderr=True)


@app.callback()
def main() -> None:
    """Learned inverse kinematics: sample, train, eval, export, report."""
    from .interrupts import install

    install()   # SIGTERM/SIGHUP end every command through its cleanup, exit 128 + signal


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


def stage_lines(prefix: str):
    """A stage's ``progress``: each line on stderr after ``prefix``."""
    return lambda text: err_console.print(f"{prefix}: {text}", highlight=False)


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
    corners: Annotated[bool, typer.Option(help="Include the all-minimum and all-maximum configurations (thesis §5.2.1; never with a region).")] = True,
    region: Annotated[str | None, typer.Option("--region", help="Working region as a YAML mapping (joints_deg, reference_deg, radius or box, cone_deg, min_sigma); overrides --params.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose sample.<robot>.region is the working region (default: none, the whole joint box).")] = None,
):
    """Sample joint space (or a working region) and label it with DLS pseudo-inverses (HDF5)."""
    from .kinematics import load_robot
    from .stages import sample as stage

    arm = load_robot(robot)
    fractions = parse_fractions(split, "--split")
    with progress_bar(f"sampling {arm.name}") as bar:
        task = bar.add_task("sample", total=n)
        summary = stage.run(arm, out, n=n, seed=seed, damping=damping, sampler=sampler, split=fractions,
                            corners=corners, region_text=region, params_path=params,
                            progress=lambda done, total: bar.update(task, completed=done))
    err_console.print(f"wrote {out} ({summary})", highlight=False)


@app.command()
@user_errors_exit_2
def train(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family (mlp, rbf, grnn, anfis, fuzzy_ga).")],
    data: Annotated[Path, typer.Option("--data", help="Dataset HDF5 file from `ikpipe sample`.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: writes OUT/model/, OUT/train_metrics.json and OUT/mlflow_run.json.")],
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose train.<family> section gives the hyper-parameters (default: ./params.yaml if it exists).")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override a hyper-parameter: key=value (YAML value), repeatable.")] = None,
):
    """Train a model family on a dataset, track it in MLflow, write the model folder and train metrics."""
    import time

    from .kinematics import load_robot
    from .params import parse_overrides
    from .stages import train as stage

    arm = load_robot(robot)
    overrides = parse_overrides(set_ or [])
    last_line = [0.0]

    shown = ("train_mse", "val_mse", "mu", "gamma", "train_rmse", "val_rmse", "step_size", "best_fitness",
             "mean_abs_error")

    def show(step, metrics):
        # families report per-system values as "s<k>.<name>" (ANFIS, GA: one system per J† element)
        text = "  ".join(f"{k} {v:.4g}" for k, v in metrics.items()
                         if k.rpartition(".")[2] in shown and isinstance(v, (int, float)) and v is not None)
        where = f"system {metrics['system'] + 1}" if "system" in metrics else f"group {metrics.get('group', 0) + 1}"
        bar.update(task, description=f"{arm.name} {family} {where} step {step}  {text}")
        if bar.disable and time.monotonic() - last_line[0] >= 5.0:   # logs (DVC, CI): a line every 5 s
            last_line[0] = time.monotonic()
            err_console.print(f"{where} step {step}  {text}", highlight=False)

    bar = Progress(TextColumn("{task.description}"), console=err_console, transient=True,
                   disable=not sys.stderr.isatty())
    with bar:
        task = bar.add_task(f"training {arm.name} {family}", total=None)
        metrics = stage.run(arm, family, data, out, params_path=params, overrides=overrides, callback=show)
    scores = "  ".join(f"{k} {metrics[k]:.4g}" for k in ("train_mse", "val_mse", "test_mse", "test_max_abs")
                       if metrics[k] is not None)
    err_console.print(f"wrote {out / 'model'}: epochs {metrics['epochs']} ({metrics['stop_reason']})  {scores}  "
                      f"{metrics['wall_time_s']:.1f} s", highlight=False)


@app.command("eval")
@user_errors_exit_2
def eval_command(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family of --model, or 'dls' for the exact DLS reference.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: metrics.json, eval.json, curves/*.csv, plots/*.png.")],
    model: ModelOption = None,
    data: Annotated[Path | None, typer.Option("--data", help="Dataset HDF5: the reference DLS damping comes from its attributes.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml; its eval section sets the trajectories (default: ./params.yaml if present).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG figures.")] = True,
    mlflow: Annotated[bool, typer.Option("--mlflow/--no-mlflow", help="Log metrics and outputs to MLflow.")] = True,
    reference: Annotated[Path | None, typer.Option("--reference", help="The DLS's tracks written by `ikpipe eval ROBOT dls` (OUT/reference.h5), used instead of tracking the DLS again when made for the same robot, damping, eval settings and region.")] = None,
):
    """Track the eval trajectories with a model (or the DLS reference); write Table 6-3/6-4 metrics and plots."""
    from .kinematics import load_robot
    from .stages import evaluate as stage

    arm = load_robot(robot)
    metrics = stage.run(arm, family, out, model_dir=model, data=data, params_path=params, plot=plots,
                        mlflow=mlflow, reference_path=reference, progress=stage_lines(f"{arm.name} {family}"))
    trajs = sorted({k.split(".")[0] for k in metrics if k.endswith(".open.pos_err_max")})
    summary = "  ".join(f"{t} {metrics[f'{t}.open.pos_err_max']:.3g}" for t in trajs)
    err_console.print(f"wrote {out / 'metrics.json'}; open-loop max position error ({arm.length_unit}): {summary}",
                      highlight=False)


@app.command("report")
@user_errors_exit_2
def report_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder for report.md, summary.json, families.png.")] = Path("reports"),
    data_root: Annotated[Path, typer.Option("--data-root", help="Folder holding <robot>/<family>/eval/metrics.json.")] = Path("data"),
):
    """Collect every robot × family evaluation into Table 6-3 / 6-4 style Markdown and a comparison figure."""
    from .stages.report import write_report

    paths = write_report(data_root, out)
    err_console.print(f"wrote {', '.join(str(p) for p in paths)}", highlight=False)


@app.command("export")
@user_errors_exit_2
def export_command(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family of --model, or 'dls' for the exact DLS in C.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: writes OUT/<format>/ for each format.")],
    model: ModelOption = None,
    format_: Annotated[str | None, typer.Option("--format", help="text, c, onnx, comma-separated (default: all; dls: c only).")] = None,
    damping: Annotated[float, typer.Option(help="DLS damping λ for family 'dls' (length unit of the robot).")] = 0.01,
    n_verify: Annotated[int, typer.Option("--n-verify", help="Random in-limit configurations each export is verified on.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the verification configurations.")] = 0,
    onnx_dtype: Annotated[str | None, typer.Option("--onnx-dtype", help="float32 (verified to 1e-5) or float64 (1e-10); default float32.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml; its export.<family> section (formats, onnx_dtype, by_robot) gives defaults for the options above.")] = None,
):
    """Export a trained model (weight files, C, ONNX) or the exact DLS (C), each verified against Python.

    A verification failure prints where the export differs and exits 1.
    """
    from .export import VerificationError
    from .kinematics import load_robot
    from .stages import export as stage

    arm = load_robot(robot)
    try:
        reports = stage.run(arm, family, out, model_dir=model, formats=format_, damping=damping, n_verify=n_verify,
                            seed=seed, onnx_dtype=onnx_dtype, params_path=params,
                            progress=stage_lines(f"{arm.name} {family}"))
    except VerificationError as exc:
        err_console.print(f"[bold red]verification failed:[/] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    for fmt, report in reports.items():
        worst = max(c["max_relative_error"] for c in report["checks"])
        ratio = max(c["max_error_over_allowed"] for c in report["checks"])
        err_console.print(f"wrote {out / fmt}: {', '.join(report['files'])} (verified on {n_verify} "
                          f"configurations: max relative error {worst:.3g}, {ratio:.2g} of the allowed)",
                          highlight=False)
