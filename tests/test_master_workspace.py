"""A working region declared by its teleop master's workspace (thesis §3.3): the master's joint box
mapped to the slave, with margins.

Oracles: the circle a single base rotation of the master sweeps (its chord and its angle, direct
formulas), random master configurations inside the box (never beyond the grid's bounds), and the
default study's named paths tracked by the exact DLS (every step inside the region).
"""

import math

import numpy as np
import pytest
import yaml
from scipy.spatial.transform import Rotation

from conftest import REPO
from ikpipe.errors import IkpipeError
from ikpipe.evaluation import trajectories
from ikpipe.evaluation.rollout import dls_predictor, track_batch
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings
from ikpipe.region import region_from_spec
from ikpipe.teleop import in_slave_frame, workspace_bounds

WAM_BOX = [10.0, 8.0, 10.0, 12.0, 8.0, 8.0, 10.0]


def master_spec(amplitude, scale=1.0, rotation=(0.0, 0.0, 0.0)):
    return {"robot": "wam7", "amplitude_deg": list(amplitude), "motion_scale": scale,
            "base_rotation_deg": list(rotation)}


def test_a_base_turn_of_the_master_sweeps_its_chord_and_angle_in_the_slaves_unit():
    wam, titan = load_robot("wam7"), load_robot("titan2")
    tcp = wam.fk(wam.home[None])[0][:3, 3]
    rho = math.hypot(tcp[0], tcp[1])                 # the TCP's distance from joint 1's axis (z)
    turn = 30.0
    region = region_from_spec(titan, {"master_workspace": master_spec([turn] + [0.0] * 6, scale=2.0,
                                                                      rotation=[0.0, 0.0, 90.0])})
    chord_inch = 2 * rho * math.sin(math.radians(turn) / 2) / 0.0254 * 2.0
    assert region.radius == pytest.approx(chord_inch, rel=1e-12)
    assert region.cone == pytest.approx(math.radians(turn), rel=1e-12)


def test_no_configuration_of_the_master_box_goes_beyond_the_bounds_and_the_corners_reach_them():
    wam = load_robot("wam7")
    amplitude = np.radians(WAM_BOX)
    offset_max, angle_max = workspace_bounds(wam, amplitude, 1.0, np.eye(3))
    q = wam.home + np.random.default_rng(3).uniform(0, 1, (100_000, 7)) * amplitude
    offset, turned = in_slave_frame(wam, q, 1.0, np.eye(3))
    home_tcp = wam.fk(wam.home[None])[0][:3, 3]
    assert np.allclose(offset, wam.fk(q)[:, :3, 3] - home_tcp, atol=1e-15)
    assert np.linalg.norm(offset, axis=1).max() <= offset_max + 1e-12
    assert np.linalg.norm(Rotation.from_matrix(turned).as_rotvec(), axis=1).max() <= angle_max + 1e-12
    corners = wam.home + np.array(np.meshgrid(*[[0, 1]] * 7)).reshape(7, -1).T * amplitude
    assert np.linalg.norm(in_slave_frame(wam, corners, 1.0, np.eye(3))[0], axis=1).max() == \
        pytest.approx(offset_max, rel=1e-12)


def test_the_bound_is_the_larger_of_the_declared_one_and_the_workspace_plus_the_margin():
    titan = load_robot("titan2")
    workspace = region_from_spec(titan, {"master_workspace": master_spec(WAM_BOX)})
    offset, angle = workspace.radius, workspace.cone
    assert 5.0 < offset < 7.0 and math.radians(30) < angle < math.radians(40)   # 0.156 m, 37° (README)
    wide = region_from_spec(titan, {"radius": 10.0, "cone_deg": 20.0, "master_workspace": master_spec(WAM_BOX),
                                    "margin": 2.0, "margin_deg": 5.0})
    assert wide.radius == pytest.approx(12.0) and wide.cone == pytest.approx(angle + math.radians(5.0))
    tight = region_from_spec(titan, {"radius": 1.0, "cone_deg": 60.0, "master_workspace": master_spec(WAM_BOX),
                                     "margin": 0.5})
    assert tight.radius == pytest.approx(offset + 0.5) and tight.cone == pytest.approx(math.radians(60.0))
    assert region_from_spec(titan, {"cone_deg": 178.0, "margin_deg": 5.0}).cone == pytest.approx(math.pi)


@pytest.mark.parametrize("spec, message", [
    ({"master_workspace": {"robot": "wam7"}}, "exactly the keys robot, amplitude_deg"),
    ({"master_workspace": master_spec(WAM_BOX[:6])}, "amplitude_deg must list 7 values"),
    ({"master_workspace": master_spec(WAM_BOX, scale=0.0)}, "motion_scale must be > 0"),
    ({"master_workspace": master_spec(WAM_BOX, rotation=[0, 0])}, "base_rotation_deg must list three"),
    ({"master_workspace": {**master_spec(WAM_BOX), "robot": "nosuch"}}, "nosuch"),
    ({"master_workspace": master_spec(WAM_BOX), "box": [[0, 1], [0, 1], [0, 1]]}, "give radius"),
    ({"cone_deg": 20.0, "margin": 1.0}, "give radius or master_workspace"),
    ({"radius": 10.0, "margin_deg": 1.0}, "give cone_deg or master_workspace"),
    ({"radius": 10.0, "margin": -1.0}, "margin must be >= 0"),
    ({"master_workspace": master_spec([0.0] * 7)}, r"commands no TCP motion, .* give radius or margin"),
    ({"master_workspace": master_spec([0.0] * 7), "margin": 1.0}, r"commands no rotation, .* give cone_deg or margin_deg"),
])
def test_bad_master_workspaces_and_margins_are_refused(spec, message):
    with pytest.raises(IkpipeError, match=message):
        region_from_spec(load_robot("titan2"), spec)


@pytest.mark.parametrize("name", ["titan2", "wam7"])
def test_the_exact_dls_stays_inside_the_default_region_on_every_named_path(name):
    params = yaml.safe_load((REPO / "params.yaml").read_text())
    robot = load_robot(name)
    region = region_from_spec(robot, params["sample"][name]["region"])
    teleop = params["eval"]["trajectories"][name]["teleop"]
    declared = params["sample"][name]["region"]["master_workspace"]
    assert declared["amplitude_deg"] == teleop["amplitude_deg"] and declared["robot"] == teleop["master"]
    paths = trajectories.build_all(robot, eval_settings(params))
    assert {"path3d", "circle", "teleop"} <= {traj.name for traj in paths}
    dls = dls_predictor(robot, params["sample"][name]["damping"])
    for mode in ("open", "closed"):
        for traj, tracked in zip(paths, track_batch(robot, dls, paths, mode=mode)):
            assert np.count_nonzero(region.status(robot, tracked.q)) == 0, (traj.name, mode)
