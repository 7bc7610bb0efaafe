"""Trainers for the tansig/purelin MLP: Levenberg–Marquardt (MATLAB trainlm) and
Bayesian regularisation (trainbr, Foresee–Hagan); the Adam baseline is :mod:`.train_adam`.

Thesis §4.2.2 eq. 4.4: Δx = −[μI + JᵀJ]⁻¹ Jᵀe. JᵀJ and Jᵀe are accumulated over
sample chunks (MATLAB's mem_reduc, thesis §6.3.1) so memory stays bounded at any N.

JᵀJ of a network is never formed from the (N·K × P) Jacobian itself. Backprop of
the identity gives D_l[n, k, i] = ∂y_k/∂z_l[i] per sample, and ∂y_k/∂W_l[i, j] =
D_l[n, k, i]·a_{l-1}[n, j]; so the (l, m) block of JᵀJ is
Σ_n G_n[i, p]·a_{l-1}[n, j]·a_{m-1}[n, q] with G_n = D_lᵀD_m (K summed out first).
That is one GEMM with inner dimension N per block pair: ~N·P² flops for the upper
blocks instead of 2·N·K·P² for JᵀJ by one matmul (K = outputs), i.e. ~12× fewer
for the planar net. The explicit per-sample Jacobian (:func:`network_jacobian`)
remains the reference the tests and the benchmark's floor use.

Layout: a network is ``weights = [W_1 (h1, n_in), …, W_L (n_out, h_{L-1})]`` and
``biases = [b_1 (h1,), …, b_L (n_out,)]``; the parameter vector is
[vec(W_1), b_1, vec(W_2), b_2, …] with W row-major. Residual rows are ordered
sample-major: row n·n_out + k is output k of sample n. Everything is float64.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg
from scipy.linalg.blas import dsyrk

CHUNK_SAMPLES = 2048
"""Default samples per chunk: the per-chunk work arrays are a few tens of MB for 30-wide layers."""


# -- the network --------------------------------------------------------------------------------------

def layer_sizes(n_in: int, hidden: list[int], n_out: int) -> list[int]:
    return [n_in, *hidden, n_out]


def n_params(sizes: list[int]) -> int:
    return sum(sizes[i + 1] * (sizes[i] + 1) for i in range(len(sizes) - 1))


def pack(weights: list[np.ndarray], biases: list[np.ndarray]) -> np.ndarray:
    """Parameter vector [vec(W_1), b_1, …] (W row-major)."""
    return np.concatenate([p for w, b in zip(weights, biases) for p in (w.ravel(), b)])


def unpack(theta: np.ndarray, sizes: list[int]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Inverse of :func:`pack` (views into ``theta``)."""
    weights, biases, off = [], [], 0
    for h_in, h_out in zip(sizes[:-1], sizes[1:]):
        weights.append(theta[off:off + h_out * h_in].reshape(h_out, h_in))
        off += h_out * h_in
        biases.append(theta[off:off + h_out])
        off += h_out
    return weights, biases


