"""Mutation score of the measuring core, per module (mutmut; configured in
pyproject.toml [tool.mutmut]: which files are mutated, which tests run).

    python benchmarks/mutation_score.py                      # every configured module
    python benchmarks/mutation_score.py robustbench_sfm.losses robustbench_sfm.metrics.depth
    python benchmarks/mutation_score.py --report-only        # the table of the last run
    python benchmarks/mutation_score.py --survivors          # re-test the survivors and unchecked (after adding tests)

Runs `mutmut run` on the modules' mutants (it resumes: mutants already
tested against unchanged code are not run again), then prints, per module:
mutants, killed (a test failed, or it timed out), survived, not reached by
any selected test, accepted (listed in tests/MUTANTS.md as equivalent or
harmless), the raw score = killed / mutants and the score = killed /
(mutants - accepted). Needs the dev extra: pip install -e '.[dev]'. Not
part of CI: the whole core is ~4,000 mutants, about half an hour on 2 cores.
"""
from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MODULES = (
    "robustbench_sfm.metrics.depth", "robustbench_sfm.metrics.pose", "robustbench_sfm.metrics.intrinsics",
    "robustbench_sfm.losses", "robustbench_sfm.geometry", "robustbench_sfm.reporting.gate",
    "robustbench_sfm.measure.depth_scoring", "robustbench_sfm.measure.inputs", "robustbench_sfm.measure.passes",
    "robustbench_sfm.measure.attack_losses", "robustbench_sfm.measure.attack_effects",
    "attacks.pgd", "attacks.sanity", "attacks.flip", "robustbench_sfm.cards", "robustbench_sfm.reporting.monotone",
    "robustbench_sfm.reporting.dee",
)
KILLED = {"killed", "timeout"}


def module_of(mutant: str) -> str:
    """robustbench_sfm.metrics.depth.x_errors__mutmut_3 -> robustbench_sfm.metrics.depth"""
    return mutant.split("__mutmut_")[0].rpartition(".")[0]


def accepted_mutants() -> set[str]:
    """Mutant names listed in tests/MUTANTS.md (each with its reason there)."""
    text = (ROOT / "tests" / "MUTANTS.md").read_text() if (ROOT / "tests" / "MUTANTS.md").exists() else ""
    return set(re.findall(r"`([\w.]+__mutmut_\d+)`", text))


def results() -> dict[str, str]:
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=ROOT,
                         capture_output=True, text=True, check=True).stdout
    pairs = (line.strip().rsplit(": ", 1) for line in out.splitlines() if "__mutmut_" in line)
    return {name: status for name, status in pairs}


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("modules", nargs="*", help=f"modules (default: all {len(MODULES)} configured)")
    ap.add_argument("--report-only", action="store_true", help="print the last run's table, run nothing")
    ap.add_argument("--survivors", action="store_true",
                    help="re-test only the modules' surviving (and untested) mutants, after adding tests")
    ap.add_argument("--max-children", type=int, default=os.cpu_count() or 2)
    args = ap.parse_args()
    modules = args.modules or list(MODULES)
    if not args.report_only:
        # one torch thread per mutant process: forked OpenMP pools can hang, and the children run in parallel
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
        if args.survivors:
            retest = ("survived", "no tests", "not checked")
            targets = [n for n, st in results().items() if st in retest and module_of(n) in modules]
            # mutmut maps tests to functions once (its stats); drop them so that new tests are seen
            (ROOT / "mutants" / "mutmut-stats.json").unlink(missing_ok=True)
        else:
            targets = [f"{m}.*" for m in modules]
        cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(args.max_children), *targets]
        subprocess.run(cmd, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, check=False)
    status = results()
    accepted = accepted_mutants()
    rows: dict[str, Counter] = defaultdict(Counter)
    for name, st in status.items():
        mod = module_of(name)
        if mod in modules:
            rows[mod]["mutants"] += 1
            rows[mod]["accepted" if name in accepted and st not in KILLED else
                      "killed" if st in KILLED else st.replace(" ", "_")] += 1
    print("| module | mutants | killed | survived | no tests | accepted | not checked | raw score | score |")
    print("|---|---|---|---|---|---|---|---|---|")
    for mod in modules:
        c = rows[mod]
        checked = c["mutants"] - c["not_checked"]
        score = c["killed"] / (checked - c["accepted"]) if checked - c["accepted"] > 0 else float("nan")
        raw = c["killed"] / checked if checked else float("nan")
        print(f"| {mod} | {c['mutants']} | {c['killed']} | {c['survived']} | {c['no_tests']} | {c['accepted']} | "
              f"{c['not_checked']} | {100 * raw:.1f} % | {100 * score:.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
