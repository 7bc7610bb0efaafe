"""Batched serial-arm kinematics in float64 (thesis chapter 2): the robot file's schema
(:mod:`.robotfile`), loading robots by name, YAML or URDF (:mod:`.loading`), DH forward kinematics and
the geometric Jacobian (:mod:`.robot`), the inverses of §2.5 (:mod:`.inverses`) and the
structure-of-arrays core they run on (:mod:`.soa`). The names below are the package's interface."""

from .inverses import MAX_DAMPING, check_damping, dls, pcr, pinv_svd, singular_values
from .loading import bundled_robots, load_robot
from .robot import SMALL_BATCH, Robot, folded_cos_sin, invariant_joints, joint_batch
from .robotfile import LENGTH_UNITS, MAX_ANGLE_DEG, MAX_LENGTH_M, NAME_PATTERN, TASK_ROWS, Joint, number_field
from .soa import WORKERS

__all__ = ["LENGTH_UNITS", "MAX_ANGLE_DEG", "MAX_DAMPING", "MAX_LENGTH_M", "NAME_PATTERN", "SMALL_BATCH", "TASK_ROWS",
           "WORKERS", "Joint", "Robot", "bundled_robots", "check_damping", "dls", "folded_cos_sin", "invariant_joints",
           "joint_batch", "load_robot", "number_field", "pcr", "pinv_svd", "singular_values"]
