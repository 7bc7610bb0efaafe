"""The thesis' Titan II network architecture as an mlp model (one LM epoch, i.e.
practically untrained), for counting its weights and timing its export: a helper of
tests/ and bench/, not of the pipeline (thesis §6.4.2, Figures 6-17/6-18, Appendix E).

Group 1 (J† columns 1-3, 18 outputs): 6→18→18→18→18, three tansig hidden layers
of 18 — the ``pmW[0..3]`` of Appendix E's loader; groups 2-4 (columns 4, 5, 6):
6→30→30→30→30→6, four hidden layers of 30. Total 10,260 weights and 450 biases
(Appendix E's ``lenw``/``lenb``).
"""

from __future__ import annotations

from ikpipe import DEFAULT_DAMPING
from ikpipe.export.verify import configurations
from ikpipe.kinematics import Robot
from ikpipe.models import get_family

TITAN_GROUP_COLUMNS = [[1, 2, 3], [4], [5], [6]]
TITAN_HIDDEN = [[18, 18, 18], [30, 30, 30, 30], [30, 30, 30, 30], [30, 30, 30, 30]]
TITAN_WEIGHTS, TITAN_BIASES = 10_260, 450


def thesis_titan_mlp(robot: Robot, seed: int = 0, damping: float = DEFAULT_DAMPING):
    """An mlp with the thesis' four networks for a 6-joint, 6-task-row robot, fitted for one
    LM epoch on 40 configurations (Nguyen-Widrow weights after one step)."""
    q = configurations(robot, 40, seed)
    model = get_family("mlp")(hidden=TITAN_HIDDEN, trainer="lm", epochs=1, group_columns=TITAN_GROUP_COLUMNS,
                              drop_invariant_inputs=False, seed=seed)
    return model.fit(q, robot.dls(q, damping).reshape(len(q), -1), robot=robot)
