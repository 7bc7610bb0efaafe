"""Per-call time of the exact DLS in Python, one configuration per call (thesis Table 6-4's Python
columns): the per-configuration path that ``Robot.dls`` takes for batches of at most
``ikpipe.kinematics.robot.SMALL_BATCH`` configurations, beside the vectorised structure-of-arrays path forced
for the same single configurations, in the same run; and the largest difference between the two.

Usage: python bench/per_call.py [--calls 2000]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ikpipe.kinematics import robot as kinematics
from ikpipe.kinematics import load_robot

DAMPING = 0.01


def per_call_us(robot, q: np.ndarray, small_batch: int) -> float:
    """Median over 5 rounds of the mean µs per ``robot.dls`` call on one configuration."""
    saved, kinematics.SMALL_BATCH = kinematics.SMALL_BATCH, small_batch
    try:
        rounds = []
        for _ in range(5):
            start = time.perf_counter()
            for row in q:
                robot.dls(row, DAMPING)
            rounds.append((time.perf_counter() - start) / len(q) * 1e6)
        return float(np.median(rounds))
    finally:
        kinematics.SMALL_BATCH = saved


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=2000)
    args = parser.parse_args()
    print("| robot | per-configuration path, µs/call | vectorised path, µs/call | ratio | largest J† difference (rel.) |")
    print("|---|---|---|---|---|")
    for name in ("planar3r", "titan2", "wam7"):
        robot = load_robot(name)
        q = np.random.default_rng(0).uniform(robot.lower, robot.upper, (args.calls, robot.dof))
        small, vectorised = per_call_us(robot, q, kinematics.SMALL_BATCH), per_call_us(robot, q, 0)
        batch = robot.dls(q, DAMPING)
        single = np.stack([robot.dls(row, DAMPING)[0] for row in q])
        diff = float(np.max(np.abs(single - batch)) / np.max(np.abs(batch)))
        print(f"| {name} | {small:.0f} | {vectorised:.0f} | {vectorised / small:.1f}× | {diff:.1e} |")


if __name__ == "__main__":
    main()
