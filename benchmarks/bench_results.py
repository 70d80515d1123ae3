"""The results store at leaderboard scale: a folder of N synthetic cards
(default 10,000: 50 models x 200 perturbation levels), then

- plan: open the store and look up every card of a 36-perturbation suite
  (the `all` suite) for one model, as `rbsfm run` does before computing;
- plan (scan per card): the same lookups with the old one-rglob-per-card
  `find_card`, side by side;
- re-plan: every card of the folder looked up (a resumed leaderboard sweep),
  with the store and with the old scan (extrapolated from 200 lookups);
- load: `load_cards` of the whole folder (what report and check read).

    python benchmarks/bench_results.py [--cards 10000]
"""
from __future__ import annotations

import argparse
import tempfile
import time

from robustbench_sfm import cards
from robustbench_sfm import results as R


def fake_card(model: int, level: int) -> dict:
    return cards.make_card(
        model={"name": f"model{model:03d}", "weights_sha256": f"{model:064x}", "weights": "checkpoint"},
        dataset={"name": "synthetic@v1@96x320", "split": "test"},
        perturbation={"kind": "corruption", "name": f"corruption{level % 15:02d}", "level": float(level // 15 + 1)},
        protocol={"name": "kitti_eigen", "version": "kitti_eigen:1;suite:1;harness:1"}, seed=0,
        metrics={"abs_rel": 0.1 + level * 1e-4, "rmse": 4.0 + model * 1e-2, "a1": 0.9}, n_images=697,
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--cards", type=int, default=10_000)
    args = ap.parse_args()
    per_model = 200
    with tempfile.TemporaryDirectory() as root:
        t = time.perf_counter()
        cards = [fake_card(m, lvl) for m in range(args.cards // per_model) for lvl in range(per_model)]
        for c in cards:
            R.write_card(c, root)
        print(f"wrote {len(cards)} cards in {time.perf_counter() - t:.1f} s")
        stubs = cards[:36]  # one model's suite

        t = time.perf_counter()
        store = R.ResultsStore(root)
        found = sum(store.lookup(s) is not None for s in stubs)
        plan = time.perf_counter() - t

        t = time.perf_counter()
        found_scan = sum(R.find_card(root, s["key"]) is not None for s in stubs)
        scan = time.perf_counter() - t

        t = time.perf_counter()
        store = R.ResultsStore(root)
        found_all = sum(store.lookup(s) is not None for s in cards)
        plan_all = time.perf_counter() - t

        t = time.perf_counter()
        sample = cards[:: len(cards) // 200]
        assert all(R.find_card(root, s["key"]) for s in sample)
        scan_all = (time.perf_counter() - t) * len(cards) / len(sample)

        t = time.perf_counter()
        df = R.load_cards(root)
        load = time.perf_counter() - t
    assert found == found_scan == len(stubs) and len(df) == len(cards) == found_all
    print(f"| {len(cards)} cards | seconds |\n|---|---|\n"
          f"| plan a 36-card run (ResultsStore: one listing) | {plan:.3f} |\n"
          f"| plan a 36-card run (rglob per card, before) | {scan:.3f} |\n"
          f"| re-plan the whole leaderboard ({len(cards)} lookups, ResultsStore) | {plan_all:.2f} |\n"
          f"| re-plan the whole leaderboard (rglob per card, extrapolated from 200) | {scan_all:.1f} |\n"
          f"| load_cards of the folder | {load:.2f} |")


if __name__ == "__main__":
    main()
