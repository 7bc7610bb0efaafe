"""How long a command takes before it does any work: ``ikpipe --help``, and ``ikpipe sample`` of ten
configurations end to end (interpreter, imports, robot, HDF5 file), in fresh interpreters.

Targets: ``ikpipe --help`` ≤ 0.5 s and ``ikpipe sample planar3r --n 10`` ≤ 1.5 s. The same runs
also give the import time of each command's module, from ``python -X importtime``, so a slow
import shows where it comes from.

    python bench/cli_latency.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMANDS = {
    "ikpipe --help": (["--help"], 0.5),
    "ikpipe sample planar3r --n 10": (["sample", "planar3r", "--n", "10", "--out", "{tmp}/s.h5"], 1.5),
}
"""What is timed: the arguments after ``ikpipe``, and the target (s)."""


def wall_seconds(args: list[str], repeats: int) -> list[float]:
    """Wall time of ``repeats`` runs of ``python -m ikpipe ARGS``, each in a fresh interpreter."""
    times = []
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run([sys.executable, "-m", "ikpipe", *(a.format(tmp=tmp) for a in args)], check=True,
                           capture_output=True)
            times.append(time.perf_counter() - start)
            Path(tmp, "s.h5").unlink(missing_ok=True)
    return times


def heaviest_imports(args: list[str], count: int = 3) -> str:
    """The ``count`` top-level imports that take longest (cumulative µs) in one run of the command."""
    with tempfile.TemporaryDirectory() as tmp:
        done = subprocess.run([sys.executable, "-X", "importtime", "-m", "ikpipe", *(a.format(tmp=tmp) for a in args)],
                              capture_output=True, text=True)
    rows = []
    for line in done.stderr.splitlines():
        if line.startswith("import time:") and line.count("|") == 2:
            _, cumulative, name = line.removeprefix("import time:").split("|")
            if cumulative.strip().isdigit() and not name.startswith("  "):   # nested imports are indented
                rows.append((int(cumulative), name.strip()))
    return ", ".join(f"{name} {us / 1e6:.2f} s" for us, name in sorted(rows, reverse=True)[:count])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    print("| command | median s | min s | target s | met | heaviest imports |")
    print("|---|---|---|---|---|---|")
    for name, (argv, target) in COMMANDS.items():
        times = wall_seconds(argv, args.repeats)
        median = statistics.median(times)
        print(f"| `{name}` | {median:.2f} | {min(times):.2f} | {target} | {'yes' if median <= target else 'no'} | "
              f"{heaviest_imports(argv)} |")


if __name__ == "__main__":
    main()
