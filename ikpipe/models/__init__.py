"""Model families that learn q ↦ J†(q): registry and loading.

Each family module registers its class with ``base.register_family``; importing
this package imports every family module that exists, so ``FAMILIES`` lists them.
"""

from __future__ import annotations

import importlib
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from ..errors import IkpipeError
from ..fileio import ensure_writable_dir, file_sha256, write_json_atomic
from .base import FAMILIES, Model, register_family
from .persistence import read_model_json
from .preprocessing import groups_from_columns

_FAMILY_MODULES = ("mlp", "rbf", "grnn", "anfis", "fuzzy_ga")

for _name in _FAMILY_MODULES:
    try:
        importlib.import_module(f"{__name__}.{_name}")
    except ModuleNotFoundError as _exc:  # a family not written yet; any other missing import is a bug
        if _exc.name != f"{__name__}.{_name}":
            raise


def get_family(name: str) -> type:
    """The class registered under ``name``; IkpipeError listing the known families otherwise."""
    try:
        return FAMILIES[name]
    except KeyError:
        raise IkpipeError(f"unknown model family {name!r}; known families: {', '.join(sorted(FAMILIES))}") from None


def load_model(path) -> Model:
    """Load a model folder (``model.json`` + ``arrays.npz``) of any registered family."""
    return get_family(read_model_json(path)["family"]).load(path)


def parse_overrides(items: list[str]) -> dict:
    """``["hidden=[30,30]", "trainer=br"]`` → ``{"hidden": [30, 30], "trainer": "br"}`` (values parsed as YAML)."""
    out = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise IkpipeError(f"--set expects key=value (e.g. hidden=[30,30]), got {item!r}")
        try:
            out[key.strip()] = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise IkpipeError(f"--set {item!r}: the value is not valid YAML ({exc})") from exc
    return out


def resolve_hyper(family: str, params_path: Path | None, overrides: dict, robot: str | None = None) -> dict:
    """Hyper-parameters of ``family``: the ``train.<family>`` section of ``params_path`` (which
    must exist) or, when None, of ./params.yaml if it exists; then that section's
    ``by_robot.<robot>`` entries; then ``overrides``."""
    from ..params import family_section, read_params

    return {**family_section(read_params(params_path), "train", family, robot), **overrides}


def train_and_save(robot, family: str, data: Path, out: Path, hyper: dict, *, callback=None) -> dict:
    """Train ``family`` on dataset ``data`` for ``robot`` and write ``out/model/`` and
    ``out/train_metrics.json``; track the run in MLflow. Returns the metrics.

    Everything the user can get wrong (dataset of another robot, missing/corrupt file,
    unknown family, bad hyper-parameters, unwritable ``out``) is checked before the
    MLflow run is created. The model folder appears only once complete.
    ``callback(step, metrics)`` sees the family's progress (metrics["group"] = group).
    """
    from .. import dataset, tracking

    cls = get_family(family)
    model = cls(**hyper)
    data = Path(data)
    stored = dataset.dataset_robot(data)
    if stored.name != robot.name:
        raise IkpipeError(f"dataset {data} was sampled for robot {stored.name!r}, not {robot.name!r}; "
                          f"train {stored.name} on it or sample a dataset for {robot.name}")
    if stored.source_text != robot.source_text:
        raise IkpipeError(f"dataset {data} was sampled with a different {robot.name} robot file than the one "
                          "given; resample the dataset with `ikpipe sample`")
    model.check_hyper(robot=robot)
    splits = {s: dataset.read_split(data, s) for s in ("train", "val", "test")}
    xy = {s: (d["q"], d["pinv"].reshape(len(d["q"]), -1)) for s, d in splits.items()}
    if len(xy["train"][0]) == 0:
        raise IkpipeError(f"dataset {data} has an empty train split; sample more configurations")
    out = ensure_writable_dir(Path(out))
    digest = file_sha256(data)
    staging = Path(tempfile.mkdtemp(prefix=".model.", dir=out))
    try:
        with tracking.start_model_run(staging, robot.name, family, {"family": family, **model.hyper},
                                      {"dataset_hash": digest, "dataset": str(data)}) as run:
            multi = len(model.resolve_groups(robot.dof, robot.task_dim)) > 1

            def on_step(step, metrics):
                prefix = f"fit.g{metrics['group'] + 1}." if multi else "fit."
                run.log_metrics({f"{prefix}{k}": v for k, v in metrics.items() if k != "group"}, step=step)
                if callback:
                    callback(step, metrics)

            start = time.perf_counter()
            val = xy["val"] if len(xy["val"][0]) else None
            model.fit(*xy["train"], val=val, callback=on_step, robot=robot, dataset_hash=digest,
                      region=dataset.dataset_region(data))
            wall = time.perf_counter() - start
            model.save(staging)
            metrics = _split_metrics(model, xy)
            infos = model.fit_info_
            reasons = sorted({str(i.get("stop_reason", "done")) for i in infos})
            metrics.update(family=family, robot=robot.name, wall_time_s=wall, dataset_hash=digest,
                           epochs=max(int(i.get("epochs", 0) or 0) for i in infos), stop_reason=",".join(reasons),
                           groups=infos, input_joints=[j + 1 for j in model.input_joints_],
                           invariant_joints=[j + 1 for j in model.invariant_joints_])
            final = out / "model"
            staging.chmod(0o755)   # mkdtemp makes it private
            _replace_folder(staging, final)
            write_json_atomic(out / "train_metrics.json", metrics)
            run.log_metrics({k: v for k, v in metrics.items() if k.endswith(("_mse", "_max_abs", "wall_time_s",
                                                                             "epochs"))})
            run.log_artifacts([final, out / "train_metrics.json"])
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return metrics


def _split_metrics(model: Model, xy: dict) -> dict:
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


def _replace_folder(src: Path, dst: Path) -> None:
    """Move the finished folder ``src`` onto ``dst`` (an old ``dst`` is removed only after)."""
    if dst.exists():
        trash = Path(tempfile.mkdtemp(prefix=".old-model.", dir=dst.parent))
        dst.rename(trash / dst.name)
        src.rename(dst)
        shutil.rmtree(trash, ignore_errors=True)
    else:
        src.rename(dst)


__all__ = ["FAMILIES", "Model", "get_family", "groups_from_columns", "load_model", "parse_overrides",
           "register_family", "resolve_hyper", "train_and_save"]
