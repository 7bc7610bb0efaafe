"""Deadline misses of an exported C module in the physics loop under SCHED_FIFO against the default
scheduler, side by side in one run.

``ikpipe sim`` times each ``PREFIX_pinv`` call; a call longer than the control period is a deadline
miss. On the default scheduler a preemption of the Python process during a call counts as one, so
on a busy machine the misses measure its load. This script runs the study's sim of one robot and
family (params.yaml's sim section, the export under data/) ``--rounds`` times each way, alternating,
and prints per path the misses, the call time p99 and max of the module and the DLS's C. Run it as
root (or with CAP_SYS_NICE) for SCHED_FIFO, and with other work on the machine to see the difference.

    python bench/sim_scheduler.py [--robot titan2] [--family rbf] [--rounds 2]
"""

from __future__ import annotations

import argparse
import contextlib
import tempfile
from pathlib import Path

from ikpipe.kinematics import load_robot
from ikpipe.sim import loop
from ikpipe.stages import sim as stage


@contextlib.contextmanager
def default_scheduler():
    yield "default (turned off)"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="titan2")
    ap.add_argument("--family", default="rbf")
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    args = ap.parse_args()
    robot = load_robot(args.robot)
    module = Path(f"data/{args.robot}/{args.family}/export/c")
    ways = {"SCHED_FIFO where granted": loop.control_priority, "default scheduler": default_scheduler}
    rows = []
    with tempfile.TemporaryDirectory(prefix="ikpipe-bench-sim-") as tmp:
        for round_ in range(args.rounds):
            for k, (way, priority) in enumerate(ways.items()):
                loop.control_priority = priority
                _, timing = stage.run(robot, args.family, module, Path(tmp) / f"{round_}-{k}", params_path=args.params)
                for path, runs in timing.items():
                    mine, dls = runs[args.family], runs["dls"]
                    rows.append(f"| {round_ + 1} | {way} ({mine['scheduler']}) | {path} | {mine['deadline_misses']} "
                                f"| {mine['compute_us_p99']:.0f} | {mine['compute_us_max']:.0f} "
                                f"| {dls['deadline_misses']} | {dls['compute_us_max']:.0f} |")
    print(f"{args.robot} {args.family}: the study's sim paths, {args.rounds} rounds\n")
    print("| round | scheduler | path | misses | p99 (µs) | max (µs) | DLS misses | DLS max (µs) |")
    print("|---|---|---|---|---|---|---|---|")
    print("\n".join(rows))


if __name__ == "__main__":
    main()
