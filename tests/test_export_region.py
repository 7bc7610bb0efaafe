"""The exports' region guard: the C ``PREFIX_pinv``/``PREFIX_step`` return 0 inside the
working region a model was trained on, else OUTSIDE_JOINT_BOX (1) | OUTSIDE_TASK_REGION (2);
checked against a status computed here from the spec values and robot.fk alone (not
Region.status), on configurations inside and outside; the exact DLS returns 0; the text
layout carries the region with which a controller computes the same status."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ikpipe.export import VerificationError, c, dls_c, export_model
from ikpipe.export.cbuild import run_harness
from ikpipe.kinematics import Robot, load_robot
from ikpipe.models import get_family
from ikpipe.region import region_from_spec

SPECS = {
    "titan2": {"radius": 10.0, "cone_deg": 30.0,
               "joints_deg": [[-30, 30], [40, 78], [-140, -80], [0, 60], [-30, 30], None]},
    "planar3r": {"radius": 0.4, "cone_deg": 30.0, "joints_deg": [[0, 40], [40, 100], [40, 100]]},
}


def _spec_box(robot, spec):
    """Joint box (rad) of a spec: its joints_deg entries, the robot's limits where null."""
    lower, upper = robot.lower.copy(), robot.upper.copy()
    for i, entry in enumerate(spec.get("joints_deg") or [None] * robot.dof):
        if entry is not None:
            lower[i], upper[i] = np.deg2rad(entry[0]), np.deg2rad(entry[1])
    return lower, upper


def oracle_status(robot, spec, q):
    """The status written from the spec: bit 1 if a non-continuous joint leaves the box; bit 2
    if the TCP is farther than radius from the reference TCP, or leaves the box of offsets, or
    the tool z axis is more than cone_deg away from the reference's."""
    lower, upper = _spec_box(robot, spec)
    status = np.zeros(len(q), np.int64)
    for i, joint in enumerate(robot.joints):
        if not joint.continuous:
            status[(q[:, i] < lower[i]) | (q[:, i] > upper[i])] |= 1
    if not {"radius", "box", "cone_deg"} & set(spec):
        return status
    ref_q = np.deg2rad(spec["reference_deg"]) if "reference_deg" in spec else robot.home
    ref, pose = robot.fk(ref_q)[0], robot.fk(q)
    offset = pose[:, :3, 3] - ref[:3, 3]
    inside = np.ones(len(q), bool)
    if "radius" in spec:
        inside &= np.linalg.norm(offset, axis=1) <= spec["radius"]
    if "box" in spec:
        box = np.asarray(spec["box"])
        inside &= ((offset >= box[:, 0]) & (offset <= box[:, 1])).all(axis=1)
    if "cone_deg" in spec:
        z, z_ref = pose[:, :3, 2], ref[:3, 2]
        cos = (z @ z_ref) / (np.linalg.norm(z, axis=1) * np.linalg.norm(z_ref))
        inside &= np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) <= spec["cone_deg"]
    status[~inside] |= 2
    return status


def _inside(robot, spec, n, seed):
    """Up to n configurations uniform in the spec's joint box that the oracle puts inside."""
    lower, upper = _spec_box(robot, spec)
    q = lower + np.random.default_rng(seed).random((200 * n, robot.dof)) * (upper - lower)
    return q[oracle_status(robot, spec, q) == 0][:n]


def region_mlp(robot_name, spec, n=200, seed=3):
    """A small mlp (3 LM epochs) fitted on DLS labels drawn inside ``spec``'s region."""
    robot = load_robot(robot_name)
    q = _inside(robot, spec, n, seed)
    assert len(q) == n
    model = get_family("mlp")(hidden=[5, 4], trainer="lm", epochs=3, seed=seed)
    return robot, model.fit(q, robot.dls(q, 0.01).reshape(n, -1), robot=robot,
                            region=region_from_spec(robot, spec))


