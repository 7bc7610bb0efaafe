"""The model interface (ikpipe.models.base, .preprocessing, .persistence): features, groups, normalisation,
base rotation, persistence."""

import json

import numpy as np
import pytest

from ikpipe.errors import IkpipeError
from ikpipe.kinematics import Robot, load_robot
from ikpipe.models import FAMILIES, get_family, load_model
from ikpipe.models.base import Model
from ikpipe.models.hyper import Hyper
from ikpipe.models.preprocessing import (check_base_rotation, check_groups, dls_cost_metric, group_output_map,
                                         groups_from_columns, mapminmax, mapminmax_reverse, minmax_range,
                                         output_groups, self_motion_penalty, task_rotation)


class Affine(Model):
    """Least-squares affine map on normalised arrays: a minimal family (not registered)."""

    family = "affine_test"

    class Hyper(Hyper):
        ridge: float = 0.0

    def _fit_core(self, x, y, *, val, callback, seed, group):
        xa = np.c_[x, np.ones(len(x))]
        coef = np.linalg.lstsq(xa, y, rcond=None)[0]
        if callback:
            callback(1, {"train_mse": float(np.mean((xa @ coef - y) ** 2))})
        return {"coef": coef, "parts": [coef[:-1], coef[-1]], "note": "affine"}, {"epochs": 1}

    def _predict_core(self, state, x):
        return x @ state["parts"][0] + state["parts"][1]


def labels(robot, n, seed=0, damping=0.05):
    q = np.random.default_rng(seed).uniform(robot.lower, robot.upper, (n, robot.dof))
    return q, robot.dls(q, damping).reshape(n, -1)


def test_mapminmax_maps_the_range_to_minus_one_one_and_back():
    x = np.random.default_rng(0).normal(size=(50, 3)) * [1, 10, 100]
    lo, hi = minmax_range(x)
    xn = mapminmax(x, lo, hi)
    np.testing.assert_allclose(xn.min(axis=0), -1, atol=1e-15)
    np.testing.assert_allclose(xn.max(axis=0), 1, atol=1e-15)
    np.testing.assert_allclose(mapminmax_reverse(xn, lo, hi), x, rtol=1e-14)


def test_a_constant_column_passes_with_unit_gain():
    x = np.c_[np.full(5, 3.0), np.arange(5.0)]
    lo, hi = minmax_range(x)
    np.testing.assert_allclose(mapminmax(x, lo, hi)[:, 0], -1.0)   # x − min − 1


def test_groups_from_columns_builds_the_titan_groups_of_figure_6_17():
    groups = groups_from_columns([[1, 2, 3], [4], [5], [6]], dof=6, task=6)
    assert [len(g) for g in groups] == [18, 6, 6, 6]
    assert groups[1] == [3, 9, 15, 21, 27, 33]            # J†[r, 3] = element 6r + 3
    pinv = np.arange(36.0).reshape(6, 6)
    np.testing.assert_array_equal(pinv.ravel()[groups[3]], pinv[:, 5])


def test_each_column_is_its_own_group_whatever_the_task():
    for dof, task in ((6, 6), (7, 6), (3, 2)):
        groups = output_groups(None, "each", dof, task)
        pinv = np.arange(dof * task, dtype=float).reshape(dof, task)      # J† is dof × task, row-major
        assert len(groups) == task
        for column, group in enumerate(groups):
            np.testing.assert_array_equal(pinv.ravel()[group], pinv[:, column])


COVER_COLUMNS = r"must cover every one of the J† column numbers 1\.\.3 exactly once"
LIST_OF_COLUMNS = r"group_columns must be a non-empty list of lists of J† column numbers 1\.\.3"


@pytest.mark.parametrize("cols, message", [
    ([[1, 2], [2, 3]], COVER_COLUMNS), ([[1, 2]], COVER_COLUMNS),
    ([[1, 2, 3, 4]], r"group_columns: 4 is not an integer in 1\.\.3"),
    ([[]], r"group_columns: every group must be a non-empty list of J† column numbers, got \[\]"),
    ([], LIST_OF_COLUMNS), ([[0, 1, 2]], r"group_columns: 0 is not an integer in 1\.\.3"), ("123", LIST_OF_COLUMNS)])
def test_column_groups_must_cover_every_column_exactly_once(cols, message):
    with pytest.raises(IkpipeError, match=message):
        groups_from_columns(cols, dof=3, task=3)


