"""The MLP's output-group networks fitted one after another on the BLAS's threads against side by side
in worker processes on one BLAS thread each (the family's default, ``workers: 2``).

LM on one group's network (P ≈ 1,600 weights, 2,048-sample chunks) gains next to nothing from a
second BLAS thread, so two processes on the two cores nearly halve an MLP of several groups. This
script fits the default study's MLP (params.yaml's train.mlp for the robot, ``--epochs`` LM epochs,
no early stop) three ways, side by side in one run, and prints the wall times, their ratios and
whether the models agree:

- serial: the groups one after another, BLAS on its default threads (the fit before workers);
- workers 1: the groups one after another, one BLAS thread (what ``workers: 1`` runs);
- workers 2: two worker processes, one BLAS thread each.

    python bench/mlp_groups.py [--robot titan2] [--epochs 8]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from ikpipe.dataset import dataset_robot, read_split
from ikpipe.models.mlp import MLP
from ikpipe.params import read_params, train_hyper


class SerialMLP(MLP):
    """The MLP with its groups fitted in this process on the BLAS's own threads."""

    parallel_groups = False


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="titan2")
    ap.add_argument("--epochs", type=int, default=8)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = ap.parse_args()
    data = Path(f"data/{args.robot}/dataset.h5")
    robot = dataset_robot(data)
    train, val = (read_split(data, split) for split in ("train", "val"))
    xy = [(d["q"], d["pinv"].reshape(len(d["q"]), -1)) for d in (train, val)]
    hyper = {**train_hyper(read_params(args.params), "mlp", args.robot, {}), "epochs": args.epochs,
             "max_fail": args.epochs + 1}
    runs = {"serial": SerialMLP(**hyper), "workers 1": MLP(**{**hyper, "workers": 1}),
            "workers 2": MLP(**{**hyper, "workers": 2})}
    seconds, predictions = {}, {}
    for name, model in runs.items():
        start = time.perf_counter()
        model.fit(*xy[0], val=xy[1], robot=robot, damping=0.01)
        seconds[name] = time.perf_counter() - start
        predictions[name] = model.predict(xy[1][0])
    groups = len(runs["serial"].groups_)
    print(f"{args.robot}: {groups} groups, {len(xy[0][0]):,} training samples, {args.epochs} LM epochs\n")
    print("| fit | wall (s) | / serial | max |Δ prediction| vs workers 1 |")
    print("|---|---|---|---|")
    for name in runs:
        diff = float(np.abs(predictions[name] - predictions["workers 1"]).max())
        print(f"| {name} | {seconds[name]:.1f} | {seconds[name] / seconds['serial']:.2f} | {diff:.3g} |")


if __name__ == "__main__":
    main()
