"""ikpipe: learned inverse kinematics, from the 2007 WAM–Titan II thesis to a real-time controller."""

__version__ = "0.1.0"

DEFAULT_DAMPING = 0.01
"""DLS damping λ (robot length unit) where none is given: the labels' and the DLS export's default."""

REFERENCE = "dls"
"""The name of the exact DLS reference, the yardstick every family is judged by (no family itself):
its folder ``data/<robot>/dls``, its MLflow run (tag ``family``), its figures' titles."""
