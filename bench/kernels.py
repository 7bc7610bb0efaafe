"""Benchmark the kernel families (rbf exact / incremental, grnn) on a dataset: fit time,
peak memory, neurons, single-configuration latency and test-split J† errors.

    nice -n 10 python bench/kernels.py DATASET.h5 [--quick]

Prints one table row per configuration. Peak RSS is the process maximum so far
(ru_maxrss), so rows are ordered smallest-memory first within each family.
"""

from __future__ import annotations

import argparse
import resource
import time

import numpy as np

from ikpipe.dataset import dataset_robot, read_split
from ikpipe.models import get_family

CONFIGS = [
    ("grnn", {"spread": 0.2}),
    ("grnn", {"spread_search": True}),
    ("grnn", {"spread_search": True, "features": "sincos"}),
    ("rbf", {"design": "incremental", "spread": 0.2, "max_neurons": 1000}),
    ("rbf", {"spread": 1.0}),
    ("rbf", {"spread_search": True, "spread_grid": [0.1, 0.14, 0.2, 0.28, 0.4]}),
    # base-joint equivariance (DESIGN.md "Facts"): the kernels see (q2, q3) only, 2-D instead of 3-D
    ("grnn", {"base_rotation": True, "spread_search": True, "spread_grid": [0.01, 0.02, 0.03, 0.05, 0.07, 0.1]}),
    ("rbf", {"base_rotation": True, "spread": 0.05, "regularization": 1e-3}),
]


def latency_us(model, q: np.ndarray, repeats: int = 200) -> float:
    """Median wall time of ``model.predict`` on one configuration, µs."""
    times = []
    for i in range(repeats):
        one = q[i % len(q)][None, :]
        t = time.perf_counter()
        model.predict(one)
        times.append(time.perf_counter() - t)
    return 1e6 * float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset")
    parser.add_argument("--quick", action="store_true", help="only the rows with a spread search")
    args = parser.parse_args()
    robot = dataset_robot(args.dataset)
    tr, va, te = (read_split(args.dataset, s) for s in ("train", "val", "test"))
    flat = lambda d: d["pinv"].reshape(len(d["q"]), -1)  # noqa: E731
    print(f"{robot.name}: train {len(tr['q'])}, val {len(va['q'])}, test {len(te['q'])}")
    print("family | hyper | fit s | peak RSS MB | neurons | spread | µs/call | test max | test RMS | test median")
    for family, hyper in CONFIGS:
        if args.quick and not hyper.get("spread_search"):
            continue
        model = get_family(family)(**hyper)
        t = time.perf_counter()
        try:
            model.fit(tr["q"], flat(tr), val=(va["q"], flat(va)), robot=robot)
        except Exception as exc:  # noqa: BLE001 - a benchmark reports and goes on
            print(f"{family} | {hyper} | {time.perf_counter() - t:.1f} | - | - | - | - | {type(exc).__name__}: {exc}")
            continue
        fit_s = time.perf_counter() - t
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        err = np.abs(model.predict(te["q"]) - flat(te))
        info = model.fit_info_[0]
        print(f"{family} | {hyper} | {fit_s:.1f} | {rss:.0f} | {info['neurons']} | {info['spread']:g} | "
              f"{latency_us(model, te['q']):.0f} | {err.max():.4g} | {np.sqrt((err ** 2).mean()):.4g} | "
              f"{np.median(err):.3g}", flush=True)


if __name__ == "__main__":
    main()