COVER_ELEMENTS = r"must cover every one of the J† element indices 0\.\.5 exactly once"


@pytest.mark.parametrize("groups, message", [
    ([[0, 1], [1, 2, 3, 4, 5]], COVER_ELEMENTS), ([[0, 1, 2]], COVER_ELEMENTS),
    ([[0, 1, 2, 3, 4, 5, 6]], r"groups: 6 is not an integer in 0\.\.5"),
    ([[]], r"groups: every group must be a non-empty list of J† element indices, got \[\]"),
    ([[0.5, 1, 2, 3, 4, 5]], r"groups: 0\.5 is not an integer in 0\.\.5")])
def test_element_groups_must_cover_every_element_exactly_once(groups, message):
    with pytest.raises(IkpipeError, match=message):
        check_groups(groups, 6)


def test_fit_rejects_bad_groups_and_unknown_hyper_parameters():
    robot = load_robot("planar3r")
    q, y = labels(robot, 30)
    with pytest.raises(IkpipeError, match="exactly once"):
        Affine(groups=[[0, 1, 2], [2, 3, 4, 5]]).fit(q, y, robot=robot)
    with pytest.raises(IkpipeError, match=r"^affine_test: hiden: unknown key; the keys are features, .*, ridge, got \[3\]$"):
        Affine(hiden=[3])
    with pytest.raises(IkpipeError, match="features"):
        Affine(features="quaternions").fit(q, y, robot=robot)


@pytest.mark.parametrize("name", ["planar3r", "titan2", "wam7"])
def test_dls_labels_satisfy_the_base_rotation_identity(name):
    """J†(q) = J†(q with q₁ = 0) · blockdiag(Rz(q₁))ᵀ on the robot's task rows (DESIGN.md Facts)."""
    robot = load_robot(name)
    q = np.random.default_rng(1).uniform(robot.lower, robot.upper, (40, robot.dof))
    q0 = q.copy()
    q0[:, 0] = 0.0
    rotated = robot.dls(q0, 0.05) @ task_rotation(robot.task, q[:, 0]).transpose(0, 2, 1)
    np.testing.assert_allclose(rotated, robot.dls(q, 0.05), rtol=0, atol=1e-10)


def test_base_rotation_model_learns_on_q2_to_qn_and_is_equivariant():
    robot = load_robot("titan2")
    q, y = labels(robot, 300)
    model = Affine(base_rotation=True).fit(q, y, robot=robot)
    # q1 by the rotation, q6 (roll about the TCP's own axis) as an invariant input
    assert model.input_features(q).shape == (300, 4)
    np.testing.assert_array_equal(model.input_features(q), q[:, 1:5])
    q0 = q.copy()
    q0[:, 0] = 0.0
    np.testing.assert_allclose(model.predict_pinv(q),
                               model.predict_pinv(q0) @ task_rotation(robot.task, q[:, 0]).transpose(0, 2, 1),
                               rtol=0, atol=1e-12)


def test_base_rotation_is_refused_when_the_task_breaks_the_symmetry(tmp_path):
    joint = "{type: revolute, a: 1.0, alpha_deg: 0, d: 0, min_deg: -90, max_deg: 90}"
    path = tmp_path / "xonly.yaml"
    # the first joint's twist tips the second's axis horizontal, so the arm moves along z too
    path.write_text(f"name: xonly\ntask: [x, z]\njoints:\n  - {joint.replace('alpha_deg: 0', 'alpha_deg: 90')}\n"
                    f"  - {joint}\n")
    robot = load_robot(path)
    q, y = labels(robot, 20)
    with pytest.raises(IkpipeError, match="base_rotation"):
        Affine(base_rotation=True).fit(q, y, robot=robot)


# -- joint 1 about −z of the base frame (Kinova URDFs: the base transform flips z) --------------------

def flipped_titan_text() -> str:
    """titan2's robot file with its base upside down (base transform Rx(180°)): joint 1 turns about
    −z of the base frame."""
    return load_robot("titan2").source_text.replace("name: titan2", "name: titan2_flipped").replace(
        "joints:\n", "base: {xyz: [0, 0, 0], rpy_deg: [180, 0, 0]}\njoints:\n", 1)


