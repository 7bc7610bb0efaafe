"""Family ``mlp``: tansig hidden layers, linear output, trained by LM / BR / Adam.

Thesis §4.2.2 (MLP, LM), §6.3.1 (planar arm: 4 hidden layers of 30 tansig
neurons, purelin output, LM), §6.4.2 and Appendix E (Titan II: four networks on
J† column groups). The network sees ``model.input_features(q)`` mapped by
mapminmax to [−1, 1] and predicts the group's J† elements mapped to [−1, 1];
``model.networks_`` holds, per group, ``weights``, ``biases``, ``x_min``,
``x_max``, ``y_min``, ``y_max`` and ``outputs`` (the layout the exporters read).
"""

from __future__ import annotations

import math

import numpy as np

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, field_validator, model_validator

from ..errors import IkpipeError
from ..settings import NonNegative, Positive
from . import train_adam, train_lm
from .base import Model, register_family
from .hyper import Hyper, PositiveInt, frozen

TRAINERS = ("lm", "br", "adam")
LOSSES = ("mse", "dls_cost")
TRAINER_MU = {"lm": 1e-3, "br": 5e-3}   # MATLAB trainlm / trainbr defaults


class MLPHyper(Hyper):
    """The MLP's hyper-parameters (:class:`MLP`)."""

    hidden: Annotated[Any, BeforeValidator(frozen)] = (30, 30, 30, 30)
    trainer: Literal[TRAINERS] = "lm"
    epochs: PositiveInt = 1000
    goal: NonNegative = 0.0
    min_grad: NonNegative = 1e-7
    mu: Positive | None = None
    mu_dec: Positive = 0.1
    mu_inc: Positive = 10.0
    mu_max: Positive = 1e10
    max_fail: PositiveInt = 6
    max_time: Positive | None = None
    chunk_rows: PositiveInt | None = None
    lr: Positive = 1e-3
    batch_size: PositiveInt = 256
    loss: Literal[LOSSES] = "mse"
    workers: PositiveInt = 2

    @field_validator("hidden")
    @classmethod
    def _layers(cls, hidden):
        for layers in (hidden if _per_group(hidden) else [hidden]):
            if (not isinstance(layers, tuple) or not layers
                    or any(isinstance(s, bool) or not isinstance(s, int) or s < 1 for s in layers)):
                raise ValueError("must be a non-empty list of positive layer sizes (or one such list per output "
                                 "group)")
        return hidden

    @model_validator(mode="after")
    def _trainer_settings(self):
        if self.loss == "dls_cost" and self.trainer == "adam":
            raise ValueError("loss dls_cost needs trainer lm or br (adam minimises the MSE)")
        if not self.mu_dec < 1 < self.mu_inc:
            raise ValueError("need mu_dec < 1 < mu_inc")
        return self


