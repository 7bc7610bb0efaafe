"""Numerics the fuzzy families (``anfis``, ``fuzzy_ga``) share: sums in index order, which
the C export reproduces, and the least-squares solve of their linear consequents from
the normal equations.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.sparse


def ordered_sum(a: np.ndarray, axis: int) -> np.ndarray:
    """Sum along ``axis`` strictly left to right.

    numpy's sum/einsum may reorder (pairwise, SIMD); the C export adds in index order,
    and with large, cancelling consequents the order shows, so predictions use this.
    """
    a = np.moveaxis(a, axis, 0)
    out = a[0].copy()
    for term in a[1:]:
        out += term
    return out


def solve_normal_equations(gram, rhs: np.ndarray, ridge: float) -> np.ndarray:
    """Least-squares solution from AᵀA (dense or scipy.sparse) and Aᵀy, float64.

    AᵀA + ridge·mean(diag)·I is factorised by Cholesky: banded (``solveh_banded``) when
    the sparse AᵀA of a triangular grid has a narrow band (rules interact only with grid
    neighbours), dense otherwise. The tiny ridge gives rules that no sample fires (zero
    rows) a zero consequent, as the minimum-norm solution would; if Cholesky still fails,
    a minimum-norm least-squares solve of the normal equations is used.
    """
    k = gram.shape[0]
    diag = gram.diagonal()
    shift = ridge * max(float(np.mean(diag)), np.finfo(float).tiny)
    if scipy.sparse.issparse(gram):
        coo = gram.tocoo()
        band = int(np.max(np.abs(coo.row - coo.col))) if coo.nnz else 0
        if 3 * band < k:
            upper = coo.row <= coo.col
            ab = np.zeros((band + 1, k))
            ab[band + coo.row[upper] - coo.col[upper], coo.col[upper]] = coo.data[upper]
            ab[band] += shift
            try:
                return scipy.linalg.solveh_banded(ab, rhs, check_finite=False)
            except np.linalg.LinAlgError:
                pass
        gram = gram.toarray()
    try:
        factor = scipy.linalg.cho_factor(gram + shift * np.eye(k), lower=True, check_finite=False)
        return scipy.linalg.cho_solve(factor, rhs, check_finite=False)
    except np.linalg.LinAlgError:
        return scipy.linalg.lstsq(gram, rhs, check_finite=False)[0]
