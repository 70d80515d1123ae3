"""Nothing lost on Ctrl-C: the README's main job (tt_deit, clean + 15 corruptions on the 200 synthetic test
images) interrupted (SIGINT, as Ctrl-C sends) once its pass's journal holds half of its chunks, then run
again, against the same job uninterrupted, side by side in one run. Prints the seconds of each and the
ratio of the resumed run to the uninterrupted one (about 0.5 expected), and checks the cards agree.

    python benchmarks/bench_resume.py [--limit 200] [--batch-size 4]
"""
from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

from robustbench_sfm import results as R


def run(args: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "robustbench_sfm", *args], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return time.perf_counter() - t


def interrupted(args: list[str], out: Path, half: int) -> float:
    """Seconds until the journal holds ``half`` chunks and the run is interrupted."""
    t = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "robustbench_sfm", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    journal = out / ".journal"
    while proc.poll() is None:
        files = list(journal.glob("*.pt")) if journal.is_dir() else []
        try:
            if files and int(torch.load(files[0], weights_only=True)["chunks"]) >= half:
                break
        except Exception:  # noqa: BLE001 - read mid-rename: look again
            pass
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    proc.wait()
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--limit", type=int, default=200)
    ap.add_argument("--batch-size", type=int, default=4)
    a = ap.parse_args()
    base = ["run", "--model", "tt_deit", "--suite", "corruptions", "--limit", str(a.limit), "--batch-size",
            str(a.batch_size), "--quiet"]
    chunks = -(-a.limit // a.batch_size)
    with tempfile.TemporaryDirectory() as tmp:
        ref, out = Path(tmp) / "ref", Path(tmp) / "out"
        warm = ["run", "--model", "tt_deit", "--suite", "clean", "--limit", "1", "--quiet"]
        run([*warm, "--results", str(Path(tmp) / "warm")])  # the split rendered once, before either is timed
        full = run([*base, "--results", str(ref)])
        first = interrupted([*base, "--results", str(out)], out, chunks // 2)
        resumed = run([*base, "--results", str(out)])
        ref_cards = {c["key"]: c["metrics"] for c in R.load_cards_list(ref)}
        same = ref_cards == {c["key"]: c["metrics"] for c in R.load_cards_list(out)}
    print(f"| uninterrupted | interrupted at {chunks // 2} of {chunks} chunks | re-run | re-run / uninterrupted | "
          "same cards |")
    print("|---|---|---|---|---|")
    print(f"| {full:.1f} s | {first:.1f} s | {resumed:.1f} s | {resumed / full:.2f} | {same} |")


if __name__ == "__main__":
    main()
