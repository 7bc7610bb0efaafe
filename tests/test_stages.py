"""The stages' shared input check (ikpipe.stages.inputs); the one-way layers are checked in
test_architecture.py."""

from types import SimpleNamespace

import pytest

from ikpipe.errors import IkpipeError
from ikpipe.kinematics import load_robot
from ikpipe.stages.inputs import check_made_for

PLANAR = load_robot("planar3r")
def test_a_dataset_of_another_robot_or_robot_file_is_refused():
    mine = PLANAR.kinematics_hash
    check_made_for(PLANAR, "dataset", "d.h5", robot_name="planar3r", kinematics_hash=mine)
    with pytest.raises(IkpipeError, match=r"dataset d.h5 was sampled for robot 'titan2', not 'planar3r'; "
                                          r"use it with robot titan2 or give one sampled for planar3r"):
        check_made_for(PLANAR, "dataset", "d.h5", robot_name="titan2", kinematics_hash=mine)
    with pytest.raises(IkpipeError, match=r"sampled for a different planar3r \(kinematics hash 0123456789ab…, "
                                          rf"this robot {mine[:12]}…\); resample it or pass the robot file"):
        check_made_for(PLANAR, "dataset", "d.h5", robot_name="planar3r", kinematics_hash="0123456789abcdef")
    with pytest.raises(IkpipeError, match="records no kinematics hash .* resample it with `ikpipe sample`"):
        check_made_for(PLANAR, "dataset", "d.h5", robot_name="planar3r", kinematics_hash=None)


def test_a_model_of_another_family_robot_or_shape_is_refused():
    model = SimpleNamespace(robot_name_="titan2", dof_=6, task_dim_=6, family="mlp")

    def check(**over):
        fields = {"robot_name": model.robot_name_, "dof": model.dof_, "task_dim": model.task_dim_,
                  "kinematics_hash": PLANAR.kinematics_hash, "family": model.family, "want_family": "mlp", **over}
        check_made_for(PLANAR, "model", "m", **fields)

    with pytest.raises(IkpipeError, match="model m holds a 'mlp' model, not 'rbf'"):
        check(want_family="rbf")
    with pytest.raises(IkpipeError, match=r"trained for robot 'titan2' \(dof 6, task 6\), not 'planar3r' "
                                          r"\(dof 3, task 2\)"):
        check()
    with pytest.raises(IkpipeError, match=r"trained for another robot \(dof 6, task 6\)"):
        check(robot_name=None)
    check(robot_name=None, dof=3, task_dim=2)          # no name recorded: its shape and kinematics fit
    with pytest.raises(IkpipeError, match="model m records no kinematics hash .* retrain it with `ikpipe train`"):
        check(robot_name=None, dof=3, task_dim=2, kinematics_hash=None)   # e.g. fitted without a robot
