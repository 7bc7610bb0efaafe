"""ANFIS: first-order Sugeno fuzzy systems trained by Jang's hybrid learning (thesis §4.1.2, §5.2.1, §6.2.1).

ANFIS has a single output (thesis §4.1.2), so the family trains one fuzzy inference
system per J† element (six for the planar arm, Table 6-1). Each system maps the
normalised regressor input ``x (N, d)`` (``mapminmax`` to [−1, 1], see preprocessing.py) to one
normalised J† element:

- premise, ``partition="grid"`` (thesis, MATLAB ``genfis1``): ``n_mfs`` triangular
  membership functions per input (Table 6-1: 9-9-9), evenly spaced over the training
  range, each ``[c − Δ, c, c + Δ]`` with Δ the centre spacing; one rule per
  combination (∏ n_mfs rules). A grid of 9⁶ rules is too many for six inputs, so
- premise, ``partition="cluster"`` (MATLAB ``genfis3``): ``n_rules`` rules from fuzzy
  c-means clustering (scikit-fuzzy ``cmeans``) of the joint input/output data, one
  Gaussian membership function per rule and input, centred on the cluster centre with
  σ the fuzzy (membership-weighted) standard deviation of the cluster.
- AND = product; output y = Σ_r w̄_r f_r with w̄_r = w_r / Σ w (weighted average) and
  linear consequents f_r = p_r · [x, 1].

Hybrid learning (Jang 1993; MATLAB ``anfis``), each epoch: the consequents are the
least-squares solution for the current premise (normal equations of the
N × rules·(d+1) design matrix in float64: sparse for the grid, whose triangles fire
2^d rules per sample, and solved by a banded Cholesky since rules couple only with
grid neighbours; dense, accumulated in row chunks, and solved by Cholesky for the
Gaussian rules); the RMS training error is
recorded; the premise parameters take one gradient step of length ``step_size``
(Δθ = −k ∇E/‖∇E‖). The step size grows by ``step_increase`` (1.1) after four
consecutive error reductions and shrinks by ``step_decrease`` (0.9) after two
up/down alternations, each rule at most once per four epochs (MATLAB's anfis.c).
The epoch with the lowest validation error (training error without validation data)
is kept. If the weights of all rules vanish at an input (outside every triangle),
the output is 0, the middle of the output range (MATLAB ``evalfis`` does the same).

Systems are independent, so with ``workers > 1`` they train in parallel processes
(parallel.py); results do not depend on the number of workers.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Callable, Literal

import numpy as np

from pydantic import BeforeValidator, Field, field_validator

from ..errors import IkpipeError
from ..settings import NonNegative, Number
from .base import Model, register_family
from .anfis_system import (ClusterPremise, GridPremise, cluster_log_weights, cluster_premise, genfis1_trimf,
                           lse_consequents, rule_outputs, softmax_rows, system_predict)
from .fuzzy_numerics import ordered_sum
from .hyper import Hyper, PositiveInt, frozen
from .parallel import run_jobs


def step_size_change(errors: list[float], last_decrease: int, last_increase: int) -> int:
    """MATLAB anfis.c rule for the epoch just recorded: −1 decrease, +1 increase, 0 keep.

    Decrease after the pattern down-up-down-up ending in a reduction (two alternations),
    increase after four consecutive reductions; each at least four epochs after its last use.
    """
    i = len(errors) - 1
    if i < 4:
        return 0
    e = errors
    if i - last_decrease >= 4 and e[i] < e[i - 1] > e[i - 2] < e[i - 3] > e[i - 4]:
        return -1
    if i - last_increase >= 4 and e[i] < e[i - 1] < e[i - 2] < e[i - 3] < e[i - 4]:
        return 1
    return 0


def train_system(x: np.ndarray, y: np.ndarray, premise, *, epochs: int, step_size: float = 0.01,
                 step_decrease: float = 0.9, step_increase: float = 1.1, val=None, ridge: float = 1e-12,
                 report: Callable[[int, dict], None] | None = None):
    """Jang's hybrid learning of one system; returns (best premise, best consequents, history).

    ``x (N, d)``, ``y (N,)``; ``val = (x_val, y_val)`` chooses the best epoch when given.
    ``history`` holds per-epoch lists ``train_rmse``, ``val_rmse`` (if val), ``step_size``.
    """
    errors, val_errors, sizes = [], [], []
    last_dec = last_inc = 0
    best, best_score = None, math.inf
    for epoch in range(epochs):
        fired = premise.fire(x)
        consequents = lse_consequents(x, y, premise, fired, ridge)
        resid = premise.output(x, fired, consequents) - y
        rmse = float(np.sqrt(np.mean(resid**2)))
        errors.append(rmse)
        sizes.append(step_size)
        metrics = {"train_rmse": rmse, "step_size": step_size}
        score = rmse
        if val is not None:
            score = float(np.sqrt(np.mean((system_predict(premise, consequents, val[0]) - val[1]) ** 2)))
            val_errors.append(score)
            metrics["val_rmse"] = score
        if score < best_score:
            best, best_score = (premise.copy(), consequents, epoch), score
        if report is not None:
            report(epoch, metrics)
        change = step_size_change(errors, last_dec, last_inc)
        if change < 0:
            step_size, last_dec = step_size * step_decrease, epoch
        elif change > 0:
            step_size, last_inc = step_size * step_increase, epoch
        if epoch == epochs - 1:
            break
        grad = premise.grad(x, fired, resid, consequents)
        norm = float(np.sqrt(np.sum(grad[np.isfinite(grad)] ** 2)))
        if norm > 0:
            premise.step(-step_size * grad / norm)
    history = {"train_rmse": errors, "step_size": sizes, "best_epoch": best[2]}
    if val is not None:
        history["val_rmse"] = val_errors
    return best[0], best[1], history


# -- one system per job (run_jobs trains them in parallel processes) ----------------------------------

def _train_one(job: dict, report):
    """Train one system: ``job`` holds its arrays and settings (picklable, for the workers)."""
    x, y, val = job["x"], job["y"], job["val"]
    if job["partition"] == "grid":
        lo, hi = x.min(axis=0), x.max(axis=0)
        premise = GridPremise(genfis1_trimf(job["n_mfs"], lo, hi), job["n_mfs"])
    else:
        premise = ClusterPremise(*cluster_premise(x, y, job["n_rules"], m=job["fcm_exponent"], seed=job["seed"]))
    return train_system(x, y, premise, epochs=job["epochs"], step_size=job["step_size"],
                        step_decrease=job["step_decrease"], step_increase=job["step_increase"], val=val,
                        ridge=job["ridge"], report=report)


def train_systems(jobs: list[dict], workers: int, callback: Callable[[int, dict], None] | None):
    """Train every job's system, in ``workers`` processes when > 1; results in job order.

    ``callback(epoch, metrics)`` gets each system's epochs: ``metrics["system"]`` is its index
    k and the values are keyed ``s<k>.train_rmse`` etc., so every system is its own curve.
    """
    def forward(k, epoch, metrics):
        if callback is not None:
            callback(epoch, {"system": k, **{f"s{k}.{name}": v for name, v in metrics.items()}})

    return run_jobs(_train_one, jobs, workers, forward)


# -- the model family ----------------------------------------------------------------------------------

class AnfisHyper(Hyper):
    """ANFIS' hyper-parameters (:class:`Anfis`): ``step_size`` is a step in the normalised input range
    [−1, 1] (a first step longer than 2 leaves it); ``fcm_exponent`` is fuzzy c-means' m."""

    partition: Literal["grid", "cluster"] = "grid"
    n_mfs: Annotated[Any, BeforeValidator(frozen)] = 9
    n_rules: PositiveInt = 30
    fcm_exponent: Annotated[Number, Field(gt=1, allow_inf_nan=False)] = 2.0
    epochs: PositiveInt = 30
    step_size: Annotated[Number, Field(gt=0, le=2)] = 0.01
    step_decrease: Annotated[Number, Field(gt=0, le=1)] = 0.9
    step_increase: Annotated[Number, Field(ge=1, allow_inf_nan=False)] = 1.1
    ridge: NonNegative = 1e-12
    workers: PositiveInt = 2
    max_rules: PositiveInt = 20000

    @field_validator("n_mfs")
    @classmethod
    def _mf_counts(cls, n_mfs):
        counts = n_mfs if isinstance(n_mfs, tuple) else (n_mfs,)
        if not counts or any(isinstance(m, bool) or not isinstance(m, int) or m < 2 for m in counts):
            raise ValueError("must be an integer >= 2 or a list of them")
        return n_mfs


