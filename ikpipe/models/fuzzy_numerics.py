"""Numerics the fuzzy families (``anfis``, ``fuzzy_ga``) share: sums in index order, which
the C export reproduces, and the least-squares solve of their linear consequents from
the normal equations (also a banded Cholesky for many right-hand sides at once).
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


def half_bandwidth(coo) -> int:
    """Largest |i − j| over the stored entries of a scipy.sparse COO matrix."""
    return int(np.max(np.abs(coo.row - coo.col))) if coo.nnz else 0


def upper_band(coo, band: int) -> np.ndarray:
    """LAPACK upper band storage ``(band + 1, k)`` of a symmetric scipy.sparse COO ``(k, k)``
    of half-bandwidth ``band``: entry (i, j), i ≤ j, at row band + i − j of column j."""
    upper = coo.row <= coo.col
    ab = np.zeros((band + 1, coo.shape[0]))
    ab[band + coo.row[upper] - coo.col[upper], coo.col[upper]] = coo.data[upper]
    return ab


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
        band = half_bandwidth(coo)
        if 3 * band < k:
            ab = upper_band(coo, band)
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


def solve_banded_spd(gram, rhs: np.ndarray, ridge: float, width: int = 128) -> np.ndarray:
    """Solution ``(k,)`` or ``(k, m)`` of (gram + ridge·mean(diag)·I) X = rhs for a symmetric
    positive definite scipy.sparse ``gram (k, k)`` and ``rhs (k,)`` or ``(k, m)``.

    Banded Cholesky (LAPACK pbtrf via ``cholesky_banded``); the two triangular solves run
    over column blocks of ``width`` as dense matrix products, because LAPACK's banded solve
    (pbtrs) handles one right-hand side at a time and reads the whole factor for each: with
    36 right-hand sides it took as long as the factorisation. Raises
    ``numpy.linalg.LinAlgError`` if the matrix is not positive definite.
    """
    coo = gram.tocoo()
    band = half_bandwidth(coo)
    ab = upper_band(coo, band)
    ab[band] += ridge * max(float(np.mean(ab[band])), np.finfo(float).tiny)
    u = scipy.linalg.cholesky_banded(ab, lower=False, check_finite=False, overwrite_ab=True)
    k = u.shape[1]
    # z holds the unknowns shifted down by `band` rows, so that the `band` rows above a block
    # always exist: the first `band` are zero padding, met only by block entries outside the matrix
    z = np.zeros((band + k,) + rhs.shape[1:])
    z[band:] = rhs
    starts = range(0, k, width)
    for j0 in starts:                               # Uᵀ z = rhs, block by block downwards
        j1 = min(j0 + width, k)
        col = _band_columns(u, j0, j1)
        z[j0 + band:j1 + band] -= col[:band].T @ z[j0:j0 + band]
        z[j0 + band:j1 + band] = scipy.linalg.solve_triangular(col[band:], z[j0 + band:j1 + band], trans="T",
                                                               check_finite=False)
    for j0 in reversed(starts):                     # U x = z, column blocks upwards
        j1 = min(j0 + width, k)
        col = _band_columns(u, j0, j1)
        z[j0 + band:j1 + band] = scipy.linalg.solve_triangular(col[band:], z[j0 + band:j1 + band],
                                                               check_finite=False)
        z[j0:j0 + band] -= col[:band] @ z[j0 + band:j1 + band]
    return z[band:]


def _band_columns(u: np.ndarray, j0: int, j1: int) -> np.ndarray:
    """Dense ``(band + w, w)`` block of columns j0…j1−1 (w of them) of the upper triangular
    band matrix held in ``u (band + 1, k)``: rows j0 − band … j1 − 1, zero outside the band.

    Column j of the band storage lies on consecutive rows of the dense block, one row
    lower for each next column: written row-wise with a row length one longer than the
    block's, the columns line up as the block's transpose.
    """
    band, w = u.shape[0] - 1, j1 - j0
    skew = np.zeros((w, band + w + 1))
    skew[:, :band + 1] = u[:, j0:j1].T
    return skew.ravel()[:w * (band + w)].reshape(w, band + w).T
