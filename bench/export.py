"""Per-call time of the exported C J† for the Titan II (thesis Table 6-4).

Compares, on the same seeded configurations in the same run:
  - the C ``PREFIX_pinv`` of the thesis' four-network MLP (10,260 weights, 450 biases;
    untrained Nguyen-Widrow weights: timing does not depend on their values), with the
    export's tansig and, bench-only, with the C library's ``tanh`` in its place (the old export),
  - the same MLP through ``PREFIX_pinv_batch`` (µs per configuration, blocks of 50),
  - the exported conventional DLS in C (FK + Jacobian + Cholesky, specialised to titan2), single
    and batch,
  - numpy per single call: robot.jacobian + SVD-based DLS, and Robot.dls (Cholesky),
  - the mlp's own Python predict per single call,
at -O2 (the verified export flags) and at -O3 -march=native -ffast-math (where the export's
tansig is the C library's tanh, so the two MLP variants are the same code). The -O2 builds
pass the export's own verification (1e-12; DLS: max(1e-12, cond·eps); batch = single calls
bit for bit); the fast-math builds are verified with a looser 1e-8 relative tolerance
(reassociated sums). The C timer interleaves the variants block by block, so that a busy
host slows them alike; it reports the fastest and the median block.

Usage: nice -n 10 python bench/export.py [--n 1000] [--rounds 20]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from unittest import mock

import numpy as np

from ikpipe.export import c as c_export
from ikpipe.export import dls_c
from ikpipe.export.cbuild import CFLAGS, build, run_harness
from ikpipe.export.verify import check, configurations
from ikpipe.kinematics import load_robot

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))   # the thesis network is a test helper
from thesis_titan import thesis_titan_mlp  # noqa: E402

FAST = ("-std=c99", "-O3", "-march=native", "-ffast-math", "-Wall", "-Wextra", "-Werror", "-pedantic")
FAST_TOLERANCE = 1e-8
DAMPING = 0.01
LIBRARY_TANH = """
#define ikpipe_tansig tanh   /* bench only: the C library's tanh, as exported before */
static void ikpipe_tansig_layer(double *v, int n)
{
    int j;
    for (j = 0; j < n; ++j) v[j] = tanh(v[j]);
}
"""

TIMER_C = r"""#define _POSIX_C_SOURCE 199309L
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include "ikmlp.h"
#include "iktanh.h"
#include "ikdls.h"