@register_family
class Anfis(Model):
    """ANFIS family: one first-order Sugeno system per J† element (thesis §5.2.1, Table 6-1).

    Hyper-parameters: ``partition`` "grid" (genfis1, ``n_mfs`` triangular MFs per input,
    an int or one per input) or "cluster" (genfis3, ``n_rules`` FCM rules, ``fcm_exponent``);
    ``epochs``, ``step_size``, ``step_decrease``, ``step_increase`` (MATLAB anfis options);
    ``ridge`` (relative Cholesky shift of the least-squares step); ``workers`` processes.
    """

    family = "anfis"
    Hyper = AnfisHyper

    def _n_mfs(self, n_in: int) -> list[int]:
        m = self.hyper.n_mfs
        if isinstance(m, int):
            return [m] * n_in
        if len(m) != n_in:
            raise IkpipeError(f"anfis: n_mfs lists {len(m)} inputs but the system has {n_in}; "
                              f"give one integer or {n_in} of them")
        return list(m)

    def _fit_core(self, x, y, *, val, callback, seed, group):
        h = self.hyper
        n_in = x.shape[1]
        n_mfs = self._n_mfs(n_in)
        if h.partition == "grid" and math.prod(n_mfs) > h.max_rules:
            raise IkpipeError(f"anfis: a grid of {'x'.join(map(str, n_mfs))} = {math.prod(n_mfs)} rules exceeds "
                              f"max_rules {h.max_rules}; use partition: cluster with n_rules, or fewer n_mfs")
        jobs = [{"x": x, "y": y[:, k], "val": None if val is None else (val[0], val[1][:, k]),
                 "partition": h.partition, "n_mfs": n_mfs, "n_rules": h.n_rules,
                 "fcm_exponent": float(h.fcm_exponent), "seed": seed, "epochs": h.epochs,
                 "step_size": float(h.step_size), "step_decrease": float(h.step_decrease),
                 "step_increase": float(h.step_increase), "ridge": float(h.ridge)}
                for k in range(y.shape[1])]
        results = train_systems(jobs, h.workers, callback)
        state = {"partition": h.partition, "consequents": np.stack([r[1] for r in results])}
        if h.partition == "grid":
            state.update(premise=np.stack([r[0].params for r in results]), n_mfs=n_mfs)
        else:
            state.update(centres=np.stack([r[0].centres for r in results]),
                         sigmas=np.stack([r[0].sigmas for r in results]))
        return state, {"epochs": h.epochs, "systems": [r[2] for r in results]}

    @staticmethod
    def premises(state: dict) -> list:
        """One premise object per system of a group ``state`` (for prediction and export)."""
        if state["partition"] == "grid":
            return [GridPremise(p, state["n_mfs"]) for p in state["premise"]]
        return [ClusterPremise(c, s) for c, s in zip(state["centres"], state["sigmas"])]

    def _array_shapes(self, state, group, n_in, n_out):
        shapes = super()._array_shapes(state, group, n_in, n_out)
        if state["partition"] == "grid":
            n_mfs = [int(m) for m in state["n_mfs"]]
            return {**shapes, "premise": (n_out, n_in, max(n_mfs, default=0), 3),
                    "consequents": (n_out, math.prod(n_mfs), n_in + 1)}
        centres = np.shape(state["centres"])
        rules = centres[1] if len(centres) == 3 else int(self.hyper.n_rules)
        return {**shapes, "centres": (n_out, rules, n_in), "sigmas": (n_out, rules, n_in),
                "consequents": (n_out, rules, n_in + 1)}

    def _stored_values(self, state, key, value):
        # a grid premise pads the inputs with fewer MFs with NaN rows (genfis1_trimf)
        if key == "premise" and state["partition"] == "grid":
            return np.concatenate([value[:, i, :int(m)].ravel() for i, m in enumerate(state["n_mfs"])])
        return value

    def _predict_core(self, state, x):
        if state["partition"] == "grid":
            return np.stack([system_predict(p, c, x) for p, c in zip(self.premises(state), state["consequents"])],
                            axis=1)
        # every clustered system at once, ClusterPremise's arithmetic on (N, S, R) arrays, in row chunks
        # of ~256 kB (32k values: they stay in the core's cache between the per-input passes, about
        # twice as fast as one large chunk): one call per step on a trajectory instead of one per system
        centres, sigmas, consequents = state["centres"], state["sigmas"], state["consequents"]
        chunk = max(1, (1 << 15) // (consequents.shape[0] * consequents.shape[1]))
        parts = []
        for start in range(0, len(x), chunk):
            xc = x[start:start + chunk]
            wbar = softmax_rows(cluster_log_weights(xc, centres, sigmas))
            parts.append(ordered_sum(wbar * rule_outputs(xc, consequents), axis=-1))
        return np.concatenate(parts) if parts else np.zeros((0, len(consequents)))

