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
    corners: Annotated[bool, typer.Option(help="Include the all-minimum and all-maximum configurations (thesis §5.2.1; never with a region).")] = True,
    region: Annotated[str | None, typer.Option("--region", help="Working region as a YAML mapping (joints_deg, reference_deg, radius or box, cone_deg, min_sigma); overrides --params.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose sample.<robot>.region is the working region (default: none, the whole joint box).")] = None,
):
    """Sample joint space (or a working region) and label it with DLS pseudo-inverses (HDF5)."""
    import yaml

    from .dataset import read_attrs, sample as sample_dataset
    from .kinematics import load_robot
    from .params import read_params
    from .region import describe, region_from_spec

    arm = load_robot(robot)
    fractions = parse_fractions(split, "--split")
    where = "--region"
    if region is not None:
        try:
            spec = yaml.safe_load(region)
        except yaml.YAMLError as exc:
            raise IkpipeError(f"--region is not valid YAML ({exc}); e.g. --region '{{radius: 10, cone_deg: 20}}'") from None
    elif params is not None:
        section = read_params(params).get("sample") or {}
        spec = (section.get(arm.name) or {}).get("region") if isinstance(section, dict) else None
        where = f"{params}: sample.{arm.name}.region"
    else:
        spec = None
    working = None if spec is None else region_from_spec(arm, spec, where)
    with progress_bar(f"sampling {arm.name}") as bar:
        task = bar.add_task("sample", total=n)
        sample_dataset(arm, out, n=n, seed=seed, damping=damping, sampler=sampler, split=fractions,
                       corners=corners, region=working, progress=lambda done, total: bar.update(task, completed=done))
    attrs = read_attrs(out)
    kept = ""
    if working is not None:
        kept = (f"; region: {describe(working, arm)}; kept {attrs['region_kept']:,} of {attrs['region_draws']:,} "
                f"draws ({attrs['region_acceptance']:.2%}), {attrs['region_dropped_conditioning']:,} dropped by "
                "the conditioning rule")
    err_console.print(f"wrote {out} ({n} configurations of {arm.name}{kept})", highlight=False)


@app.command()
@user_errors_exit_2
def train(
    robot: Annotated[str, typer.Argument(help="Bundled robot name or path to a robot YAML file.")],
    family: Annotated[str, typer.Argument(help="Model family (mlp, rbf, grnn, anfis, fuzzy_ga).")],
    data: Annotated[Path, typer.Option("--data", help="Dataset HDF5 file from `ikpipe sample`.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: writes OUT/model/ and OUT/train_metrics.json.")],
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose train.<family> section gives the hyper-parameters (default: ./params.yaml if it exists).")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override a hyper-parameter: key=value (YAML value), repeatable.")] = None,
):
    """Train a model family on a dataset, track it in MLflow, write the model folder and train metrics."""
    import time

    from .kinematics import load_robot
    from .models import parse_overrides, resolve_hyper, train_and_save

    arm = load_robot(robot)
    hyper = resolve_hyper(family, params, parse_overrides(set_ or []), robot=arm.name)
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
        metrics = train_and_save(arm, family, data, out, hyper, callback=show)
    scores = "  ".join(f"{k} {metrics[k]:.4g}" for k in ("train_mse", "val_mse", "test_mse", "test_max_abs")
                       if metrics[k] is not None)
    err_console.print(f"wrote {out / 'model'}: epochs {metrics['epochs']} ({metrics['stop_reason']})  {scores}  "
                      f"{metrics['wall_time_s']:.1f} s", highlight=False)


# --- begin: eval and report (evaluation helper) ------------------------------------------------------
@app.command("eval")
@user_errors_exit_2
def eval_command(
    robot: Annotated[str, typer.Argument(help="Bundled robot name or path to a robot YAML file.")],
    family: Annotated[str, typer.Argument(help="Model family of --model, or 'dls' for the exact DLS reference.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: metrics.json, eval.json, curves/*.csv, plots/*.png.")],
    model: Annotated[Path | None, typer.Option("--model", help="Model folder written by `ikpipe train` (OUT/model).")] = None,
    data: Annotated[Path | None, typer.Option("--data", help="Dataset HDF5: the reference DLS damping comes from its attributes.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml; its eval section sets the trajectories (default: ./params.yaml if present).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG figures.")] = True,
    mlflow: Annotated[bool, typer.Option("--mlflow/--no-mlflow", help="Log metrics and outputs to MLflow.")] = True,
):
    """Track the eval trajectories with a model (or the DLS reference); write Table 6-3/6-4 metrics and plots."""
    from .evaluation import run
    from .kinematics import load_robot

    arm = load_robot(robot)
    metrics = run(arm, family, out, model_dir=model, data=data, params_path=params, plot=plots, mlflow=mlflow,
                  progress=lambda text: err_console.print(f"{arm.name} {family}: {text}", highlight=False))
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
    from .report import write_report

    paths = write_report(data_root, out)
    err_console.print(f"wrote {', '.join(str(p) for p in paths)}", highlight=False)
# --- end: eval and report -------------------------------------------------------------------------------


# --- begin: export (export helper) ----------------------------------------------------------------------
@app.command("export")
@user_errors_exit_2
def export_command(
    robot: Annotated[str, typer.Argument(help="Bundled robot name or path to a robot YAML file.")],
    family: Annotated[str, typer.Argument(help="Model family of --model, or 'dls' for the exact DLS in C.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: writes OUT/<format>/ for each format.")],
    model: Annotated[Path | None, typer.Option("--model", help="Model folder written by `ikpipe train` (OUT/model).")] = None,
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
    from .export import FORMATS, VerificationError, export_dls, export_model, parse_formats
    from .kinematics import load_robot

    from .params import family_section, read_params

    arm = load_robot(robot)
    defaults = family_section(read_params(params), "export", family, arm.name)
    format_ = format_ or defaults.get("formats")
    if isinstance(format_, list):
        format_ = ",".join(format_)
    onnx_dtype = onnx_dtype or defaults.get("onnx_dtype", "float32")
    if n_verify < 1000:
        raise IkpipeError(f"--n-verify must be at least 1000, got {n_verify}")
    try:
        if family == "dls":
            if parse_formats(format_ or "c") != ["c"]:
                raise IkpipeError("the dls path exports C only; use --format c")
            reports = {"c": export_dls(arm, damping, out, n_verify=n_verify, seed=seed)}
        else:
            from .models import load_model
            if model is None:
                raise IkpipeError(f"give the trained {family} model folder with --model (e.g. data/{arm.name}/"
                                  f"{family}/model)")
            loaded = load_model(model)
            if loaded.family != family:
                raise IkpipeError(f"{model} holds a {loaded.family!r} model, not {family!r}")
            reports = export_model(loaded, arm, parse_formats(format_ or ",".join(FORMATS)), out, model_dir=model,
                                   n_verify=n_verify, seed=seed, onnx_dtype=onnx_dtype)
    except VerificationError as exc:
        err_console.print(f"[bold red]verification failed:[/] {exc}", highlight=False, soft_wrap=True)
        raise typer.Exit(code=1) from None
    for fmt, report in reports.items():
        worst = max(c["max_relative_error"] for c in report["checks"])
        ratio = max(c["max_error_over_allowed"] for c in report["checks"])
        err_console.print(f"wrote {out / fmt}: {', '.join(report['files'])} (verified on {n_verify} "
                          f"configurations: max relative error {worst:.3g}, {ratio:.2g} of the allowed)",
                          highlight=False)
# --- end: export ----------------------------------------------------------------------------------------
