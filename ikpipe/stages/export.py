"""``ikpipe export`` and ``ikpipe export-dls``: the formats from the options or params.yaml, the model checked against the
robot; every format built, verified and written (:mod:`ikpipe.export`) into a staging folder that
replaces ``OUT/<format>/`` only once all formats passed, then logged to the model's MLflow run
when that run is reachable (the export never needs the training's store)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from .. import mlflow_runs
from ..sampling import check_seed
from ..errors import IkpipeError
from ..export import FORMATS, export_dls, export_model, parse_formats
from ..export.verify import MAX_VERIFY
from ..fileio import staged_outputs
from ..kinematics import Robot, check_damping
from ..params import export_settings, read_params, sample_entry
from ..settings import ONNX_DTYPES
from . import to_stderr
from .inputs import check_output_apart, open_model

MIN_VERIFY = 1000
"""Fewest verification configurations an export may be checked on."""


def check_verify_count(n_verify: int) -> None:
    """IkpipeError unless ``n_verify`` verification configurations are allowed."""
    if not MIN_VERIFY <= n_verify <= MAX_VERIFY:
        raise IkpipeError(f"--n-verify must be between {MIN_VERIFY:,} and {MAX_VERIFY:,}, got {n_verify:,}")


def run(robot: Robot, family: str, out: Path, *, model_dir: Path | None = None, formats: str | None = None,
        n_verify: int = MIN_VERIFY, seed: int = 0, onnx_dtype: str | None = None,
        params_path: Path | None = None, progress: Callable[[str], None] = to_stderr) -> dict[str, dict]:
    """Export the ``family`` model in ``model_dir`` in ``formats`` (comma-separated; None:
    ``export.<family>.formats``, else every format) under ``out/<format>/``, each verified on
    ``n_verify`` seeded configurations (the exact DLS reference: :func:`export_reference`).

    Returns ``{format: verification report}``. On a VerificationError or any IkpipeError nothing
    under ``out`` changes; every option is checked before any work. ``progress`` gets one line when
    the export is not logged to MLflow.
    """
    if formats is not None and not formats.strip():
        raise IkpipeError("--format is empty; give text, c or onnx (comma-separated), or leave it out for all")
    settings = export_settings(read_params(params_path), family, robot.name, str(params_path or "params.yaml"))
    if onnx_dtype is not None and onnx_dtype not in ONNX_DTYPES:
        raise IkpipeError(f"--onnx-dtype must be {' or '.join(ONNX_DTYPES)}, got {onnx_dtype!r}")
    options = {"formats": formats or settings.formats, "onnx_dtype": onnx_dtype or settings.onnx_dtype}
    check_verify_count(n_verify)
    check_seed(seed, "--seed")
    check_output_apart(out, {"model folder": model_dir, "params file": params_path})
    model = open_model(model_dir, family, robot)
    chosen = parse_formats(options["formats"] or ",".join(FORMATS))
    model_run = None
    try:
        model_run = mlflow_runs.find_model_run(model_dir)
    except mlflow_runs.RunUnavailable as exc:
        progress(f"not logged to MLflow: {exc}")
    with staged_outputs(out, marks={fmt: "export" for fmt in chosen}) as staging:
        reports = export_model(model, robot, chosen, staging, n_verify=n_verify, seed=seed,
                               onnx_dtype=options["onnx_dtype"])
        if model_run is not None:   # before the move: a failed upload leaves no artifacts behind either
            for fmt, report in reports.items():
                model_run.log_metrics(mlflow_runs.export_summary(fmt, report))
                model_run.log_artifacts([staging / fmt / name for name in [*report["files"], "verification.json"]],
                                        artifact_path=f"export/{fmt}")
                if fmt == "onnx":   # also as an MLflow Model of the onnx flavor, loadable without ikpipe
                    graph = next(name for name in report["files"] if name.endswith(".onnx"))
                    model_run.log_onnx_model(staging / fmt / graph, robot, family, getattr(model, "region_", None),
                                             options["onnx_dtype"])
    return reports


def export_reference(robot: Robot, out: Path, *, damping: float | None = None, params_path: Path | None = None,
                     n_verify: int = MIN_VERIFY, seed: int = 0) -> dict[str, dict]:
    """Export the exact DLS of ``robot`` at damping λ = ``damping`` (robot length unit; None:
    ``sample.<robot>.damping`` of ``params_path``, the study's λ, else its default) as C under ``out/c/``, verified on ``n_verify`` seeded configurations against
    :meth:`~ikpipe.kinematics.Robot.dls`; returns ``{"c": verification report}``. On any error
    nothing under ``out`` changes; every option is checked before any work."""
    if damping is None:
        damping = sample_entry(params_path, robot.name).damping
    check_damping(damping)
    check_verify_count(n_verify)
    check_seed(seed, "--seed")
    check_output_apart(out, {})
    with staged_outputs(out, marks={"c": "export"}) as staging:
        return {"c": export_dls(robot, damping, staging, n_verify=n_verify, seed=seed)}
