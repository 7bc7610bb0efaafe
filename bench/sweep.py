"""`ikpipe sweep`: 8 short trials one at a time against 2 at once, on one in-process Ray.

The same 8-point grid (rbf's incremental design, newrb, with 400 neurons on a 6,000-configuration
planar3r dataset: single-threaded work of a few seconds per trial, the same for every spread) runs
with ``max_concurrent`` 1 and then 2, each trial on one CPU (one torch/BLAS thread). Prints the
wall times and their ratio; on 2 idle cores the concurrent sweep should be >= 1.6x faster.

    python bench/sweep.py [--trials 8] [--n 6000] [--neurons 400]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import yaml


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=8)
    ap.add_argument("--n", type=int, default=6000, help="configurations of the dataset")
    ap.add_argument("--neurons", type=int, default=400, help="newrb's max_neurons (the work of a trial)")
    args = ap.parse_args()

    import ray

    from ikpipe.dataset import sample
    from ikpipe.kinematics import load_robot
    from ikpipe.stages.sweep import run_sweep

    robot = load_robot("planar3r")
    with tempfile.TemporaryDirectory(prefix="ikpipe-bench-sweep-") as folder:
        folder = Path(folder)
        os.environ["MLFLOW_TRACKING_URI"] = f"sqlite:///{folder / 'mlflow.db'}"
        data = folder / "dataset.h5"
        sample(robot, data, n=args.n, seed=0, damping=0.01)
        params = folder / "params.yaml"
        params.write_text(yaml.safe_dump({"train": {"rbf": {"base_rotation": True, "design": "incremental",
                                                            "max_neurons": args.neurons, "seed": 0}}}))
        spreads = [round(0.1 + 0.05 * i, 2) for i in range(args.trials)]
        space = folder / "space.yaml"
        space.write_text(yaml.safe_dump({"spread": {"kind": "grid", "values": spreads}, "spread_search": False}))
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)   # one Ray for both sweeps
        try:
            walls = {}
            for concurrent in (1, 2):
                start = time.perf_counter()
                result = run_sweep(robot, "rbf", data, space, trials=None, params_path=params,
                                   out=folder / f"best{concurrent}.yaml", max_concurrent=concurrent, seed=0,
                                   progress=lambda line: None)
                walls[concurrent] = time.perf_counter() - start
                print(f"max_concurrent {concurrent}: {len(result['trials'])} trials, best spread "
                      f"{result['best']['spread']}, val_mse {result['score']:.6g}", flush=True)
        finally:
            ray.shutdown()
    print("\n| trials at once | trials | wall (s) | speed-up |\n|---|---|---|---|")
    for concurrent, wall in walls.items():
        print(f"| {concurrent} | {args.trials} | {wall:.1f} | {walls[1] / wall:.2f}x |")


if __name__ == "__main__":
    main()
