"""Wall time of the test suite (the README's command, slow tests deselected) run in one process and on
every core (pytest-xdist, each test file on one worker), side by side in one run.

    python bench/suite_time.py [--repeat 1]

prints a table: the way the suite is run, its wall time in seconds, and its ratio to one process.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time

WAYS = {"one process": ["-p", "no:xdist"], "every core (-n auto --dist loadfile)": ["-n", "auto", "--dist", "loadfile"]}


def wall_time(options: list[str]) -> float:
    """Seconds the suite takes with ``options``; exits with pytest's output if a test fails."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *options],
                          capture_output=True, text=True)
    seconds = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(done.stdout[-3000:])
    return seconds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeat", type=int, default=1, help="runs of each way, alternating; the fastest counts")
    args = ap.parse_args()
    best = {way: float("inf") for way in WAYS}
    for _ in range(args.repeat):
        for way, options in WAYS.items():
            best[way] = min(best[way], wall_time(options))
    base = best["one process"]
    print(f"{os.cpu_count()} cores\n\n| suite | wall s | ratio |\n|---|---|---|")
    for way, seconds in best.items():
        print(f"| {way} | {seconds:.0f} | {seconds / base:.2f} |")


if __name__ == "__main__":
    main()
