"""Fitting a family on a dataset's splits, as ``ikpipe train`` and every sweep trial do: the split
arrays, the checks before a fit (enough training samples, memory for the fit) and the split errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .dataset import SPLITS, read_split
from .errors import IkpipeError
from .kinematics import Robot
from .models.base import Model
from .resources import check_memory


def split_arrays(data: Path, robot: Robot) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Dataset ``data``'s splits as training arrays, ``{"train"|"val"|"test": (q, y)}``: q the
    configurations ``(N, dof)`` (rad; a prismatic joint in the robot length unit) and y their J†
    flattened to the label dimension ``(N, robot.label_dim)``. N may be 0."""
    splits = {s: read_split(data, s) for s in SPLITS}
    return {s: (d["q"], d["pinv"].reshape(len(d["q"]), robot.label_dim)) for s, d in splits.items()}


def check_train_size(data: Path, family: str, n_train: int, needed: int) -> None:
    """IkpipeError, before any run is created, unless dataset ``data``'s train split holds the
    ``needed`` samples ``family`` learns from at least."""
    if n_train < needed:
        held = "an empty train split" if n_train == 0 else f"{n_train:,} sample(s) in its train split"
        raise IkpipeError(f"dataset {data} has {held}; {family} needs at least {needed} training samples: "
                          "sample more configurations (ikpipe sample --n)")


def check_fit_memory(model: Model, robot: Robot, n_train: int) -> None:
    """IkpipeError, before the fit, when fitting ``model`` on ``n_train`` samples for ``robot`` would
    not fit in memory (:meth:`~ikpipe.models.base.Model.fit_memory_bytes`; the message says what to change)."""
    need = model.fit_memory_bytes(robot, n_train)
    if need:
        check_memory(need, f"training {model.family} on {n_train:,} samples", model.memory_advice)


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