def rz_blocks(angle: np.ndarray) -> np.ndarray:
    """blockdiag(Rz(angle), Rz(angle)) ``(N, 6, 6)`` for the task rows x y z wx wy wz, written out
    here rather than taken from preprocessing.task_rotation."""
    c, s = np.cos(angle), np.sin(angle)
    rz = np.zeros((len(angle), 3, 3))
    rz[:, 0, 0], rz[:, 0, 1], rz[:, 1, 0], rz[:, 1, 1], rz[:, 2, 2] = c, -s, s, c, 1.0
    out = np.zeros((len(angle), 6, 6))
    out[:, :3, :3] = out[:, 3:, 3:] = rz
    return out


@pytest.mark.parametrize("axis,sign", [((0, 0, 1), 1), ((0, 0, -1), -1), ((0, 1e-13, -1), -1),
                                       ((0, 0.6, -0.8), None), ((1, 0, 0), None), ((0, 0, 0.5), None)])
def test_check_base_rotation_gives_the_sign_of_a_z_axis_and_refuses_any_other(axis, sign):
    task = ("x", "y", "z", "wx", "wy", "wz")
    if sign is not None:
        assert check_base_rotation(task, True, np.array(axis, float)) == sign
    else:
        with pytest.raises(IkpipeError, match=r"needs joint 1 to turn about the base z axis, but its axis is"):
            check_base_rotation(task, True, np.array(axis, float))


def test_kinematics_of_a_robot_turning_about_minus_z_satisfy_the_identity_with_angle_minus_q1():
    """J(q) = R(−q₁)·J(q₁=0) and J†(q) = J†(q₁=0)·R(−q₁)ᵀ from the flipped robot's own kinematics;
    the +z identity (angle +q₁) does not hold for it."""
    robot = Robot.from_yaml_text(flipped_titan_text())
    np.testing.assert_allclose(robot.base[:3, 2], (0, 0, -1), rtol=0, atol=1e-15)
    q = np.random.default_rng(1).uniform(robot.lower, robot.upper, (40, robot.dof))
    q0 = q.copy()
    q0[:, 0] = 0.0
    np.testing.assert_allclose(robot.jacobian(q), rz_blocks(-q[:, 0]) @ robot.jacobian(q0), rtol=0, atol=1e-12)
    # the DLS's rounding grows with the conditioning (cond J up to ~1e4 here): 1e-10, as the +z test above
    pinv, pinv0 = robot.dls(q, 0.05), robot.dls(q0, 0.05)
    np.testing.assert_allclose(pinv, pinv0 @ rz_blocks(-q[:, 0]).transpose(0, 2, 1), rtol=0, atol=1e-10)
    assert np.abs(pinv - pinv0 @ rz_blocks(q[:, 0]).transpose(0, 2, 1)).max() > 1.0


def test_base_rotation_model_of_a_robot_turning_about_minus_z():
    """A grnn with base_rotation on the flipped Titan rotates its regressor's J†(q₁=0) by −q₁, and
    equals the upright Titan's grnn turned by the base: J_flipped = B·J with B = blockdiag(Rx(180°))
    twice, so J†_flipped = J†·Bᵀ, and the grnn's weighted mean carries B's sign flips through."""
    flipped, upright = Robot.from_yaml_text(flipped_titan_text()), load_robot("titan2")
    q = np.random.default_rng(2).uniform(upright.lower, upright.upper, (300, upright.dof))
    models = [get_family("grnn")(spread=0.3, base_rotation=True).fit(q, r.dls(q, 0.05).reshape(300, -1), robot=r)
              for r in (flipped, upright)]
    assert [m.base_rotation_sign_ for m in models] == [-1, 1]
    assert models[0].input_joints_ == [1, 2, 3, 4]          # q₁ by the rotation, q₆ invariant
    qs = np.random.default_rng(3).uniform(upright.lower, upright.upper, (50, upright.dof))
    qs0 = qs.copy()
    qs0[:, 0] = 0.0
    got = models[0].predict_pinv(qs)
    np.testing.assert_allclose(got, models[0].predict_pinv(qs0) @ rz_blocks(-qs[:, 0]).transpose(0, 2, 1),
                               rtol=0, atol=1e-12 * np.abs(got).max())
    b = np.diag([1.0, -1.0, -1.0, 1.0, -1.0, -1.0])
    np.testing.assert_allclose(got, models[1].predict_pinv(qs) @ b.T, rtol=0, atol=1e-12 * np.abs(got).max())


