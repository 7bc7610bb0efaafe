"""Per-call time of the exported C J† for the Titan II (issue 5, item 8; thesis Table 6-4).

Compares, on the same seeded configurations in the same run:
  - the C ``ikpipe_pinv`` of the thesis' four-network MLP (10,260 weights, 450 biases;
    untrained Nguyen-Widrow weights: timing does not depend on their values),
  - the exported conventional DLS in C (FK + Jacobian + Cholesky, specialised to titan2),
  - numpy per single call: robot.jacobian + SVD-based DLS, and Robot.dls (Cholesky),
  - the mlp's own Python predict per single call,
at -O2 (the verified export flags) and at -O3 -march=native -ffast-math. The -O2 builds
pass the export's own verification (1e-12; DLS: max(1e-12, cond·eps)); the fast-math
builds are verified with a looser 1e-8 relative tolerance (reassociated sums, the
C library's vectorised tanh).

Usage: nice -n 10 /work/venv/bin/python bench/export.py [--n 1000] [--rounds 30]
"""

from __future__ import annotations

import argparse
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ikpipe.export import c as c_export
from ikpipe.export import dls_c
from ikpipe.export.cbuild import CFLAGS, build, run_harness
from ikpipe.export.thesis import thesis_titan_mlp
from ikpipe.export.verify import check, configurations
from ikpipe.kinematics import load_robot

FAST = ("-std=c99", "-O3", "-march=native", "-ffast-math", "-Wall", "-Wextra", "-Werror", "-pedantic")
FAST_TOLERANCE = 1e-8
DAMPING = 0.01

TIMER_C = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ikmlp.h"
#include "ikdls.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

typedef int (*pinv_fn)(const double *, double *);

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* Per-call time over blocks of BLOCK consecutive configurations, `rounds` passes over all of
 * them; prints the minimum and the median block (short blocks dodge preemption on a busy host). */
#define BLOCK 50
static void time_fn(const char *name, pinv_fn fn, const double *q, long n, int rounds, double *sink)
{
    const long blocks = n / BLOCK;
    double pinv[36], *per = malloc(sizeof(double) * (size_t)(blocks * rounds));
    long b, i, k = 0;
    int r;
    if (per == NULL) exit(3);
    for (r = 0; r < rounds; ++r)
        for (b = 0; b < blocks; ++b) {
            const double t0 = now();
            for (i = b * BLOCK; i < (b + 1) * BLOCK; ++i) {
                fn(q + 6 * i, pinv);
                *sink += pinv[i % 36];
            }
            per[k++] = (now() - t0) / BLOCK;
        }
    qsort(per, (size_t)k, sizeof(double), cmp);
    printf("%s %.6f %.6f\n", name, 1e6 * per[0], 1e6 * per[k / 2]);
    free(per);
}

