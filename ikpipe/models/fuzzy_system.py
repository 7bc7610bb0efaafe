"""The fuzzy system the GA designs (thesis §5.2.2, eq. 5.5): membership-function centres warped by
their characteristic spacing, the rule table, inference as the multilinear interpolation of that
table over the centres (product AND, height defuzzification on a Ruspini partition), and the
least-squares consequents with the optional smoothness penalty. The chromosome that parameterises
it and the GA are :mod:`ikpipe.models.fuzzy_ga`; its module docstring gives the design.
"""

from __future__ import annotations

import math

import numpy as np

from .fuzzy_numerics import ordered_sum, solve_banded_spd, solve_normal_equations

_FEW_CORNERS = 4096   # N·2^d up to which interpolation_weights forms all corners at once


def warp(u: np.ndarray, spacing: float, exponent: int) -> np.ndarray:
    """sign(u)|u|^p with p = spacing^exponent: the characteristic spacing of points in [−1, 1]."""
    return np.sign(u) * np.abs(u) ** (spacing**exponent)


def mf_centres(n: int, spacing: float, exponent: int) -> np.ndarray:
    """Centres ``(n,)`` of a variable's MFs in [−1, 1] (ascending, ends at ±1)."""
    return warp(np.linspace(-1.0, 1.0, n), spacing, exponent)


def output_values(c: np.ndarray, universe) -> np.ndarray:
    """Output MF positions c ∈ [−1, 1] in J† units: −1 → lo, 0 → median, 1 → hi."""
    lo, mid, hi = universe
    return np.where(c < 0, mid + c * (mid - lo), mid + c * (hi - mid))


def output_universe(y: np.ndarray) -> tuple[float, float, float]:
    """(min, median, max) of a training output ``y (N,)``."""
    return float(y.min()), float(np.median(y)), float(y.max())


def rule_table(params: dict, universe) -> np.ndarray:
    """Characteristic rule base: consequent of every rule, shape ``(n_1, …, n_d)``, in the
    output ``universe`` (lo, median, hi)."""
    n_in = len(params["rb_angle"])
    a = np.cos(np.asarray(params["rb_angle"]))
    grids = np.meshgrid(*[warp(np.linspace(-1.0, 1.0, params["n_mf"][i]), params["rb_spacing"][i],
                               params["rb_exp"][i]) for i in range(n_in)], indexing="ij")
    norm = np.abs(a).sum()
    z = sum(a[i] * grids[i] for i in range(n_in)) / (norm if norm > 0 else 1.0)
    o = warp(np.clip(z, -1.0, 1.0), params["rb_spacing"][n_in], params["rb_exp"][n_in])
    n_out = params["n_mf"][n_in]
    k = np.rint((o + 1.0) / 2.0 * (n_out - 1)).astype(int)
    out_c = mf_centres(n_out, params["mf_spacing"][n_in], params["mf_exp"][n_in])
    return output_values(out_c[k], universe)


