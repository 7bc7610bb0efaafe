"""The thesis' published results the report sets beside ikpipe's (Tables 6-3 and 6-4, §6.4.3), and the
names of the metrics they correspond to."""

THESIS_TABLE_6_3 = {
    "anfis": (0.04, 1.9e-4, 3.3e-4, 0.030),
    "fuzzy_ga": (0.05, 2.8e-4, 5e-4, 0.035),
    "mlp": (0.005, 2.7e-5, 0.7e-4, 0.013),
    "rbf": (0.15, 6e-4, 8e-4, 0.070),
    "grnn": (0.025, 1.2e-4, 1.8e-4, 0.020),
}
"""Table 6-3, planar3r circle, maximum errors: J†, joint velocity (rad/s), Cartesian velocity (m/s), position (m)."""

THESIS_TITAN = {"mlp": (0.03, 2.9e-4, 0.01, 1.3)}
"""§6.4.3, Titan II 3-D path, MLP: J†, joint velocity (rad/s), Cartesian velocity (in/s), position (in)."""

THESIS_TABLE_6_4 = {"conventional": (64.0, 45.0, 37.0), "ann": (15.6, 11.0, 9.06)}
"""Table 6-4, IK time (ms) over the Original (Titan 3-D path), Circle and Rectangular trajectories."""

TABLE_6_4_COLUMNS = {"path3d": 0, "circle": 1, "rectangle": 2}
"""Our trajectories standing for Table 6-4's columns Original (the Titan's 3-D path), Circle, Rectangular."""

COLUMNS = ("pinv_err_max", "qdot_err_max", "vel_err_max", "pos_err_max")
"""Table 6-3's columns; the thesis' J† figure is over every element of J† (all task columns)."""

FAMILIES = tuple(THESIS_TABLE_6_3)
"""The learned families of Table 6-3."""

COLUMN_NAMES = (("J† error", ""), ("joint-velocity error", "rad/s"), ("Cartesian-velocity error", "m/s"),
                ("position error", "m"))

THESIS_ROBOTS = ("planar3r", "titan2")
"""The robots of the thesis' result tables; every other robot evaluated gets a table of its own."""