def forward(weights, biases, x: np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Network output ``(N, n_out)`` and the layer inputs [x, a_1, …, a_{L-1}]."""
    acts = [x]
    for w, b in zip(weights[:-1], biases[:-1]):
        acts.append(np.tanh(acts[-1] @ w.T + b))
    return acts[-1] @ weights[-1].T + biases[-1], acts


def network_jacobian(weights, biases, x: np.ndarray, out: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-sample Jacobian of the outputs w.r.t. all parameters, analytically.

    Returns ``(y (N, n_out), J (N*n_out, P))``, row n·n_out + k = ∂y[n, k]/∂θ in the
    :func:`pack` order. Backprop of the identity: D_L = I (per sample), then
    D_{l-1} = (D_l W_l) ⊙ (1 − a_{l-1}²); ∂y_k/∂W_l[i, j] = D_l[k, i]·a_{l-1}[j].
    """
    y, acts = forward(weights, biases, x)
    n, k = y.shape
    sizes = [x.shape[1]] + [w.shape[0] for w in weights]
    jac = np.empty((n * k, n_params(sizes))) if out is None else out[: n * k]
    j3 = jac.reshape(n, k, -1)
    offsets, off = [], 0
    for h_in, h_out in zip(sizes[:-1], sizes[1:]):
        offsets.append(off)
        off += h_out * (h_in + 1)
    delta = np.broadcast_to(np.eye(k), (n, k, k))       # ∂y/∂z_L
    for layer in range(len(weights) - 1, -1, -1):
        h_out, h_in = weights[layer].shape
        o = offsets[layer]
        a = acts[layer]
        np.multiply(delta[:, :, :, None], a[:, None, None, :],
                    out=j3[:, :, o:o + h_out * h_in].reshape(n, k, h_out, h_in))
        j3[:, :, o + h_out * h_in:o + h_out * (h_in + 1)] = delta
        if layer:
            delta = (delta @ weights[layer]) * (1.0 - a * a)[:, None, :]
    return y, jac


def nguyen_widrow(sizes: list[int], rng: np.random.Generator) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """MATLAB initnw for tansig layers on inputs in [−1, 1]; purelin output layer rands.

    Hidden layer with S neurons and R inputs: rows of W are random directions of
    magnitude 0.7·S^(1/R), biases spread over [−mag, mag] by sign(W[:, 0]), both scaled by 2
    to tansig's active input range [−2, 2]. The linear output layer gets uniform [−1, 1].
    """
    weights, biases = [], []
    for li, (r, s) in enumerate(zip(sizes[:-1], sizes[1:])):
        if li == len(sizes) - 2:
            weights.append(rng.uniform(-1.0, 1.0, (s, r)))
            biases.append(rng.uniform(-1.0, 1.0, s))
            continue
        mag = 0.7 * s ** (1.0 / r)
        direction = rng.uniform(-1.0, 1.0, (s, r))
        direction /= np.linalg.norm(direction, axis=1, keepdims=True)
        w = mag * direction
        b = mag * np.linspace(-1.0, 1.0, s) * np.sign(w[:, 0]) if s > 1 else np.zeros(1)
        weights.append(2.0 * w)
        biases.append(2.0 * b)
    return weights, biases


# -- chunked Gauss–Newton terms ------------------------------------------------------------------------

def accumulate_gauss_newton(chunk_terms, n_samples: int, chunk_samples: int, n_par: int):
    """Sum JᵀJ, Jᵀr and rᵀr over sample chunks of an explicit Jacobian.

    ``chunk_terms(slice) -> (J (rows, P), r (rows,))``. Returns ``(jtj (P, P), jtr (P,), sse)``;
    ``jtj`` is Fortran-ordered with only its upper triangle filled (BLAS dsyrk), the
    triangle :func:`solve_damped` reads.
    """
    jtj = np.zeros((n_par, n_par), order="F")
    jtr = np.zeros(n_par)
    sse = 0.0
    for lo in range(0, n_samples, chunk_samples):
        jac, r = chunk_terms(slice(lo, min(lo + chunk_samples, n_samples)))
        # jac.T is F-contiguous (P, rows): dsyrk(trans=0) gives (jac.T)(jac.T)ᵀ = JᵀJ, no copy
        jtj = dsyrk(1.0, jac.T, beta=1.0, c=jtj, trans=0, lower=0, overwrite_c=1)
        jtr += jac.T @ r
        sse += float(r @ r)
    return jtj, jtr, sse


def _extended_order(sizes: list[int]) -> np.ndarray:
    """Pack index of each parameter in "extended" order: per layer, row i of [W_l | b_l]."""
    perm, off = [], 0
    for h_in, h_out in zip(sizes[:-1], sizes[1:]):
        i, j = np.divmod(np.arange(h_out * (h_in + 1)), h_in + 1)
        perm.append(np.where(j < h_in, off + i * h_in + j, off + h_out * h_in + i))
        off += h_out * (h_in + 1)
    return np.concatenate(perm)


def network_gauss_newton(weights, biases, x: np.ndarray, t: np.ndarray, chunk_samples: int,
                         output_map: np.ndarray | None = None):
    """JᵀJ, Jᵀr and rᵀr of r = net(x) − t without forming J (module docstring).

    ``x (N, n_in)``, ``t (N, K)``; ``output_map (N, K', K)``, if given, makes sample n's
    residual L_n(net(x_n) − t_n): the error is measured in the metric L_nᵀL_n (backprop is
    seeded with D_L = L_n instead of I). Returns ``(jtj (P, P) F-ordered, upper blocks filled;
    jtr (P,); sse)`` in :func:`pack` order, equal to :func:`accumulate_gauss_newton` on
    :func:`network_jacobian` up to rounding.

    Two structures cut the work: a diagonal block's G_n = D_lᵀD_l and a_{l-1}a_{l-1}ᵀ are both
    symmetric, so only their upper triangles enter the GEMM (about a quarter of the flops), and
    the linear output layer has D_L = I, so its diagonal block is I_K ⊗ Σ_n a aᵀ and its
    off-diagonal blocks need no D_lᵀD_L product.
    """
    sizes = [x.shape[1]] + [w.shape[0] for w in weights]
    n_layers = len(weights)
    out = n_layers - 1
    # with an output map the output layer's D_L is no longer I: it takes the general branches
    identity_out = out if output_map is None else -1
    ext_sizes = [h_out * (h_in + 1) for h_in, h_out in zip(sizes[:-1], sizes[1:])]
    offsets = np.concatenate([[0], np.cumsum(ext_sizes)])
    hidden_pairs = [np.triu_indices(sizes[l + 1]) for l in range(n_layers)]   # (i <= p) of G_n
    input_pairs = [np.triu_indices(sizes[l] + 1) for l in range(n_layers)]    # (j <= q) of a aᵀ
    sums: dict[tuple[int, int], np.ndarray] = {}
    jtr = np.zeros(int(offsets[-1]))
    sse = 0.0
    for lo in range(0, len(x), chunk_samples):
        xs, ts = x[lo:lo + chunk_samples], t[lo:lo + chunk_samples]
        y, acts = forward(weights, biases, xs)
        r = y - ts
        n, k = y.shape
        deltas: list[np.ndarray | None] = [None] * n_layers          # D_l = ∂(L y)/∂z_l (n, K', h_l)
        if output_map is not None:
            chunk_map = output_map[lo:lo + chunk_samples]
            r = np.einsum("nik,nk->ni", chunk_map, r)
            deltas[out] = chunk_map
        sse += float(np.sum(r * r))
        ext = [np.hstack([a, np.ones((n, 1))]) for a in acts]      # layer inputs with the bias "1"
        if out:
            w_out = weights[out][None] if output_map is None else chunk_map @ weights[out]
            d = w_out * (1.0 - acts[out] ** 2)[:, None, :]
            for layer in range(out - 1, -1, -1):
                deltas[layer] = d
                if layer:
                    d = (d @ weights[layer]) * (1.0 - acts[layer] ** 2)[:, None, :]
        for l in range(n_layers):
            g_r = r if l == identity_out else np.einsum("nk,nki->ni", r, deltas[l])
            jtr[offsets[l]:offsets[l + 1]] += (g_r.T @ ext[l]).ravel()
            for m in range(l, n_layers):
                if l == m == identity_out:
                    prod = ext[l].T @ ext[l]
                elif l == m:
                    (i, p), (j, q) = hidden_pairs[l], input_pairs[l]
                    g = (deltas[l].transpose(0, 2, 1) @ deltas[l])[:, i, p]
                    prod = g.T @ (ext[l][:, j] * ext[l][:, q])
                else:
                    g = deltas[l].transpose(0, 2, 1) if m == identity_out else deltas[l].transpose(0, 2, 1) @ deltas[m]
                    a = (ext[l][:, :, None] * ext[m][:, None, :]).reshape(n, -1)
                    prod = g.reshape(n, -1).T @ a
                if (l, m) in sums:
                    sums[(l, m)] += prod
                else:
                    sums[(l, m)] = prod
    p_total = int(offsets[-1])
    jtj = np.zeros((p_total, p_total))
    for (l, m), prod in sums.items():
        h_l, e_l, h_m, e_m = sizes[l + 1], sizes[l] + 1, sizes[m + 1], sizes[m] + 1
        if l == m == identity_out:
            block = np.kron(np.eye(h_l), prod)
        elif l == m:
            # K[(i, j), (p, q)] = G[i, p]·A[j, q] from the (i <= p, j <= q) sums
            g_index, a_index = _pair_index(h_l), _pair_index(e_l)
            block = prod[g_index[:, None, :, None], a_index[None, :, None, :]].reshape(h_l * e_l, h_l * e_l)
        else:
            block = prod.reshape(h_l, h_m, e_l, e_m).transpose(0, 2, 1, 3).reshape(h_l * e_l, h_m * e_m)
        jtj[offsets[l]:offsets[l + 1], offsets[m]:offsets[m + 1]] = block
    inv = np.argsort(_extended_order(sizes))
    return np.asfortranarray(jtj[np.ix_(inv, inv)]), jtr[inv], sse


def _pair_index(size: int) -> np.ndarray:
    """``(size, size)``: the position of (min(i, j), max(i, j)) in ``np.triu_indices(size)`` order."""
    i, j = np.triu_indices(size)
    index = np.empty((size, size), dtype=np.intp)
    index[i, j] = index[j, i] = np.arange(len(i))
    return index


def symmetric_from_upper(a: np.ndarray) -> np.ndarray:
    """Full symmetric matrix from an upper-triangle-filled one."""
    return np.triu(a) + np.triu(a, 1).T


def solve_damped(jtj: np.ndarray, rhs: np.ndarray, shift: float) -> np.ndarray | None:
    """Solve (JᵀJ + shift·I) x = rhs by Cholesky on the upper triangle; None if not positive definite."""
    a = np.array(jtj, order="F", copy=True)
    a.flat[:: len(a) + 1] += shift
    try:
        factor = scipy.linalg.cho_factor(a, lower=False, overwrite_a=True, check_finite=False)
    except np.linalg.LinAlgError:
        return None
    x = scipy.linalg.cho_solve(factor, rhs, check_finite=False)
    return x if np.isfinite(x).all() else None


def trace_inverse(jtj: np.ndarray, shift: float) -> float:
    """tr((JᵀJ + shift·I)⁻¹) from the Cholesky factor (upper triangle input)."""
    a = np.array(jtj, order="F", copy=True)
    a.flat[:: len(a) + 1] += shift
    u = scipy.linalg.cholesky(a, lower=False, overwrite_a=True, check_finite=False)
    u_inv = scipy.linalg.solve_triangular(u, np.eye(len(a)), lower=False, check_finite=False)
    return float(np.sum(u_inv * u_inv))


# -- problems: what LM minimises -------------------------------------------------------------------------

class NetworkProblem:
    """Sum of squared errors of a tansig/purelin network on ``x (N, n_in)``, ``t (N, n_out)``.

    ``chunk_rows``: residual rows (samples × outputs) per chunk; None = CHUNK_SAMPLES samples.
    """

    def __init__(self, sizes: list[int], x: np.ndarray, t: np.ndarray, chunk_rows: int | None = None,
                 output_map: np.ndarray | None = None):
        self.sizes, self.x, self.t, self.output_map = sizes, x, t, output_map
        self.n_par = n_params(sizes)
        self.n_errors = t.size
        self.chunk_samples = CHUNK_SAMPLES if chunk_rows is None else max(1, chunk_rows // t.shape[1])

    def terms(self, theta):
        """(JᵀJ upper blocks, Jᵀr, SSE) at ``theta``."""
        return network_gauss_newton(*unpack(theta, self.sizes), self.x, self.t, self.chunk_samples,
                                    self.output_map)

    def sse(self, theta) -> float:
        return sse_of(theta, self.sizes, self.x, self.t, self.output_map)


def sse_of(theta, sizes, x, t, output_map: np.ndarray | None = None) -> float:
    """Σ_n ‖L_n(net(x_n) − t_n)‖² (L_n = I without ``output_map (N, K', K)``)."""
    w, b = unpack(theta, sizes)
    r = forward(w, b, x)[0] - t
    if output_map is not None:
        r = np.einsum("nik,nk->ni", output_map, r)
    return float(np.sum(r * r))


# -- Levenberg–Marquardt and Bayesian regularisation ---------------------------------------------------

@dataclass
class LMOptions:
    """trainlm / trainbr parameters (MATLAB names and defaults)."""

    epochs: int = 1000
    goal: float = 0.0
    min_grad: float = 1e-7
    mu: float = 1e-3
    mu_dec: float = 0.1
    mu_inc: float = 10.0
    mu_max: float = 1e10
    max_fail: int = 6
    max_time: float = math.inf
    bayes: bool = False
    clock: Callable[[], float] = time.perf_counter   # for max_time and the "time" metric


@dataclass
class LMResult:
    theta: np.ndarray
    epochs: int
    stop_reason: str
    best_epoch: int
    train_mse: float
    val_mse: float | None
    gamma: float | None = None
    history: list = field(default_factory=list)


def _stop_reason(opts: LMOptions, epoch: int, mse: float, grad: np.ndarray, elapsed: float) -> str | None:
    """Why training stops before this epoch's step (trainlm's order of checks), or None."""
    if epoch >= opts.epochs:
        return "epochs"
    if mse <= opts.goal:
        return "goal"
    if float(np.linalg.norm(grad)) < opts.min_grad:
        return "min_grad"
    if elapsed >= opts.max_time:
        return "max_time"
    return None


def _damped_step(problem, opts: LMOptions, theta: np.ndarray, sse: float, jtj: np.ndarray, rhs: np.ndarray,
                 mu: float, alpha: float, score) -> tuple[np.ndarray, float, float, bool]:
    """One LM step: raise μ until (JᵀJ + (μ+α)I)Δθ = rhs lowers ``score`` or μ passes μ_max.
    Returns (θ, its SSE, the next μ, whether a step was accepted)."""
    perf = score(sse, theta)
    while mu <= opts.mu_max:
        step = solve_damped(jtj, rhs, mu + alpha)
        if step is not None:
            trial = theta + step
            trial_sse = problem.sse(trial)
            if score(trial_sse, trial) < perf:
                return trial, trial_sse, max(mu * opts.mu_dec, 1e-20), True
        mu *= opts.mu_inc
    return theta, sse, mu, False


def levenberg_marquardt(theta0: np.ndarray, problem, opts: LMOptions, *, val_sse=None,
                        n_val: int = 0, callback=None, on_best=None) -> LMResult:
    """Minimise the problem's SSE (or βE_D + αE_W when ``opts.bayes``) from ``theta0``.

    trainlm (thesis §4.2.2 eq. 4.4): try Δθ = −(JᵀJ + μI)⁻¹Jᵀr; accepted if the
    performance drops (then μ ← μ·μ_dec), else μ ← μ·μ_inc and retry until μ > μ_max.
    Stops on epochs, goal (train MSE), min_grad (‖2Jᵀr‖), μ > μ_max, max_time, or
    ``max_fail`` consecutive validation-error rises; returns the best-validation
    parameters when ``val_sse`` (θ → validation SSE over ``n_val`` errors) is given.
    ``on_best(epoch, θ)`` sees each new best-validation θ (checkpointing).

    trainbr (Foresee & Hagan 1997): performance F = βE_D + αE_W, step
    −(βJᵀJ + (α+μ)I)⁻¹(βJᵀr + αθ); after each accepted step γ = P − α·tr((βJᵀJ + αI)⁻¹),
    α = γ/(2E_W), β = (n − γ)/(2E_D), with α = 0, β = 1 initially. ``gamma`` in the
    result is the effective number of parameters.
    """
    theta = theta0.astype(np.float64, copy=True)
    n, p = problem.n_errors, len(theta)
    mu = opts.mu
    alpha, beta, gamma = 0.0, 1.0, (float(p) if opts.bayes else None)
    start = opts.clock()
    best = (math.inf, theta.copy(), 0)
    fails, epoch = 0, 0
    history = []

    def score(sse, th):
        return beta * sse + alpha * float(th @ th) if opts.bayes else sse

    jtj, jtr, sse = problem.terms(theta)
    vmse = val_sse(theta) / n_val if val_sse else None
    if vmse is not None:
        best = (vmse, theta.copy(), 0)
        if on_best:
            on_best(0, theta)
    while True:
        reason = _stop_reason(opts, epoch, sse / n, 2.0 * (beta * jtr + alpha * theta), opts.clock() - start)
        if reason:
            break
        theta, sse, mu, accepted = _damped_step(problem, opts, theta, sse, beta * jtj if opts.bayes else jtj,
                                                -(beta * jtr + alpha * theta), mu, alpha, score)
        if not accepted:
            reason = "mu_max"
            break
        epoch += 1
        jtj, jtr, sse = problem.terms(theta)
        if opts.bayes:
            ew = float(theta @ theta)
            gamma = p - alpha * trace_inverse(beta * jtj, alpha) if alpha > 0 else float(p)
            alpha = gamma / (2.0 * ew) if ew > 0 else 1.0
            # n − γ > 0 unless the data are fewer than the parameters; keep β positive then
            beta = max(n - gamma, 1.0) / (2.0 * sse) if sse > 0 else 1.0
        metrics = {"epoch": epoch, "train_mse": sse / n, "mu": mu, "time": opts.clock() - start}
        if opts.bayes:
            metrics.update(gamma=gamma, alpha=alpha, beta=beta)
        if val_sse:
            vmse = val_sse(theta) / n_val
            metrics["val_mse"] = vmse
            if vmse < best[0]:
                best, fails = (vmse, theta.copy(), epoch), 0
                if on_best:
                    on_best(epoch, theta)
            elif vmse > best[0]:
                fails += 1
        history.append(metrics)
        if callback:
            callback(epoch, metrics)
        if val_sse and fails >= opts.max_fail:
            reason = "max_fail"
            break
    if val_sse:
        theta, best_epoch, vmse = best[1], best[2], best[0]
        train_mse = problem.sse(theta) / n
    else:
        best_epoch, train_mse = epoch, sse / n
    return LMResult(theta, epoch, reason, best_epoch, train_mse, vmse, gamma, history)
