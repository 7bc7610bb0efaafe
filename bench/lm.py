"""LM benchmark on planar3r at the thesis' data size (§6.3.1: 10,002 samples, 4×30 tansig layers).

    nice -n 10 python bench/lm.py iter   [--iters 5]
    nice -n 10 python bench/lm.py race   [--budgets 120,300] [--trainers lm,adam] [--n 10002]

``iter``: median seconds per LM iteration (structured JᵀJ, see train_lm, + Cholesky
μ loop) and, in the same run, the floor: seconds to form JᵀJ of the full
(60,012 × 3,096) Jacobian with one BLAS call (numpy dot and torch matmul), and one
pass of the explicit route (chunked analytic J + dsyrk). Target: iteration <= 1.5 × floor.

``race``: test RMS (J† elements, label units) reached by LM and by Adam after
fixed budgets of single-threaded CPU time, both from the same Nguyen–Widrow start;
one run per trainer scored at every budget. The issue asks for 10/30/60 min:
``OPENBLAS_NUM_THREADS=1 python bench/lm.py race --budgets 600,1800,3600`` (the two
trainers can run side by side: ``--trainers lm`` and ``--trainers adam``).
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from ikpipe.dataset import read_split, sample
from ikpipe.kinematics import load_robot
from ikpipe.models import train_adam
from ikpipe.models import train_lm as T

HIDDEN = [30, 30, 30, 30]


def bench_iter(n: int, iters: int) -> None:
    from ikpipe.models.base import mapminmax, minmax_range

    robot = load_robot("planar3r")
    q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (n, robot.dof))
    y = robot.dls(q, 0.01).reshape(n, -1)
    x, t = mapminmax(q, *minmax_range(q)), mapminmax(y, *minmax_range(y))
    sizes = T.layer_sizes(3, HIDDEN, 6)
    theta = T.pack(*T.nguyen_widrow(sizes, np.random.default_rng(0)))
    problem = T.NetworkProblem(sizes, x, t)
    rows, p = t.size, problem.n_par
    print(f"planar3r: {n} samples x 6 outputs = {rows} rows, {p} parameters, chunk {problem.chunk_samples} samples")

    # floor: the whole Jacobian at once, JᵀJ with one BLAS call
    w, b = T.unpack(theta, sizes)
    _, jac = T.network_jacobian(w, b, x)
    floors = {}
    t0 = time.perf_counter()
    np.dot(jac.T, jac)
    floors["numpy dot(J.T, J)"] = time.perf_counter() - t0
    import torch

    jt = torch.from_numpy(jac)
    t0 = time.perf_counter()
    torch.matmul(jt.T, jt)
    floors["torch matmul(J.T, J)"] = time.perf_counter() - t0
    del jac, jt

    chunk = 677   # explicit-J chunk: 4,062 rows x 3,096 params = 96 MB

    def explicit(sl):
        y, jac = T.network_jacobian(w, b, x[sl])
        return jac, (y - t[sl]).ravel()

    t0 = time.perf_counter()
    T.accumulate_gauss_newton(explicit, n, chunk, p)
    explicit_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    jtj, jtr, _ = problem.terms(theta)
    terms_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    T.solve_damped(jtj, -jtr, 1e-3)
    solve_s = time.perf_counter() - t0

    stamps = []
    T.levenberg_marquardt(theta, problem, T.LMOptions(epochs=iters),
                          callback=lambda step, m: stamps.append(m["time"]))
    per_iter = np.diff([0.0, *stamps])[1:]     # the first includes the initial JᵀJ
    median = statistics.median(per_iter)
    floor = min(floors.values())
    print("\n| quantity | seconds |\n|---|---|")
    for name, sec in floors.items():
        print(f"| floor: {name} (full J, one call) | {sec:.2f} |")
    print(f"| chunked explicit analytic J + dsyrk JᵀJ + Jᵀe (one pass) | {explicit_s:.2f} |")
    print(f"| structured JᵀJ + Jᵀe, no J formed (one pass, used by LM) | {terms_s:.2f} |")
    print(f"| Cholesky solve (one μ trial) | {solve_s:.3f} |")
    print(f"| LM iteration, median of {len(per_iter)} | {median:.2f} |")
    print(f"| ratio iteration / floor | {median / floor:.2f} (target <= 1.5) |")
    print(f"iterations: {', '.join(f'{s:.2f}' for s in per_iter)}")


def bench_race(n: int, budgets: list[float], seed: int, trainers: list[str]) -> None:
    """One run per trainer to the largest budget, budgets measured in this process's CPU
    seconds (single-threaded BLAS and torch), so a busy machine slows the race without
    changing it. At each budget the trainer would return its best-validation weights so
    far: that is what is scored. LM runs without trainlm's max_fail stop so that it uses
    the whole budget; where max_fail = 6 would have stopped it is reported too.
    """
    import torch

    from ikpipe.models.base import mapminmax, mapminmax_reverse, minmax_range

    torch.set_num_threads(1)
    robot = load_robot("planar3r")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "planar.h5"
        sample(robot, path, n=n, seed=seed, damping=0.01)
        data = {s: read_split(path, s) for s in ("train", "val", "test")}
    xy = {s: (d["q"], d["pinv"].reshape(len(d["q"]), -1)) for s, d in data.items()}
    # normalised as MLP.fit does: mapminmax on the training split's ranges
    x_rng, y_rng = minmax_range(xy["train"][0]), minmax_range(xy["train"][1])
    norm = {s: (mapminmax(q, *x_rng), mapminmax(y, *y_rng)) for s, (q, y) in xy.items()}
    sizes = T.layer_sizes(3, HIDDEN, 6)
    print(f"planar3r {n} samples (train/val/test {', '.join(str(len(v[0])) for v in xy.values())}), "
          f"hidden {HIDDEN}, budgets {budgets} CPU s, trainers {trainers}", flush=True)
    horizon = max(budgets)
    rows = []
    for trainer in trainers:
        weights, biases = T.nguyen_widrow(sizes, np.random.default_rng(seed))
        checkpoints = []   # (cpu s, epoch, test RMS, test max-abs) at each new best validation

        def on_best(epoch, theta):
            w, b = T.unpack(theta, sizes)
            pred = mapminmax_reverse(T.forward(w, b, norm["test"][0])[0], *y_rng)
            err = pred - xy["test"][1]
            checkpoints.append((time.process_time() - cpu0, epoch, float(np.sqrt(np.mean(err ** 2))),
                                float(np.abs(err).max())))

        wall0, cpu0 = time.perf_counter(), time.process_time()
        if trainer == "adam":
            res = train_adam.train_adam(weights, biases, *norm["train"], train_adam.AdamOptions(
                epochs=10**9, max_fail=10**9, max_time=horizon, clock=time.process_time),
                val=norm["val"], seed=seed, on_best=on_best)
        else:
            problem = T.NetworkProblem(sizes, *norm["train"])
            res = T.levenberg_marquardt(
                T.pack(weights, biases), problem,
                T.LMOptions(epochs=10**9, max_fail=10**9, max_time=horizon, clock=time.process_time),
                val_sse=lambda th: T.sse_of(th, sizes, *norm["val"]), n_val=norm["val"][1].size,
                on_best=on_best)
        wall = time.perf_counter() - wall0
        epoch_cpu = {m["epoch"]: m["time"] for m in res.history}
        for budget in budgets:
            _, epoch, rms, max_abs = [c for c in checkpoints if c[0] <= budget][-1]
            rows.append((budget, trainer, rms, max_abs, epoch, sum(t <= budget for t in epoch_cpu.values())))
        print(f"  {trainer}: {res.epochs} epochs in {wall:.0f} s wall", flush=True)
        if trainer == "lm":
            stop = _max_fail_stop([m["val_mse"] for m in res.history], 6)
            if stop is not None:
                best = [c for c in checkpoints if c[1] <= stop][-1]
                print(f"  trainlm's max_fail = 6 would stop at epoch {stop} ({epoch_cpu[stop]:.0f} CPU s) "
                      f"returning epoch {best[1]}: test RMS {best[2]:.4g}")
    print("\n| budget (CPU s) | trainer | test RMS | test max-abs | best-val epoch | epochs run |\n"
          "|---|---|---|---|---|---|")
    for r in sorted(rows):
        print(f"| {r[0]:g} | {r[1]} | {r[2]:.4g} | {r[3]:.3g} | {r[4]} | {r[5]} |")


def _max_fail_stop(val_mse: list[float], max_fail: int) -> int | None:
    """The epoch (1-based) at which trainlm's rule (max_fail rises without a new best) stops."""
    best, fails = float("inf"), 0
    for epoch, v in enumerate(val_mse, start=1):
        if v < best:
            best, fails = v, 0
        elif v > best:
            fails += 1
        if fails >= max_fail:
            return epoch
    return None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=["iter", "race"])
    parser.add_argument("--n", type=int, default=10_002, help="samples (thesis: 10,002)")
    parser.add_argument("--iters", type=int, default=5, help="LM iterations to time (iter)")
    parser.add_argument("--budgets", default="120,300", help="comma-separated CPU-second budgets (race)")
    parser.add_argument("--trainers", default="lm,adam", help="comma-separated, lm and/or adam (race)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.mode == "iter":
        bench_iter(args.n, args.iters)
    else:
        bench_race(args.n, [float(b) for b in args.budgets.split(",")], args.seed, args.trainers.split(","))


if __name__ == "__main__":
    main()