def interpolation_weights(x: np.ndarray, centres: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Fired rules and their strengths for Ruspini triangles: ``(N, 2^d)`` flat rule indices
    (first input slowest) and weights ∏ μ (which sum to 1 per sample)."""
    d = len(centres)
    strides = np.cumprod([1] + [len(c) for c in centres[::-1]])[:-1][::-1]
    segments, lams = [], []
    for i, c in enumerate(centres):
        j = np.clip(np.searchsorted(c, x[:, i], side="right") - 1, 0, len(c) - 2)
        lams.append(np.clip((x[:, i] - c[j]) / (c[j + 1] - c[j]), 0.0, 1.0))
        segments.append(j * strides[i])
    base = np.sum(segments, axis=0)
    # corner bit i (most significant first) selects the upper MF of input i
    upper = (np.arange(2**d)[:, None] >> np.arange(d - 1, -1, -1)[None, :]) & 1      # (2^d, d)
    idx = base[:, None] + upper @ np.asarray(strides, dtype=np.int64)
    if len(x) * 2**d <= _FEW_CORNERS:
        # a tracking step: one array op over all corners (a Python loop over corners dominated)
        lam = np.stack(lams, axis=1)[:, None, :]                                    # (N, 1, d)
        return idx, np.where(upper[None].astype(bool), lam, 1.0 - lam).prod(axis=2)
    # many samples (a GA fitness): each input doubles the corners, (N, 2^i) -> (N, 2^(i+1)), the same
    # products left to right without the (N, 2^d, d) array: 52 -> 17 ms on the Titan's 12,000 x 6
    # (42 -> 6.7 ms in a GA worker, which keeps freed memory)
    wts = np.ones((len(x), 1))
    for lam in lams:
        wts = np.stack([wts * (1.0 - lam[:, None]), wts * lam[:, None]], axis=2).reshape(len(x), -1)
    return idx, wts


def memberships(x: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Triangular memberships ``(N, n)`` of ``x (N,)`` for ascending ``centres`` (Ruspini, shoulders)."""
    idx, wts = interpolation_weights(x[:, None], [centres])
    mu = np.zeros((len(x), len(centres)))
    np.add.at(mu, (np.arange(len(x))[:, None], idx), wts)
    return mu


def infer(x: np.ndarray, centres: list[np.ndarray], table: np.ndarray) -> np.ndarray:
    """Fuzzy system output ``(N,)``: weighted average of the rule consequents ``table
    (n_1, …, n_d)``; or the outputs ``(N, m)`` of m systems on one partition, ``table
    (n_1, …, n_d, m)`` (the firing strengths are computed once for all of them)."""
    idx, wts = interpolation_weights(x, centres)
    if table.ndim == len(centres):
        return ordered_sum(wts * table.ravel()[idx], axis=1)
    return ordered_sum(wts[:, :, None] * table.reshape(-1, table.shape[-1])[idx], axis=1)


def normal_equations(x: np.ndarray, y: np.ndarray, centres: list[np.ndarray]):
    """AᵀA (scipy.sparse ``(R, R)``) and Aᵀy (``(R,)`` or ``(R, m)``) of the interpolation design
    matrix A ``(N, R)`` (R = ∏ n_i rules, first input slowest) for ``y (N,)`` or ``(N, m)``."""
    import scipy.sparse

    idx, wts = interpolation_weights(x, centres)
    a = scipy.sparse.csr_matrix((wts.ravel(), (np.repeat(np.arange(len(x)), idx.shape[1]), idx.ravel())),
                                shape=(len(x), math.prod(len(c) for c in centres)))
    return a.T @ a, a.T @ y


def second_difference(c: np.ndarray):
    """Second divided differences over ascending centres ``c (n,)``, scipy.sparse ``(n − 2, n)``.

    Row j is the second derivative of the parabola through the table values at c_j, c_{j+1},
    c_{j+2}, times the squared mean spacing (2/(n − 1))²: on evenly spaced centres the
    plain t_j − 2 t_{j+1} + t_{j+2}; zero on any table linear in the input, also on
    warped partitions.
    """
    import scipy.sparse

    n = len(c)
    h = np.diff(c)
    scale = (2.0 / (n - 1)) ** 2 * 2.0 / (h[:-1] + h[1:])
    rows = np.repeat(np.arange(n - 2), 3)
    cols = (np.arange(n - 2)[:, None] + np.arange(3)).ravel()
    vals = np.column_stack([scale / h[:-1], -scale * (1.0 / h[:-1] + 1.0 / h[1:]), scale / h[1:]]).ravel()
    return scipy.sparse.csr_matrix((vals, (rows, cols)), shape=(max(n - 2, 0), n))


def smoothness_penalty(centres: list[np.ndarray]):
    """Σ_i D_iᵀ D_i, scipy.sparse ``(R, R)``: D_i the :func:`second_difference` of input i
    applied along axis i of the rule table (first input slowest, as the flat rule index)."""
    import scipy.sparse

    sizes = [len(c) for c in centres]
    total = scipy.sparse.csr_matrix((math.prod(sizes),) * 2)
    for i, c in enumerate(centres):
        d = second_difference(c)
        total = total + scipy.sparse.kron(scipy.sparse.kron(scipy.sparse.identity(math.prod(sizes[:i])), d.T @ d),
                                          scipy.sparse.identity(math.prod(sizes[i + 1:])), format="csr")
    return total


def least_squares_table(x: np.ndarray, y: np.ndarray, centres: list[np.ndarray], ridge: float = 1e-12,
                        smoothing: float = 0.0) -> np.ndarray:
    """Rule consequents for the given partition: ``(n_1, …, n_d)`` for ``y (N,)``, or
    ``(n_1, …, n_d, m)`` for ``y (N, m)`` (one table per column, one factorisation).

    They minimise ‖A t − y‖² + w Σ_i ‖D_i t‖² with A the interpolation design matrix,
    D_i the :func:`second_difference` along input i and w = ``smoothing``·mean(diag AᵀA).
    With ``smoothing`` 0 a rule no sample fires gets 0 (by the tiny ``ridge``), one that
    few samples fire whatever fits them; with ``smoothing`` > 0 such rules continue their
    neighbours linearly along each input (the penalty vanishes on multilinear tables).
    """
    shape = tuple(len(c) for c in centres)
    if smoothing == 0:
        gram, rhs = normal_equations(x, y, centres)
        return solve_normal_equations(gram, rhs, ridge).reshape(shape + y.shape[1:])
    # the penalty along the slowest input couples rules two strides apart, so the band is
    # twice that stride and the Cholesky costs ~ R·band²: the input with most MFs goes slowest
    order = sorted(range(len(centres)), key=lambda i: -shape[i])
    ordered = [centres[i] for i in order]
    gram, rhs = normal_equations(x[:, order], y, ordered)
    gram = gram + smoothing * float(np.mean(gram.diagonal())) * smoothness_penalty(ordered)
    try:
        t = solve_banded_spd(gram, rhs, ridge)
    except np.linalg.LinAlgError:
        t = solve_normal_equations(gram, rhs, ridge)
    back = list(np.argsort(order)) + list(range(len(order), len(order) + y.ndim - 1))
    return t.reshape(tuple(shape[i] for i in order) + y.shape[1:]).transpose(back)


def build_system(params: dict, x: np.ndarray, y: np.ndarray, universe, consequents: str, smoothing: float = 0.0):
    """Input MF centres (list of ``(n_i,)``) and rule table for decoded ``params``: ``(n_1, …, n_d)``,
    or ``(n_1, …, n_d, m)`` for least-squares consequents of ``y (N, m)``."""
    n_in = len(params["rb_angle"])
    centres = [mf_centres(params["n_mf"][i], params["mf_spacing"][i], params["mf_exp"][i]) for i in range(n_in)]
    if consequents == "least_squares":
        return centres, least_squares_table(x, y, centres, smoothing=smoothing)
    return centres, rule_table(params, universe)


def fitness(y: np.ndarray, y_hat: np.ndarray) -> float:
    """Eq. 5.5: 1 / (1 + Σ|error| / N)."""
    return 1.0 / (1.0 + float(np.mean(np.abs(y - y_hat))))
