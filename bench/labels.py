"""Label generation speed: FK + geometric Jacobian + DLS pseudo-inverse for titan2.

Times ikpipe's vectorised path on 10⁶ configurations and, in the same run,
roboticstoolbox-python's fastest path (its compiled ETS ``jacob0`` and ``eval``
per configuration, plus a numpy DLS) on a subset, and prints both rates and the
ratio. Targets (issue 2): >= 500,000 labelled configurations/s and >= 25x the
roboticstoolbox path on a 2-core machine.

    pip install -e '.[bench]' && python bench/labels.py [--n 1000000] [--n-rtb 20000]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from ikpipe.kinematics import load_robot


def best_of(repeats: int, fn) -> float:
    """Smallest wall time of ``repeats`` calls (the machine is shared and noisy)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def rtb_labeller(robot):
    """Per-configuration labels with roboticstoolbox-python's ETS path."""
    import roboticstoolbox as rtb

    links = [rtb.RevoluteDH(a=j.a, alpha=j.alpha, d=j.d, offset=j.offset) for j in robot.joints]
    ets = rtb.DHRobot(links, name=robot.name).ets()
    eye = np.eye(robot.task_dim)

    def label(q_all, damping):
        out = np.empty((len(q_all), robot.dof, robot.task_dim))
        for k, q in enumerate(q_all):
            ets.eval(q)
            jac = ets.jacob0(q)
            out[k] = jac.T @ np.linalg.solve(jac @ jac.T + damping**2 * eye, eye)
        return out

    return label


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1_000_000, help="configurations for ikpipe")
    parser.add_argument("--n-rtb", type=int, default=20_000, help="configurations for roboticstoolbox")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--damping", type=float, default=0.01)
    args = parser.parse_args()

    robot = load_robot("titan2")
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (args.n, robot.dof))

    t_ikpipe = best_of(args.repeats, lambda: robot.fk_jacobian_dls(q, args.damping))
    rate_ikpipe = args.n / t_ikpipe

    label = rtb_labeller(robot)
    q_rtb = q[:args.n_rtb]
    # same labels, checked before timing: the comparison is like for like
    np.testing.assert_allclose(label(q_rtb[:200], args.damping), robot.dls(q_rtb[:200], args.damping), atol=1e-8)
    t_rtb = best_of(max(1, args.repeats - 1), lambda: label(q_rtb, args.damping))
    rate_rtb = args.n_rtb / t_rtb

    print(f"{'path':<44} {'configs':>10} {'seconds':>9} {'configs/s':>12}")
    print(f"{'ikpipe (vectorised numpy, float64)':<44} {args.n:>10} {t_ikpipe:>9.3f} {rate_ikpipe:>12,.0f}")
    print(f"{'roboticstoolbox ETS jacob0 + numpy DLS':<44} {args.n_rtb:>10} {t_rtb:>9.3f} {rate_rtb:>12,.0f}")
    ratio = rate_ikpipe / rate_rtb
    print(f"ratio ikpipe / roboticstoolbox: {ratio:.1f}x   "
          f"targets: >= 500,000 configs/s [{'met' if rate_ikpipe >= 5e5 else 'MISSED'}], "
          f">= 25x [{'met' if ratio >= 25 else 'MISSED'}]")
    assert math.isfinite(ratio)


if __name__ == "__main__":
    main()