def test_base_rotation_sign_is_saved_only_for_minus_z_and_loaded_back(tmp_path):
    flipped, upright = Robot.from_yaml_text(flipped_titan_text()), load_robot("titan2")
    for name, robot in (("flipped", flipped), ("upright", upright)):
        q, y = labels(robot, 100)
        Affine(base_rotation=True).fit(q, y, robot=robot).save(tmp_path / name)
    doc = json.loads((tmp_path / "flipped" / "model.json").read_text())
    assert doc["base_rotation_sign"] == -1
    assert "base_rotation_sign" not in json.loads((tmp_path / "upright" / "model.json").read_text())
    q, y = labels(flipped, 100)
    model = Affine(base_rotation=True).fit(q, y, robot=flipped)
    back = Affine.load(tmp_path / "flipped")
    assert back.base_rotation_sign_ == -1 and Affine.load(tmp_path / "upright").base_rotation_sign_ == 1
    np.testing.assert_array_equal(back.predict(q), model.predict(q))
    (tmp_path / "flipped" / "model.json").write_text(json.dumps({**doc, "base_rotation_sign": 2}))
    with pytest.raises(IkpipeError, match="base_rotation_sign 2 is neither 1 nor -1"):
        Affine.load(tmp_path / "flipped")


def test_sincos_features_of_revolute_joints():
    robot = load_robot("planar3r")
    q, y = labels(robot, 20)
    model = Affine(features="sincos").fit(q, y, robot=robot)
    x = model.input_features(q)
    np.testing.assert_array_equal(x[:, 0::2], np.sin(q))
    np.testing.assert_array_equal(x[:, 1::2], np.cos(q))


def test_groups_scatter_outputs_and_each_group_has_its_own_output_range():
    robot = load_robot("planar3r")
    q, y = labels(robot, 200)
    model = Affine(group_columns=[[2], [1]]).fit(q, y, robot=robot)
    whole = Affine().fit(q, y, robot=robot)
    # an affine least-squares fit is separable per output: the grouped model equals the whole one
    np.testing.assert_allclose(model.predict(q), whole.predict(q), rtol=0, atol=1e-10)
    np.testing.assert_array_equal(model.submodels_[0]["y_min"], y[:, [1, 3, 5]].min(axis=0))


def test_callback_sees_the_group_index():
    robot = load_robot("planar3r")
    q, y = labels(robot, 50)
    seen = []
    Affine(group_columns=[[1], [2]]).fit(q, y, robot=robot, callback=lambda step, m: seen.append(m["group"]))
    assert seen == [0, 1]


