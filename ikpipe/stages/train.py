"""``ikpipe train``: hyper-parameters from params.yaml (and ``--set``), the dataset checked against
the robot, the model fitted, the run tracked in MLflow.

Writes, all at once when training succeeded, under ``OUT``: ``model/`` (``model.json`` +
``arrays.npz``; what DVC caches, the same bytes for the same inputs), ``train_metrics.json``
(errors, epochs, wall times) and ``mlflow_run.json`` (the run id eval and export resume).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from .. import mlflow_runs
from ..dataset import dataset_region, read_attrs, read_split
from ..errors import IkpipeError
from ..fileio import file_sha256, staged_outputs, write_json_atomic
from ..kinematics import Robot
from ..models import Model, get_family
from ..models.fuzzy_ga import n_bits, resolve_mf_bits
from ..models.train_lm import layer_sizes, n_params
from ..params import read_params, train_hyper
from . import to_stderr
from ..resources import check_memory
from .inputs import check_made_for


OUTPUT_MARKS = {"model": "model", "train_metrics.json": "train metrics", mlflow_runs.RUN_FILE: "run record"}
"""What train replaces under ``OUT`` and the kind of each (:data:`ikpipe.fileio.MARKS`)."""


MEMORY_ADVICE = {
    "rbf": "sample fewer configurations (both rbf designs hold the n x n Gaussian matrix)",
    "mlp": "use smaller hidden layers, or trainer adam (no P x P matrix)",
    "fuzzy_ga": "use a smaller population",
}
"""What to do when a fit of the family would not fit in memory (:func:`fit_memory_bytes`)."""


def run(robot: Robot, family: str, data: Path, out: Path, *, params_path: Path | None = None,
        overrides: dict | None = None, callback: Callable[[int, dict], None] | None = None,
        register: str | None = None) -> dict:
    """Train ``family`` for ``robot`` with the hyper-parameters of ``params_path`` (None: ./params.yaml
    if it exists) and ``overrides``; see :func:`train_and_save`."""
    hyper = train_hyper(read_params(params_path), family, robot.name, overrides or {})
    return train_and_save(robot, family, data, out, hyper, callback=callback, register=register)


def _note_empty_splits(model, xy: dict, data: Path, progress: Callable[[str], None]) -> None:
    """One line each for an empty val split (no early stopping; a spread search, which scores spreads
    on that split, is turned off and the given spread used) and an empty test split (no test metrics)."""
    if len(xy["val"][0]) == 0:
        searched = model.hyper.get("spread_search") is True
        if searched:
            model.hyper["spread_search"] = False
        note = f", no spread search (spread {model.hyper['spread']})" if searched else ""
        progress(f"dataset {data} has an empty val split: no early stopping{note}; sample with a val "
                 "fraction > 0 for them")
    if len(xy["test"][0]) == 0:
        progress(f"dataset {data} has an empty test split: no test metrics")


def _train_metrics(model, xy: dict, family: str, robot: Robot, wall: float, digest: str) -> dict:
    """train_metrics.json of a fitted model: the split metrics, the fit's epochs and stop reasons,
    each group's figures, the input and invariant joints (1-based), the wall time."""
    metrics = split_metrics(model, xy)
    infos = model.fit_info_
    reasons = sorted({str(i.get("stop_reason", "done")) for i in infos})
    # a family's wall-clock figures (fuzzy_ga: seconds per GA generation) are no part of the
    # model, whose folder keeps the same bytes for the same inputs: they go to the metrics only
    timing = getattr(model, "fit_timing_", None) or [{} for _ in infos]
    metrics.update(family=family, robot=robot.name, wall_time_s=wall, dataset_hash=digest,
                   epochs=max(int(i.get("epochs", 0) or 0) for i in infos), stop_reason=",".join(reasons),
                   groups=_merged(infos, timing), input_joints=[j + 1 for j in model.input_joints_],
                   invariant_joints=[j + 1 for j in model.invariant_joints_])
    return metrics