def probe_configurations(robot, spec, seed=7):
    """Inside the region, just outside its joint box (one joint nudged past a bound), across
    the region's joint box and the robot's whole one, and beyond the continuous joints' limits."""
    inside = _inside(robot, spec, 100, seed)
    lower, upper = _spec_box(robot, spec)
    nudged = []
    for i in range(robot.dof):
        if not robot.joints[i].continuous and spec["joints_deg"][i] is not None:
            for bound, sign in ((lower[i], -1), (upper[i], 1)):
                q = inside.copy()
                q[:, i] = bound + sign * 0.02
                nudged.append(q)
    rng = np.random.default_rng(seed + 1)
    box = lower + rng.random((300, robot.dof)) * (upper - lower)
    whole = robot.lower + rng.random((300, robot.dof)) * (robot.upper - robot.lower)
    wrapped = inside[:20].copy()
    wrapped[:, robot.continuous] += 2 * np.pi     # continuous joints: no joint-box bound
    return np.concatenate([inside, *nudged, box, whole, wrapped])


@pytest.mark.parametrize("robot_name", ["titan2", "planar3r"])
def test_c_status_matches_an_independent_computation(robot_name):
    spec = SPECS[robot_name]
    robot, model = region_mlp(robot_name, spec)
    q = probe_configurations(robot, spec)
    expected = oracle_status(robot, spec, q)
    assert set(np.unique(expected)) == {0, 1, 2, 3}          # every outcome is exercised
    export = c.generate(model)
    xdot = np.random.default_rng(2).uniform(-1, 1, (len(q), robot.task_dim))
    pinv_c, q_next, status = run_harness(export, q, xdot, 0.01)
    np.testing.assert_array_equal(status, expected)         # (the harness checks step's status too)
    np.testing.assert_array_equal(model.region_status(q), expected)
    # J† is computed and written whatever the status
    pinv = model.predict(q)
    np.testing.assert_allclose(pinv_c, pinv, rtol=0, atol=1e-12 * max(1.0, np.abs(pinv).max()))
    header = export.files["ikpipe.h"]
    assert "#define IKPIPE_OUTSIDE_JOINT_BOX 1" in header and "#define IKPIPE_OUTSIDE_TASK_REGION 2" in header
    assert '"the learned J-dagger is extrapolating"' in header
    assert "int ikpipe_pinv(const double q[IKPIPE_DOF], double pinv[IKPIPE_DOF * IKPIPE_TASK]);" in header
    assert "int ikpipe_step(double q[IKPIPE_DOF], const double xdot[IKPIPE_TASK], double dt);" in header


def test_export_verifies_status_on_inside_and_outside_configurations(tmp_path):
    robot, model = region_mlp("titan2", SPECS["titan2"])
    report = export_model(model, robot, ["c", "text"], tmp_path)
    for fmt in ("c", "text"):
        status = next(ch for ch in report[fmt]["checks"] if ch["what"].endswith("status"))
        assert 1000 < status["configurations"] <= 1500      # the whole box and a set inside the region
        assert 0 < status["outside_region"] < status["configurations"]
        assert all(ch["configurations"] == status["configurations"] for ch in report[fmt]["checks"])
        assert all(ch["max_error_over_allowed"] <= 1 for ch in report[fmt]["checks"])


def test_a_wrong_status_fails_verification(monkeypatch):
    robot, model = region_mlp("planar3r", SPECS["planar3r"])
    original = dls_c.region_status_c

    def swapped(*args):   # task-region exits reported as joint-box exits
        source, call = original(*args)
        return source.replace("|= IKPIPE_OUTSIDE_TASK_REGION", "|= IKPIPE_OUTSIDE_JOINT_BOX"), call

    monkeypatch.setattr(dls_c, "region_status_c", swapped)
    with pytest.raises(VerificationError, match=r"C mlp status differs from Python at configuration #\d+ q = "):
        c.verify(c.generate(model), model, robot)


def test_joint_box_region_reports_only_the_joint_box():
    spec = {"method": "rejection", "joints_deg": [[-90, 90], None, None]}
    robot = load_robot("planar3r")
    q_train = _inside(robot, spec, 200, 1)
    model = get_family("mlp")(hidden=[5, 4], trainer="lm", epochs=3, seed=1).fit(
        q_train, robot.dls(q_train, 0.01).reshape(200, -1), robot=robot, region=region_from_spec(robot, spec))
    q = robot.lower - 0.3 + np.random.default_rng(4).random((400, 3)) * (robot.upper - robot.lower + 0.6)
    expected = oracle_status(robot, spec, q)
    assert set(np.unique(expected)) == {0, 1}
    export = c.generate(model)
    assert "OUTSIDE_TASK_REGION;" not in export.files["ikpipe.c"] and "cos(" not in export.files["ikpipe.c"]
    _, _, status = run_harness(export, q, np.zeros((400, 2)), 0.0)
    np.testing.assert_array_equal(status, expected)


