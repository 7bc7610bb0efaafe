"""The ``ikpipe`` command line: parse options, show progress, call a stage (:mod:`ikpipe.stages`).

Every command has one error path (:func:`command`), each case one line on stderr: an
:class:`~ikpipe.errors.IkpipeError` (bad input: the line says what to do) exits 2; Ctrl-C exits 130;
any other exception is a bug: exit 1, and its traceback is written to a file
``ikpipe-traceback-*.txt`` in the system's temporary folder (``tempfile.gettempdir()``, e.g. /tmp)
whose path the line gives, or shown in full with ``ikpipe --debug <command>``.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.markup import escape
from rich.progress import Progress, TextColumn

from .commandline import (BaseOption, FamilyArgument, ForceOption, LengthUnitOption, ModelOption, OutFolderOption,
                          ParamsOption, RobotArgument, TaskOption, TipOption, app, command, err_console, load_arm,
                          one_line, parse_fractions, progress_bar, stage_lines)
from .interrupts import Interrupted, exit_within


@command()
def sample(
    robot: RobotArgument,
    out: Annotated[Path, typer.Option("--out", help="Output HDF5 file.")],
    n: Annotated[int | None, typer.Option("--n", help="Number of configurations (including the two corners; default: sample.<robot>.n of --params, else 10,002).")] = None,
    seed: Annotated[int | None, typer.Option(help="Random seed (default: sample.<robot>.seed of --params, else 0).")] = None,
    damping: Annotated[float | None, typer.Option(help="DLS damping λ (length unit of the robot; default: sample.<robot>.damping of --params, else 0.01).")] = None,
    sampler: Annotated[str | None, typer.Option(help="uniform or sobol (default: sample.<robot>.sampler of --params, else uniform).")] = None,
    split: Annotated[str | None, typer.Option(help="train,val,test fractions summing to 1 (default: sample.<robot>.split of --params, else 0.7,0.15,0.15).")] = None,
    corners: Annotated[bool | None, typer.Option(help="Include the all-minimum and all-maximum configurations (thesis §5.2.1; default: yes without a region, never with one).")] = None,
    region: Annotated[str | None, typer.Option("--region", help="Working region as a YAML mapping (method: task or rejection, reference_deg, radius or box, cone_deg, joints_deg, min_sigma, self_motion_deg, jitter_deg); overrides --params.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose sample.<robot> gives every setting an option leaves out: n, seed, damping, sampler, split, the working region, chunk_rows and compression (default: none: the defaults, the whole joint box).")] = None,
    chunk_rows: Annotated[int | None, typer.Option("--chunk-rows", help="Configurations per HDF5 chunk, 1 to 65536 (default: contiguous storage, the fastest; 4096 when compressed); overrides --params.")] = None,
    compression: Annotated[str | None, typer.Option("--compression", help="none, gzip or lzf (default none, the fastest; lzf is readable with h5py only); overrides --params.")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Sample joint space (or a working region) and label it with DLS pseudo-inverses (HDF5)."""
    import time

    arm = load_arm(robot, base, tip, task_rows, length_unit)   # a bad robot is refused before the imports below
    fractions = None if split is None else parse_fractions(split, "--split")

    from .dataset import read_attrs
    from .stages import sample as stage

    start = time.perf_counter()
    with progress_bar(f"sampling {arm.name}") as bar:
        task = bar.add_task("sample", total=n)
        summary = stage.run(arm, out, n=n, seed=seed, damping=damping, sampler=sampler, split=fractions,
                            corners=corners, region_text=region, params_path=params, chunk_rows=chunk_rows,
                            compression=compression,
                            progress=lambda done, total: bar.update(task, completed=done, total=total))
    seconds = time.perf_counter() - start
    count = read_attrs(out)["n"]
    err_console.print(f"wrote {out} ({summary})", highlight=False)
    err_console.print(f"{count / seconds:,.0f} configurations/s: {count:,} in {seconds:.2f} s, "
                      f"{out.stat().st_size / 1e6:,.1f} MB", highlight=False)


