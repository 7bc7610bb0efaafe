"""ikpipe: learned inverse kinematics, from the 2007 WAM–Titan II thesis to a real-time controller."""

__version__ = "0.1.0"

DEFAULT_DAMPING = 0.01
"""DLS damping λ (robot length unit) where none is given: the labels' and the DLS export's default."""