static double now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static int cmp(const void *a, const void *b)
{
    const double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

typedef int (*pinv_fn)(const double *, double *);
typedef int (*batch_fn)(int, const double *, double *);

#define BLOCK 50
#define N_FN 6
static const char *const names[N_FN] = {"mlp", "mlp_tanh", "mlp_batch", "dls", "dls_batch", "mlp_tanh_batch"};
static const pinv_fn single[N_FN] = {ikmlp_pinv, iktanh_pinv, NULL, ikdls_pinv, NULL, NULL};
static const batch_fn batched[N_FN] = {NULL, NULL, ikmlp_pinv_batch, NULL, ikdls_pinv_batch, iktanh_pinv_batch};

/* Per-call time over blocks of BLOCK consecutive configurations, `rounds` passes over all of
 * them, the functions taking turns block by block; prints each one's fastest and median block
 * (short blocks dodge preemption on a busy host). */
int main(int argc, char **argv)
{
    static double pinv[BLOCK * 36];
    FILE *in;
    double *q, *per[N_FN], sink = 0.0;
    long n, blocks, b, i, k = 0;
    int rounds, r, f;
    if (argc != 4) return 2;
    n = atol(argv[2]);
    rounds = atoi(argv[3]);
    blocks = n / BLOCK;
    q = malloc(sizeof(double) * 6 * (size_t)n);
    in = fopen(argv[1], "rb");
    if (q == NULL || in == NULL || fread(q, sizeof(double), 6 * (size_t)n, in) != 6 * (size_t)n) return 3;
    fclose(in);
    for (f = 0; f < N_FN; ++f)
        if ((per[f] = malloc(sizeof(double) * (size_t)(blocks * rounds))) == NULL) return 3;
    for (r = 0; r < rounds; ++r)
        for (b = 0; b < blocks; ++b, ++k)
            for (f = 0; f < N_FN; ++f) {
                const double *qb = q + 6 * b * BLOCK;
                const double t0 = now();
                if (single[f] != NULL)
                    for (i = 0; i < BLOCK; ++i)
                        single[f](qb + 6 * i, pinv + 36 * i);
                else
                    batched[f](BLOCK, qb, pinv);
                per[f][k] = (now() - t0) / BLOCK;
                sink += pinv[k % (BLOCK * 36)];
            }
    for (f = 0; f < N_FN; ++f) {
        qsort(per[f], (size_t)k, sizeof(double), cmp);
        printf("%s %.6f %.6f\n", names[f], 1e6 * per[f][0], 1e6 * per[f][k / 2]);
        free(per[f]);
    }
    fprintf(stderr, "checksum %g\n", sink);
    free(q);
    return 0;
}
"""


def c_times(exports, q: np.ndarray, flags, rounds: int) -> dict[str, tuple[float, float]]:
    """µs per configuration (fastest, median block of 50) of every timer entry, compiled with ``flags``."""
    with tempfile.TemporaryDirectory(prefix="ikpipe-bench-") as tmp:
        files = {name: text for export in exports for name, text in export.files.items()}
        exe = build({**files, "timer.c": TIMER_C}, Path(tmp), "timer", flags)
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
    with mock.patch.object(c_export, "tansig_c", lambda: LIBRARY_TANH):
        mlp_tanh = c_export.generate(model, "iktanh")
    dls = dls_c.generate(robot, DAMPING, "ikdls")
    exports = (mlp, mlp_tanh, dls)
    q = configurations(robot, args.n, args.seed)
    xdot = np.zeros((len(q), robot.task_dim))

    verified = {}
    for label, flags in (("-O2", CFLAGS), ("-O3 -march=native -ffast-math", FAST)):
        if flags is CFLAGS:      # run_harness inside also checks the batch entry against single calls
            for export in (mlp, mlp_tanh):
                c_export.verify(export, model, robot, seed=args.seed)
            dls_c.verify(dls, robot, DAMPING, seed=args.seed)
            verified[label] = "1e-12 (DLS: max(1e-12, cond*eps))"
        else:
            for export, ref in ((mlp, model.predict(q)), (mlp_tanh, model.predict(q)),
                                (dls, robot.dls(q, DAMPING).reshape(len(q), -1))):
                got, _, _ = run_harness(export, q, xdot, 0.0, flags)
                check(f"{export.prefix} {label}", got, ref, FAST_TOLERANCE, q)
            verified[label] = f"{FAST_TOLERANCE:g}"

    rows = []
    what = {"mlp": f"C MLP pinv ({n_w} w, {n_b} b)", "mlp_batch": "C MLP pinv_batch, per configuration",
            "mlp_tanh": "C MLP pinv, library tanh (old)", "mlp_tanh_batch": "C MLP pinv_batch, library tanh",
            "dls": "C DLS pinv (FK+J+Cholesky)", "dls_batch": "C DLS pinv_batch, per configuration"}
    for label, flags in (("-O2", CFLAGS), ("-O3 -march=native -ffast-math", FAST)):
        t = c_times(exports, q, flags, args.rounds)
        for key in ("mlp", "mlp_batch", "mlp_tanh", "mlp_tanh_batch", "dls", "dls_batch"):
            rows.append((what[key], label, *t[key], t[key][0] / t["dls"][0], t["mlp_tanh"][0] / t[key][0],
                         verified[label]))
    for name, fn in (("numpy jacobian + SVD DLS, per call", svd_dls(robot, DAMPING)),
                     ("Robot.dls (numpy Cholesky), per call", lambda q1: robot.dls(q1, DAMPING)),
                     ("mlp predict (numpy), per call", model.predict)):
        rows.append((name, "python", *python_per_call(fn, q), None, None, ""))

    print(f"titan2, {len(q)} configurations (seed {args.seed}), lambda = {DAMPING}; "
          f"C: {args.rounds} passes in blocks of 50 calls, variants interleaved")
    print(f"{'method':38s} {'build':30s} {'min us':>8s} {'median us':>10s} {'/DLS':>6s} {'tanh/x':>7s}  verified to")
    for name, label, best, median, ratio, speedup, ver in rows:
        r = f"{ratio:6.1f}" if ratio is not None else " " * 6
        sp = f"{speedup:7.2f}" if speedup is not None else " " * 7
        print(f"{name:38s} {label:30s} {best:8.3f} {median:10.3f} {r} {sp}  {ver}")
    o2 = {r[0]: r[2] for r in rows if r[1] == "-O2"}
    mlp_o2, dls_o2 = o2[what["mlp"]], o2[what["dls"]]
    print(f"targets (min, -O2): MLP C <= 3 us {'met' if mlp_o2 <= 3 else 'MISSED'} ({mlp_o2:.2f}), "
          f"DLS C <= 1 us {'met' if dls_o2 <= 1 else 'MISSED'} ({dls_o2:.3f})")


if __name__ == "__main__":
    main()
