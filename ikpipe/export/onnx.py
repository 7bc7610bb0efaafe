"""Learned J† as an ONNX graph: ``q (N, dof)`` → ``pinv (N, dof*task)``, float32 by
default (float64 on request), dynamic batch N, built with ``onnx.helper``/
``numpy_helper`` and checked with onnxruntime against ``model.predict``
(float32: ≤ ONNX_TOLERANCE = 1e-5; float64: ≤ 1e-10).

float32 limits: the output layer's rounding error is about 6e-8 × (y_max − y_min)/2
× Σ|W_out·h|, so a network whose outputs span tens of units (the Titan's rotation
columns in inches) exceeds 1e-5 (measured: 2e-5 for 15-epoch LM titan2 nets, 9e-6
for a planar3r 4×30 net); verification then fails and says so, and
``dtype="float64"`` is the way out.

The graph holds the whole of ``model.predict``: input features (Gather, Sin,
Cos), the family's regressor, and the base rotation J†·blockdiag(Rz(s·q₁))ᵀ
(s = ``model.base_rotation_sign_``, ±1).

The family's entry of :data:`MODEL_NODES`, ``nodes(model, graph: Graph, x: str) -> str``,
adds nodes mapping the feature tensor named ``x`` ``(N, n_in)`` to a tensor
``(N, dof*task)`` (all J† elements before the base rotation) and returns its name.
"""

from __future__ import annotations

import numpy as np
import onnx
from onnx import TensorProto, helper, numpy_helper

from ..errors import IkpipeError
from .verify import (N_VERIFY, ONNX_TOLERANCE, Check, VerificationError, check, model_configurations,
                     pinv_element_name)

OPSET = 17
FILE = "pinv.onnx"


DTYPES = {"float32": (np.float32, TensorProto.FLOAT, ONNX_TOLERANCE), "float64": (np.float64, TensorProto.DOUBLE, 1e-10)}


class Graph:
    """Accumulates ONNX nodes and float (``dtype``) / int64 initialisers under unique names."""

    def __init__(self, dtype=np.float32):
        self.dtype = dtype
        self.nodes: list[onnx.NodeProto] = []
        self.initializers: list[onnx.TensorProto] = []
        self._count = 0

    def _name(self, hint: str) -> str:
        self._count += 1
        return f"{hint}_{self._count}"

    def const(self, hint: str, value, dtype=None) -> str:
        """An initialiser holding ``value`` as ``dtype`` (default: the graph's float type)."""
        name = self._name(hint)
        self.initializers.append(numpy_helper.from_array(np.asarray(value, dtype=dtype or self.dtype), name))
        return name

    def op(self, op_type: str, *inputs: str, hint: str | None = None, **attrs) -> str:
        """Add one node with a single output; returns the output's name."""
        out = self._name(hint or op_type.lower())
        self.nodes.append(helper.make_node(op_type, list(inputs), [out], **attrs))
        return out


def mlp_onnx_nodes(model, graph: Graph, x: str) -> str:
    """The mlp regressor: per network mapminmax, MatMul+Add(+Tanh) layers, reverse mapminmax;
    the networks' outputs concatenated and permuted into J† element order."""
    outs, order = [], []
    for g, net in enumerate(model.networks_):
        x_min = np.asarray(net["x_min"], np.float64)
        gain = 2.0 / (np.asarray(net["x_max"], np.float64) - x_min)
        a = graph.op("Sub", graph.op("Mul", graph.op("Sub", x, graph.const("x_min", x_min)),
                                     graph.const("x_gain", gain)), graph.const("one", 1.0), hint=f"g{g}_in")
        layers = list(zip(net["weights"], net["biases"]))
        for li, (w, b) in enumerate(layers):
            a = graph.op("Add", graph.op("MatMul", a, graph.const(f"g{g}_w{li + 1}", np.asarray(w).T)),
                         graph.const(f"g{g}_b{li + 1}", b))
            if li < len(layers) - 1:
                a = graph.op("Tanh", a)
        half = (np.asarray(net["y_max"], np.float64) - np.asarray(net["y_min"], np.float64)) / 2.0
        outs.append(graph.op("Add", graph.op("Mul", graph.op("Add", a, graph.const("one", 1.0)),
                                             graph.const("y_half", half)), graph.const("y_min", net["y_min"])))
        order += [int(e) for e in net["outputs"]]
    joined = graph.op("Concat", *outs, axis=1) if len(outs) > 1 else outs[0]
    position = np.argsort(order)   # element e sits at column position[e] of the concatenation
    return graph.op("Gather", joined, graph.const("order", position, np.int64), axis=1)


MODEL_NODES = {"mlp": mlp_onnx_nodes}
"""Family → builder of its regressor's nodes (see the module docstring)."""


def _features(model, graph: Graph, q: str) -> str:
    """Nodes computing Model.input_features: gather from [q, sin q, cos q]."""
    dof = model.dof_
    index = []
    for j in model.input_joints_:
        if model.features_ == "sincos" and model.revolute_[j]:
            index += [dof + j, 2 * dof + j]
        else:
            index.append(j)
    source = q
    if model.features_ == "sincos":
        source = graph.op("Concat", q, graph.op("Sin", q), graph.op("Cos", q), axis=1)
    return graph.op("Gather", source, graph.const("feature_index", index, np.int64), axis=1, hint="x")


