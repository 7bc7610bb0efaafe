"""Lockstep evaluation against tracking each group of paths on its own, side by side in one run.

``ikpipe.evaluation.evaluate`` advances every named trajectory and every suite path, in every mode,
in one batch: one predictor call per step (``track_batch``). Before, each (mode, dt, length) group
was its own batch: the open and closed loops of one path, and paths of different lengths, cost
separate calls. This script tracks the same jobs both ways with a trained model (or the exact DLS)
and prints the predictor calls, CPU seconds and the ratio, and checks that the tracks agree.
For ANFIS models it also times predict on 1 and 56 rows with every clustered system at once
against one system after another (the per-system loop it replaced).

    python bench/lockstep.py [--robot titan2] [--model data/titan2/anfis/model] [--suite 24]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from threadpoolctl import threadpool_limits

from ikpipe.evaluation.rollout import MODES, dls_predictor, track_batch
from ikpipe.evaluation.suite import candidate
from ikpipe.evaluation.trajectories import build_all
from ikpipe.kinematics import load_robot
from ikpipe.models import load_model
from ikpipe.params import eval_settings, read_params
from ikpipe.region import full_region


def cpu_seconds(fn):
    """(result, CPU seconds of this process): robust to other jobs on the machine."""
    start = time.process_time()
    out = fn()
    return out, time.process_time() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robot", default="titan2")
    ap.add_argument("--model", type=Path, default=None, help="model folder (default: the exact DLS)")
    ap.add_argument("--params", type=Path, default=Path("params.yaml"))
    ap.add_argument("--suite", type=int, default=24, help="suite paths added to the named trajectories")
    args = ap.parse_args()
    robot = load_robot(args.robot)
    settings = eval_settings(read_params(args.params))
    model = load_model(args.model) if args.model else None
    predictor = model.predict if model else dls_predictor(robot, 0.01)
    spec = settings.suite.for_robot(robot.name)
    paths = [candidate(robot, spec, full_region(robot), i) for i in range(args.suite)] if spec else []
    jobs = [(traj, mode) for mode in MODES for traj in build_all(robot, settings) + paths]
    calls = []

    def counted(q):
        calls.append(len(q))
        return predictor(q)

    def grouped():
        groups: dict = {}
        for traj, mode in jobs:
            groups.setdefault((mode, traj.dt, traj.steps), []).append(traj)
        return {(traj.name, mode): trk for (mode, _, _), trajs in groups.items()
                for traj, trk in zip(trajs, track_batch(robot, counted, trajs, mode=mode))}

    def lockstep():
        trks = track_batch(robot, counted, [t for t, _ in jobs], mode=[m for _, m in jobs])
        return {(traj.name, mode): trk for (traj, mode), trk in zip(jobs, trks)}

    with threadpool_limits(limits=1, user_api="blas"):
        rows = []
        for name, fn in (("per group", grouped), ("lockstep", lockstep)):
            calls.clear()
            tracks, seconds = cpu_seconds(fn)
            rows.append((name, len(calls), seconds, tracks))
        print(f"{robot.name} {args.model or 'dls'}: {len(jobs)} tracks ({len(paths)} suite paths × 2 modes + named)")
        print("| rollout | predictor calls | CPU s |\n|---|---|---|")
        for name, n_calls, seconds, _ in rows:
            print(f"| {name} | {n_calls:,} | {seconds:.1f} |")
        print(f"lockstep / per group: {rows[1][2] / rows[0][2]:.2f}× CPU")
        worst = max(float(np.max(np.abs(rows[0][3][key].q - trk.q))) for key, trk in rows[1][3].items())
        print(f"largest joint difference between the two: {worst:.2e} rad")
        if model is not None and model.family == "anfis" and "centres" in model._prepared[0]:
            _anfis_predict(model, robot)


def _anfis_predict(model, robot) -> None:
    from ikpipe.models.anfis_system import ClusterPremise, system_predict

    rng = np.random.default_rng(0)
    print("| ANFIS predict rows | per system (ms) | all systems at once (ms) | ratio |\n|---|---|---|---|")
    for n in (1, 56):
        x = rng.uniform(-1, 1, (n, model._prepared[0]["centres"].shape[2]))
        times = []
        for fn in (lambda: [np.stack([system_predict(ClusterPremise(c, s), p, x) for c, s, p in
                                      zip(st["centres"], st["sigmas"], st["consequents"])], axis=1)
                            for st in model._prepared],
                   lambda: [model._predict_core(st, x) for st in model._prepared]):
            _, seconds = cpu_seconds(lambda: [fn() for _ in range(200)])
            times.append(seconds / 200 * 1e3)
        print(f"| {n} | {times[0]:.2f} | {times[1]:.2f} | {times[0] / times[1]:.1f}× |")


if __name__ == "__main__":
    main()
