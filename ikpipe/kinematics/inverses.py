"""The inverses of thesis §2.5 on batches of Jacobians: damped least squares (§2.5.3), the exact
pseudo-inverse by SVD and principal component regression (§2.5.2). Jacobian ``(N, m, n)`` → J†
``(N, n, m)``, float64."""

from __future__ import annotations

import math

import numpy as np

from ..errors import IkpipeError
from .soa import dls_soa, for_each_chunk

def dls(jacobian: np.ndarray, damping: float) -> np.ndarray:
    """Damped least squares J† = Jᵀ(JJᵀ + λ²I)⁻¹ = (JᵀJ + λ²I)⁻¹Jᵀ (thesis §2.5.3, eq. 2.24).

    jacobian ``(N, m, n)`` → ``(N, n, m)``. Solved by a Cholesky factorisation of
    the smaller Gram matrix (m×m for a redundant arm, n×n otherwise). With
    ``damping = 0`` this is the exact right/left pseudo-inverse (eq. 2.14) and a
    singular Jacobian is an error: use :func:`pinv_svd` there.
    """
    jacobian = np.asarray(jacobian, dtype=np.float64)
    if jacobian.ndim != 3:
        raise IkpipeError(f"jacobian must have shape (N, m, n), got {jacobian.shape}")
    check_damping(damping)
    n_conf, m, n = jacobian.shape
    out = np.empty((n_conf, n, m))

    def work(sl):
        soa = np.ascontiguousarray(jacobian[sl].transpose(1, 2, 0))
        out[sl] = dls_soa(soa, damping).transpose(2, 0, 1)

    for_each_chunk(n_conf, work)
    return out


def pinv_svd(jacobian: np.ndarray, rcond: float = 1e-12) -> np.ndarray:
    """Exact pseudo-inverse by SVD, J† = V Σ† Uᵀ (thesis §2.5.2, eqs. 2.16–2.18).

    Singular values below ``rcond · σ_max`` count as zero (their 1/σ is replaced
    by 0, as eq. 2.17 prescribes). jacobian ``(N, m, n)`` → ``(N, n, m)``.
    """
    u, s, vt = np.linalg.svd(np.asarray(jacobian, dtype=np.float64), full_matrices=False)
    keep = s > rcond * s[:, :1]
    inv = np.where(keep, 1.0 / np.where(keep, s, 1.0), 0.0)
    return np.einsum("nia,ni,nbi->nab", vt, inv, u)


def pcr(jacobian: np.ndarray, max_condition: float) -> np.ndarray:
    """Principal component regression (thesis §2.5.2): the SVD pseudo-inverse with every
    singular value σ_i for which σ_max/σ_i exceeds ``max_condition`` dropped.

    jacobian ``(N, m, n)`` → ``(N, n, m)``.
    """
    if not max_condition >= 1.0:
        raise IkpipeError(f"max_condition must be >= 1, got {max_condition}")
    return pinv_svd(jacobian, rcond=1.0 / max_condition)


def singular_values(jacobian: np.ndarray) -> np.ndarray:
    """Singular values of J, descending: ``(N, m, n)`` → ``(N, min(m, n))``."""
    return np.linalg.svd(np.asarray(jacobian, dtype=np.float64), compute_uv=False)


MAX_DAMPING = 1e6
"""Largest damping λ accepted (robot length unit): far beyond any useful value (J† ≈ Jᵀ/λ² there),
and small enough that λ² and the C export's constants stay finite."""


def check_damping(damping: float) -> None:
    """IkpipeError unless ``damping`` is a number in [0, :data:`MAX_DAMPING`]."""
    if isinstance(damping, bool) or not (isinstance(damping, (int, float)) and math.isfinite(damping)
                                         and 0 <= damping <= MAX_DAMPING):
        raise IkpipeError(f"damping λ must be a number from 0 to {MAX_DAMPING:g} (robot length unit), got {damping!r}")
