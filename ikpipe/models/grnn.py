"""Family ``grnn``: generalized regression neural network (MATLAB newgrnn).

Thesis §4.2.4 (a radial-basis layer, then a summation layer of weighted and
un-weighted sums and a division neuron), §6.3.2 (newgrnn on 10,002 samples,
spread 0.2, planar maximum position error 0.020 m) and Appendix D.

With one pattern neuron per training sample (c_j, t_j),
a_j(x) = exp(−(b·‖x − c_j‖)²), b = √(ln 2)/spread = 0.8326/spread, and the
output is the Nadaraya–Watson estimate y(x) = Σ_j a_j t_j / Σ_j a_j. Far from
every sample (relative to the spread) all a_j underflow and MATLAB returns
0/0 = NaN; here, when Σ_j a_j is below the smallest normal float64 (every weight
zero or subnormal, so the ratio has lost its precision), the output is the
target of the nearest training sample — the limit of the estimate as the spread
shrinks — and :meth:`GRNN.count_fallbacks` counts such queries.

Inputs and outputs are treated as in ``rbf`` (shared :class:`.kernels.KernelModel`):
raw features by default, no output normalisation (the weights sum to one, so an
affine output map commutes with the estimate); ``spread_search`` picks the
spread from ``spread_grid`` by the validation-split MSE or (``spread_metric:
median_abs``) median absolute error.
"""

from __future__ import annotations

import numpy as np

from ..settings import Positive
from .base import register_family
from .kernels import KernelHyper, KernelModel, kernel_b, mse, row_blocks, sq_distances

TINY = np.finfo(np.float64).tiny


def grnn_predict(x: np.ndarray, centres: np.ndarray, targets: np.ndarray, b: float) -> tuple[np.ndarray, int]:
    """GRNN output ``(M, n_out)`` and the number of underflow fallbacks.

    ``x (M, d)``, ``centres (Q, d)``, ``targets (Q, n_out)``. Rows whose weight sum
    Σ_j exp(−b²‖x − c_j‖²) is below the smallest normal float64 get the target of
    the nearest centre (first one on ties). Evaluated in row blocks (bounded memory).
    """
    out = np.empty((len(x), targets.shape[1]))
    fallbacks = 0
    for rows in row_blocks(len(x), len(centres)):
        d2 = sq_distances(x[rows], centres)
        a = np.exp(-(b * b) * d2)
        total = a.sum(axis=1)
        low = total < TINY
        total[low] = 1.0
        out[rows] = (a @ targets) / total[:, None]
        if low.any():
            out[rows][low] = targets[np.argmin(d2[low], axis=1)]
            fallbacks += int(low.sum())
    return out, fallbacks


class GRNNHyper(KernelHyper):
    """The GRNN's hyper-parameters: the kernel families' (:class:`~.kernels.KernelHyper`), spread 0.2."""

    spread: Positive = 0.2


@register_family
class GRNN(KernelModel):
    """Generalized regression network q ↦ J† (thesis §4.2.4, §6.3.2).

    Hyper-parameters: ``spread`` (default 0.2 as the thesis), ``spread_search`` /
    ``spread_grid`` / ``spread_metric`` / ``spread_unit`` (as rbf), ``input_scaling`` none | minmax. Learned state per group:
    ``centres (Q, n_in)`` (the training inputs), ``targets (Q, n_out)``, ``b``, ``spread``.
    The validation split's fallbacks are ``fit_info_[g]["val_fallbacks"]`` (the training
    samples never fall back: each is a centre at distance 0); :meth:`count_fallbacks`
    counts them for any queries.
    """

    family = "grnn"
    Hyper = GRNNHyper

    def _fit_core(self, x, y, *, val, callback, seed, group):
        def fit(spread: float) -> dict:
            return {"centres": x.copy(), "targets": y.copy(), "b": kernel_b(spread), "spread": spread}

        info: dict = {}
        spreads = self._spreads(x, val, info)
        if len(spreads) == 1:
            state = fit(spreads[0])
        else:
            _, state, info["spread_search"] = self._search(
                spreads, fit, lambda s, xv: grnn_predict(xv, s["centres"], s["targets"], s["b"])[0], val)
        info["spread"], info["neurons"] = state["spread"], len(x)
        if val is not None:
            pred, info["val_fallbacks"] = grnn_predict(val[0], state["centres"], state["targets"], state["b"])
            info["val_mse"] = mse(pred, val[1])
        if callback is not None:
            callback(len(x), {k: v for k, v in info.items() if isinstance(v, (int, float))})
        return state, info

    def _array_shapes(self, state, group, n_in, n_out):
        count = (np.shape(state["centres"]) or (0,))[0]
        return {**super()._array_shapes(state, group, n_in, n_out), "centres": (count, n_in),
                "targets": (count, n_out)}

    def _predict_core(self, state, x):
        return grnn_predict(x, state["centres"], state["targets"], float(state["b"]))[0]

    def count_fallbacks(self, q) -> int:
        """How many (configuration, group) pairs of ``q (N, dof)`` :meth:`predict` answers by
        the nearest-sample fallback."""
        return sum(grnn_predict(x, sub["centres"], sub["targets"], float(sub["b"]))[1]
                   for sub, x in self.normalised_inputs(q))
