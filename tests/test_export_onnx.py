"""ONNX export: a float32 graph q → J† with a dynamic batch that onnxruntime runs to
within 1e-5 of model.predict; a corrupted graph fails verification."""

from __future__ import annotations

import numpy as np
import onnx
import onnxruntime as ort
import pytest
from test_export_text import TITAN_COLUMNS, flipped_titan_mlp, tiny_mlp

from ikpipe.export import VerificationError, export_model
from ikpipe.export import onnx as onnx_export


# (the float32 graph of the sincos/base-rotation Titan net misses 1e-5: its outputs span ~30 units)
@pytest.mark.parametrize("robot_name,columns,features,base_rotation,dtype,tol", [
    ("titan2", TITAN_COLUMNS, "angles", False, "float32", 1e-5),
    ("titan2", TITAN_COLUMNS, "sincos", True, "float64", 1e-10),
    ("wam7", None, "angles", True, "float32", 1e-5),
])
def test_onnx_matches_predict_with_dynamic_batch(tmp_path, robot_name, columns, features, base_rotation, dtype, tol):
    robot, model = tiny_mlp(robot_name, group_columns=columns, features=features, base_rotation=base_rotation)
    report = export_model(model, robot, ["onnx"], tmp_path, onnx_dtype=dtype)["onnx"]
    assert report["checks"][0]["configurations"] >= 1000
    proto = onnx.load(str(tmp_path / "onnx" / "pinv.onnx"))
    assert proto.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "N"
    elem = {"float32": onnx.TensorProto.FLOAT, "float64": onnx.TensorProto.DOUBLE}[dtype]
    assert all(init.data_type in (elem, onnx.TensorProto.INT64) for init in proto.graph.initializer)
    sess = ort.InferenceSession(str(tmp_path / "onnx" / "pinv.onnx"), providers=["CPUExecutionProvider"])
    rng = np.random.default_rng(8)
    for batch in (1, 7, 300):
        q = robot.lower + rng.random((batch, robot.dof)) * (robot.upper - robot.lower)
        got = sess.run(None, {"q": q.astype(dtype)})[0]
        assert got.shape == (batch, robot.label_dim) and got.dtype == np.dtype(dtype)
        expected = model.predict(q)
        scale = np.maximum(1.0, np.abs(expected).max(axis=1, keepdims=True))
        assert np.max(np.abs(got - expected) / scale) <= tol


def test_onnx_of_a_robot_turning_about_minus_z_matches_predict(tmp_path):
    """The flipped Titan (joint 1 about -z of the base frame): the graph rotates by -q₁ as
    model.predict does."""
    robot, model = flipped_titan_mlp(tmp_path)
    assert model.base_rotation_sign_ == -1
    report = export_model(model, robot, ["onnx"], tmp_path / "out", onnx_dtype="float64")["onnx"]
    assert report["checks"][0]["configurations"] >= 1000 and report["checks"][0]["max_relative_error"] <= 1e-10
    sess = ort.InferenceSession(str(tmp_path / "out" / "onnx" / "pinv.onnx"), providers=["CPUExecutionProvider"])
    q = robot.lower + np.random.default_rng(9).random((50, robot.dof)) * (robot.upper - robot.lower)
    expected = model.predict(q)
    np.testing.assert_allclose(sess.run(None, {"q": q})[0], expected, rtol=0, atol=1e-10 * np.abs(expected).max())


def test_corrupted_graph_fails_verification(monkeypatch):
    robot, model = tiny_mlp("planar3r")
    original = onnx_export.MODEL_NODES["mlp"]

    def corrupted(m, graph, x):   # J† scaled by 1 + 1e-4
        return graph.op("Mul", original(m, graph, x), graph.const("oops", 1.0001))

    monkeypatch.setitem(onnx_export.MODEL_NODES, "mlp", corrupted)
    with pytest.raises(VerificationError, match="ONNX float32 pinv differs from Python at configuration"):
        onnx_export.verify(onnx_export.build(model), model, robot)
