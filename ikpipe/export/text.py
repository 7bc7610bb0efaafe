"""Thesis-compatible weight files: ``weights.txt``, ``biases.txt`` and ``layout.json``.

Order (thesis Appendix E, ``ANNload_wb_files``): network by network in group
order; within a network layer by layer; each weight matrix row-major
``[neuron][input]``; biases likewise network by network, layer by layer. One
value per line as ``%.17g``, which reads back as exactly the same double. For
the thesis' Titan II architecture (6→18→18→18→18 for J† columns 1-3 and three
6→30→30→30→30→6 networks for columns 4, 5, 6) that is 10,260 weights and 450
biases, the ``lenw``/``lenb`` of Appendix E.

``layout.json`` says everything a loader needs: per network the layer sizes,
weight and transfer functions, offsets into both files, mapminmax ranges and the
J† elements it fills; the input features and the base rotation (``base_rotation_sign``
-1, written only then, when joint 1 turns about the base's −z axis); and the working
region the model was trained on (``region``, ``region_reference``, ``continuous``,
``robot_yaml``, formulas in ``region_doc``), from which a controller computes the
same extrapolation status as :meth:`Model.region_status` and the C export.

Every family writes the same three files, its parts built by its entry of
:data:`TEXT_PARTS`:

- ``mlp``: layers ``dotprod`` + ``tansig`` …, last ``purelin``;
- ``rbf`` / ``grnn`` as MATLAB's newrbe/newrb/newgrnn networks (thesis §4.2.3-4.2.4):
  layer 1 ``dist`` + ``radbas`` (weights = centres ``[neuron][input]``, one bias
  b = 0.8326/spread per neuron), layer 2 ``dotprod`` + ``purelin`` (rbf: weights
  ``[output][neuron]`` and a bias per output) or ``normprod`` + ``purelin`` (grnn:
  the training targets ``[output][neuron]``, no bias);
- ``anfis`` / ``fuzzy_ga`` (thesis §5.2): one entry per group holding its fuzzy
  systems, one per J† element; the premise (membership-function) parameters go to
  ``weights.txt``, the consequents (rule outputs) to ``biases.txt``, system by system,
  with each system's offsets in the layout.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np

from ..errors import IkpipeError
from ..fileio import write_json_atomic, write_text_atomic
from ..models.fuzzy_ga import FuzzyGA
from ..models.fuzzy_numerics import ordered_sum
from .verify import (C_TOLERANCE, N_VERIFY, Check, check, model_allowed_error, model_configurations,
                     pinv_element_name, status_check)

FORMAT = "ikpipe-text-weights"
FORMAT_VERSION = 4
"""Version of ``layout.json``: raised whenever a reader of the three files has to change."""
SIGNED_BASE_ROTATION_VERSION = 5
"""The version of a layout whose base rotation turns by −q₁ (``base_rotation_sign`` −1): a version-4
reader ignores the key and would rotate the wrong way, so it must refuse such a layout."""
FILES = ("weights.txt", "biases.txt", "layout.json")
DBL_MIN = 2.2250738585072014e-308

LAYERED_ORDER = ("network by network in group order; layer by layer; weight matrices row-major "
                 "[neuron][input] (thesis Appendix E); biases likewise")
FUNCTIONS_DOC = {
    "dotprod": "n = W a (+ b)",
    "dist": "n_j = b_j * sqrt(sum_k (a_k - W[j][k])^2)  (Euclidean distance to centre j, times its bias)",
    "normprod": "n = W a / sum(a), no bias; if sum(a) < DBL_MIN (2.2250738585072014e-308): n = column j* of W, "
                "j* the layer-1 neuron nearest to the input (smallest distance)",
    "tansig": "f(n) = 2/(1 + exp(-2n)) - 1", "purelin": "f(n) = n",
    "radbas": "f(n) = exp(-n^2); after dist evaluate it as exp(-b_j^2 * sum_k (a_k - W[j][k])^2), without the "
              "square root, summing k in order: exact-RBF output weights are large and cancel, so the "
              "rounding of sqrt-then-square shows at 1e-12",
}
FUZZY_ORDER = ("group by group, system by system (one per output element, in 'outputs' order): the system's "
               "premise parameters in weights.txt, its consequents in biases.txt, at the offsets given")
FUZZY_DOC = {
    "anfis-grid": "premise: per input i (ascending), n_mfs[i] triangles [a, b, c] (3 values each), "
                  "mu(u) = max(0, min((u - a)/(b - a), (c - u)/(c - b))) (a = b: 1 for u >= b on the left "
                  "side; b = c: 1 for u <= b on the right side); rules: every combination of one MF per "
                  "input, first input slowest; consequents [rule][p_1..p_d, r]: f = p . u + r; "
                  "w = product of the memberships; output = sum_rules (w / sum w) f in rule order, "
                  "0 if no rule fires",
    "anfis-cluster": "premise: centres [rule][input] then sigmas [rule][input]; log w_r = -1/2 sum_i "
                     "((u_i - c_ri)/sigma_ri)^2, w_r = exp(log w_r - max_r log w_r); consequents [rule]"
                     "[p_1..p_d, r]: f = p . u + r; output = sum_rules (w / sum w) f",
    "fuzzy-ga": "premise: per input i, n_mfs[i] ascending MF centres c (Ruspini triangles peaking at each "
                "centre, shoulders outside [c_0, c_last]): segment j = largest index with c_j <= u, "
                "clamped to [0, n - 2], lambda = clamp((u - c_j)/(c_j+1 - c_j), 0, 1), "
                "mu_j = 1 - lambda, mu_j+1 = lambda, others 0; consequents: the rule table, one "
                "constant per MF combination, first input slowest; output = sum_rules (product of the "
                "memberships) * table value",
}


BASE_ROTATION_DOC = {
    1: "if true: J-dagger = J-dagger_net * blockdiag(Rz(q_1))^T over the task rows "
       "(x,y and wx,wy pairs rotate, z and wz fixed)",
    -1: "if true: J-dagger = J-dagger_net * blockdiag(Rz(-q_1))^T over the task rows (base_rotation_sign -1: "
        "joint 1 turns about -z of the base frame; x,y and wx,wy pairs rotate, z and wz fixed)",
}
"""The layout's ``base_rotation_doc`` by ``model.base_rotation_sign_``."""

