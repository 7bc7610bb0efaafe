"""Screenshots of the MLflow UI over the study's store, for docs/mlflow.md: start ``ikpipe ui`` in the
project folder, open its printed experiment list in headless Chromium (a fresh profile, as a first-time
user), click a robot, and save its ranked runs table and its Models tab.

    python bench/ui_screenshots.py [--robot titan2] [--out docs]

writes ``<out>/runs-table.png`` and ``<out>/models-tab.png`` (the MLflow assistant panel closed; on the
Models tab only the name and the headline metrics' columns shown; each page cropped to its table). Needs the study's ``mlflow.db`` (``dvc repro``) and Debian's chromium.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import subprocess
import sys
from pathlib import Path

from playwright.sync_api import sync_playwright


def free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def printed_links(proc: subprocess.Popen, robot: str) -> dict[str, str]:
    """``ikpipe ui``'s printed ``name: URL`` lines, read until the one of ``robot``."""
    links = {}
    while robot not in links:
        line = proc.stdout.readline()
        if not line:
            sys.exit(f"ikpipe ui stopped without a link for {robot}: {links}")
        name, _, url = line.strip().partition(": ")
        links[name] = url
    return links


def close_assistant(page) -> None:
    """Close MLflow's assistant panel, which opens by itself on a first visit."""
    close = page.locator("[aria-label='Close']").first
    if close.count():
        close.click()
        page.wait_for_timeout(500)


HEADLINE_PREFIXES = ("suite_", "step_time_")
"""The Models tab's columns kept in the screenshot: the suite's p95 figures and the time per step."""


def hide_columns(page) -> None:
    """In the Models tab's Columns tree, uncheck the model attributes, the parameters and every metric
    but the headline ones, so that the name and the headline figures fit the page."""
    page.get_by_role("button", name="Columns").click()
    for group in ("Model attributes", "Parameters"):
        page.locator(f"[title='{group}']").first.click()
    page.locator(".du-bois-light-tree-treenode:has([title='No dataset']) .du-bois-light-tree-switcher").first.click()
    page.wait_for_timeout(500)
    titles = page.locator(".du-bois-light-tree-node-content-wrapper[title]")
    names = [titles.nth(i).get_attribute("title") for i in range(titles.count())]
    for name in names:
        if "_" in name and not name.startswith(HEADLINE_PREFIXES):
            page.locator(f".du-bois-light-tree-node-content-wrapper[title='{name}']").first.click()
    page.keyboard.press("Escape")


def save(page, path: Path, rows: int) -> None:
    """Screenshot the page's table (header and ``rows`` rows) to ``path``."""
    grid = page.locator("[role=grid], [role=treegrid], table").first
    box = grid.bounding_box()
    height = min(box["height"], 90 + 34 * rows)
    page.screenshot(path=str(path), clip={"x": 0, "y": 0, "width": box["x"] + box["width"],
                                          "height": box["y"] + height})
    print(f"wrote {path}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="titan2")
    ap.add_argument("--out", type=Path, default=Path("docs"))
    args = ap.parse_args()
    env = {k: v for k, v in os.environ.items() if not k.startswith("MLFLOW_")}
    proc = subprocess.Popen([sys.executable, "-m", "ikpipe", "ui", "--no-browser", "--port", str(free_port())],
                            env=env, stdout=subprocess.PIPE, text=True, start_new_session=True)
    try:
        links = printed_links(proc, args.robot)
        with sync_playwright() as playwright:
            browser = playwright.chromium.launch(executable_path=shutil.which("chromium"), args=["--no-sandbox"])
            page = browser.new_page(viewport={"width": 2600, "height": 900})
            page.goto(links["experiments"])
            page.get_by_role("link", name=args.robot, exact=True).click()
            page.get_by_text("Sort: suite_open_pos_err_max_p95").wait_for(timeout=60_000)
            page.wait_for_timeout(2000)
            close_assistant(page)
            save(page, args.out / "runs-table.png", rows=7)
            page.get_by_role("link", name="Models", exact=True).first.click()
            page.get_by_text(f"{args.robot}-mlp").first.wait_for(timeout=60_000)
            page.wait_for_timeout(2000)
            hide_columns(page)
            page.wait_for_timeout(1000)
            save(page, args.out / "models-tab.png", rows=10)
            browser.close()
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(30)


if __name__ == "__main__":
    main()
