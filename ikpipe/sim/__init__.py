"""The exported controller in a physics loop (MuJoCo): the robot's arm with mass, gravity and joint
servos, the C module of a learned J† (or of the exact DLS, the yardstick) called at the control rate.

:mod:`.mujoco_model` builds the arm, :mod:`.cmodule` loads the C export, :mod:`.loop` runs a path.
"""

from .cmodule import CModule
from .loop import TIMING_KEYS, ServoSettings, SimTrack, simulate, summary
from .mujoco_model import DEFAULT_LINK, Arm, build_arm

__all__ = ["DEFAULT_LINK", "TIMING_KEYS", "Arm", "CModule", "ServoSettings", "SimTrack", "build_arm", "simulate",
           "summary"]
