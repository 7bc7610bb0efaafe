"""``ikpipe sim``: an exported J† module in MuJoCo's physics loop beside the exact DLS's (:mod:`ikpipe.sim`).

Each named path of ``eval.trajectories.<robot>`` (or those ``sim.paths`` lists) is built at the control
rate and run twice in the same loop: with the model's C module and with the exact DLS's, generated for
the same robot and λ. OUT/sim.json holds per path both runs' TCP errors, out-of-region steps and
saturations and the model's ratios to the DLS (the same bytes for the same inputs); OUT/timing.json the
modules' call times and deadline misses (this machine's clock); OUT/curves/<path>.csv the TCP error over
time. Nothing is logged to MLflow.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path

from ..errors import IkpipeError
from ..evaluation import trajectories
from ..export import dls_c
from ..fileio import staged_outputs, write_json_atomic
from ..kinematics import Robot
from ..params import declared_urdf, eval_settings, read_params, sample_settings, sim_settings
from ..settings import ServoSettings
from ..sim import TIMING_KEYS, CModule, build_arm, simulate, summary
from ..urdf import chain_ends

def run(robot: Robot, family: str, module_dir: Path, out: Path, *, params_path: Path | None = None,
        urdf: tuple[ET.Element, str, str] | None = None, damping: float | None = None,
        progress: Callable[[str], None] | None = None) -> tuple[dict, dict]:
    """Simulate ``robot``'s paths with the C export in ``module_dir`` and the exact DLS; write OUT (module
    docstring) and return the contents of sim.json and timing.json.

    ``urdf``: the robot's URDF as (root element, base, tip) (:func:`ikpipe.urdf.chain_ends`); default the one
    ``urdf_robots.<robot>`` of the params declares, else None: a robot file, simulated with the default link.
    ``damping``: the DLS's λ (default ``sample.<robot>.damping`` of the params, else 0.01)."""
    doc = read_params(params_path)
    source = str(params_path or "params.yaml")
    servo = sim_settings(doc, robot.name, source)
    if damping is None:
        damping = sample_settings(doc, robot.name, source).damping
    declared = declared_urdf(doc, robot.name, source) if urdf is None else None
    if declared is not None:
        urdf = chain_ends(declared["urdf"], base=declared.get("base"), tip=declared.get("tip"))
    specs = trajectories.trajectory_specs(robot, eval_settings(doc, source), source)
    names = list(servo.paths or specs)
    missing = [name for name in names if name not in specs]
    if missing:
        raise IkpipeError(f"{source}: sim.paths names {missing[0]!r}, which eval.trajectories.{robot.name} does "
                          f"not define; choose from {', '.join(specs)}")
    paths = [trajectories.build(robot, name, {**specs[name], "dt": servo.period}, source) for name in names]
    link = {"link_mass_kg": servo.link_mass_kg, "link_radius_m": servo.link_radius_m}
    arm = build_arm(robot, urdf, link=link, timestep=servo.timestep_s, inertia=servo.inertia, gravity=servo.gravity)
    model = CModule(module_dir)
    with tempfile.TemporaryDirectory(prefix="ikpipe-sim-dls-") as tmp:
        dls_c.generate(robot, damping).write(Path(tmp))
        reference = CModule(tmp)
        results, timing, curves = {}, {}, {}
        for traj in paths:
            if progress:
                progress(f"{traj.name}: {traj.steps:,} control steps")
            runs = {who: simulate(robot, arm, module, traj, servo) for who, module in ((family, model), ("dls", reference))}
            measured = {who: summary(track, servo.period) for who, track in runs.items()}
            figures = {who: {k: v for k, v in m.items() if k not in TIMING_KEYS} for who, m in measured.items()}
            figures["ratio"] = {key: figures[family][key] / figures["dls"][key] for key in ("pos_err_max", "pos_err_rms")}
            timing[traj.name] = {who: {k: m[k] for k in TIMING_KEYS} for who, m in measured.items()}
            timing[traj.name]["ratio"] = {"compute_us_p99": measured[family]["compute_us_p99"]
                                          / measured["dls"]["compute_us_p99"]}
            results[traj.name] = figures
            curves[traj.name] = "t,error_" + family + ",error_dls\n" + "".join(
                f"{float(t)!r},{float(a)!r},{float(b)!r}\n" for t, a, b in zip(traj.t, runs[family].position_error, runs["dls"].position_error))
        model.close()
        reference.close()
    record = {"format": "ikpipe-sim", "robot": robot.name, "family": family, "length_unit": robot.length_unit,
              "damping": damping, "servo": servo.model_dump(include=set(ServoSettings.model_fields)),
              "gravity": bool(arm.model.opt.gravity.any()), "inertia": arm.inertia, "paths": results}
    with staged_outputs(out, whole=True, mark="simulation") as staging:
        (staging / "curves").mkdir()
        for name, text in curves.items():
            (staging / "curves" / f"{name}.csv").write_text(text, encoding="utf-8")
        write_json_atomic(staging / "sim.json", record)
        write_json_atomic(staging / "timing.json", timing)
    return record, timing
