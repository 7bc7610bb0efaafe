"""Label generation speed: FK + geometric Jacobian + DLS pseudo-inverse for titan2, and
``ikpipe sample`` end to end.

Times ikpipe's vectorised path on 10⁶ configurations and, in the same run,
roboticstoolbox-python's fastest path (its compiled ETS ``jacob0`` and ``eval``
per configuration, plus a numpy DLS) on a subset; then the dataset rows chunk by chunk
(``ikpipe.sampling.label``), the singular values of J that ``read_split`` derives on request
(for information: the file does not store them), and ``ikpipe.dataset.sample`` writing a real HDF5 file of the 10⁶ configurations
(full joint box, no region) into ``--dir``; and, for information, ``sample`` in
params.yaml's titan2 working region (rejection sampling). Prints one table with
wall and CPU seconds (the machine may be shared) and the ratios. Targets: >= 500,000
labelled configurations/s and >= 25x the roboticstoolbox path; >= 300,000
configurations/s end to end, the write included, on a 2-core machine.

    pip install -e '.[bench]' && python bench/labels.py [--n 1000000] [--n-rtb 20000] [--dir /tmp]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import numpy as np

from ikpipe import dataset, sampling
from ikpipe.kinematics import load_robot, singular_values
from ikpipe.params import read_params
from ikpipe.region import region_from_spec

PARAMS = Path(__file__).resolve().parent.parent / "params.yaml"
LABELS = "ikpipe labels (FK + J + DLS, vectorised)"
RTB = "roboticstoolbox ETS jacob0 + numpy DLS"
END_TO_END = "ikpipe sample end to end (HDF5 written)"
URDF_LABELS = "ikpipe labels, the same arm read from titan2.urdf"
URDF_END_TO_END = "ikpipe sample end to end, from titan2.urdf"


def best_of(repeats: int, fn) -> tuple[float, float]:
    """Wall and CPU seconds (all threads) of the fastest of ``repeats`` calls (the machine is
    shared and noisy)."""
    times = []
    for _ in range(repeats):
        start, cpu = time.perf_counter(), time.process_time()
        fn()
        times.append((time.perf_counter() - start, time.process_time() - cpu))
    return min(times)


def sample_into(folder: str, robot, **kwargs):
    """``ikpipe.dataset.sample`` writing a real file in ``folder`` (removed afterwards): a callable."""
    def run():
        with tempfile.TemporaryDirectory(dir=folder) as tmp:
            dataset.sample(robot, Path(tmp) / "dataset.h5", **kwargs)
    return run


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
    parser.add_argument("--dir", default=tempfile.gettempdir(), help="where the end-to-end datasets are written")
    parser.add_argument("--no-region", action="store_true", help="skip the working-region row (slow)")
    args = parser.parse_args()

    robot = load_robot("titan2")
    rng = np.random.default_rng(0)
    q = rng.uniform(robot.lower, robot.upper, (args.n, robot.dof))
    rows = []   # (path, configurations, wall s, CPU s)

    # the same arm read from its URDF (converted to DH with base and tool transforms), timed in turns
    # with the DH file so that allocation and cache effects hit both alike
    urdf_robot = load_robot(Path(__file__).resolve().parents[1] / "ikpipe" / "robots" / "titan2.urdf",
                            length_unit="inch")
    dh_times, urdf_times = [], []
    for _ in range(args.repeats):
        dh_times.append(best_of(1, lambda: robot.fk_jacobian_dls(q, args.damping)))
        urdf_times.append(best_of(1, lambda: urdf_robot.fk_jacobian_dls(q, args.damping)))
    rows.append((LABELS, args.n, *min(dh_times)))
    rows.append((URDF_LABELS, args.n, *min(urdf_times)))

    try:
        label = rtb_labeller(robot)
    except ImportError:
        print("roboticstoolbox-python is not installed (pip install -e '.[bench]'): its row is left out")
    else:
        q_rtb = q[:args.n_rtb]
        # same labels, checked before timing: the comparison is like for like
        np.testing.assert_allclose(label(q_rtb[:200], args.damping), robot.dls(q_rtb[:200], args.damping), atol=1e-8)
        rows.append((RTB, args.n_rtb, *best_of(max(1, args.repeats - 1), lambda: label(q_rtb, args.damping))))

    chunks = [q[lo:lo + sampling.WRITE_CHUNK] for lo in range(0, args.n, sampling.WRITE_CHUNK)]
    rows.append(("ikpipe dataset rows (sampling.label), chunk by chunk", args.n,
                 *best_of(args.repeats, lambda: [sampling.label(robot, c, args.damping) for c in chunks])))
    jacobians = [robot.jacobian(c) for c in chunks]
    rows.append(("σ(J) on reading (not stored), chunk by chunk", args.n,
                 *best_of(args.repeats, lambda: [singular_values(j) for j in jacobians])))
    rows.append((END_TO_END, args.n,
                 *best_of(args.repeats, sample_into(args.dir, robot, n=args.n, damping=args.damping))))
    rows.append((URDF_END_TO_END, args.n,
                 *best_of(args.repeats, sample_into(args.dir, urdf_robot, n=args.n, damping=args.damping))))
    if not args.no_region:
        entry = read_params(PARAMS)["sample"]["titan2"]
        region = region_from_spec(robot, entry["region"], f"{PARAMS}: sample.titan2.region")
        rows.append(("ikpipe sample in params.yaml's titan2 region", entry["n"],
                     *best_of(1, sample_into(args.dir, robot, n=entry["n"], damping=args.damping, region=region))))

    print(f"{'path':<52} {'configs':>10} {'wall s':>8} {'CPU s':>8} {'configs/s':>12}")
    for name, count, wall, cpu in rows:
        print(f"{name:<52} {count:>10} {wall:>8.3f} {cpu:>8.3f} {count / wall:>12,.0f}")
    rate = {name: count / wall for name, count, wall, _ in rows}
    labels, end_to_end = rate[LABELS], rate[END_TO_END]
    print(f"targets: >= 500,000 labelled configs/s [{'met' if labels >= 5e5 else 'MISSED'}]", end="")
    if RTB in rate:
        ratio = labels / rate[RTB]
        print(f"; ratio ikpipe / roboticstoolbox {ratio:.1f}x, >= 25x [{'met' if ratio >= 25 else 'MISSED'}]", end="")
    print(f"\nURDF / DH time: labels {labels / rate[URDF_LABELS]:.2f}, end to end "
          f"{end_to_end / rate[URDF_END_TO_END]:.2f} (<= 1.5 [{'met' if labels / rate[URDF_LABELS] <= 1.5 else 'MISSED'}])")
    print(f"ratio end to end / labels: {end_to_end / labels:.2f}; "
          f">= 300,000 configs/s end to end [{'met' if end_to_end >= 3e5 else 'MISSED'}]")
    assert math.isfinite(end_to_end / labels)


if __name__ == "__main__":
    main()