def train_and_save(robot: Robot, family: str, data: Path, out: Path, hyper: dict, *,
                   callback: Callable[[int, dict], None] | None = None,
                   progress: Callable[[str], None] = to_stderr, register: str | None = None) -> dict:
    """Train ``family`` with ``hyper`` on dataset ``data`` for ``robot``, write ``out/model/``,
    ``out/train_metrics.json`` and ``out/mlflow_run.json``, track the run in MLflow. Returns the metrics.

    The run gets a few headline metrics (:func:`ikpipe.mlflow_runs.train_summary`), the per-step
    errors of a one-network fit as curves, every sub-model's steps in ``train/fit_history.json``,
    ``train/train_metrics.json``, and the model folder as the MLflow Model ``model`` (a pyfunc:
    ``mlflow.pyfunc.load_model("runs:/<run id>/model").predict(q)`` is ``Model.predict(q)``),
    registered as a new version of ``register`` when given.

    Everything the user can get wrong (dataset of another robot, missing/corrupt file,
    unknown family, bad hyper-parameters, unwritable ``out``, an MLflow store that is malformed
    or unreachable, a fit that would not fit in memory) is checked before the MLflow run is
    created; on any failure or interrupt nothing under ``out`` changes.
    ``callback(step, metrics)`` sees the family's progress (metrics["group"] = group); ``progress``
    gets one line for an empty val split (no early stopping, no spread search) and one for an empty
    test split (no test metrics: null in train_metrics.json, not logged).
    """
    model = get_family(family)(**hyper)
    if register is not None:
        mlflow_runs.check_model_name(register)
    mlflow_runs.check_store(create=True)
    if register is not None:   # before the fit, not after it
        mlflow_runs.check_registered_robot(register, robot.name, robot.kinematics_hash, "--register")
    data = Path(data)
    attrs = read_attrs(data)
    check_made_for(robot, "dataset", data, robot_name=attrs.get("robot"),
                   kinematics_hash=attrs.get("kinematics_hash"))
    model.check_hyper(robot=robot)
    xy = split_arrays(data, robot)
    check_train_size(data, family, len(xy["train"][0]), model.min_train_samples)
    _note_empty_splits(model, xy, data, progress)
    need = fit_memory_bytes(model, robot, len(xy["train"][0]))
    if need:
        check_memory(need, f"training {family} on {len(xy['train'][0]):,} samples", MEMORY_ADVICE[family])
    region = dataset_region(data, robot.dof)
    digest = file_sha256(data)
    with staged_outputs(out, marks=OUTPUT_MARKS) as staging, mlflow_runs.start_model_run(
            robot.name, family, {"family": family, **model.hyper}, {"dataset_hash": digest, "dataset": str(data)}
    ) as run:
        # one network: its error curves in MLflow; several (groups, ANFIS/GA systems): their steps in
        # the fit history only, so that a run has a few metrics, not one set per sub-model
        curves = len(model.resolve_groups(robot.dof, robot.task_dim)) == 1
        history = []

        def on_step(step, metrics):
            history.append({"step": step, **metrics})
            if curves and "system" not in metrics:
                run.log_metrics(mlflow_runs.fit_curve(metrics), step=step)
            if callback:
                callback(step, metrics)

        start = time.perf_counter()
        val = xy["val"] if len(xy["val"][0]) else None
        model.fit(*xy["train"], val=val, callback=on_step, robot=robot, dataset_hash=digest,
                  region=region, damping=float(attrs["damping"]))
        wall = time.perf_counter() - start
        metrics = _train_metrics(model, xy, family, robot, wall, digest)
        model.save(staging / "model")
        write_json_atomic(staging / "train_metrics.json", metrics)
        run.save_id(staging)
        run.log_train(metrics, history, staging / "train_metrics.json")
        run.log_model(staging / "model", robot, family, model.region_, xy["train"][0][:2], register=register)
    return metrics


def check_train_size(data: Path, family: str, n_train: int, needed: int) -> None:
    """IkpipeError, before any run is created, unless dataset ``data``'s train split holds the
    ``needed`` samples ``family`` learns from at least."""
    if n_train < needed:
        held = "an empty train split" if n_train == 0 else f"{n_train:,} sample(s) in its train split"
        raise IkpipeError(f"dataset {data} has {held}; {family} needs at least {needed} training samples: "
                          "sample more configurations (ikpipe sample --n)")


def fit_memory_bytes(model: Model, robot: Robot, n_train: int) -> int:
    """A lower bound of the bytes fitting ``model`` on ``n_train`` samples allocates at once, for the
    families whose memory grows beyond the data: the MLP's P x P Gauss-Newton matrix (lm, br; three
    copies while it is permuted and factored) or its parameters and batch activations (adam), P
    parameters of the largest network; the RBF's n_train x n_train Gaussian matrix (incremental: plus
    its basis); the GA's population of chromosomes (fuzzy_ga: pygad's population and its copy of the
    initial one, int64 genes, counted for a system of one input). 0 for the others."""
    h = model.hyper
    if model.family == "fuzzy_ga":
        return 2 * 8 * int(h["population"]) * n_bits(1, resolve_mf_bits(h["mf_bits"], 1))
    if model.family == "rbf":
        q = n_train
        s = min(int(h["max_neurons"]), q) + 1
        return 8 * (q * q if h["design"] == "exact" else q * q + s * q + s * s)
    if model.family != "mlp":
        return 0
    n_in = {"angles": robot.dof, "sincos": 2 * robot.dof}.get(h["features"], robot.task_dim * robot.dof)
    lists = h["hidden"] if isinstance(h["hidden"][0], (list, tuple)) else [h["hidden"]]
    widest = max(lists, key=lambda layers: n_params(layer_sizes(n_in, list(layers), robot.dof * robot.task_dim)))
    p = n_params(layer_sizes(n_in, list(widest), robot.dof * robot.task_dim))
    if h["trainer"] == "adam":
        return 8 * (4 * p + 2 * int(h["batch_size"]) * max(widest))
    return 3 * 8 * p * p


def split_arrays(data: Path, robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Dataset ``data``'s splits as training arrays, ``{"train"|"val"|"test": (q, y)}``: q the
    configurations ``(N, dof)`` (rad; a prismatic joint in the robot length unit) and y their J†
    flattened to the label dimension ``(N, robot.label_dim)``. N may be 0."""
    splits = {s: read_split(data, s) for s in ("train", "val", "test")}
    return {s: (d["q"], d["pinv"].reshape(len(d["q"]), robot.label_dim)) for s, d in splits.items()}


def split_metrics(model: Model, xy: dict) -> dict:
    """MSE of the J† elements (label units) per split, and the max-abs error on test."""
    out = {}
    for split, (q, y) in xy.items():
        if len(q) == 0:
            out[f"{split}_mse"] = None
            out.setdefault("test_max_abs", None)
            continue
        err = model.predict(q) - y
        out[f"{split}_mse"] = float(np.mean(err * err))
        if split == "test":
            out["test_max_abs"] = float(np.max(np.abs(err)))
    return out


def _merged(info, extra):
    """``info`` (nested dicts and lists) with ``extra``'s entries added at the same places."""
    if isinstance(info, dict) and isinstance(extra, dict):
        return {**info, **{k: _merged(info.get(k), v) for k, v in extra.items()}}
    if isinstance(info, list) and isinstance(extra, list):
        return [_merged(a, b) for a, b in zip(info, extra)]
    return extra
