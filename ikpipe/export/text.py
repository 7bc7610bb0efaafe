"""Thesis-compatible weight files: ``weights.txt``, ``biases.txt`` and ``layout.json``.

Order (thesis Appendix E, ``ANNload_wb_files``): network by network in group
order; within a network layer by layer; each weight matrix row-major
``[neuron][input]``; biases likewise network by network, layer by layer. One
value per line as ``%.17g``, which reads back as exactly the same double. For
the thesis' Titan II architecture (6→18→18→18→18 for J† columns 1-3 and three
6→30→30→30→30→6 networks for columns 4, 5, 6) that is 10,260 weights and 450
biases, the ``lenw``/``lenb`` of Appendix E.

``layout.json`` says everything a loader needs: per network the layer sizes,
transfer functions, offsets into both files, mapminmax ranges and the J†
elements it fills; the input features and the base rotation.

Family hook: ``text_export(model) -> (weights, biases, networks)`` in the
family's module, or :data:`BUILTIN_HOOKS`; ``weights``/``biases`` are lists of
arrays written in order, ``networks`` the per-network layout entries.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..errors import IkpipeError
from ..fileio import write_json_atomic, write_text_atomic
from . import family_hook
from .verify import C_TOLERANCE, N_VERIFY, Check, check, configurations, pinv_element_name

FORMAT = "ikpipe-text-weights"
FILES = ("weights.txt", "biases.txt", "layout.json")


def mlp_text_export(model):
    """Arrays and layout of an mlp: Appendix E order, ``[neuron][input]`` matrices."""
    weights, biases, networks = [], [], []
    w_off = b_off = 0
    for g, net in enumerate(model.networks_):
        ws = [np.asarray(w, np.float64) for w in net["weights"]]
        bs = [np.asarray(b, np.float64) for b in net["biases"]]
        n_w, n_b = sum(w.size for w in ws), sum(b.size for b in bs)
        task = model.task_dim_
        networks.append({
            "name": f"network {g + 1}",
            "layer_sizes": [ws[0].shape[1]] + [w.shape[0] for w in ws],
            "transfer": ["tansig"] * (len(ws) - 1) + ["purelin"],
            "weights_offset": w_off, "n_weights": n_w, "biases_offset": b_off, "n_biases": n_b,
            "x_min": _floats(net["x_min"]), "x_max": _floats(net["x_max"]),
            "y_min": _floats(net["y_min"]), "y_max": _floats(net["y_max"]),
            "outputs": [int(e) for e in net["outputs"]],
            "outputs_pinv_1based": [[int(e) // task + 1, int(e) % task + 1] for e in net["outputs"]],
        })
        weights += ws
        biases += bs
        w_off, b_off = w_off + n_w, b_off + n_b
    return weights, biases, networks


BUILTIN_HOOKS = {"mlp": mlp_text_export}


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, np.float64).ravel()]


def _lines(arrays) -> str:
    flat = np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays]) if arrays else np.empty(0)
    if not np.isfinite(flat).all():
        raise IkpipeError("the model has non-finite weights; retrain it before exporting")
    return "".join("%.17g\n" % v for v in flat)


def build(model) -> dict[str, str]:
    """File name → text of the three files for ``model``."""
    hook = family_hook(model, "text_export", BUILTIN_HOOKS)
    if hook is None:
        raise IkpipeError(f"text export not supported for {model.family} yet; use an mlp model")
    weights, biases, networks = hook(model)
    layout = {
        "format": FORMAT, "format_version": 1, "family": model.family, "robot": model.robot_name_,
        "dof": model.dof_, "task": list(model.task_), "dataset_hash": model.dataset_hash_,
        "n_weights": int(sum(np.size(w) for w in weights)), "n_biases": int(sum(np.size(b) for b in biases)),
        "value_format": "one value per line, %.17g (reads back exactly)",
        "order": "network by network in group order; layer by layer; weight matrices row-major "
                 "[neuron][input] (thesis Appendix E); biases likewise",
        "features": model.features_,
        "features_doc": "network input x from joint values q: 'angles' x = q; 'sincos' x = sin q_j, cos q_j "
                        "for each revolute joint j (prismatic q_j as is); with base_rotation q_1 is dropped",
        "revolute": [bool(r) for r in model.revolute_],
        "base_rotation": bool(model.base_rotation_),
        "base_rotation_doc": "if true: J-dagger = J-dagger_net * blockdiag(Rz(q_1))^T over the task rows "
                             "(x,y and wx,wy pairs rotate, z and wz fixed)",
        "normalisation": "mapminmax per network: x_n = 2(x - x_min)/(x_max - x_min) - 1; "
                         "y = (y_n + 1)(y_max - y_min)/2 + y_min",
        "transfer_doc": "tansig(n) = 2/(1 + exp(-2n)) - 1; purelin(n) = n; layer output = f(W a + b)",
        "pinv_layout": "element e of the flattened J-dagger is J-dagger[e // task][e % task] (row = joint)",
        "networks": networks,
    }
    return {"weights.txt": _lines(weights), "biases.txt": _lines(biases), "layout.json": layout}


def write(files: dict, folder: Path) -> list[Path]:
    """Write the files of :func:`build` atomically into ``folder``."""
    paths = []
    for name, content in files.items():
        path = Path(folder) / name
        if isinstance(content, dict):
            write_json_atomic(path, content)
        else:
            write_text_atomic(path, content)
        paths.append(path)
    return paths


def predict_from_files(files: dict, q: np.ndarray) -> np.ndarray:
    """J† ``(N, dof*task)`` computed from the files' contents alone (what a loader does).

    Accepts the output of :func:`build`; used to verify that the text round-trips.
    """
    layout = files["layout.json"]
    w_all = np.array(files["weights.txt"].split(), dtype=np.float64)
    b_all = np.array(files["biases.txt"].split(), dtype=np.float64)
    q = np.asarray(q, np.float64)
    cols = range(1 if layout["base_rotation"] else 0, layout["dof"])
    feats = []
    for j in cols:
        if layout["features"] == "sincos" and layout["revolute"][j]:
            feats += [np.sin(q[:, j]), np.cos(q[:, j])]
        else:
            feats.append(q[:, j])
    x = np.stack(feats, axis=1)
    out = np.empty((len(q), layout["dof"] * len(layout["task"])))
    for net in layout["networks"]:
        sizes, w_off, b_off = net["layer_sizes"], net["weights_offset"], net["biases_offset"]
        a = 2.0 * (x - net["x_min"]) / (np.asarray(net["x_max"]) - net["x_min"]) - 1.0
        for layer, (n_prev, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
            w = w_all[w_off:w_off + n_out * n_prev].reshape(n_out, n_prev)
            b = b_all[b_off:b_off + n_out]
            w_off, b_off = w_off + w.size, b_off + n_out
            a = a @ w.T + b
            if net["transfer"][layer] == "tansig":
                a = np.tanh(a)
        out[:, net["outputs"]] = (a + 1.0) * (np.asarray(net["y_max"]) - net["y_min"]) / 2.0 + net["y_min"]
    if layout["base_rotation"]:
        task = layout["task"]
        c, s = np.cos(q[:, :1]), np.sin(q[:, :1])
        pinv = out.reshape(len(q), layout["dof"], len(task)).copy()
        for a_row, b_row in (("x", "y"), ("wx", "wy")):
            if a_row in task:
                i, j = task.index(a_row), task.index(b_row)
                pi, pj = pinv[:, :, i].copy(), pinv[:, :, j].copy()
                pinv[:, :, i], pinv[:, :, j] = pi * c - pj * s, pi * s + pj * c
        out = pinv.reshape(len(q), -1)
    return out


def verify(files: dict, model, robot, n: int = N_VERIFY, seed: int = 0) -> list[Check]:
    """Read the files back and compare their J† with ``model.predict`` (≤ C_TOLERANCE)."""
    q = configurations(robot, n, seed)
    return [check("text weights", predict_from_files(files, q), model.predict(q), C_TOLERANCE, q,
                  pinv_element_name(robot.task_dim))]
