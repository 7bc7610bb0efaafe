"""The first-order Sugeno system ANFIS trains (thesis §4.1.2, §5.2.1): triangular (grid, MATLAB
``genfis1``) or Gaussian (cluster, ``genfis3`` by fuzzy c-means) premises, firing strengths, the
least-squares consequents and the premise gradient. Hybrid learning and the family are
:mod:`ikpipe.models.anfis`; its module docstring gives the design.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse

from .fuzzy_numerics import ordered_sum, solve_normal_equations

_CHUNK = 4096          # rows per chunk: bounds the (chunk, rules) work arrays


# -- membership functions -------------------------------------------------------------------------------

def trimf(x: np.ndarray, params: np.ndarray) -> np.ndarray:
    """Triangular memberships ``(N, m)`` of ``x (N,)`` for ``params (m, 3)`` rows (a ≤ b ≤ c).

    Same values as ``skfuzzy.trimf`` (1 at b, 0 outside (a, c)); a = b or b = c give a
    vertical side.
    """
    a, b, c = (params[:, k][None, :] for k in range(3))
    xc = x[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        left = np.where(b > a, (xc - a) / (b - a), (xc >= b).astype(float))
        right = np.where(c > b, (c - xc) / (c - b), (xc <= b).astype(float))
    return np.clip(np.minimum(left, right), 0.0, None)


def trimf_grad(x: np.ndarray, params: np.ndarray) -> np.ndarray:
    """∂μ/∂(a, b, c) of :func:`trimf`: ``(N, m, 3)`` for ``x (N,)``, ``params (m, 3)``."""
    a, b, c = (params[:, k][None, :] for k in range(3))
    xc = x[:, None]
    grad = np.zeros((len(x), len(params), 3))
    with np.errstate(divide="ignore", invalid="ignore"):
        on_left = (xc > a) & (xc < b)
        on_right = (xc >= b) & (xc < c) & (c > b)
        dl, dr = b - a, c - b
        grad[..., 0] = np.where(on_left, (xc - b) / dl**2, 0.0)
        grad[..., 1] = np.where(on_left, -(xc - a) / dl**2, 0.0) + np.where(on_right, (c - xc) / dr**2, 0.0)
        grad[..., 2] = np.where(on_right, (xc - b) / dr**2, 0.0)
    return grad


def genfis1_trimf(n_mfs: list[int], lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """MATLAB genfis1 triangular MFs: ``(d, max(n_mfs), 3)``, rows past n_mfs[i] are NaN.

    Input i gets ``n_mfs[i]`` centres linspace(lo, hi) and feet one spacing either side.
    """
    out = np.full((len(n_mfs), max(n_mfs), 3), np.nan)
    for i, m in enumerate(n_mfs):
        centres = np.linspace(lo[i], hi[i], m)
        step = (hi[i] - lo[i]) / (m - 1)
        out[i, :m] = np.stack([centres - step, centres, centres + step], axis=1)
    return out


def cluster_premise(x: np.ndarray, y: np.ndarray, n_rules: int, *, m: float = 2.0, seed: int = 0,
                    maxiter: int = 100, error: float = 1e-5) -> tuple[np.ndarray, np.ndarray]:
    """genfis3-style premise from fuzzy c-means of ``[x, y]``: centres and σ, each ``(n_rules, d)``.

    σ_ri = sqrt(Σ_n u_rn^m (x_ni − c_ri)² / Σ_n u_rn^m), floored at 1e-3 of the input range.
    """
    import skfuzzy

    data = np.column_stack([x, y]).T
    centres, u, *_ = skfuzzy.cluster.cmeans(data, n_rules, m, error=error, maxiter=maxiter, seed=seed)
    c = centres[:, : x.shape[1]]
    um = u**m
    var = np.einsum("rn,rnd->rd", um, (x[None, :, :] - c[:, None, :]) ** 2) / um.sum(axis=1)[:, None]
    floor = 1e-3 * np.maximum(np.ptp(x, axis=0), 1e-12)
    return c, np.maximum(np.sqrt(var), floor[None, :])


# -- forward pass ---------------------------------------------------------------------------------------

def grid_memberships(x: np.ndarray, premise: np.ndarray, n_mfs: list[int]) -> list[np.ndarray]:
    """Per-input memberships ``[(N, n_mfs[i])]`` of a grid premise ``(d, max_m, 3)``."""
    return [trimf(x[:, i], premise[i, : n_mfs[i]]) for i in range(len(n_mfs))]


def grid_weights(mus: list[np.ndarray]) -> np.ndarray:
    """Rule firing strengths (product AND) ``(N, ∏ m_i)``, first input slowest."""
    w = mus[0]
    for mu in mus[1:]:
        w = (w[:, :, None] * mu[:, None, :]).reshape(len(w), -1)
    return w


def _input_planes(params: np.ndarray) -> np.ndarray:
    """Per-rule parameters ``(..., R, d')`` as contiguous planes ``(d', ..., R)``: each input's values
    one contiguous array, so the per-input loops below run on unit-stride data (~1.7× faster than the
    strided slices ``params[..., k]``, the same numbers)."""
    return np.ascontiguousarray(np.moveaxis(params, -1, 0))


def _against_rules(x: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """``x (N, d)`` shaped to broadcast against one input plane ``(..., R)``: ``(N, 1, …, 1, d)``."""
    return x.reshape(len(x), *(1,) * (planes.ndim - 1), x.shape[1])


def cluster_log_weights(x: np.ndarray, centres: np.ndarray, sigmas: np.ndarray) -> np.ndarray:
    """log of the Gaussian rule firing strengths (product AND): centres, sigmas ``(R, d)`` → ``(N, R)``,
    or ``(S, R, d)`` for S systems at once → ``(N, S, R)`` (the same arithmetic per system)."""
    c, s = _input_planes(centres), _input_planes(sigmas)
    xs = _against_rules(x, c)
    total = np.empty((len(x), *c.shape[1:]))
    z = np.empty_like(total)
    for k in range(x.shape[1]):   # input by input, in index order (the C export's sum), on (N, …, R) arrays
        np.subtract(xs[..., k], c[k], out=z)
        z /= s[k]
        z *= z
        if k:
            total += z
        else:
            total[...] = z
    total *= -0.5
    return total


def softmax_rows(logw: np.ndarray) -> np.ndarray:
    """w̄ from log weights ``(..., R)``, shifted by the maximum over the rules so Gaussians far from every
    centre do not underflow."""
    e = np.exp(logw - logw.max(axis=-1, keepdims=True))
    return e / e.sum(axis=-1, keepdims=True)


def linear_terms(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """p_n · [x_n, 1] row by row, summed in index order: ``x (N, d)``, ``p (N, d+1)`` → ``(N,)``."""
    return ordered_sum(x * p[:, :-1], axis=1) + p[:, -1]


def rule_outputs(x: np.ndarray, consequents: np.ndarray) -> np.ndarray:
    """Linear consequents f_r = p_r · [x, 1]: ``(N, R)`` from ``consequents (R, d+1)``, or ``(N, S, R)``
    from ``(S, R, d+1)``."""
    p = _input_planes(consequents)
    xs = _against_rules(x, p)
    total = np.multiply(xs[..., 0], p[0])
    term = np.empty_like(total)
    for k in range(1, x.shape[1]):   # input by input, in index order, as ordered_sum over the products
        np.multiply(xs[..., k], p[k], out=term)
        total += term
    total += p[-1]
    return total


# -- least squares for the consequents ------------------------------------------------------------------

def design_matrix(x: np.ndarray, wbar: np.ndarray) -> np.ndarray:
    """Dense consequent design matrix ``(N, R*(d+1))``: column r*(d+1)+j is w̄_r·[x, 1]_j."""
    xa = np.column_stack([x, np.ones(len(x))])
    return (wbar[:, :, None] * xa[:, None, :]).reshape(len(x), -1)


def lse_consequents(x: np.ndarray, y: np.ndarray, premise, fired=None, ridge: float = 1e-12) -> np.ndarray:
    """Least-squares consequents ``(R, d+1)`` of ``premise`` for data ``x (N, d)``, ``y (N,)``.

    ``fired`` = ``premise.fire(x)`` if already computed. The normal equations are
    accumulated from the premise's design matrix (sparse or in dense row chunks).
    """
    fired = premise.fire(x) if fired is None else fired
    gram, rhs = premise.normal_equations(x, fired, y)
    return solve_normal_equations(gram, rhs, ridge).reshape(premise.n_rules, -1)


# -- premises: firing strengths, design matrix, output, gradient ----------------------------------------

class GridPremise:
    """Grid partition with triangular MFs: parameters ``(d, max_m, 3)``, ``n_mfs`` per input.

    Triangles overlap only their neighbours, so a sample fires few rules (2^d at the
    genfis1 start): firing strengths are kept sparse as (row, rule, value) triplets.
    """

    def __init__(self, params: np.ndarray, n_mfs: list[int]):
        self.params, self.n_mfs = params, list(n_mfs)
        self.n_rules = math.prod(self.n_mfs)
        # rule r uses MF rule_mf[r, i] of input i (first input slowest, as grid_weights)
        self.rule_mf = np.indices(self.n_mfs).reshape(len(self.n_mfs), -1).T

    def fire(self, x: np.ndarray) -> dict:
        """Sparse firing of ``x (N, d)``: rows, rules, w (product), s (Σw per row), wbar, mus."""
        mus = grid_memberships(x, self.params, self.n_mfs)
        rows, rules, w = [], [], []
        for start in range(0, len(x), _CHUNK):
            wc = grid_weights([mu[start:start + _CHUNK] for mu in mus])
            r, k = np.nonzero(wc)
            rows.append(r + start)
            rules.append(k)
            w.append(wc[r, k])
        rows, rules, w = np.concatenate(rows), np.concatenate(rules), np.concatenate(w)
        s = np.bincount(rows, w, minlength=len(x))
        return {"rows": rows, "rules": rules, "w": w, "s": s, "wbar": w / s[rows], "mus": mus}

    def normal_equations(self, x, fired, y):
        d1 = x.shape[1] + 1
        rows, rules = fired["rows"], fired["rules"]
        xa = np.column_stack([x, np.ones(len(x))])
        vals = (fired["wbar"][:, None] * xa[rows]).ravel()
        cols = (rules[:, None] * d1 + np.arange(d1)[None, :]).ravel()
        a = scipy.sparse.csr_matrix((vals, (np.repeat(rows, d1), cols)), shape=(len(x), self.n_rules * d1))
        return (a.T @ a), a.T @ y

    def rule_values(self, x, fired, consequents):
        """f_r at the fired (row, rule) pairs."""
        rows, rules = fired["rows"], fired["rules"]
        return linear_terms(x[rows], consequents[rules])

    def output(self, x, fired, consequents) -> np.ndarray:
        return np.bincount(fired["rows"], fired["wbar"] * self.rule_values(x, fired, consequents),
                           minlength=len(x))

    def grad(self, x, fired, e, consequents) -> np.ndarray:
        """∂(Σ e²)/∂params for residuals ``e = ŷ − y``: same shape as params."""
        rows, rules, w, s = fired["rows"], fired["rules"], fired["w"], fired["s"]
        f = self.rule_values(x, fired, consequents)
        yhat = np.bincount(rows, fired["wbar"] * f, minlength=len(x))
        h = 2.0 * e[rows] / s[rows] * (f - yhat[rows])       # ∂E/∂w_r at each fired pair
        grad = np.zeros_like(self.params)
        for i, m in enumerate(self.n_mfs):
            k = self.rule_mf[rules, i]
            # ∂w_r/∂μ_i = product of the other inputs' memberships = w_r / μ_i (μ_i > 0 where fired)
            others = w / fired["mus"][i][rows, k]
            de_dmu = np.bincount(rows * m + k, h * others, minlength=len(x) * m).reshape(len(x), m)
            grad[i, :m] = np.einsum("nm,nmk->mk", de_dmu, trimf_grad(x[:, i], self.params[i, :m]))
        return grad

    def step(self, delta: np.ndarray) -> None:
        # a ≤ b ≤ c must hold for a triangle, so each MF's corners are re-sorted
        p = self.params + np.nan_to_num(delta)
        for i, m in enumerate(self.n_mfs):
            p[i, :m] = np.sort(p[i, :m], axis=1)
        self.params = p

    def copy(self) -> "GridPremise":
        return GridPremise(self.params.copy(), self.n_mfs)


class ClusterPremise:
    """One Gaussian MF per rule and input: centres and σ, each ``(R, d)``; dense firing."""

    def __init__(self, centres: np.ndarray, sigmas: np.ndarray):
        self.centres, self.sigmas = centres, sigmas
        self.n_rules = len(centres)

    def fire(self, x: np.ndarray) -> np.ndarray:
        """Normalised firing strengths ``(N, R)``."""
        return softmax_rows(cluster_log_weights(x, self.centres, self.sigmas))

    def normal_equations(self, x, wbar, y):
        k = self.n_rules * (x.shape[1] + 1)
        gram, rhs = np.zeros((k, k)), np.zeros(k)
        for start in range(0, len(x), _CHUNK):      # the dense design matrix one row chunk at a time
            a = design_matrix(x[start:start + _CHUNK], wbar[start:start + _CHUNK])
            gram += a.T @ a
            rhs += a.T @ y[start:start + _CHUNK]
        return gram, rhs

    def output(self, x, wbar, consequents) -> np.ndarray:
        return ordered_sum(wbar * rule_outputs(x, consequents), axis=-1)

    def grad(self, x, wbar, e, consequents) -> np.ndarray:
        f = rule_outputs(x, consequents)
        yhat = np.einsum("nr,nr->n", wbar, f)
        h = 2.0 * e[:, None] * wbar * (f - yhat[:, None])       # ∂E/∂log w_r
        diff = x[:, None, :] - self.centres[None]
        g_c = np.einsum("nr,nrd->rd", h, diff) / self.sigmas**2
        g_s = np.einsum("nr,nrd->rd", h, diff**2) / self.sigmas**3
        return np.stack([g_c, g_s])

    def step(self, delta: np.ndarray) -> None:
        self.centres = self.centres + delta[0]
        self.sigmas = np.maximum(self.sigmas + delta[1], 1e-6)   # σ must stay positive

    def copy(self) -> "ClusterPremise":
        return ClusterPremise(self.centres.copy(), self.sigmas.copy())


def system_predict(premise, consequents: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Output ``(N,)`` of one fuzzy system, in row chunks."""
    return np.concatenate([premise.output(x[s:s + _CHUNK], premise.fire(x[s:s + _CHUNK]), consequents)
                           for s in range(0, len(x), _CHUNK)])
