"""How much do the gate's numbers move between machines? The evidence behind
`.ci/gate`'s tolerance.

With shipped weights only inference kernels can differ across machines of one
kind. Their differences come from which instructions and reduction orders a
kernel uses, and those can be forced on one machine: PyTorch's own kernels
(`ATEN_CPU_CAPABILITY`: default / avx2 / avx512), oneDNN's convolutions
(`ONEDNN_MAX_CPU_ISA`), MKL's matrix products (`MKL_ENABLE_INSTRUCTIONS`),
the numba-compiled corruption and rendering kernels (`NUMBA_CPU_NAME=generic`:
no FMA contraction, no wide vectors) and the torch thread count (a 4- or
16-core CI machine splits reductions differently). Each setting runs the
whole gate (`.ci/gate`: its slice, its commands) in a fresh clone-like
environment (empty HOME and RBSFM_CACHE, so the synthetic data is rendered
again under that setting) and compares every baseline value with tolerance 0.

    python benchmarks/bench_gate_portability.py [--settings NAME,...]

Prints, per setting, the largest relative difference of the error metrics
(abs rel, sq rel, RMSE, RMSE log) and of the aggregates, the largest absolute
difference of the accuracies (a1-a3), and which card moved most.
"""
from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from robustbench_sfm.reporting.aggregates import GROUP  # noqa: E402
from robustbench_sfm.reporting.gate import METRICS, _aggregate_rows, _entry, read_baseline  # noqa: E402  # noqa: E402
from robustbench_sfm.results import load_cards_list  # noqa: E402
from robustbench_sfm.suites import perturbation_kind  # noqa: E402

SETTINGS = {
    "as is": {},
    "1 torch thread": {"OMP_NUM_THREADS": "1"},
    "aten avx2": {"ATEN_CPU_CAPABILITY": "avx2"},
    "aten default (no vectors)": {"ATEN_CPU_CAPABILITY": "default"},
    "onednn avx2": {"ONEDNN_MAX_CPU_ISA": "AVX2", "DNNL_MAX_CPU_ISA": "AVX2"},
    "mkl avx2": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"},
    "numba generic cpu": {"NUMBA_CPU_NAME": "generic"},
    "all of the above": {"OMP_NUM_THREADS": "1", "ATEN_CPU_CAPABILITY": "avx2", "ONEDNN_MAX_CPU_ISA": "AVX2",
                         "DNNL_MAX_CPU_ISA": "AVX2", "MKL_ENABLE_INSTRUCTIONS": "AVX2", "NUMBA_CPU_NAME": "generic"},
}


def gate_run(env_extra: dict) -> tuple[Path, float]:
    home = Path(tempfile.mkdtemp(prefix="gate-home-"))
    results = home / "results"
    env = {**os.environ, "HOME": str(home), "RBSFM_CACHE": str(home / "cache"), "RBSFM_GATE_RESULTS": str(results),
           **env_extra}
    env.pop("XDG_CACHE_HOME", None)
    t = time.perf_counter()
    proc = subprocess.run(["bash", str(ROOT / ".ci" / "gate")], cwd=ROOT, env=env, capture_output=True, text=True)
    if not results.exists():
        raise SystemExit(f"gate run failed ({env_extra}):\n{proc.stderr[-3000:]}")
    return results, time.perf_counter() - t


def differences(baseline: dict, results: Path) -> dict:
    """Largest differences: relative for the error metrics, absolute for the
    accuracies, split into attack cards and the others (clean, corruptions)."""
    cards = {c["key"]: _entry(c) for c in load_cards_list(results)}
    worst = {f"{group} {slot}": (0.0, "") for group in ("attack", "other") for slot in ("rel", "abs")}
    worst.update({"agg": (0.0, ""), "matched": 0, "missing": 0})
    for e in baseline["entries"]:
        cur = cards.get(e["key"])
        if cur is None:
            worst["missing"] += 1
            continue
        worst["matched"] += 1
        group = "attack" if perturbation_kind(e["perturbation"]) == "attack" else "other"
        for m, base in e["metrics"].items():
            now = cur["metrics"].get(m)
            if now is None:
                continue
            rule = METRICS[m]
            d = abs(now - base) / abs(base) if rule.mode == "rel" and base else abs(now - base)
            slot = f"{group} {'rel' if rule.mode == 'rel' else 'abs'}"
            if d > worst[slot][0]:
                worst[slot] = (d, f"{e['model']} {e['perturbation']}@{e['level']} {m}")
    current = {tuple(a[k] for k in GROUP) + (a["aggregate"],): a for a in _aggregate_rows(list(cards.values()))}
    for a in baseline.get("aggregates", []):
        now = current.get(tuple(a[k] for k in GROUP) + (a["aggregate"],))
        if now is not None and a["value"]:
            d = abs(now["value"] - a["value"]) / abs(a["value"])
            if d > worst["agg"][0]:
                worst["agg"] = (d, f"{a['model']} {a['aggregate']}")
    return worst


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--baseline", default=str(ROOT / "reports" / "baseline" / "demo.json"))
    ap.add_argument("--settings", default=",".join(SETTINGS))
    args = ap.parse_args()
    baseline = read_baseline(args.baseline)
    print(f"baseline {args.baseline}: {len(baseline['entries'])} cards\n")
    print("| setting | cards matched | attack cards: errors (rel.) | attack cards: accuracies (abs.) | "
          "clean + corruption cards: errors (rel.) | clean + corruption cards: accuracies (abs.) | "
          "aggregates (rel.) | moved most | gate s |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name in args.settings.split(","):
        results, seconds = gate_run(SETTINGS[name])
        w = differences(baseline, results)
        cells = " | ".join(f"{w[k][0]:.1e}" for k in ("attack rel", "attack abs", "other rel", "other abs", "agg"))
        print(f"| {name} | {w['matched']} ({w['missing']} missing) | {cells} | {w['attack rel'][1] or '-'} | "
              f"{seconds:.0f} |", flush=True)


if __name__ == "__main__":
    main()
