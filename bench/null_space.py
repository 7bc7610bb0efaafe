"""Effect of the DLS reference's joint-limit null-space term on the redundant 7-DOF WAM.

Tracks WAM paths from its home pose with the exact DLS (λ = 0.01 m), minimum-norm (gain 0, the thesis)
and with θ̇ = J†ẋ + (I − J†J)·θ̇₀, θ̇₀ = −k·∇H (``eval.dls_null_space_gain``, ikpipe/evaluation/rollout.py)
at a few gains k, open and closed loop, and prints per path and gain: the smallest distance of any joint
to its nearest limit as a fraction of its half-range over the path's second half (the first half
lets the self-motion act), the range cost H = ½ Σ ((q_i − c_i)/h_i)² averaged over the path (what the
term lowers), the clamped joint-steps, and the largest position error. The paths: a circle and a 3-D path in the WAM's workspace and the
teleoperation master motion itself: the study's WAM paths, ``eval.trajectories.wam7`` of params.yaml.

    python bench/null_space.py [--gains 0,0.5,2,8] [--params params.yaml]
"""

from __future__ import annotations

import argparse

import numpy as np

from ikpipe.evaluation.metrics import error_curves
from ikpipe.evaluation.rollout import dls_predictor, joint_limit_velocity, track
from ikpipe.evaluation.trajectories import build_all
from ikpipe.kinematics import load_robot
from ikpipe.params import eval_settings, read_params

DAMPING = 0.01


def margin(robot, q: np.ndarray) -> float:
    """Smallest distance to the nearest joint limit over the second half of the track, as a fraction of
    the half-range."""
    half = 0.5 * (robot.upper - robot.lower)
    late = q[len(q) // 2:]
    return float(np.min(np.minimum(late - robot.lower, robot.upper - late) / half))


def range_cost(robot, q: np.ndarray) -> float:
    """H(q) = ½ Σ ((q_i − c_i)/h_i)² averaged over the track."""
    centre, half = 0.5 * (robot.lower + robot.upper), 0.5 * (robot.upper - robot.lower)
    return float(np.mean(0.5 * np.sum(((q - centre) / half) ** 2, axis=1)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gains", default="0,0.5,2,8", help="null-space gains k (rad²/s), comma-separated")
    parser.add_argument("--params", default="params.yaml", help="the params file whose eval.trajectories.wam7 to track")
    args = parser.parse_args()
    robot = load_robot("wam7")
    paths = build_all(robot, eval_settings(read_params(args.params), args.params), args.params)
    dls = dls_predictor(robot, DAMPING)
    gains = [float(g) for g in args.gains.split(",")]
    print(f"{'path':8} {'mode':6} {'gain':>6} {'min margin':>11} {'mean H':>7} {'clamps':>7} {'max pos err mm':>15}")
    for traj in paths:
        name = traj.name
        for mode in ("open", "closed"):
            for gain in gains:
                term = joint_limit_velocity(robot, gain) if gain > 0 else None
                trk = track(robot, dls, traj, mode=mode, null_space=term)
                err = np.linalg.norm(error_curves(robot, traj, trk, DAMPING)["pos_err"], axis=1)
                print(f"{name:8} {mode:6} {gain:>6g} {margin(robot, trk.q):>11.3f} {range_cost(robot, trk.q):>7.3f} "
                      f"{trk.clamps:>7d} "
                      f"{1e3 * float(np.max(err)):>15.3f}")


if __name__ == "__main__":
    main()
