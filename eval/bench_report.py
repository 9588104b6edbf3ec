"""The report's figures for the closing note: its build time and size on the regression data.

Builds the report of ``data/regression`` (every available method, detection once, measurement
with each) several times in this process and prints the median wall time, the time of one
``mmv report`` process (imports included), and the page's size and figure count.

    python -m mmv.eval.bench_report [--repeats 3] [--dataset DIR]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from mmv.eval.report import build_report

REGRESSION = Path(__file__).resolve().parents[1] / "data" / "regression"


def time_build(dataset: Path, repeats: int) -> tuple[list[float], str]:
    """Wall times of :func:`build_report` and the last page."""
    walls, page = [], ""
    for _ in range(repeats):
        t0 = time.perf_counter()
        page = build_report(dataset)
        walls.append(time.perf_counter() - t0)
    return walls, page


def time_process(dataset: Path) -> float:
    """Wall time of one ``mmv report`` process, start-up and imports included."""
    mmv = Path(sys.executable).with_name("mmv")
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run([str(mmv), "report", str(dataset), "-o", str(Path(tmp) / "r.html")],
                       check=True, capture_output=True)
        return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> None:
    """Run the benchmark from the command line (``--help``)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--dataset", type=Path, default=REGRESSION)
    args = parser.parse_args(argv)
    walls, page = time_build(args.dataset, args.repeats)
    process_s = time_process(args.dataset)
    size = len(page.encode("utf-8"))
    figures = re.findall(r"<svg .*?</svg>", page, re.DOTALL)
    figure_bytes = sum(len(f.encode("utf-8")) for f in figures)
    print(f"report of {args.dataset}: build median {np.median(walls):.2f} s over "
          f"{len(walls)} runs ({', '.join(f'{w:.2f}' for w in walls)} s); one `mmv report` "
          f"process {process_s:.2f} s")
    print(f"page: {size / 1024:.0f} KiB, {len(figures)} inline SVG figures "
          f"({100 * figure_bytes / size:.0f}% of the page)")


if __name__ == "__main__":
    main()
