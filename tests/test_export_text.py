"""Text export: the weight files follow Appendix E's loader order, hold every value
exactly, and an independent loader written here reproduces the model's predictions."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from ikpipe.export import export_model, text
from ikpipe.export.thesis import TITAN_BIASES, TITAN_WEIGHTS, thesis_titan_mlp
from ikpipe.kinematics import load_robot
from ikpipe.models import get_family

TITAN_COLUMNS = [[1, 2, 3], [4], [5], [6]]


def tiny_mlp(robot_name: str, *, group_columns=None, features="angles", base_rotation=False, hidden=(5, 4),
             n: int = 200, seed: int = 3):
    """A quickly trained small mlp on DLS labels of ``robot_name`` (3 LM epochs)."""
    robot = load_robot(robot_name)
    rng = np.random.default_rng(seed)
    q = robot.lower + rng.random((n, robot.dof)) * (robot.upper - robot.lower)
    y = robot.dls(q, 0.01).reshape(n, -1)
    model = get_family("mlp")(hidden=list(hidden), trainer="lm", epochs=3, group_columns=group_columns,
                              features=features, base_rotation=base_rotation, seed=seed)
    return robot, model.fit(q, y, robot=robot)


def independent_loader(folder):
    """Read weights.txt/biases.txt with layout.json (as a controller's loader would) into
    a predict function; written from the file description only."""
    layout = json.loads((folder / "layout.json").read_text())
    weights = [float(line) for line in (folder / "weights.txt").read_text().splitlines()]
    biases = [float(line) for line in (folder / "biases.txt").read_text().splitlines()]
    nets, tw, tb = [], 0, 0   # Appendix E: one running index through each file
    for net in layout["networks"]:
        layers = []
        for n_in, n_out in zip(net["layer_sizes"][:-1], net["layer_sizes"][1:]):
            w = [[weights[tw + j * n_in + k] for k in range(n_in)] for j in range(n_out)]
            tw += n_in * n_out
            b = biases[tb:tb + n_out]
            tb += n_out
            layers.append((w, b))
        nets.append((net, layers))
    assert (tw, tb) == (len(weights), len(biases))
    task, dof = layout["task"], layout["dof"]

    def predict_one(q):
        joints = range(1, dof) if layout["base_rotation"] else range(dof)
        x = []
        for j in joints:
            x += [math.sin(q[j]), math.cos(q[j])] if layout["features"] == "sincos" and layout["revolute"][j] \
                else [q[j]]
        pinv = [0.0] * (dof * len(task))
        for net, layers in nets:
            a = [2 * (v - lo) / (hi - lo) - 1 for v, lo, hi in zip(x, net["x_min"], net["x_max"])]
            for li, (w, b) in enumerate(layers):
                s = [sum(wjk * ak for wjk, ak in zip(row, a)) + bj for row, bj in zip(w, b)]
                a = [2 / (1 + math.exp(-2 * v)) - 1 for v in s] if net["transfer"][li] == "tansig" else s
            for e, v, lo, hi in zip(net["outputs"], a, net["y_min"], net["y_max"]):
                pinv[e] = (v + 1) * (hi - lo) / 2 + lo
        if layout["base_rotation"]:
            c, s = math.cos(q[0]), math.sin(q[0])
            for r in range(dof):
                for a_row, b_row in (("x", "y"), ("wx", "wy")):
                    if a_row in task:
                        i, j = r * len(task) + task.index(a_row), r * len(task) + task.index(b_row)
                        pinv[i], pinv[j] = c * pinv[i] - s * pinv[j], s * pinv[i] + c * pinv[j]
        return pinv

    return lambda qs: np.array([predict_one(list(q)) for q in qs])


def test_thesis_titan_architecture_has_10260_weights_and_450_biases(tmp_path):
    robot = load_robot("titan2")
    model = thesis_titan_mlp(robot)
    files = text.build(model)
    assert len(files["weights.txt"].splitlines()) == TITAN_WEIGHTS == 10_260
    assert len(files["biases.txt"].splitlines()) == TITAN_BIASES == 450
    layout = files["layout.json"]
    assert [n["layer_sizes"] for n in layout["networks"]] == [[6, 18, 18, 18, 18]] + [[6, 30, 30, 30, 30, 6]] * 3
    assert (layout["n_weights"], layout["n_biases"]) == (10_260, 450)


@pytest.mark.parametrize("features,base_rotation", [("angles", False), ("sincos", True)])
def test_independent_loader_reproduces_grouped_titan_predictions(tmp_path, features, base_rotation):
    robot, model = tiny_mlp("titan2", group_columns=TITAN_COLUMNS, features=features, base_rotation=base_rotation)
    export_model(model, robot, ["text"], tmp_path)
    predict = independent_loader(tmp_path / "text")
    q = robot.lower + np.random.default_rng(11).random((50, robot.dof)) * (robot.upper - robot.lower)
    expected = model.predict(q)
    assert np.abs(expected).max() > 0.1   # a real, non-trivial prediction
    np.testing.assert_allclose(predict(q), expected, rtol=0, atol=1e-11 * np.abs(expected).max())


def test_values_are_exact_and_in_appendix_e_order(tmp_path):
    robot, model = tiny_mlp("titan2", group_columns=TITAN_COLUMNS)
    export_model(model, robot, ["text"], tmp_path)
    read = np.array([float(v) for v in (tmp_path / "text" / "weights.txt").read_text().split()])
    expected = []
    for net in model.networks_:        # network by network; layer by layer; W[neuron][input]
        for w in net["weights"]:
            for row in w:
                expected.extend(row)
    assert np.array_equal(read, np.array(expected))   # bit-exact
    biases = np.array([float(v) for v in (tmp_path / "text" / "biases.txt").read_text().split()])
    assert np.array_equal(biases, np.concatenate([b for net in model.networks_ for b in net["biases"]]))
    layout = json.loads((tmp_path / "text" / "layout.json").read_text())
    assert [n["outputs"] for n in layout["networks"]] == model.groups_
    assert layout["networks"][1]["outputs_pinv_1based"] == [[r, 4] for r in range(1, 7)]
    report = json.loads((tmp_path / "text" / "verification.json").read_text())
    assert report["checks"][0]["configurations"] >= 1000 and report["checks"][0]["max_relative_error"] <= 1e-12
