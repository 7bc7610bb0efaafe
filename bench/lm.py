"""LM benchmark on planar3r at the thesis' data size (§6.3.1: 10,002 samples, 4×30 tansig layers).

    nice -n 10 python bench/lm.py iter   [--iters 5]
    nice -n 10 python bench/lm.py race   [--budgets 120,300] [--n 10002]

``iter``: median seconds per LM iteration (structured JᵀJ, see train_lm, + Cholesky
μ loop) and, in the same run, the floor: seconds to form JᵀJ of the full
(60,012 × 3,096) Jacobian with one BLAS call (numpy dot and torch matmul), and one
pass of the explicit route (chunked analytic J + dsyrk). Target: iteration <= 1.5 × floor.

``race``: test RMS (J† elements, label units) reached by LM and by Adam after
fixed wall-clock budgets, each budget a fresh run from the same Nguyen–Widrow
start. The issue asks for 10/30/60 min: ``--budgets 600,1800,3600``.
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
from ikpipe.models import train_lm as T
from ikpipe.models.mlp import MLP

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
    print(f"\n| quantity | seconds |\n|---|---|")
    for name, sec in floors.items():
        print(f"| floor: {name} (full J, one call) | {sec:.2f} |")
    print(f"| chunked explicit analytic J + dsyrk JᵀJ + Jᵀe (one pass) | {explicit_s:.2f} |")
    print(f"| structured JᵀJ + Jᵀe, no J formed (one pass, used by LM) | {terms_s:.2f} |")
    print(f"| Cholesky solve (one μ trial) | {solve_s:.3f} |")
    print(f"| LM iteration, median of {len(per_iter)} | {median:.2f} |")
    print(f"| ratio iteration / floor | {median / floor:.2f} (target <= 1.5) |")
    print(f"iterations: {', '.join(f'{s:.2f}' for s in per_iter)}")


def bench_race(n: int, budgets: list[float], seed: int) -> None:
    robot = load_robot("planar3r")
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "planar.h5"
        sample(robot, path, n=n, seed=seed, damping=0.01)
        data = {s: read_split(path, s) for s in ("train", "val", "test")}
    xy = {s: (d["q"], d["pinv"].reshape(len(d["q"]), -1)) for s, d in data.items()}
    print(f"planar3r {n} samples (train/val/test {', '.join(str(len(v[0])) for v in xy.values())}), "
          f"hidden {HIDDEN}, budgets {budgets} s")
    rows = []
    for budget in budgets:
        for trainer in ("lm", "adam"):
            model = MLP(hidden=HIDDEN, trainer=trainer, epochs=10**6, max_time=budget, seed=seed,
                        max_fail=10**6 if trainer == "adam" else 6)
            t0 = time.perf_counter()
            model.fit(*xy["train"], val=xy["val"], robot=robot)
            wall = time.perf_counter() - t0
            err = model.predict(xy["test"][0]) - xy["test"][1]
            info = model.fit_info_[0]
            rows.append((budget, trainer, float(np.sqrt(np.mean(err ** 2))), float(np.abs(err).max()),
                         info["epochs"], info["stop_reason"], wall))
            print(f"  budget {budget:g} s {trainer}: test RMS {rows[-1][2]:.4g} after {info['epochs']} epochs "
                  f"({info['stop_reason']}, {wall:.0f} s)", flush=True)
    print("\n| budget (s) | trainer | test RMS | test max-abs | epochs | stop | wall (s) |\n|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]:g} | {r[1]} | {r[2]:.4g} | {r[3]:.3g} | {r[4]} | {r[5]} | {r[6]:.0f} |")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("mode", choices=["iter", "race"])
    parser.add_argument("--n", type=int, default=10_002, help="samples (thesis: 10,002)")
    parser.add_argument("--iters", type=int, default=5, help="LM iterations to time (iter)")
    parser.add_argument("--budgets", default="120,300", help="comma-separated wall-clock budgets in seconds (race)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.mode == "iter":
        bench_iter(args.n, args.iters)
    else:
        bench_race(args.n, [float(b) for b in args.budgets.split(",")], args.seed)


if __name__ == "__main__":
    main()