REGION_DOC = (
    "status of joint values q (rad, or the robot's length unit for prismatic joints): 0 inside the region "
    "the model was trained on, else the OR of 1 (OUTSIDE_JOINT_BOX) and 2 (OUTSIDE_TASK_REGION); a controller "
    "must treat a non-zero status as 'the learned J-dagger is extrapolating'. region null: always 0. "
    "Bit 1 is set if q_j < region.joint_lower[j] or q_j > region.joint_upper[j] for some joint j with "
    "continuous[j] false. Bit 2 (only if region.radius, region.box or region.cone is non-null) is set unless "
    "all of the following hold, with T(q) the end-effector pose (forward kinematics of robot_yaml, 4x4), "
    "p = T(q)[0:3][3] - region_reference.tcp (TCP offset, base axes) and z = T(q)[0:3][2] (tool z axis): "
    "radius null or p.p <= radius^2; box null or box[i][0] <= p[i] <= box[i][1] for i = x, y, z; cone null "
    "or z . region_reference.tool_z >= cos(cone) (cone in rad). region_reference is the pose of "
    "region.reference_q: tcp = T(reference_q)[0:3][3], tool_z = T(reference_q)[0:3][2]. region.min_sigma "
    "is the dataset's conditioning rule and not part of the status")


class TextParts(NamedTuple):
    """A family's contribution to the files: arrays written in order, layout entries."""

    weights: list      # arrays concatenated into weights.txt
    biases: list       # arrays concatenated into biases.txt
    networks: list     # one layout entry per network (layered) or group (fuzzy)
    order: str         # how the two files are laid out
    functions: dict    # formulas of the functions the entries name


