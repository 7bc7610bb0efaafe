"""Text export: the weight files follow Appendix E's loader order, hold every value
exactly, and an independent loader written here reproduces the model's predictions."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from test_models_base import flipped_titan_text

from ikpipe.export import export_model, text
from thesis_titan import TITAN_BIASES, TITAN_WEIGHTS, thesis_titan_mlp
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
        x = []
        for j in layout["input_joints"]:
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
            angle = layout.get("base_rotation_sign", 1) * q[0]   # -1: joint 1 turns about -z
            c, s = math.cos(angle), math.sin(angle)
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


def flipped_titan_mlp(tmp_path):
    """(robot, a small MLP with base_rotation) for the Titan whose joint 1 turns about −z of the base."""
    path = tmp_path / "flipped.yaml"
    path.write_text(flipped_titan_text(), encoding="utf-8")
    return tiny_mlp(str(path), group_columns=TITAN_COLUMNS, features="sincos", base_rotation=True)


def test_layout_of_a_robot_turning_about_minus_z_gives_the_sign_and_reads_back(tmp_path):
    """base_rotation_sign -1 in the layout of the flipped Titan (none for the upright one), and the
    independent loader, rotating by -q_1 as the layout says, reproduces the model."""
    robot, model = flipped_titan_mlp(tmp_path)
    export_model(model, robot, ["text"], tmp_path / "out")
    layout = json.loads((tmp_path / "out" / "text" / "layout.json").read_text())
    assert layout["base_rotation_sign"] == -1 and "Rz(-q_1)" in layout["base_rotation_doc"]
    assert layout["format_version"] == 5           # a version-4 reader, blind to the sign, refuses it
    upright = text.build(tiny_mlp("titan2", base_rotation=True)[1])["layout.json"]
    assert "base_rotation_sign" not in upright and upright["format_version"] == 4
    q = robot.lower + np.random.default_rng(12).random((50, robot.dof)) * (robot.upper - robot.lower)
    expected = model.predict(q)
    np.testing.assert_allclose(independent_loader(tmp_path / "out" / "text")(q), expected, rtol=0,
                               atol=1e-11 * np.abs(expected).max())
    np.testing.assert_allclose(text.predict_from_files(text.build(model), q), expected, rtol=0,
                               atol=1e-12 * np.abs(expected).max())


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


# -- kernel and fuzzy families (issues 7, 8): same three files, read back from the layout's formulas --

def _read_files(folder):
    layout = json.loads((folder / "layout.json").read_text())
    weights = [float(line) for line in (folder / "weights.txt").read_text().splitlines()]
    biases = [float(line) for line in (folder / "biases.txt").read_text().splitlines()]
    return layout, weights, biases


def _features(layout, q):
    joints = range(1, layout["dof"]) if layout["base_rotation"] else range(layout["dof"])
    x = []
    for j in joints:
        x += [math.sin(q[j]), math.cos(q[j])] if layout["features"] == "sincos" and layout["revolute"][j] \
            else [q[j]]
    return x


def _scatter(pinv, net, v):
    for e, vn, lo, hi in zip(net["outputs"], v, net["y_min"], net["y_max"]):
        pinv[e] = (vn + 1) * (hi - lo) / 2 + lo


def _normalise(x, net):
    return [2 * (v - lo) / (hi - lo) - 1 for v, lo, hi in zip(x, net["x_min"], net["x_max"])]


def kernel_loader(folder):
    """radbas/dist layer then dotprod or normprod, per the layout's function formulas."""
    layout, weights, biases = _read_files(folder)

    def predict_one(q):
        pinv = [0.0] * (layout["dof"] * len(layout["task"]))
        for net in layout["networks"]:
            n_in, n_hidden, n_out = net["layer_sizes"]
            tw, tb = net["weights_offset"], net["biases_offset"]
            centres = [weights[tw + j * n_in: tw + (j + 1) * n_in] for j in range(n_hidden)]
            out_w = [weights[tw + n_in * n_hidden + k * n_hidden: tw + n_in * n_hidden + (k + 1) * n_hidden]
                     for k in range(n_out)]
            spread_b = biases[tb:tb + n_hidden]
            u = _normalise(_features(layout, q), net)
            dist = [math.sqrt(sum((uk - ck) ** 2 for uk, ck in zip(u, c))) for c in centres]
            a = [math.exp(-(d * b) ** 2) for d, b in zip(dist, spread_b)]
            if net["weight_function"][1] == "normprod":
                total = sum(a)
                nearest = min(range(n_hidden), key=lambda j: dist[j])
                v = [sum(w * aj for w, aj in zip(row, a)) / total if total >= 2.2250738585072014e-308
                     else row[nearest] for row in out_w]
            else:
                v = [sum(w * aj for w, aj in zip(row, a)) + b
                     for row, b in zip(out_w, biases[tb + n_hidden: tb + n_hidden + n_out])]
            _scatter(pinv, net, v)
        return pinv

    return lambda qs: np.array([predict_one(list(q)) for q in qs])