def test_save_load_round_trip_is_exact_and_bytes_are_stable(tmp_path):
    robot = load_robot("wam7")
    q, y = labels(robot, 100)
    model = Affine(features="sincos", base_rotation=True, group_columns=[[1, 2, 3], [4, 5, 6]])
    model.fit(q, y, robot=robot, dataset_hash="f00d")
    model.save(tmp_path / "a")
    model.save(tmp_path / "b")
    for name in ("model.json", "arrays.npz"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()
    back = Affine.load(tmp_path / "a")
    np.testing.assert_array_equal(back.predict(q), model.predict(q))
    assert back.dataset_hash_ == "f00d" and back.groups_ == model.groups_ and back.task_ == list(robot.task)
    doc = json.loads((tmp_path / "a" / "model.json").read_text())
    assert doc["family"] == "affine_test" and doc["dataset_hash"] == "f00d"
    with np.load(tmp_path / "a" / "arrays.npz", allow_pickle=False) as npz:
        assert "g0.coef" in npz.files and "g1.parts.1" in npz.files


def test_load_errors_are_user_errors(tmp_path):
    with pytest.raises(IkpipeError, match="does not exist"):
        load_model(tmp_path)
    (tmp_path / "model.json").write_text("{not json")
    with pytest.raises(IkpipeError, match="JSON"):
        load_model(tmp_path)
    (tmp_path / "model.json").write_text(json.dumps({"format": "ikpipe-model", "family": "nope"}))
    with pytest.raises(IkpipeError, match="unknown model family"):
        load_model(tmp_path)


def test_registry_lists_mlp_and_names_known_families_on_error():
    assert FAMILIES["mlp"].family == "mlp"
    with pytest.raises(IkpipeError, match="mlp"):
        get_family("svm")


def test_the_dls_cost_metric_is_the_excess_of_eq_2_20_over_the_dls_solution():
    """For θ̇ = θ̇* + e, ‖ẋ − Jθ̇‖² + λ²‖θ̇‖² − (the same at θ̇*) = eᵀ(JᵀJ + λ²I)e, with θ̇* the DLS
    solution of eq. 2.24 (solved here from the normal equations 2.23)."""
    rng = np.random.default_rng(3)
    jac, xdot, e = rng.normal(size=(5, 3, 4)), rng.normal(size=(5, 3)), rng.normal(size=(5, 4))
    damping = 0.3
    best = np.linalg.solve(np.einsum("nki,nkj->nij", jac, jac) + damping ** 2 * np.eye(4),
                           np.einsum("nki,nk->ni", jac, xdot)[..., None])[..., 0]

    def cost(v):
        return np.sum((xdot - np.einsum("nki,ni->nk", jac, v)) ** 2, axis=1) + damping ** 2 * np.sum(v ** 2, axis=1)

    metric = dls_cost_metric(jac, damping)
    np.testing.assert_allclose(cost(best + e) - cost(best), np.einsum("ni,nij,nj->n", e, metric, e), rtol=1e-10)


def test_a_groups_output_map_weighs_each_column_by_the_metric_and_columns_apart():
    """‖L·e‖² of a group mixing whole and partial columns, with the errors in mapminmax units, against
    Σ over the group's columns of e_cᵀ·M·e_c on the rows the group holds (J† units)."""
    rng = np.random.default_rng(4)
    dof, task, n = 3, 2, 6
    a = rng.normal(size=(n, dof, dof))
    metric = a @ a.transpose(0, 2, 1) + 0.1 * np.eye(dof)
    outputs = [0, 1, 3, 5]                       # J†[0, 0], J†[0, 1], J†[1, 1], J†[2, 1]
    scale = rng.uniform(0.5, 2.0, len(outputs))
    e_norm = rng.normal(size=(n, len(outputs)))
    e = e_norm * scale                           # J† units
    want = np.zeros(n)
    for c in range(task):
        held = [(i, o // task) for i, o in enumerate(outputs) if o % task == c]
        idx, rows = [i for i, _ in held], [r for _, r in held]
        want += np.einsum("ni,nij,nj->n", e[:, idx], metric[:, rows][:, :, rows], e[:, idx])
    mapped = np.einsum("nik,nk->ni", group_output_map(metric, outputs, task, scale), e_norm)
    np.testing.assert_allclose(np.sum(mapped ** 2, axis=1), want, rtol=1e-10)


def test_the_dls_cost_metric_is_unchanged_by_a_base_rotation():
    """JᵀJ at q and at q with q₁ turned: the base rotation is orthogonal on the task rows, so the
    metric of the regressor labels (learned at q₁ = 0) is that of the data's configurations."""
    robot = load_robot("titan2")
    q = np.random.default_rng(5).uniform(robot.lower, robot.upper, (20, robot.dof))
    turned = q.copy()
    turned[:, 0] = 0.0
    np.testing.assert_allclose(dls_cost_metric(robot.jacobian(q), 0.01), dls_cost_metric(robot.jacobian(turned), 0.01),
                               rtol=0, atol=1e-9)


def test_the_self_motion_penalty_charges_null_space_errors_at_the_mean_squared_singular_value():
    """For a 6 x 7 Jacobian (the WAM's shape): an error along J's null space (J·n = 0, found here by
    solving J n = 0 with one free component) costs ν‖n‖², ν = Σσᵢ²/6 = ‖J‖²_F/6; an error in J's row
    space (Jᵀu) costs nothing; a 6 x 6 Jacobian has no penalty at all."""
    rng = np.random.default_rng(7)
    jac = rng.normal(size=(3, 6, 7))
    null = np.concatenate([np.linalg.solve(jac[:, :, :6], -jac[:, :, 6:])[..., 0], np.ones((3, 1))], axis=1)
    penalty = self_motion_penalty(jac)
    nu = np.sum(jac ** 2, axis=(1, 2)) / 6
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", null, penalty, null), nu * np.sum(null ** 2, axis=1),
                               rtol=1e-10)
    row = np.einsum("nki,nk->ni", jac, rng.normal(size=(3, 6)))
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", row, penalty, row), 0.0, atol=1e-9)
    assert not self_motion_penalty(rng.normal(size=(2, 6, 6))).any()

