"""Wall seconds per stage of a `dvc repro` (or `dvc exp run`) log with a Unix timestamp on every line.

    dvc repro 2>&1 | while IFS= read -r line; do printf '%s %s\n' "$(date +%s)" "$line"; done > repro.log
    python bench/stage_times.py repro.log

A stage runs from its "Running stage" line to the next one (the last to the log's last line); prints
a table of stage and seconds, then the total in minutes.
"""

from __future__ import annotations

import re
import sys


def stage_seconds(lines) -> list[tuple[str, float]]:
    """(stage name, wall seconds) in the order the log ran them."""
    rows, name, start, last = [], None, None, None
    for line in lines:
        stamp, _, text = line.partition(" ")
        try:
            now = float(stamp)
        except ValueError:
            continue
        last = now
        found = re.search(r"Running stage '([^']+)'", text)
        if found:
            if name is not None:
                rows.append((name, now - start))
            name, start = found.group(1), now
    if name is not None:
        rows.append((name, last - start))
    return rows


if __name__ == "__main__":
    with open(sys.argv[1], encoding="utf-8", errors="replace") as log:
        rows = stage_seconds(log)
    print("| stage | s |\n|---|---|")
    for name, seconds in rows:
        print(f"| {name} | {seconds:.0f} |")
    print(f"\ntotal {sum(s for _, s in rows) / 60:.1f} min over {len(rows)} stages")
