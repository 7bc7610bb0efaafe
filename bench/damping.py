"""DLS damping trade-off: tracking drift of the exact DLS against the size of its labels, per λ.

J† = Jᵀ(JJᵀ + λ²I)⁻¹ (thesis eq. 2.24). A larger λ bounds the labels (every element of J† is at most
‖J†‖₂ ≤ 1/(2λ)), which is what the learned families must fit, but makes the DLS itself track worse.
For each robot (planar3r, titan2) and each λ this measures both sides:

- tracking: the exact DLS (``ikpipe.evaluation.evaluate`` with predictor None, ``timing=False``) on every
  named trajectory of params.yaml's ``eval`` section, open and closed loop: the largest 2-norm of the
  position error along the path (``<traj>.<mode>.pos_err_norm_max``, the drift; ``pos_err_max``, the
  max-abs element, goes to the JSON too) and the joint-limit clamp count (``clamps``);
- labels: 20,000 configurations drawn uniformly (seeded) from the robot's whole joint box, the largest
  |J†| element of each (``robot.dls(q, λ)``), and of these the 99th percentile and the maximum.

Prints one Markdown table per robot, rows λ; each drift cell is "drift (clamps)". About 5 minutes on
a 2-core machine (the Titan trajectories have up to 4,000 steps, tracked one step per call).

    python bench/damping.py [--dampings 0.001,0.003,0.01,0.03,0.1] [--robots planar3r,titan2]
                            [--n-labels 20000] [--seed 0] [--params params.yaml] [--out FILE.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from pathlib import Path

import numpy as np

from ikpipe.evaluation import DLSReference, evaluate, plan
from ikpipe.evaluation.trajectories import trajectory_specs
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings, read_params

DEFAULT_PARAMS = Path(__file__).resolve().parents[1] / "params.yaml"


def float_list(text: str) -> list[float]:
    """'0.001,0.01' → [0.001, 0.01]; every value must be a finite number > 0."""
    values = [float(v) for v in text.split(",") if v.strip()]
    if not values or not all(math.isfinite(v) and v > 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers > 0, got {text!r}")
    return values


def label_stats(robot, damping: float, n: int, seed: int) -> dict[str, float]:
    """99th percentile and max over ``n`` uniform configurations of each one's largest |J†| element."""
    rng = np.random.default_rng(seed)
    q = rng.uniform(robot.lower, robot.upper, (n, robot.dof))
    peak = np.abs(robot.dls(q, damping)).reshape(n, -1).max(axis=1)
    return {"label_absmax_p99": float(np.percentile(peak, 99)), "label_absmax_max": float(peak.max())}


def tracking_stats(robot, settings, damping: float) -> dict[str, dict[str, float]]:
    """Per named trajectory and mode: the exact DLS's drift, max-abs position error and clamp count."""
    names = list(trajectory_specs(robot, settings))
    modes = list(settings.modes)
    metrics, _ = evaluate(None, plan(robot, settings), DLSReference(robot, damping), timing=False)
    out = {}
    for name in names:
        for mode in modes:
            key = f"{name}.{mode}"
            if f"{key}.pos_err_norm_max" not in metrics:
                continue
            out[key] = {"pos_err_norm_max": metrics[f"{key}.pos_err_norm_max"],
                        "pos_err_max": metrics[f"{key}.pos_err_max"],
                        "clamps": int(metrics[f"{key}.clamps"])}
    return out


def markdown_table(robot, rows: dict[float, dict]) -> str:
    """Rows λ; a "drift (clamps)" column per trajectory × mode, then the label statistics."""
    unit = robot.length_unit
    columns = list(next(iter(rows.values()))["tracking"])
    head = (["λ"] + [f"{c.replace('.', ' ')} drift, {unit} (clamps)" for c in columns]
            + ["max\\|J†\\| p99", "max\\|J†\\| max", "bound 1/(2λ)"])
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for damping, row in rows.items():
        cells = [f"{damping:g}"]
        for c in columns:
            t = row["tracking"].get(c)
            cells.append("—" if t is None else f"{t['pos_err_norm_max']:.3g} ({t['clamps']})")
        cells += [f"{row['labels']['label_absmax_p99']:.3g}", f"{row['labels']['label_absmax_max']:.3g}",
                  f"{1 / (2 * damping):.3g}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dampings", type=float_list, default=[0.001, 0.003, 0.01, 0.03, 0.1],
                        help="comma-separated DLS dampings λ")
    parser.add_argument("--robots", default="planar3r,titan2", help="comma-separated robot names or YAML paths")
    parser.add_argument("--n-labels", type=int, default=20_000, help="configurations for the label statistics")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--params", type=Path, default=DEFAULT_PARAMS, help="params file (its eval section)")
    parser.add_argument("--out", type=Path, help="also write the figures as JSON here")
    args = parser.parse_args()

    settings = eval_settings(read_params(args.params))
    report: dict = {"params": str(args.params), "n_labels": args.n_labels, "seed": args.seed, "robots": {}}
    for name in [r for r in args.robots.split(",") if r.strip()]:
        robot = load_robot(name.strip())
        rows: dict[float, dict] = {}
        for damping in args.dampings:
            start = time.perf_counter()
            rows[damping] = {"tracking": tracking_stats(robot, settings, damping),
                             "labels": label_stats(robot, damping, args.n_labels, args.seed)}
            print(f"# {robot.name} λ = {damping:g}: {time.perf_counter() - start:.1f} s", flush=True)
        print(f"\n{robot.name}: exact DLS, largest position-error 2-norm along the path and clamped joint-steps; "
              f"largest |J†| element per configuration over {args.n_labels:,} uniform configurations "
              f"(J† in rad/{robot.length_unit}"
              + (", rad/rad in the angular columns" if robot.task_dim > 3 else "") + ")\n")
        print(markdown_table(robot, rows) + "\n", flush=True)
        report["robots"][robot.name] = {"length_unit": robot.length_unit,
                                        "dampings": [{"damping": d, **row} for d, row in rows.items()]}
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(report, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
