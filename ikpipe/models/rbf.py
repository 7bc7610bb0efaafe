"""Family ``rbf``: Gaussian radial-basis networks, exact (newrbe) or incremental (newrb).

Thesis §4.2.3 (RBF: a Gaussian hidden layer on distances to centres, a linear
output layer, a spread constant), §6.3.2 (newrbe with spread 1.0 on 5,000 samples
gave 5,002 neurons and the largest planar error, 0.070 m; newrb gave nearly
5,000 neurons with poor performance) and Appendix C.

Hidden neuron j with centre c_j answers a_j(x) = exp(−(b·‖x − c_j‖)²) with
b = 0.8326/spread (:mod:`.kernels`). The output is y(x) = Σ_j a_j(x)·W[j, :] + bias.

Designs (hyper-parameter ``design``):

- ``exact`` (newrbe): a centre on every training sample and the linear layer
  solved exactly on the training set. The (Q+1)×Q system [A; 1ᵀ]ᵀ[W; bias] = Y
  has one degree of freedom more than equations; we fix it with 1ᵀW = 0 (the
  usual side condition of kernel interpolation), which makes the solution unique
  and lets one Cholesky factor of the Q×Q Gaussian matrix A (positive definite
  for distinct samples) do all the work in place: Q = 10,002 needs one 800 MB
  matrix. The reciprocal condition number of A is estimated from the factor
  (LAPACK dpocon); above ``max_condition`` the weights would be dominated by
  rounding, and the fit raises :class:`IllConditionedError` instead of returning
  them. ``regularization`` λ > 0 solves (A + λI) instead (no longer exact).
- ``incremental`` (newrb): orthogonal least squares (Chen, Cowan & Grant 1991,
  as newrb's designrb). Centres are picked one at a time among the training
  samples, each the candidate whose component orthogonal to the chosen ones
  (and to the bias column) reduces newrb's error measure most; the training SSE
  after each pick is tracked exactly, and picking stops at ``goal`` (SSE) or
  ``max_neurons``. Unlike newrb the bias column is part of the orthogonal basis
  from the start, so every tracked SSE is that of the least-squares fit with bias.

Input scaling, unnormalised outputs and the spread search are shared with ``grnn``
(:class:`.kernels.KernelModel`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from scipy.linalg import lapack, solve_triangular

from ..settings import NonNegative, Positive
from .base import register_family
from .hyper import PositiveInt
from .kernels import B_FACTOR, IllConditionedError, KernelHyper, KernelModel, gaussian, kernel_b, mse, row_blocks

DESIGNS = ("exact", "incremental")


# -- kernel ----------------------------------------------------------------------------------------

def kernel_matrix(x: np.ndarray, b: float) -> np.ndarray:
    """Gaussian matrix A[i, j] = exp(−b²‖x_i − x_j‖²) ``(Q, Q)``, filled block by block (no Q² temporaries)."""
    a = np.empty((len(x), len(x)))
    for rows in row_blocks(len(x), len(x)):
        a[rows] = gaussian(x[rows], x, b)
    return a


def rbf_predict(x: np.ndarray, centres: np.ndarray, weights: np.ndarray, bias: np.ndarray,
                b: float) -> np.ndarray:
    """RBF network output ``(M, n_out)``: Σ_j exp(−b²‖x − c_j‖²)·weights[j] + bias.

    ``x (M, d)``, ``centres (S, d)``, ``weights (S, n_out)``, ``bias (n_out,)``.
    Evaluated in row blocks, so memory stays bounded for any M.
    """
    out = np.empty((len(x), weights.shape[1]))
    for rows in row_blocks(len(x), len(centres)):
        out[rows] = gaussian(x[rows], centres, b) @ weights + bias
    return out


# -- exact design (newrbe) ---------------------------------------------------------------------------

def exact_design(x: np.ndarray, y: np.ndarray, b: float, *, regularization: float = 0.0,
                 max_condition: float = 1e12) -> tuple[np.ndarray, np.ndarray, dict]:
    """newrbe: weights ``(Q, n_out)`` and bias ``(n_out,)`` interpolating ``y (Q, n_out)`` at ``x (Q, d)``.

    Solves (A + λI)W + 1·biasᵀ = Y with 1ᵀW = 0 through one in-place Cholesky
    factor of A + λI (peak memory one Q×Q float64 matrix): W = Z − z₁biasᵀ with
    Z = (A + λI)⁻¹Y, z₁ = (A + λI)⁻¹1, bias = 1ᵀZ / 1ᵀz₁. Raises
    :class:`IllConditionedError` when the matrix is not numerically positive
    definite or its estimated 1-norm condition number exceeds ``max_condition``.
    Returns (weights, bias, info) with info["condition"] the estimate (four significant digits).
    """
    q = len(x)
    a = kernel_matrix(x, b)
    if regularization:
        a[np.diag_indices(q)] += regularization
    anorm = float(a.sum(axis=0).max())   # 1-norm: every entry is positive
    # A is symmetric, so its C-ordered buffer is the Fortran-ordered A.T = A: LAPACK works in place.
    factor, info = lapack.dpotrf(a.T, lower=0, clean=0, overwrite_a=1)
    del a
    spread = B_FACTOR / b
    advice = ("use a smaller spread, spread_search: true, regularization > 0, or design: incremental")
    if info > 0:
        raise IllConditionedError(
            f"rbf exact design: the {q}x{q} Gaussian matrix for spread {spread:g} is numerically singular "
            f"(Cholesky failed at row {info}; duplicate samples or a spread too wide for their spacing); {advice}")
    rcond, info = lapack.dpocon(factor, anorm, uplo="U")
    condition = math.inf if rcond == 0 else 1.0 / rcond
    if not condition <= max_condition:
        raise IllConditionedError(
            f"rbf exact design: the {q}x{q} Gaussian matrix for spread {spread:g} has condition number "
            f"~{condition:.2g} > max_condition {max_condition:g}, so its weights would be mostly rounding "
            f"error; {advice}")
    rhs = np.asfortranarray(np.column_stack([y, np.ones(q)]))
    sol, info = lapack.dpotrs(factor, rhs, lower=0, overwrite_b=1)
    if info != 0:   # only on invalid arguments, i.e. a bug
        raise RuntimeError(f"dpotrs failed with info {info}")
    z, z1 = sol[:, :-1], sol[:, -1]
    bias = z.sum(axis=0) / z1.sum()
    weights = np.ascontiguousarray(z - z1[:, None] * bias[None, :])
    # dpocon's estimate (good to a small factor) moved in its last bit between runs on two BLAS threads;
    # four digits keep model.json the same bytes for the same inputs
    return weights, bias, {"condition": float(f"{condition:.4g}")}


# -- incremental design (newrb, orthogonal least squares) -------------------------------------------

def ols_design(x: np.ndarray, y: np.ndarray, b: float, *, goal: float = 0.0, max_neurons: int = 1000,
               callback: Callable[[int, dict], None] | None = None, report_every: int = 25,
               tol: float = 1e-10) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]:
    """newrb by orthogonal least squares on ``x (Q, d)``, ``y (Q, n_out)``.

    Returns (centre indices ``(S,)`` into x in pick order, weights ``(S, n_out)``,
    bias ``(n_out,)``, SSE history) where history[k] is the training sum of
    squared errors of the least-squares fit with bias and the first k centres
    (history[0]: bias only). Picks stop when history[-1] <= ``goal``, at
    ``max_neurons``, or when no candidate has a component orthogonal to the
    chosen ones above ``tol`` (relative squared norm).

    The candidate matrix P[i, j] = a_j(x_i) is the symmetric Gaussian matrix and
    is never modified; per pick one product P·u (u the new orthonormal basis
    vector) updates each candidate's orthogonal squared norm and its
    correlation with the residual, as classical OLS with re-orthogonalised
    Gram–Schmidt. Cost per pick O(Q²) time, memory one Q×Q matrix plus the S×Q basis.
    """
    q = len(x)
    max_neurons = min(max_neurons, q)
    p = kernel_matrix(x, b)
    basis = np.empty((max_neurons + 1, q))    # orthonormal vectors as rows: basis[:k] is contiguous
    r = np.zeros((max_neurons + 1, max_neurons + 1))
    basis[0] = 1.0 / math.sqrt(q)             # the bias column, normalised
    r[0, 0] = math.sqrt(q)
    resid = y - y.mean(axis=0)                # target minus its projection on the bias column
    g = p @ basis[0]
    norms0 = np.einsum("ij,ij->j", p, p)      # ‖p_j‖² (P symmetric: columns are rows)
    norms = norms0 - g * g                    # ‖p_j⊥‖² after removing the bias direction
    corr = p @ resid                          # p_jᵀ·resid = p_j⊥ᵀ·resid (resid ⟂ basis)
    # newrb's error measure divides by each output's energy; outputs that are constant carry none.
    energy = np.maximum(np.einsum("ij,ij->j", resid, resid), np.finfo(float).tiny)
    alive = norms > tol * norms0
    history = [float(np.einsum("ij,ij->", resid, resid))]
    picks: list[int] = []
    while len(picks) < max_neurons and history[-1] > goal and alive.any():
        score = np.where(alive, (corr * corr / energy).sum(axis=1) / np.where(alive, norms, 1.0), -np.inf)
        j = int(np.argmax(score))
        k = len(picks) + 1
        col = p[j]
        coef = basis[:k] @ col
        v = col - coef @ basis[:k]
        again = basis[:k] @ v                 # second Gram–Schmidt pass keeps the basis orthonormal
        v -= again @ basis[:k]
        coef += again
        length = float(np.linalg.norm(v))
        if length * length <= tol * norms0[j]:
            alive[j] = False                  # rounding made it dependent after all
            continue
        u = v / length
        basis[k], r[:k, k], r[k, k] = u, coef, length
        picks.append(j)
        alive[j] = False
        g = p @ u
        norms -= g * g
        alive &= norms > tol * norms0
        proj = u @ resid
        resid -= np.outer(u, proj)
        corr -= np.outer(g, proj)
        history.append(float(np.einsum("ij,ij->", resid, resid)))
        if callback is not None and (k % report_every == 0 or len(picks) == max_neurons):
            callback(k, {"neurons": k, "sse": history[-1]})
    del p
    s = len(picks) + 1
    theta = solve_triangular(r[:s, :s], basis[:s] @ y)   # [bias; weights] of the selected columns
    # C order: the memory layout of a matmul operand changes its rounding, and a loaded model is C-ordered.
    return np.asarray(picks, dtype=np.int64), np.ascontiguousarray(theta[1:]), theta[0].copy(), history


# -- the model family ----------------------------------------------------------------------------------

class RBFHyper(KernelHyper):
    """The RBF's hyper-parameters (:class:`RBF`)."""

    design: Literal[DESIGNS] = "exact"
    regularization: NonNegative = 0.0
    max_condition: Positive = 1e12
    goal: NonNegative = 0.0
    max_neurons: PositiveInt = 1000