def _io_entry(sub: dict, task: int) -> dict:
    return {"x_min": _floats(sub["x_min"]), "x_max": _floats(sub["x_max"]),
            "y_min": _floats(sub["y_min"]), "y_max": _floats(sub["y_max"]),
            "outputs": [int(e) for e in sub["outputs"]],
            "outputs_pinv_1based": [[int(e) // task + 1, int(e) % task + 1] for e in sub["outputs"]]}


def _layered_parts(model, layers_of) -> TextParts:
    """Layered networks; ``layers_of(sub) -> [(weight_function, transfer, W, b or None)]``."""
    weights, biases, networks = [], [], []
    w_off = b_off = 0
    for g, sub in enumerate(model.submodels_):
        layers = layers_of(sub)
        ws = [np.asarray(w, np.float64) for _, _, w, _ in layers]
        bs = [np.asarray(b, np.float64) for _, _, _, b in layers if b is not None]
        n_w, n_b = sum(w.size for w in ws), sum(b.size for b in bs)
        networks.append({
            "name": f"network {g + 1}", "kind": model.family,
            "layer_sizes": [ws[0].shape[1]] + [w.shape[0] for w in ws],
            "weight_function": [wf for wf, _, _, _ in layers],
            "transfer": [tf for _, tf, _, _ in layers],
            "layer_has_bias": [b is not None for _, _, _, b in layers],
            "weights_offset": w_off, "n_weights": n_w, "biases_offset": b_off, "n_biases": n_b,
            **_io_entry(sub, model.task_dim_),
        })
        weights += ws
        biases += bs
        w_off, b_off = w_off + n_w, b_off + n_b
    used = {f for net in networks for f in net["weight_function"] + net["transfer"]}
    return TextParts(weights, biases, networks, LAYERED_ORDER, {f: FUNCTIONS_DOC[f] for f in sorted(used)})


def mlp_text_export(model) -> TextParts:
    """An mlp: Appendix E order, ``[neuron][input]`` matrices, tansig hidden and purelin output layers."""
    def layers(sub):
        n = len(sub["weights"])
        return [("dotprod", "tansig" if i < n - 1 else "purelin", w, b)
                for i, (w, b) in enumerate(zip(sub["weights"], sub["biases"]))]
    return _layered_parts(model, layers)


def kernel_text_export(model) -> TextParts:
    """An rbf or grnn as MATLAB's two-layer radial-basis network (thesis §4.2.3-4.2.4)."""
    def layers(sub):
        centres = np.asarray(sub["centres"], np.float64)
        first = ("dist", "radbas", centres, np.full(len(centres), float(sub["b"])))
        if model.family == "grnn":
            return [first, ("normprod", "purelin", np.asarray(sub["targets"], np.float64).T, None)]
        return [first, ("dotprod", "purelin", np.asarray(sub["weights"], np.float64).T, sub["bias"])]
    return _layered_parts(model, layers)


def fuzzy_text_export(model) -> TextParts:
    """ANFIS (grid or cluster premise) or Fuzzy-GA systems (thesis §5.2.1-5.2.2), one entry per group."""
    weights, biases, networks = [], [], []
    w_off = b_off = 0
    n_in = len(model.submodels_[0]["x_min"])
    for g, sub in enumerate(model.submodels_):
        if model.family == "fuzzy_ga":
            kind = "fuzzy-ga"
            systems = [(list(c), [np.asarray(t, np.float64).ravel()], [len(ci) for ci in c])
                       for c, t in FuzzyGA.systems(sub, n_in)]
        elif sub["partition"] == "grid":
            kind = "anfis-grid"
            n_mfs = [int(m) for m in sub["n_mfs"]]
            systems = [([p[i, :n_mfs[i]] for i in range(n_in)], [c], n_mfs)
                       for p, c in zip(np.asarray(sub["premise"], np.float64), sub["consequents"])]
        else:
            kind = "anfis-cluster"
            systems = [([c, s], [k], None) for c, s, k in zip(sub["centres"], sub["sigmas"], sub["consequents"])]
        entries = []
        for premise, consequents, n_mfs in systems:
            premise = [np.asarray(a, np.float64) for a in premise]
            consequents = [np.asarray(a, np.float64) for a in consequents]
            n_p, n_c = sum(a.size for a in premise), sum(a.size for a in consequents)
            entry = {"premise_offset": w_off, "n_premise": n_p, "consequents_offset": b_off, "n_consequents": n_c}
            if n_mfs is not None:
                entry["n_mfs"] = n_mfs
            else:
                entry["n_rules"] = int(premise[0].shape[0])
            entries.append(entry)
            weights += premise
            biases += consequents
            w_off, b_off = w_off + n_p, b_off + n_c
        networks.append({"name": f"group {g + 1}", "kind": kind, "n_inputs": n_in,
                         **_io_entry(sub, model.task_dim_), "systems": entries})
    kinds = sorted({net["kind"] for net in networks})
    return TextParts(weights, biases, networks, FUZZY_ORDER, {k: FUZZY_DOC[k] for k in kinds})


TEXT_PARTS = {"mlp": mlp_text_export, "rbf": kernel_text_export, "grnn": kernel_text_export,
              "anfis": fuzzy_text_export, "fuzzy_ga": fuzzy_text_export}
"""Family → ``parts(model) -> TextParts``."""


def _floats(values) -> list[float]:
    return [float(v) for v in np.asarray(values, np.float64).ravel()]


def _lines(arrays) -> str:
    flat = np.concatenate([np.asarray(a, np.float64).ravel() for a in arrays]) if arrays else np.empty(0)
    if not np.isfinite(flat).all():
        raise IkpipeError("the model has non-finite weights; retrain it before exporting")
    return "".join("%.17g\n" % v for v in flat)


def build(model) -> dict[str, str]:
    """File name → text of the three files for ``model``."""
    parts_of = TEXT_PARTS.get(model.family)
    if parts_of is None:
        raise IkpipeError(f"text export not supported for {model.family} yet; use the c or onnx format")
    parts = parts_of(model)
    layout = {
        "format": FORMAT, "family": model.family, "robot": model.robot_name_,
        "format_version": SIGNED_BASE_ROTATION_VERSION if model.base_rotation_sign_ == -1 else FORMAT_VERSION,
        "dof": model.dof_, "task": list(model.task_), "dataset_hash": model.dataset_hash_,
        "n_weights": int(sum(np.size(w) for w in parts.weights)),
        "n_biases": int(sum(np.size(b) for b in parts.biases)),
        "value_format": "one value per line, %.17g (reads back exactly)",
        "order": parts.order,
        "features": model.features_,
        "features_doc": "network input x from joint values q: 'angles' x = q_j; 'sincos' x = sin q_j, cos q_j "
                        "for each revolute joint j (prismatic q_j as is), j over input_joints (0-based; q_1 "
                        "is left out with base_rotation, joints J-dagger does not depend on are left out); "
                        "'jacobian' x = the task rows of the geometric Jacobian J(q) of feature_robot_yaml, "
                        "row-major [task row][joint] (thesis Figure 5-4)",
        "input_joints": [int(j) for j in model.input_joints_],
        "revolute": [bool(r) for r in model.revolute_],
        "base_rotation": bool(model.base_rotation_),
        # the sign only for joint 1 about -z: layouts of +z robots keep their bytes
        **({"base_rotation_sign": -1} if model.base_rotation_sign_ == -1 else {}),
        "base_rotation_doc": BASE_ROTATION_DOC[model.base_rotation_sign_],
        "normalisation": "mapminmax per network: u = 2(x - x_min)/(x_max - x_min) - 1; "
                         "y = (y_n + 1)(y_max - y_min)/2 + y_min",
        "functions": parts.functions,
        "pinv_layout": "element e of the flattened J-dagger is J-dagger[e // task][e % task] (row = joint)",
        "networks": parts.networks,
        **_region_layout(model),
    }
    if model.feature_robot_ is not None:
        layout["feature_robot_yaml"] = model.feature_robot_.source_text
    return {"weights.txt": _lines(parts.weights), "biases.txt": _lines(parts.biases), "layout.json": layout}


def _region_layout(model) -> dict:
    """The layout's region entries (see REGION_DOC); the reference pose as exact floats."""
    region, robot = getattr(model, "region_", None), getattr(model, "robot_", None)
    out = {"region": None if region is None else region.to_dict(), "region_doc": REGION_DOC,
           "region_reference": None, "continuous": [False] * model.dof_}
    if robot is not None:
        out["continuous"] = [bool(c) for c in robot.continuous]
        out["robot_yaml"] = robot.source_text
    if region is not None:
        pose = region.reference_pose(robot)
        out["region_reference"] = {"tcp": _floats(pose[:3, 3]), "tool_z": _floats(pose[:3, 2])}
    return out


def status_from_files(files: dict, q: np.ndarray) -> np.ndarray:
    """Region status ``(N,)`` int64 of q ``(N, dof)`` from the layout alone (its region and robot)."""
    layout = files["layout.json"]
    if layout.get("region") is None:
        return np.zeros(len(q), np.int64)
    from ..kinematics import Robot
    from ..region import Region
    robot = Robot.from_yaml_text(layout["robot_yaml"], "layout.json")
    return Region.from_dict(layout["region"], robot.dof).status(robot, q)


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
    if layout["features"] == "jacobian":
        from ..kinematics import Robot
        x = Robot.from_yaml_text(layout["feature_robot_yaml"], "layout.json").jacobian(q).reshape(len(q), -1)
    else:
        feats = []
        for j in layout["input_joints"]:
            if layout["features"] == "sincos" and layout["revolute"][j]:
                feats += [np.sin(q[:, j]), np.cos(q[:, j])]
            else:
                feats.append(q[:, j])
        x = np.stack(feats, axis=1)
    out = np.empty((len(q), layout["dof"] * len(layout["task"])))
    for net in layout["networks"]:
        u = 2.0 * (x - net["x_min"]) / (np.asarray(net["x_max"]) - net["x_min"]) - 1.0
        if "systems" in net:
            v = np.stack([_read_system(net["kind"], sys, u, w_all, b_all) for sys in net["systems"]], axis=1)
        else:
            v = _read_layered(net, u, w_all, b_all)
        out[:, net["outputs"]] = (v + 1.0) * (np.asarray(net["y_max"]) - net["y_min"]) / 2.0 + net["y_min"]
    if layout["base_rotation"]:
        task = layout["task"]
        angle = layout.get("base_rotation_sign", 1) * q[:, :1]
        c, s = np.cos(angle), np.sin(angle)
        pinv = out.reshape(len(q), layout["dof"], len(task)).copy()
        for a_row, b_row in (("x", "y"), ("wx", "wy")):
            if a_row in task:
                i, j = task.index(a_row), task.index(b_row)
                pi, pj = pinv[:, :, i].copy(), pinv[:, :, j].copy()
                pinv[:, :, i], pinv[:, :, j] = pi * c - pj * s, pi * s + pj * c
        out = pinv.reshape(len(q), -1)
    return out


def _read_layered(net: dict, a: np.ndarray, w_all: np.ndarray, b_all: np.ndarray) -> np.ndarray:
    """One layered network (mlp, rbf, grnn) evaluated from the flat files, per FUNCTIONS_DOC."""
    sizes, w_off, b_off = net["layer_sizes"], net["weights_offset"], net["biases_offset"]
    nearest = None
    for layer, (n_prev, n_out) in enumerate(zip(sizes[:-1], sizes[1:])):
        w = w_all[w_off:w_off + n_out * n_prev].reshape(n_out, n_prev)
        w_off += w.size
        b = 0.0
        if net["layer_has_bias"][layer]:
            b, b_off = b_all[b_off:b_off + n_out], b_off + n_out
        wf, tf = net["weight_function"][layer], net["transfer"][layer]
        if wf == "dist":
            # as the model: squared distances summed input by input, and radbas(n) = exp(−b²·d²)
            # without the square root (exact RBF weights are large and cancel: rounding shows)
            d2 = np.zeros((len(a), n_out))
            for k in range(n_prev):
                d2 += (a[:, k, None] - w[None, :, k]) ** 2
            nearest = d2.argmin(axis=1)
            if tf == "radbas":
                a = np.exp(d2 * -(b * b))
                continue
            n = np.sqrt(d2) * b
        elif wf == "normprod":
            total = a.sum(axis=1, keepdims=True)
            safe = total >= DBL_MIN
            n = np.where(safe, a @ w.T / np.where(safe, total, 1.0), w.T[nearest])
        else:
            n = a @ w.T + b
        a = {"tansig": np.tanh, "radbas": lambda v: np.exp(-v * v), "purelin": lambda v: v}[tf](n)
    return a


def _read_system(kind: str, sys: dict, u: np.ndarray, w_all: np.ndarray, b_all: np.ndarray) -> np.ndarray:
    """One fuzzy system's normalised output ``(N,)`` from the flat files, per FUZZY_DOC."""
    premise = w_all[sys["premise_offset"]:sys["premise_offset"] + sys["n_premise"]]
    cons = b_all[sys["consequents_offset"]:sys["consequents_offset"] + sys["n_consequents"]]
    d = u.shape[1]
    if kind == "anfis-cluster":
        c, sigma = premise.reshape(2, sys["n_rules"], d)
        logw = -0.5 * (((u[:, None, :] - c[None]) / sigma[None]) ** 2).sum(axis=2)
        w = np.exp(logw - logw.max(axis=1, keepdims=True))
        return _weighted_linear(w, u, cons.reshape(sys["n_rules"], d + 1))
    mus, offset = [], 0
    for i, m in enumerate(sys["n_mfs"]):
        x = u[:, i:i + 1]
        if kind == "anfis-grid":
            a, b, c = premise[offset:offset + 3 * m].reshape(m, 3).T
            offset += 3 * m
            with np.errstate(divide="ignore", invalid="ignore"):
                left = np.where(b > a, (x - a) / (b - a), x >= b)
                right = np.where(c > b, (c - x) / (c - b), x <= b)
            mus.append(np.maximum(np.minimum(left, right), 0.0))
        else:
            centres = premise[offset:offset + m]
            offset += m
            seg = np.clip(np.searchsorted(centres, x[:, 0], side="right") - 1, 0, m - 2)
            lam = np.clip((x[:, 0] - centres[seg]) / (centres[seg + 1] - centres[seg]), 0.0, 1.0)
            mu = np.zeros((len(x), m))
            mu[np.arange(len(x)), seg], mu[np.arange(len(x)), seg + 1] = 1.0 - lam, lam
            mus.append(mu)
    w = mus[0]
    for mu in mus[1:]:                      # first input slowest
        w = (w[:, :, None] * mu[:, None, :]).reshape(len(u), -1)
    if kind == "fuzzy-ga":
        return w @ cons
    return _weighted_linear(w, u, cons.reshape(w.shape[1], d + 1))


def _weighted_linear(w: np.ndarray, u: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Σ_r (w_r / Σw) (p_r · [u, 1]); 0 where no rule fires. Sums run in index order, as
    the model and the C do: large consequents cancel, so the order shows at 1e-12."""
    total = ordered_sum(w, axis=1)
    f = ordered_sum(u[:, None, :] * p[None, :, :-1], axis=2) + p[:, -1]
    wbar = w / np.where(total > 0, total, 1.0)[:, None]
    return np.where(total > 0, ordered_sum(wbar * f, axis=1), 0.0)


def verify(files: dict, model, robot, n: int = N_VERIFY, seed: int = 0) -> list[Check]:
    """Read the files back and compare their J† with ``model.predict`` (≤ C_TOLERANCE) and their
    region's status with ``model.region_status`` on :func:`.verify.model_configurations`."""
    q = model_configurations(model, robot, n, seed)
    pinv = model.predict(q)
    allowed, note = model_allowed_error(model, q, pinv, C_TOLERANCE)
    return [check("text weights", predict_from_files(files, q), pinv, C_TOLERANCE, q,
                  pinv_element_name(robot.task_dim), allowed, note),
            status_check("text region status", status_from_files(files, q), model.region_status(q), q)]