def fuzzy_loader(folder):
    """Grid/cluster ANFIS and Fuzzy-GA systems, per the layout's FUZZY formulas."""
    layout, weights, biases = _read_files(folder)

    def tri(u, a, b, c):
        left = (u - a) / (b - a) if b > a else float(u >= b)
        right = (c - u) / (c - b) if c > b else float(u <= b)
        return max(0.0, min(left, right))

    def grid_rules(mu_per_input):   # all MF combinations, first input slowest
        rules = [1.0]
        for mus in mu_per_input:
            rules = [w * m for w in rules for m in mus]
        return rules

    def system(kind, s, u):
        d = len(u)
        prem = weights[s["premise_offset"]:s["premise_offset"] + s["n_premise"]]
        cons = biases[s["consequents_offset"]:s["consequents_offset"] + s["n_consequents"]]
        if kind == "fuzzy-ga":
            mus, o = [], 0
            for i, m in enumerate(s["n_mfs"]):
                c = prem[o:o + m]
                o += m
                j = max(0, min(m - 2, max(k for k in range(m) if c[k] <= u[i]) if c[0] <= u[i] else 0))
                lam = min(1.0, max(0.0, (u[i] - c[j]) / (c[j + 1] - c[j])))
                mus.append([1 - lam if k == j else lam if k == j + 1 else 0.0 for k in range(m)])
            return sum(w * t for w, t in zip(grid_rules(mus), cons))
        if kind == "anfis-grid":
            mus, o = [], 0
            for i, m in enumerate(s["n_mfs"]):
                mus.append([tri(u[i], *prem[o + 3 * k: o + 3 * k + 3]) for k in range(m)])
                o += 3 * m
            w = grid_rules(mus)
        else:
            r = s["n_rules"]
            logw = [-0.5 * sum(((u[i] - prem[k * d + i]) / prem[r * d + k * d + i]) ** 2 for i in range(d))
                    for k in range(r)]
            w = [math.exp(v - max(logw)) for v in logw]
        total = sum(w)
        f = [sum(cons[k * (d + 1) + i] * u[i] for i in range(d)) + cons[k * (d + 1) + d] for k in range(len(w))]
        return sum(wk / total * fk for wk, fk in zip(w, f)) if total > 0 else 0.0

    def predict_one(q):
        pinv = [0.0] * (layout["dof"] * len(layout["task"]))
        for net in layout["networks"]:
            u = _normalise(_features(layout, q), net)
            _scatter(pinv, net, [system(net["kind"], s, u) for s in net["systems"]])
        return pinv

    return lambda qs: np.array([predict_one(list(q)) for q in qs])


def _planar_data(n=300, seed=5):
    robot = load_robot("planar3r")
    q = robot.lower + np.random.default_rng(seed).random((n, robot.dof)) * (robot.upper - robot.lower)
    return robot, q, robot.dls(q, 0.01).reshape(n, -1)


@pytest.mark.parametrize("family,hyper", [
    ("rbf", {"design": "exact", "spread": 0.6}),
    ("rbf", {"design": "incremental", "spread": 0.5, "max_neurons": 25, "group_columns": [[1], [2]]}),
    ("grnn", {"spread": 0.2}),
    ("grnn", {"spread": 0.001}),   # every weight underflows away from the samples: nearest-sample fallback
])
def test_kernel_text_export_read_back_by_an_independent_loader(tmp_path, family, hyper):
    robot, q, y = _planar_data()
    model = get_family(family)(**hyper).fit(q, y, robot=robot)
    export_model(model, robot, ["text"], tmp_path)
    layout = json.loads((tmp_path / "text" / "layout.json").read_text())
    assert [n["transfer"] for n in layout["networks"]] == [["radbas", "purelin"]] * len(model.groups_)
    assert layout["n_weights"] == sum(len(s["centres"]) * (3 + len(s["outputs"])) for s in model.submodels_)
    q_test = robot.lower + np.random.default_rng(8).random((20, 3)) * (robot.upper - robot.lower)
    expected = model.predict(q_test)
    if hyper.get("spread") == 0.001:
        assert model.count_fallbacks(q_test) == 20
    np.testing.assert_allclose(kernel_loader(tmp_path / "text")(q_test), expected, rtol=0,
                               atol=1e-11 * np.abs(expected).max())


