"""The structure-of-arrays core of the kinematics: every matrix element a contiguous vector over a
chunk of configurations, so that each DH step, Gram entry and Cholesky update is one numpy operation
on thousands of numbers rather than a batched call on tiny 4×4 or 6×6 matrices (whose per-matrix
overhead would dominate). Chunks run on threads; results do not depend on the chunk size or the
thread count."""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..errors import IkpipeError

CHUNK = 8192
"""Configurations per vectorised chunk: large enough to amortise numpy's call
overhead, small enough that a chunk's working set stays in cache."""

WORKERS = min(4, os.cpu_count() or 1)
"""Threads over chunks: numpy releases the GIL in every vector op, and chunks are
independent, so results are identical for any thread count."""


def for_each_chunk(n: int, work) -> None:
    """Call ``work(slice)`` for consecutive chunks of ``range(n)``, on WORKERS threads."""
    slices = [slice(lo, min(lo + CHUNK, n)) for lo in range(0, n, CHUNK)]
    if len(slices) <= 1 or WORKERS == 1:
        for sl in slices:
            work(sl)
        return
    with ThreadPoolExecutor(WORKERS) as pool:
        for _ in pool.map(work, slices):
            pass


def dls_soa(jac: np.ndarray, damping: float) -> np.ndarray:
    """DLS on a structure-of-arrays chunk: J ``(m, n, M)`` → J† ``(n, m, M)``."""
    m, n = jac.shape[:2]
    lam2 = float(damping) ** 2
    if m <= n:
        # (JJᵀ + λ²I) X = J  ⇒  J† = Xᵀ
        return cholesky_solve_soa(gram_soa(jac, lam2), jac).transpose(1, 0, 2)
    # (JᵀJ + λ²I) J† = Jᵀ for an arm with fewer joints than task rows
    jac_t = np.ascontiguousarray(jac.transpose(1, 0, 2))
    return cholesky_solve_soa(gram_soa(jac_t, lam2), jac_t)


def dls_one(jac: np.ndarray, damping: float) -> np.ndarray:
    """:func:`dls_soa` for one Jacobian ``(m, n)`` → J† ``(n, m)``, on Python floats with the same
    operations in the same order (so a configuration's J† does not depend on its batch's size)."""
    m, n = jac.shape
    lam2 = float(damping) ** 2
    a = (jac if m <= n else jac.T).tolist()      # the smaller Gram matrix's factor, (k, r)
    k, r = len(a), len(a[0])
    gram = [[0.0] * k for _ in range(k)]
    for i in range(k):
        for j in range(i + 1):
            total = 0.0
            for u, v in zip(a[i], a[j]):
                total += u * v
            gram[i][j] = total
        gram[i][i] += lam2
    low = [[0.0] * k for _ in range(k)]
    inv_diag = [0.0] * k
    for j in range(k):
        pivot = gram[j][j]
        for t in range(j):
            pivot -= low[j][t] * low[j][t]
        if not pivot > 0:
            raise IkpipeError("J Jᵀ + λ²I is singular at 1 configuration(s); use a damping λ > 0 "
                              "(or the SVD pseudo-inverse) for configurations at or near a singularity")
        low[j][j] = math.sqrt(pivot)
        inv_diag[j] = 1.0 / low[j][j]
        for i in range(j + 1, k):
            acc = gram[i][j]
            for t in range(j):
                acc -= low[i][t] * low[j][t]
            low[i][j] = acc * inv_diag[j]
    y = [[0.0] * r for _ in range(k)]
    for i in range(k):
        for c in range(r):
            acc = a[i][c]
            for t in range(i):
                acc -= low[i][t] * y[t][c]
            y[i][c] = acc * inv_diag[i]
    x = [[0.0] * r for _ in range(k)]
    for i in reversed(range(k)):
        for c in range(r):
            acc = y[i][c]
            for t in range(i + 1, k):
                acc -= low[t][i] * x[t][c]
            x[i][c] = acc * inv_diag[i]
    out = np.array(x)
    return out.T if m <= n else out


def gram_soa(a: np.ndarray, shift: float) -> np.ndarray:
    """A Aᵀ + shift·I for a chunk, a ``(k, r, M)`` → ``(k, k, M)`` (lower triangle filled only)."""
    k = a.shape[0]
    gram = np.empty((k, k, a.shape[2]))
    for i in range(k):
        for j in range(i + 1):
            np.einsum("rM,rM->M", a[i], a[j], out=gram[i, j])
        gram[i, i] += shift
    return gram


def cholesky_solve_soa(gram: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """Solve G X = B for SPD G ``(k, k, M)`` (lower triangle read) and B ``(k, r, M)``
    by Cholesky, vectorised over M. The inner sums are explicit multiply-subtracts:
    for k <= 7 that is about twice as fast as einsum on these shapes."""
    k = gram.shape[0]
    low = np.empty_like(gram)
    inv_diag = np.empty((k, gram.shape[2]))
    for j in range(k):
        pivot = gram[j, j].copy()
        for t in range(j):
            pivot -= low[j, t] * low[j, t]
        if not np.all(pivot > 0):
            bad = int(np.count_nonzero(~(pivot > 0)))
            raise IkpipeError(
                f"J Jᵀ + λ²I is singular at {bad} configuration(s); use a damping λ > 0 "
                "(or the SVD pseudo-inverse) for configurations at or near a singularity")
        np.sqrt(pivot, out=low[j, j])
        np.divide(1.0, low[j, j], out=inv_diag[j])
        for i in range(j + 1, k):
            acc = gram[i, j].copy()
            for t in range(j):
                acc -= low[i, t] * low[j, t]
            np.multiply(acc, inv_diag[j], out=low[i, j])
    y = np.empty_like(rhs)
    for i in range(k):
        acc = rhs[i].copy()
        for t in range(i):
            acc -= low[i, t] * y[t]
        np.multiply(acc, inv_diag[i], out=y[i])
    x = np.empty_like(rhs)
    for i in reversed(range(k)):
        acc = y[i].copy()
        for t in range(i + 1, k):
            acc -= low[t, i] * x[t]
        np.multiply(acc, inv_diag[i], out=x[i])
    return x


def pose_from_soa(rot: np.ndarray, pos: np.ndarray, out: np.ndarray) -> None:
    """Write one frame of a chunk, rot ``(3, 3, M)`` and pos ``(3, M)``, into out ``(M, 4, 4)``."""
    out[:, :3, :3] = rot.transpose(2, 0, 1)
    out[:, :3, 3] = pos.T
    out[:, 3, :3] = 0.0
    out[:, 3, 3] = 1.0
