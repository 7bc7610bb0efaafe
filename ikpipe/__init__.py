"""ikpipe: learned inverse kinematics, from the 2007 WAM–Titan II thesis to a real-time controller."""

__version__ = "0.1.0"