int main(int argc, char **argv)
{
    FILE *in;
    double *q, sink = 0.0;
    long n;
    int rounds;
    if (argc != 4) return 2;
    n = atol(argv[2]);
    rounds = atoi(argv[3]);
    q = malloc(sizeof(double) * 6 * (size_t)n);
    in = fopen(argv[1], "rb");
    if (q == NULL || in == NULL || fread(q, sizeof(double), 6 * (size_t)n, in) != 6 * (size_t)n) return 3;
    fclose(in);
    time_fn("mlp", ikmlp_pinv, q, n, rounds, &sink);
    time_fn("dls", ikdls_pinv, q, n, rounds, &sink);
    fprintf(stderr, "checksum %g\n", sink);
    free(q);
    return 0;
}
"""


def c_times(mlp_export, dls_export, q: np.ndarray, flags, rounds: int) -> dict[str, float]:
    """µs per call (minimum, median over blocks of 50 calls) of both C modules compiled with ``flags``."""
    with tempfile.TemporaryDirectory(prefix="ikpipe-bench-") as tmp:
        exe = build({**mlp_export.files, **dls_export.files, "timer.c": TIMER_C}, Path(tmp), "timer", flags)
        (Path(tmp) / "q.bin").write_bytes(np.ascontiguousarray(q).tobytes())
        out = subprocess.run([str(exe), str(Path(tmp) / "q.bin"), str(len(q)), str(rounds)],
                             capture_output=True, text=True, check=True).stdout
    return {line.split()[0]: (float(line.split()[1]), float(line.split()[2])) for line in out.splitlines()}


def python_per_call(fn, q: np.ndarray) -> tuple[float, float]:
    """µs per single-configuration call of ``fn``: (minimum, median) over all calls of 2 passes."""
    per = []
    for _ in range(2):
        for row in q:
            t0 = time.perf_counter()
            fn(row[None, :])
            per.append(time.perf_counter() - t0)
    return float(np.min(per)) * 1e6, float(np.median(per)) * 1e6


def svd_dls(robot, lam: float):
    def call(q1):
        jac = robot.jacobian(q1)[0]
        u, s, vt = np.linalg.svd(jac, full_matrices=False)
        return (vt.T * (s / (s * s + lam * lam))) @ u.T
    return call


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="configurations")
    parser.add_argument("--rounds", type=int, default=20, help="timing passes over all configurations (C)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    robot = load_robot("titan2")
    model = thesis_titan_mlp(robot, seed=args.seed)
    n_w = sum(w.size for net in model.networks_ for w in net["weights"])
    n_b = sum(b.size for net in model.networks_ for b in net["biases"])
    mlp = c_export.generate(model, "ikmlp")
    dls = dls_c.generate(robot, DAMPING, "ikdls")
    q = configurations(robot, args.n, args.seed)
    xdot = np.zeros((len(q), robot.task_dim))

    verified = {}
    for label, flags in (("-O2", CFLAGS), ("-O3 -march=native -ffast-math", FAST)):
        if flags is CFLAGS:
            c_export.verify(mlp, model, robot, seed=args.seed)
            dls_c.verify(dls, robot, DAMPING, seed=args.seed)
            verified[label] = "1e-12 (DLS: max(1e-12, cond*eps))"
        else:
            for export, ref in ((mlp, model.predict(q)), (dls, robot.dls(q, DAMPING).reshape(len(q), -1))):
                got, _, _ = run_harness(export, q, xdot, 0.0, flags)
                check(f"{export.prefix} {label}", got, ref, FAST_TOLERANCE, q)
            verified[label] = f"{FAST_TOLERANCE:g}"

    rows = []
    for label, flags in (("-O2", CFLAGS), ("-O3 -march=native -ffast-math", FAST)):
        t = c_times(mlp, dls, q, flags, args.rounds)
        rows.append((f"C MLP ikpipe_pinv ({n_w} w, {n_b} b)", label, *t["mlp"], t["mlp"][0] / t["dls"][0],
                     verified[label]))
        rows.append(("C DLS ikpipe_pinv (FK+J+Cholesky)", label, *t["dls"], None, verified[label]))
    rows.append(("numpy jacobian + SVD DLS, per call", "python", *python_per_call(svd_dls(robot, DAMPING), q),
                 None, ""))
    rows.append(("Robot.dls (numpy Cholesky), per call", "python",
                 *python_per_call(lambda q1: robot.dls(q1, DAMPING), q), None, ""))
    rows.append(("mlp predict (numpy), per call", "python", *python_per_call(model.predict, q), None, ""))

    print(f"titan2, {len(q)} configurations (seed {args.seed}), lambda = {DAMPING}; "
          f"C: {args.rounds} passes in blocks of 50 calls")
    print(f"{'method':40s} {'build':30s} {'min us':>8s} {'median us':>10s} {'MLP/DLS':>8s}  verified to")
    for name, label, best, median, ratio, ver in rows:
        r = f"{ratio:8.1f}" if ratio is not None else " " * 8
        print(f"{name:40s} {label:30s} {best:8.3f} {median:10.3f} {r}  {ver}")
    o2 = {r[0][:5]: r[2] for r in rows if r[1] == "-O2"}
    print(f"targets (min, -O2): MLP C <= 5 us {'met' if o2['C MLP'] <= 5 else 'MISSED'}, "
          f"DLS C <= 1 us {'met' if o2['C DLS'] <= 1 else 'MISSED'}")


if __name__ == "__main__":
    main()