@register_family
class MLP(Model):
    """Multilayer perceptron q ↦ J† (one network per output group).

    Hyper-parameters: ``hidden`` layer sizes, shared by every group, or one list per
    group (Titan II, Appendix E: ``[[18, 18, 18], [30, 30, 30, 30], [30, 30, 30, 30],
    [30, 30, 30, 30]]`` with ``group_columns: [[1, 2, 3], [4], [5], [6]]``: 10,260
    weights, 450 biases); ``trainer`` lm | br | adam; ``epochs``, ``goal`` (train MSE,
    normalised units), ``min_grad``, ``mu``/``mu_dec``/``mu_inc``/``mu_max`` (None mu =
    trainer default), ``max_fail`` (validation failures; Adam: patience), ``max_time``
    seconds (None = no limit), ``chunk_rows`` (residual rows = samples × outputs per
    chunk, MATLAB's mem_reduc; None = 2,048 samples), Adam's ``lr`` and ``batch_size``.
    ``loss``: ``mse``, the MSE of the normalised outputs, as trainlm on mapminmax'd targets;
    or (LM and BR) ``dls_cost``, each sample's error weighed by what it adds to the DLS cost
    ‖ẋ − Jθ̇‖² + λ²‖θ̇‖² (thesis eq. 2.20): ‖J·e‖² + λ²‖e‖² per J† column, so that errors the
    tool's motion does not see (along near-singular directions) cost little; a redundant arm's
    self-motion error is charged as a typical task error (:func:`.base.loss_metric`).
    ``workers``: processes that fit the groups' networks side by side (one BLAS thread each; the model
    does not depend on it).
    """

    family = "mlp"
    Hyper = MLPHyper
    parallel_groups = True

    @property
    def networks_(self) -> list[dict]:
        """Per group: weights, biases, x_min, x_max, y_min, y_max, outputs (export contract)."""
        self._check_fitted()
        return self.submodels_

    memory_advice = "use smaller hidden layers, or trainer adam (no P x P matrix)"

    def fit_memory_bytes(self, robot, n_train: int) -> int:
        """The P x P Gauss-Newton matrix (lm, br; three copies while it is permuted and factored) or the
        parameters and batch activations (adam), P parameters of the largest network."""
        h = self.hyper
        n_in = {"angles": robot.dof, "sincos": 2 * robot.dof}.get(h.features, robot.task_dim * robot.dof)
        n_out = robot.dof * robot.task_dim
        lists = h.hidden if isinstance(h.hidden[0], (list, tuple)) else [h.hidden]
        widest = max(lists, key=lambda layers: train_lm.n_params(train_lm.layer_sizes(n_in, list(layers), n_out)))
        p = train_lm.n_params(train_lm.layer_sizes(n_in, list(widest), n_out))
        if h.trainer == "adam":
            return 8 * (4 * p + 2 * int(h.batch_size) * max(widest))
        return 3 * 8 * p * p

    def check_hyper(self, dof: int | None = None, task_dim: int | None = None, robot=None) -> None:
        super().check_hyper(dof, task_dim, robot)
        if robot is not None:
            dof, task_dim = robot.dof, robot.task_dim
        hidden = self.hyper.hidden
        if _per_group(hidden) and dof is not None and task_dim is not None:
            n_groups = len(self.resolve_groups(dof, task_dim))
            if len(hidden) != n_groups:
                raise IkpipeError(f"mlp: hidden gives {len(hidden)} layer lists but there are {n_groups} "
                                  "output groups; give one list per group or a single list for all")

    def learns_dls_cost(self) -> bool:
        return self.hyper.loss == "dls_cost"

    def _fit_core(self, x, y, *, val, callback, seed, group, output_map=(None, None)):
        h = self.hyper
        hidden = h.hidden[group] if _per_group(h.hidden) else h.hidden
        sizes = train_lm.layer_sizes(x.shape[1], list(hidden), y.shape[1])
        weights, biases = train_lm.nguyen_widrow(sizes, np.random.default_rng(seed))
        max_time = math.inf if h.max_time is None else float(h.max_time)
        if h.trainer == "adam":
            res = train_adam.train_adam(weights, biases, x, y, train_adam.AdamOptions(
                epochs=h.epochs, lr=h.lr, batch_size=h.batch_size, max_fail=h.max_fail,
                max_time=max_time, goal=h.goal), val=val, seed=seed, callback=callback)
        else:
            opts = train_lm.LMOptions(
                epochs=h.epochs, goal=h.goal, min_grad=h.min_grad,
                mu=TRAINER_MU[h.trainer] if h.mu is None else float(h.mu), mu_dec=h.mu_dec,
                mu_inc=h.mu_inc, mu_max=h.mu_max, max_fail=h.max_fail, max_time=max_time,
                bayes=h.trainer == "br")
            train_map, val_map = output_map
            problem = train_lm.NetworkProblem(sizes, x, y, h.chunk_rows, train_map)
            val_sse = None if val is None else (lambda th: train_lm.sse_of(th, sizes, *val, val_map))
            res = train_lm.levenberg_marquardt(train_lm.pack(weights, biases), problem, opts, val_sse=val_sse,
                                               n_val=0 if val is None else val[1].size, callback=callback)
        w, b = train_lm.unpack(res.theta, sizes)
        info = {"epochs": res.epochs, "stop_reason": res.stop_reason, "best_epoch": res.best_epoch,
                "train_mse_normalised": res.train_mse, "val_mse_normalised": res.val_mse,
                "n_params": train_lm.n_params(sizes), "trainer": h.trainer,
                "dtype": "float32" if h.trainer == "adam" else "float64"}
        if res.gamma is not None:
            info["gamma"] = res.gamma
        return {"weights": [a.copy() for a in w], "biases": [a.copy() for a in b]}, info

    def _array_shapes(self, state, group, n_in, n_out):
        hidden = self.hyper.hidden[group] if _per_group(self.hyper.hidden) else self.hyper.hidden
        sizes = train_lm.layer_sizes(n_in, list(hidden), n_out)
        shapes = super()._array_shapes(state, group, n_in, n_out)
        for i, (r, s) in enumerate(zip(sizes[:-1], sizes[1:])):
            shapes.update({f"weights.{i}": (s, r), f"biases.{i}": (s,)})
        return shapes

    def _predict_core(self, state, x):
        return train_lm.forward(state["weights"], state["biases"], x)[0]


def _per_group(hidden) -> bool:
    return isinstance(hidden, (list, tuple)) and bool(hidden) and isinstance(hidden[0], (list, tuple))