@register_family
class RBF(KernelModel):
    """Gaussian RBF network q ↦ J† (thesis §4.2.3, §6.3.2; module docstring for the designs).

    Hyper-parameters: ``design`` exact | incremental; ``spread`` (thesis 1.0);
    ``spread_search`` / ``spread_grid`` / ``spread_metric`` mse | median_abs (pick the
    spread with the lowest validation error); ``spread_unit`` input | spacing (spreads in input
    units or in the inputs' median nearest-neighbour distance); ``input_scaling`` none | minmax; exact: ``regularization`` λ (0 = exact
    interpolation), ``max_condition``; incremental: ``goal`` (training SSE, J†
    units), ``max_neurons``. Learned state per group: ``centres (S, n_in)``,
    ``weights (S, n_out)``, ``bias (n_out,)``, ``b`` (= 0.8326/spread), ``spread``.
    """

    family = "rbf"
    Hyper = RBFHyper

    memory_advice = "sample fewer configurations (both rbf designs hold the n x n Gaussian matrix)"

    def fit_memory_bytes(self, robot, n_train: int) -> int:
        """The n_train x n_train Gaussian matrix (incremental: plus its basis of up to max_neurons)."""
        s = min(int(self.hyper.max_neurons), n_train) + 1
        return 8 * (n_train * n_train if self.hyper.design == "exact" else n_train * n_train + s * n_train + s * s)

    def _fit_core(self, x, y, *, val, callback, seed, group):
        h = self.hyper
        info: dict = {}

        def fit(spread: float) -> dict:
            b = kernel_b(spread)
            if h.design == "exact":
                weights, bias, extra = exact_design(x, y, b, regularization=float(h.regularization),
                                                    max_condition=float(h.max_condition))
                centres = x.copy()
                info_s = {"condition": extra["condition"], "stop_reason": "exact"}
            else:
                picks, weights, bias, history = ols_design(x, y, b, goal=float(h.goal),
                                                           max_neurons=int(h.max_neurons), callback=callback)
                centres = x[picks]
                reason = ("goal" if history[-1] <= h.goal else
                          "max_neurons" if len(picks) == min(int(h.max_neurons), len(x)) else
                          "no independent candidate left")
                info_s = {"sse_history": history, "epochs": len(picks), "stop_reason": reason}
            return {"centres": centres, "weights": weights, "bias": bias, "b": b, "spread": spread, "_info": info_s}

        spreads = self._spreads(x, val, info)
        if len(spreads) == 1:
            state = fit(spreads[0])
        else:
            spread, state, table = self._search(
                spreads, fit, lambda s, xv: rbf_predict(xv, s["centres"], s["weights"], s["bias"], s["b"]), val)
            info["spread_search"] = table
        info.update(state.pop("_info"))
        info["spread"], info["neurons"] = state["spread"], len(state["centres"])
        train = rbf_predict(x, state["centres"], state["weights"], state["bias"], state["b"])
        info["train_sse"], info["train_max_abs_error"] = float(((train - y) ** 2).sum()), float(abs(train - y).max())
        if val is not None:
            info["val_mse"] = mse(rbf_predict(val[0], state["centres"], state["weights"], state["bias"], state["b"]),
                                  val[1])
        if callback is not None:
            callback(info["neurons"], {k: v for k, v in info.items() if isinstance(v, (int, float))})
        return state, info

    def _array_shapes(self, state, group, n_in, n_out):
        count = (np.shape(state["centres"]) or (0,))[0]
        return {**super()._array_shapes(state, group, n_in, n_out), "centres": (count, n_in),
                "weights": (count, n_out), "bias": (n_out,)}

    def _predict_core(self, state, x):
        return rbf_predict(x, state["centres"], state["weights"], state["bias"], float(state["b"]))