def _rotation(model, graph: Graph, q: str, flat: str) -> str:
    """J† ← J†·blockdiag(Rz(s·q₁))ᵀ over the task rows (as preprocessing.task_rotation, s =
    ``model.base_rotation_sign_``), ``(N, dof*task)``."""
    dof, task = model.dof_, list(model.task_)
    m = len(task)
    pinv = graph.op("Reshape", flat, graph.const("shape3", [-1, dof, m], np.int64))
    q1 = graph.op("Reshape", graph.op("Gather", q, graph.const("i0", [0], np.int64), axis=1),
                  graph.const("shape_n11", [-1, 1, 1], np.int64))
    if model.base_rotation_sign_ == -1:   # a node only then: the graphs of +z robots stay as they were
        q1 = graph.op("Neg", q1)
    c, s = graph.op("Cos", q1), graph.op("Sin", q1)
    cols = [graph.op("Gather", pinv, graph.const(f"col{k}", [k], np.int64), axis=2) for k in range(m)]
    for a, b in (("x", "y"), ("wx", "wy")):
        if a in task:
            i, j = task.index(a), task.index(b)
            ci, cj = cols[i], cols[j]
            cols[i] = graph.op("Sub", graph.op("Mul", ci, c), graph.op("Mul", cj, s))
            cols[j] = graph.op("Add", graph.op("Mul", ci, s), graph.op("Mul", cj, c))
    rotated = graph.op("Concat", *cols, axis=2)
    return graph.op("Reshape", rotated, graph.const("shape2", [-1, dof * m], np.int64))


def check_supported(model) -> None:
    """IkpipeError unless ``model`` has an ONNX graph here (the caller checks before any other export work)."""
    if model.family not in MODEL_NODES:
        raise IkpipeError(f"ONNX export not supported for {model.family} yet; export it as c or text "
                          "(ONNX covers mlp models)")
    if model.features_ == "jacobian":
        raise IkpipeError("ONNX export of a model with features: jacobian is not supported (the graph "
                          "would need the robot's kinematics); export it as c or text")


def build(model, dtype: str = "float32") -> bytes:
    """Serialized, checked ONNX model of ``model.predict`` in ``dtype`` (float32 or float64)."""
    check_supported(model)
    nodes = MODEL_NODES[model.family]
    if dtype not in DTYPES:
        raise IkpipeError(f"ONNX dtype must be one of {', '.join(DTYPES)}, got {dtype!r}")
    np_type, onnx_type, _ = DTYPES[dtype]
    graph = Graph(np_type)
    dof, n_out = model.dof_, model.dof_ * model.task_dim_
    y = nodes(model, graph, _features(model, graph, "q"))
    if model.base_rotation_:
        y = _rotation(model, graph, "q", y)
    graph.nodes.append(helper.make_node("Identity", [y], ["pinv"]))
    g = helper.make_graph(
        graph.nodes, f"ikpipe_{model.family}_{model.robot_name_ or 'robot'}",
        [helper.make_tensor_value_info("q", onnx_type, ["N", dof])],
        [helper.make_tensor_value_info("pinv", onnx_type, ["N", n_out])],
        graph.initializers)
    proto = helper.make_model(g, producer_name="ikpipe", opset_imports=[helper.make_opsetid("", OPSET)],
                              doc_string="q (rad / length unit) -> J-dagger flattened row-major, "
                                         "pinv[:, r*task + c] = J-dagger[r, c]")
    proto.ir_version = 8
    helper.set_model_props(proto, {"robot": str(model.robot_name_), "family": model.family,
                                   "task": ",".join(model.task_), "dataset_hash": str(model.dataset_hash_)})
    onnx.checker.check_model(proto, full_check=True)
    return proto.SerializeToString()


def run(data: bytes, q: np.ndarray, dtype: str = "float32") -> np.ndarray:
    """Evaluate the serialized graph with onnxruntime (CPU, one thread): ``(N, dof*task)`` float64."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = opts.inter_op_num_threads = 1
    sess = ort.InferenceSession(data, opts, providers=["CPUExecutionProvider"])
    return sess.run(["pinv"], {"q": np.asarray(q, DTYPES[dtype][0])})[0].astype(np.float64)


def verify(data: bytes, model, robot, n: int = N_VERIFY, seed: int = 0, dtype: str = "float32") -> list[Check]:
    """Compare onnxruntime's output with ``model.predict`` (≤ the dtype's tolerance)."""
    q = model_configurations(model, robot, n, seed)
    try:
        return [check(f"ONNX {dtype} pinv", run(data, q, dtype), model.predict(q), DTYPES[dtype][2], q,
                      pinv_element_name(robot.task_dim))]
    except VerificationError as exc:
        if dtype != "float32":
            raise
        raise VerificationError(f"{exc}. float32 rounding of this model's output range exceeds the tolerance; "
                                "export the graph in float64 (--onnx-dtype float64)") from None