@pytest.mark.parametrize("family,hyper", [
    ("anfis", {"n_mfs": 3, "epochs": 2, "workers": 1}),
    ("anfis", {"partition": "cluster", "n_rules": 4, "epochs": 2, "workers": 1, "features": "sincos",
               "base_rotation": True}),
    ("fuzzy_ga", {"generations": 2, "population": 6, "parents": 3}),
    ("fuzzy_ga", {"generations": 2, "population": 6, "parents": 3, "consequents": "least_squares"}),
    ("fuzzy_ga", {"generations": 2, "population": 6, "parents": 3, "consequents": "least_squares",
                  "shared_partition": True, "smoothing": 1e-3}),
])
def test_fuzzy_text_export_read_back_by_an_independent_loader(tmp_path, family, hyper):
    robot, q, y = _planar_data()
    model = get_family(family)(**hyper).fit(q, y, robot=robot)
    export_model(model, robot, ["text"], tmp_path)
    layout = json.loads((tmp_path / "text" / "layout.json").read_text())
    assert sum(len(n["systems"]) for n in layout["networks"]) == 6     # one system per J† element
    q_test = robot.lower + np.random.default_rng(9).random((20, 3)) * (robot.upper - robot.lower)
    expected = model.predict(q_test)
    assert np.abs(expected).max() > 0.1
    got = fuzzy_loader(tmp_path / "text")(q_test)
    if layout["base_rotation"]:   # the loader above reads the regressor; rotate as the layout says
        c, s = np.cos(q_test[:, :1]), np.sin(q_test[:, :1])
        p = got.reshape(-1, 3, 2).copy()
        got = np.stack([p[:, :, 0] * c - p[:, :, 1] * s, p[:, :, 0] * s + p[:, :, 1] * c], axis=2).reshape(-1, 6)
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11 * np.abs(expected).max())
    report = json.loads((tmp_path / "text" / "verification.json").read_text())
    assert report["checks"][0]["max_relative_error"] <= 1e-12


def test_exact_rbf_exports_allow_rounding_of_their_cancelling_sums_but_not_a_wrong_weight(tmp_path):
    """Exact-RBF weights are large and cancel; the allowed error grows with Σ|a_j w_j| (computed
    here directly), and a single changed weight is still caught."""
    from ikpipe.export.verify import C_TOLERANCE, SUM_ROUNDING, VerificationError, configurations, \
        model_allowed_error, rbf_output_sum_scale

    robot, q, y = _planar_data(400)
    model = get_family("rbf")(design="exact", spread=0.9, regularization=1e-9).fit(q, y, robot=robot)
    sub = model.submodels_[0]
    qc = configurations(robot, 50, 0)
    u = model.input_features(qc)           # input_scaling none: the features are the kernel inputs
    a = np.exp(-(sub["b"] ** 2) * ((u[:, None, :] - sub["centres"][None]) ** 2).sum(axis=2))
    direct = (a @ np.abs(sub["weights"]) + np.abs(sub["bias"])).max(axis=1)
    np.testing.assert_allclose(rbf_output_sum_scale(model, qc), direct, rtol=1e-10)
    assert direct.max() > 1e3 * np.abs(model.predict(qc)).max()     # a strongly cancelling design
    allowed, note = model_allowed_error(model, qc, model.predict(qc), C_TOLERANCE)
    assert allowed.min() >= C_TOLERANCE and allowed.max() == pytest.approx(
        max(C_TOLERANCE, (SUM_ROUNDING * np.finfo(float).eps * direct
                          / np.maximum(1, np.abs(model.predict(qc)).max(axis=1))).max()))
    files = text.build(model)
    assert text.verify(files, model, robot)[0].max_ratio <= 1.0
    lines = files["weights.txt"].splitlines()
    k = 400 * 3 + 7                              # an output-layer weight (after the 400 x 3 centres)
    lines[k] = "%.17g" % (float(lines[k]) * (1 + 1e-9))
    with pytest.raises(VerificationError, match="text weights differs"):
        text.verify({**files, "weights.txt": "\n".join(lines) + "\n"}, model, robot)
