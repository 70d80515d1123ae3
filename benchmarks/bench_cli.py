"""How fast does `rbsfm` answer a person? Wall time of `rbsfm --help`, each
subcommand's `--help` and the listings, side by side in one run with a bare
interpreter (`python -c "import argparse"`, target: each within 5x of it),
a mistyped model or suite name (refused before torch is imported: target 0.5 s),
and the start-up overhead of `rbsfm run ... --limit 1` (a one-card run minus
the card's own measured seconds).

    python benchmarks/bench_cli.py [--repeat 5]
"""
from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

COMMANDS = [["--help"], ["models"], ["suites"], ["datasets"], ["weights"], *([c, "--help"] for c in (
    "run", "sweep", "report", "compare", "check", "export-corrupted", "train")),
    # a typo is refused before torch is imported (target: within 0.5 s)
    ["run", "--model", "tt_deti"], ["run", "--model", "tt_deit", "--suite", "corruption"]]


def wall(cmd: list[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        subprocess.run(cmd, capture_output=True, check=False)
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    rbsfm = str(Path(sys.executable).with_name("rbsfm"))
    base = wall([sys.executable, "-c", "import argparse"], a.repeat)
    print(f"| command | wall (median of {a.repeat}) | / bare interpreter |\n|---|---|---|")
    print(f"| python -c 'import argparse' | {base:.3f} s | 1.0 |")
    for c in COMMANDS:
        t = wall([rbsfm, *c], a.repeat)
        print(f"| rbsfm {' '.join(c)} | {t:.3f} s | {t / base:.1f}{'' if t <= 5 * base else ' (over 5x)'} |")
    tmp = Path(tempfile.mkdtemp(prefix="bench-cli-"))
    try:
        subprocess.run([rbsfm, "run", "--model", "monodepth2", "--limit", "1", "--results", str(tmp / "warm"),
                        "--quiet"], capture_output=True, check=True)  # renders / caches the split first
        t = time.perf_counter()
        subprocess.run([rbsfm, "run", "--model", "monodepth2", "--limit", "1", "--results", str(tmp / "r"),
                        "--quiet"], capture_output=True, check=True)
        total = time.perf_counter() - t
        card = json.loads(next((tmp / "r").rglob("*.json")).read_text())
        print(f"\nrbsfm run --model monodepth2 --limit 1: {total:.2f} s wall, of which the card measured "
              f"{card['timings']['seconds']:.2f} s: start-up overhead {total - card['timings']['seconds']:.2f} s "
              "(imports, model and data, planning, writing)")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