@command("region")
def region_command(
    robot: RobotArgument,
    region: Annotated[str | None, typer.Option("--region", help="Working region as a YAML mapping (method, joints_deg, reference_deg, radius or box, cone_deg, min_sigma, ...); overrides --params.")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose sample.<robot>.region is the working region (and .damping the default λ); default: none, the whole joint box.")] = None,
    n: Annotated[int, typer.Option("--n", help="Draws: targets of a task region, joint-box configurations of a rejection region (at most 1,000,000).")] = 5000,
    seed: Annotated[int, typer.Option(help="Random seed (the stream `ikpipe sample` draws with the same seed).")] = 0,
    damping: Annotated[float | None, typer.Option(help="DLS damping λ of max|J†| (length unit of the robot; default: sample.<robot>.damping of --params, else 0.01).")] = None,
    figure: Annotated[Path | None, typer.Option("--figure", help="Also write a PNG: histograms of sigma_min(J) and max|J†|, the joint ranges spanned.")] = None,
    steps: Annotated[int, typer.Option("--steps", help="Step budget of the descent to the nearest singular configuration.")] = 200,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Show what a working region holds before any training: how its configurations were generated and
    how many were kept, the joint ranges they span, sigma_min(J) and max|J†| quantiles, the nearest
    singular configuration and the solution branch (text on stdout; nothing else is written)."""
    from .stages import region as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    with progress_bar(f"drawing {arm.name}'s region") as bar:
        task = bar.add_task("draw", total=max(n, 0))
        _, lines = stage.run(arm, n=n, seed=seed, damping=damping, region_text=region, params_path=params,
                             figure=figure, max_steps=steps,
                             progress=lambda done, total: bar.update(task, completed=done))
    for line in lines:
        typer.echo(line)
    if figure is not None:
        err_console.print(f"wrote {figure}", highlight=False)


@command()
def train(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family (mlp, rbf, grnn, anfis, fuzzy_ga).")],
    data: Annotated[Path, typer.Option("--data", help="Dataset HDF5 file from `ikpipe sample`.")],
    out: Annotated[Path, typer.Option("--out", help="Output folder: writes OUT/model/, OUT/train_metrics.json and OUT/mlflow_run.json.")],
    params: ParamsOption = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="Override a hyper-parameter: key=value (YAML value), repeatable.")] = None,
    register: Annotated[str | None, typer.Option("--register", help="Register the logged MLflow Model as a new version of the registered model NAME.")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Train a model family on a dataset (hyper-parameters: params.yaml's train.<family>), track it in
    MLflow (the model logged as an MLflow Model), write the model folder and train metrics."""
    import time

    from .params import parse_overrides
    from .stages import train as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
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
        metrics = stage.run(arm, family, data, out, params_path=params, overrides=overrides, callback=show,
                            register=register)
    scores = "  ".join(f"{k} {metrics[k]:.4g}" for k in ("train_mse", "val_mse", "test_mse", "test_max_abs")
                       if metrics[k] is not None)
    err_console.print(f"wrote {out / 'model'}: epochs {metrics['epochs']} ({metrics['stop_reason']})  {scores}  "
                      f"{metrics['wall_time_s']:.1f} s", highlight=False)


@command("eval")
def eval_command(
    robot: RobotArgument,
    family: FamilyArgument,
    out: OutFolderOption,
    model: ModelOption = None,
    params: ParamsOption = None,
    data: Annotated[Path | None, typer.Option("--data", help="Dataset HDF5: the reference DLS damping comes from its attributes.")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG figures.")] = True,
    mlflow: Annotated[bool, typer.Option("--mlflow/--no-mlflow", help="Log metrics and outputs to MLflow.")] = True,
    reference: Annotated[Path | None, typer.Option("--reference", help="The DLS's tracks written by `ikpipe eval-dls ROBOT` (OUT/reference.h5), used instead of tracking the DLS again when made for the same robot, damping, eval settings and region.")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Track the eval trajectories (params.yaml's eval section) with a model beside the exact DLS reference;
    write OUT/metrics.json, eval.json, timing.json, curves/*.csv and plots/*.png (Table 6-3/6-4 metrics)."""
    from .stages import evaluate as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    metrics = stage.run(arm, family, out, model_dir=model, data=data, params_path=params, plot=plots,
                        mlflow=mlflow, reference_path=reference, progress=stage_lines(f"{arm.name} {family}"))
    report_evaluation(out, arm, metrics)


@command("eval-dls")
def eval_dls_command(
    robot: RobotArgument,
    out: OutFolderOption,
    params: ParamsOption = None,
    data: Annotated[Path | None, typer.Option("--data", help="Dataset HDF5: the DLS damping and working region come from its attributes (default: params.yaml's sample.<robot>.damping, no region).")] = None,
    plots: Annotated[bool, typer.Option("--plots/--no-plots", help="Write the PNG figures.")] = True,
    mlflow: Annotated[bool, typer.Option("--mlflow/--no-mlflow", help="Log metrics and outputs to the robot's DLS run in MLflow.")] = True,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Track the eval trajectories with the exact DLS reference the families are judged by; write what
    `ikpipe eval` writes and OUT/reference.h5, its tracks, which `ikpipe eval --reference` reuses."""
    from .stages import reference as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    metrics = stage.evaluate(arm, out, data=data, params_path=params, plot=plots, mlflow=mlflow,
                             progress=stage_lines(f"{arm.name} dls"))
    report_evaluation(out, arm, metrics)


def report_evaluation(out: Path, arm, metrics: dict) -> None:
    """An evaluation's lines on stderr: where it wrote, each path's open-loop maximum position error,
    and a warning where the arm was halted on a non-finite J†."""
    trajs = sorted({k.split(".")[0] for k in metrics if k.endswith(".open.pos_err_max")})
    summary = "  ".join(f"{t} {metrics[f'{t}.open.pos_err_max']:.3g}" for t in trajs)
    err_console.print(f"wrote {out / 'metrics.json'}; open-loop max position error ({arm.length_unit}): {summary}",
                      highlight=False)
    halted = {k.removesuffix(".halted_steps"): int(v) for k, v in metrics.items() if k.endswith(".halted_steps") and v}
    if halted:
        where = ", ".join(f"{path} {steps}" for path, steps in halted.items())
        err_console.print(f"warning: the model's J† was not finite on some steps, where the arm was halted "
                          f"(steps per path and mode: {where}; metrics `*.halted_steps`): it is far outside "
                          "its data there", highlight=False)


@command("report")
def report_command(
    out: Annotated[Path, typer.Option("--out", help="Output folder for report.md, summary.json, families.png.")] = Path("reports"),
    data_root: Annotated[Path, typer.Option("--data-root", help="Folder holding <robot>/<family>/eval/metrics.json.")] = Path("data"),
    mlflow: Annotated[bool, typer.Option("--mlflow/--no-mlflow", help="Also log the report to a run <robot>-report in each robot's MLflow experiment.")] = False,
    thesis_setup: Annotated[Path | None, typer.Option("--thesis-setup", help="Data root of a run of params/thesis.yaml: adds the thesis / its setup / ours tables.")] = None,
    docs: Annotated[Path | None, typer.Option("--docs", help="Also write the report and its figure as the docs site's results page: DOCS/index.md, DOCS/families.png.")] = None,
    stage_log: Annotated[Path | None, typer.Option("--stage-log", help="A dvc repro log with a Unix timestamp on every line: adds the study's stage wall times.")] = None,
    force: ForceOption = False,
):
    """Collect every robot × family evaluation into Table 6-3 / 6-4 style Markdown and a comparison figure."""
    from .stages.report import write_report

    paths = write_report(data_root, out, mlflow=mlflow, thesis_setup_root=thesis_setup, docs_dir=docs, stage_log=stage_log)
    err_console.print(f"wrote {', '.join(str(p) for p in paths)}", highlight=False)


@command("export")
def export_command(
    robot: RobotArgument,
    family: FamilyArgument,
    out: OutFolderOption,
    format_: Annotated[str | None, typer.Option("--format", help="text, c, onnx, comma-separated (default: params.yaml's export.<family>.formats, else all).")] = None,
    model: ModelOption = None,
    params: ParamsOption = None,
    n_verify: Annotated[int, typer.Option("--n-verify", help="Random in-limit configurations each export is verified on.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the verification configurations.")] = 0,
    onnx_dtype: Annotated[str | None, typer.Option("--onnx-dtype", help="float32 (verified to 1e-5) or float64 (1e-10); default float32.")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Export a trained model (weight files, C, ONNX) to OUT/<format>/, each verified against Python;
    params.yaml's export.<family> (formats, onnx_dtype, by_robot) gives the defaults of --format and
    --onnx-dtype.

    A verification failure prints where the export differs and exits 1.
    """
    from .export import VerificationError
    from .stages import export as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    try:
        reports = stage.run(arm, family, out, model_dir=model, formats=format_, n_verify=n_verify,
                            seed=seed, onnx_dtype=onnx_dtype, params_path=params,
                            progress=stage_lines(f"{arm.name} {family}"))
    except VerificationError as exc:
        verification_failed(exc)
    report_exports(out, reports, n_verify)


@command("export-dls")
def export_dls_command(
    robot: RobotArgument,
    out: OutFolderOption,
    damping: Annotated[float | None, typer.Option(help="DLS damping λ (length unit of the robot; default: sample.<robot>.damping of --params, the study's λ, else 0.01).")] = None,
    params: Annotated[Path | None, typer.Option("--params", help="params.yaml whose sample.<robot>.damping is λ when --damping is not given.")] = None,
    n_verify: Annotated[int, typer.Option("--n-verify", help="Random in-limit configurations the export is verified on.")] = 1000,
    seed: Annotated[int, typer.Option(help="Seed of the verification configurations.")] = 0,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Export the exact DLS reference J† = Jᵀ(JJᵀ + λ²I)⁻¹ as C to OUT/c/, verified against Python: the
    yardstick a controller compares a learned J†'s C with.

    A verification failure prints where the export differs and exits 1.
    """
    from .export import VerificationError
    from .stages.export import export_reference

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    try:
        reports = export_reference(arm, out, damping=damping, params_path=params, n_verify=n_verify, seed=seed)
    except VerificationError as exc:
        verification_failed(exc)
    report_exports(out, reports, n_verify)


@command("sim")
def sim_command(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family of --model (a name for the tables: mlp, rbf, …).")],
    model: Annotated[Path, typer.Option("--model", help="C export folder written by `ikpipe export` (OUT/c).")],
    out: OutFolderOption,
    params: ParamsOption = None,
    damping: Annotated[float | None, typer.Option(help="The exact DLS's λ (default: params.yaml's sample.<robot>.damping, else 0.01).")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Run the eval paths in MuJoCo with the exported C module in the control loop (params.yaml's sim
    section: control rate, servos, gravity, inertias) and the exact DLS's C in the same loop; write
    OUT/sim.json (TCP error max and RMS, the module's compute time, deadline misses, out-of-region steps)
    and OUT/curves/<path>.csv."""
    from .stages import sim as stage
    from .urdf import chain_ends, is_urdf_path

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    urdf = chain_ends(robot, base=base, tip=tip) if is_urdf_path(robot) else None
    record, timing = stage.run(arm, family, model, out, params_path=params, urdf=urdf, damping=damping,
                               progress=stage_lines(f"{arm.name} {family} sim"))
    unit = arm.length_unit
    for name, figures in record["paths"].items():
        mine, ratio = figures[family], figures["ratio"]
        took, dls_took = timing[name][family], timing[name]["dls"]
        err_console.print(f"{name}: TCP error max {mine['pos_err_max']:.3g} {unit} ({ratio['pos_err_max']:.3g}× the "
                          f"DLS), RMS {mine['pos_err_rms']:.3g} {unit} ({ratio['pos_err_rms']:.3g}×); C p99 "
                          f"{took['compute_us_p99']:.3g} µs (DLS {dls_took['compute_us_p99']:.3g} µs), "
                          f"{took['deadline_misses']} deadline misses, {mine['out_of_region_steps']} out-of-region steps",
                          highlight=False, soft_wrap=True)
    err_console.print(f"wrote {out}/sim.json and {out}/curves/", highlight=False)


def verification_failed(exc: Exception) -> None:
    """An export's failed verification: where it differs on stderr, exit 1."""
    err_console.print(f"[bold red]verification failed:[/] {exc}", highlight=False, soft_wrap=True)
    raise typer.Exit(code=1) from None


def report_exports(out: Path, reports: dict, n_verify: int) -> None:
    """One line per exported format on stderr: its files and how closely it matched Python."""
    for fmt, report in reports.items():
        worst = max(c["max_relative_error"] for c in report["checks"])
        ratio = max(c["max_error_over_allowed"] for c in report["checks"])
        err_console.print(f"wrote {out / fmt}: {', '.join(report['files'])} (verified on {n_verify} "
                          f"configurations: max relative error {worst:.3g}, {ratio:.2g} of the allowed)",
                          highlight=False)


@command("robot")
def robot_command(
    robot: RobotArgument,
    out: Annotated[Path, typer.Option("--out", help="The robot YAML file to write.")],
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    name: Annotated[str | None, typer.Option("--name", help="URDF only: the robot's name in the file (default: the URDF's robot name); the study's robot key for dvc.yaml's robot stage.")] = None,
    force: ForceOption = False,
):
    """Write ROBOT (e.g. a URDF chain) as an ikpipe robot YAML file (standard DH with base and tool
    transforms), for params.yaml and pipelines that name robot files."""
    from .fileio import write_text_atomic
    from .stages.inputs import check_output_apart

    arm = load_arm(robot, base, tip, task_rows, length_unit, name)
    check_output_apart(out, {"robot file": arm.source_path})
    text = arm.source_text
    if not text.startswith(("# converted by ikpipe", "# written by ikpipe")):   # the mark of a file ikpipe wrote
        source = Path(arm.source_path).name if arm.source_path else arm.name
        text = f"# written by ikpipe robot from {source!r}\n{text}"
    write_text_atomic(out, text, "robot file")
    err_console.print(f"wrote {out}: {arm.name}, {arm.dof} joints, task {','.join(arm.task)}, "
                      f"{arm.length_unit}", highlight=False)


@command("preset")
def preset_command(
    preset: Annotated[Path, typer.Argument(help="Preset parameter file, e.g. params/thesis.yaml.")],
    params: Annotated[Path, typer.Option("--params", help="The parameter file the preset is applied over.")] = Path("params.yaml"),
):
    """Print, one a line, the `dvc exp run` arguments that run PRESET without copying it over params.yaml:

    ikpipe preset params/thesis.yaml | xargs -d '\\n' dvc exp run --temp
    """
    from .params import preset_arguments

    for argument in preset_arguments(params, preset):
        typer.echo(argument)


@command("ui")
def ui_command(
    host: Annotated[str, typer.Option(help="Address the UI listens on (127.0.0.1: this machine only).")] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="TCP port of the UI.")] = 5000,
    browser: Annotated[bool, typer.Option("--browser/--no-browser", help="Open the first robot's runs table in a browser, where one exists.")] = True,
):
    """Start MLflow's UI over the study's store (./mlflow.db, or MLFLOW_TRACKING_URI) and print each robot's
    runs table, ranked by the suite's p95 position error (best first), in the model-training view;
    Ctrl-C stops it."""
    from .stages import ui as stage

    def show(experiments: str, links: dict[str, str]) -> None:
        print(f"experiments: {experiments}", flush=True)
        for robot, url in links.items():
            print(f"{robot}: {url}", flush=True)
        if browser and links:
            import webbrowser

            try:
                webbrowser.get().open(next(iter(links.values())))
            except webbrowser.Error:   # no browser on this machine: the links above are the way in
                err_console.print("no browser found: open a link above", highlight=False)

    stage.run(host, port, on_ready=show, progress=stage_lines("ui"))


@command("promote")
def promote_command(
    robot: RobotArgument,
    alias: Annotated[str, typer.Option("--alias", help="The alias to set, e.g. best.")] = "best",
    name: Annotated[str | None, typer.Option("--name", help="The registered model (default: the robot's name); the best model is registered in it unless a version already comes from its run.")] = None,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
):
    """Give ROBOT's best model (smallest suite_open_pos_err_max_p95_<unit> of its MLflow runs) the alias
    ALIAS of a registered model, loadable as models:/NAME@ALIAS."""
    from .stages import promote as stage

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    best = stage.run(arm, alias, name)
    err_console.print(f"models:/{name or arm.name}@{alias} is version {best['version']}: {arm.name} "
                      f"{best['family']} (run {best['run_id']}), {best['metric']} {best['value']:.3g}"
                      + (f"; {best['skipped']} better run(s) of another {arm.name} robot file skipped"
                         if best["skipped"] else ""), highlight=False)


@command("sweep")
def sweep_command(
    robot: RobotArgument,
    family: Annotated[str, typer.Argument(help="Model family (mlp, rbf, grnn, anfis, fuzzy_ga).")],
    space: Annotated[Path, typer.Option("--space", help="Search space YAML: hyper-parameter → {kind: choice|grid|uniform|loguniform|int, ...} or a fixed value (docs/pipeline.md: Sweeps).")],
    trials: Annotated[int | None, typer.Option("--trials", help="Number of trials (a grid-only space: its size, the default).")] = None,
    data: Annotated[Path | None, typer.Option("--data", help="Dataset HDF5 file from `ikpipe sample` (default data/ROBOT/dataset.h5).")] = None,
    params: ParamsOption = None,
    out: Annotated[Path, typer.Option("--out", help="The best trial's params file (params.yaml with its values in train.FAMILY.by_robot.ROBOT).")] = Path("best.yaml"),
    address: Annotated[str | None, typer.Option("--address", help="Ray cluster address (HOST:PORT of `ray start --head`, or auto); default: Ray in-process on this machine.")] = None,
    max_concurrent: Annotated[int | None, typer.Option("--max-concurrent", help="Trials at once (default: as many as the CPUs allow).")] = None,
    cpus_per_trial: Annotated[int, typer.Option("--cpus-per-trial", help="CPUs (and torch/BLAS threads) per trial.")] = 1,
    objective: Annotated[str, typer.Option("--objective", help="What to minimise: val_mse (validation MSE of J†, label units) or suite_p95 (the generalisation suite's open-loop p95 position error, robot length unit).")] = "val_mse",
    seed: Annotated[int, typer.Option(help="Seed of Optuna's sampler.")] = 0,
    base: BaseOption = None,
    tip: TipOption = None,
    task_rows: TaskOption = None,
    length_unit: LengthUnitOption = None,
    force: ForceOption = False,
):
    """Search FAMILY's hyper-parameters on ROBOT's dataset with Ray Tune (Optuna; ASHA for the MLP),
    one child MLflow run per trial under one sweep run; writes the best values as a params file:

    ikpipe preset best.yaml | xargs -d '\\n' dvc exp run
    """
    from .stages.sweep import run_sweep

    arm = load_arm(robot, base, tip, task_rows, length_unit)
    result = run_sweep(arm, family, data or Path("data") / arm.name / "dataset.h5", space, trials=trials,
                       params_path=params, out=out, address=address, max_concurrent=max_concurrent,
                       cpus_per_trial=cpus_per_trial, objective=objective, seed=seed,
                       progress=stage_lines(f"{arm.name} {family} sweep"))
    err_console.print(f"wrote {out}: best {objective} {result['score']:.6g} of {len(result['trials'])} trials "
                      f"(MLflow sweep run {result['parent_run_id']})", highlight=False)


def run() -> None:
    """The ``ikpipe`` program (console script and ``python -m ikpipe``): :data:`app`, with a usage
    error (a bad option value, a missing argument) as one line on stderr and exit 2, like every
    other bad input."""
    try:
        code = app(prog_name="ikpipe", standalone_mode=False)
    except Interrupted as exc:   # cleaned up: Python's shutdown may not wait for library threads forever
        exit_within(exc.code)
        raise
    except typer.TyperException as exc:
        message = (exc.format_message() if hasattr(exc, "format_message") else str(exc)).strip().rstrip(".")
        context = getattr(exc, "ctx", None)
        hint = f"; see `{context.command_path} --help`" if context is not None else ""
        if message:   # (no arguments at all: the help was shown instead)
            err_console.print(f"[bold red]error:[/] {one_line(message)}{escape(hint)}", highlight=False, soft_wrap=True)
        sys.exit(getattr(exc, "exit_code", 2))
    except typer.Abort:
        err_console.print("[bold red]aborted[/]", highlight=False)
        sys.exit(1)
    sys.exit(code if isinstance(code, int) else 0)
