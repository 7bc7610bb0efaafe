"""Evaluation's per-step model calls on one BLAS thread against the default thread count.

A rollout calls the predictor once per step on a few rows (one per path advancing in lockstep).
For the kernel families that is a (rows × centres) Gaussian times a (centres × 36) weight matrix;
OpenBLAS splits such small products over threads and pays more in hand-offs than it gains,
badly so when the other core is busy. ``ikpipe.evaluation.evaluate`` therefore runs on one BLAS
thread (threadpoolctl). This script times an RBF-shaped product and a trained model's predict
at 1, 6, 56 and 200 rows both ways, side by side in one run, and prints the ratios.

    python bench/eval_threads.py [--model data/titan2/rbf/model] [--repeats 30]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_info, threadpool_limits

from ikpipe.dataset import read_split
from ikpipe.models import load_model


def best_ms(fn, repeats: int) -> float:
    """Smallest wall time of ``repeats`` calls, in ms (the machine is shared and noisy)."""
    fn()
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * min(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", type=Path, default=Path("data/titan2/rbf/model"))
    ap.add_argument("--data", type=Path, default=Path("data/titan2/dataset.h5"))
    ap.add_argument("--repeats", type=int, default=30)
    args = ap.parse_args()
    threads = max(pool["num_threads"] for pool in threadpool_info() if pool["user_api"] == "blas")
    rng = np.random.default_rng(0)
    weights = rng.random((14_000, 36))
    model = load_model(args.model) if args.model.exists() else None
    q = read_split(args.data, "test")["q"] if model is not None else None
    print(f"| rows | product, {threads} threads (ms) | product, 1 thread (ms) | ratio "
          f"| predict, {threads} threads (ms) | predict, 1 thread (ms) | ratio |")
    print("|---|---|---|---|---|---|---|")
    for rows in (1, 6, 56, 200):
        gauss = rng.random((rows, len(weights)))
        cases = [lambda: gauss @ weights]
        if model is not None:
            cases.append(lambda: model.predict(q[:rows]))
        cells = []
        for case in cases:
            many = best_ms(case, args.repeats)
            with threadpool_limits(limits=1, user_api="blas"):
                one = best_ms(case, args.repeats)
            cells += [f"{many:.3g}", f"{one:.3g}", f"{many / one:.2f}"]
        print(f"| {rows} | " + " | ".join(cells + ["—"] * (6 - len(cells))) + " |")


if __name__ == "__main__":
    main()