def test_model_without_robot_and_exact_dls_return_zero():
    robot = load_robot("titan2")
    q = robot.lower - 1.0 + np.random.default_rng(6).random((300, 6)) * (robot.upper - robot.lower + 2.0)
    assert oracle_status(robot, {}, q).any()               # many lie beyond the joint limits
    q_train = robot.lower + np.random.default_rng(0).random((100, 6)) * (robot.upper - robot.lower)
    model = get_family("mlp")(hidden=[4], trainer="lm", epochs=2).fit(q_train, robot.dls(q_train, 0.01)
                                                                    .reshape(100, -1))
    assert model.region_ is None
    _, _, status = run_harness(c.generate(model), q, np.zeros((300, 6)), 0.0)
    assert not status.any()
    dls = dls_c.generate(robot, 0.01)
    assert "exact everywhere" in dls.files["ikpipe.h"]
    _, _, status = run_harness(dls, q, np.zeros((300, 6)), 0.0)
    assert not status.any()
    assert not dls_c.verify(dls, robot, 0.01)[-1].outside


def layout_status(layout, q):
    """The status from layout.json alone, following its region_doc."""
    region = layout["region"]
    if region is None:
        return np.zeros(len(q), np.int64)
    pose = Robot.from_yaml_text(layout["robot_yaml"]).fk(q)
    status = np.zeros(len(q), np.int64)
    for j, continuous in enumerate(layout["continuous"]):
        if not continuous:
            status[(q[:, j] < region["joint_lower"][j]) | (q[:, j] > region["joint_upper"][j])] |= 1
    if region["radius"] is None and region["box"] is None and region["cone"] is None:
        return status
    p = pose[:, :3, 3] - np.asarray(layout["region_reference"]["tcp"])
    inside = np.ones(len(q), bool)
    if region["radius"] is not None:
        inside &= np.einsum("ni,ni->n", p, p) <= region["radius"] ** 2
    if region["box"] is not None:
        box = np.asarray(region["box"])
        inside &= np.all((box[:, 0] <= p) & (p <= box[:, 1]), axis=1)
    if region["cone"] is not None:
        inside &= pose[:, :3, 2] @ np.asarray(layout["region_reference"]["tool_z"]) >= np.cos(region["cone"])
    status[~inside] |= 2
    return status


@pytest.mark.parametrize("robot_name", ["titan2", "planar3r"])
def test_text_layout_region_reproduces_the_status(tmp_path, robot_name):
    spec = SPECS[robot_name]
    robot, model = region_mlp(robot_name, spec)
    export_model(model, robot, ["text"], tmp_path)
    layout = json.loads((tmp_path / "text" / "layout.json").read_text())
    for word in ("OUTSIDE_JOINT_BOX", "OUTSIDE_TASK_REGION", "continuous", "radius^2", "cos(cone)", "tool_z"):
        assert word in layout["region_doc"]
    np.testing.assert_array_equal(layout["region"]["joint_lower"], _spec_box(robot, spec)[0])
    np.testing.assert_array_equal(layout["region_reference"]["tcp"], robot.fk(robot.home)[0, :3, 3])
    q = probe_configurations(robot, spec)
    np.testing.assert_array_equal(layout_status(layout, q), oracle_status(robot, spec, q))


def test_text_layout_of_a_model_without_robot_has_no_region(tmp_path):
    robot = load_robot("planar3r")
    q = robot.lower + np.random.default_rng(0).random((100, 3)) * (robot.upper - robot.lower)
    model = get_family("mlp")(hidden=[4], trainer="lm", epochs=2).fit(q, robot.dls(q, 0.01).reshape(100, -1))
    export_model(model, robot, ["text"], tmp_path)
    layout = json.loads((tmp_path / "text" / "layout.json").read_text())
    assert layout["region"] is None and layout["region_reference"] is None
    assert not layout_status(layout, q - 10.0).any()
