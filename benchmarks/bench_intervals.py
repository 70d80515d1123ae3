"""How long do a report's intervals take? 20 models x 100 cards x 697 images
(the KITTI Eigen test split), 10,000 resamples: every card's RMSE interval,
each model's mean over its 100 cards (resampled jointly across the cards),
and the rank bands of the 20 models on that mean.

    python benchmarks/bench_intervals.py [--models 20] [--cards 100] [--images 697] [--resamples 10000]

Target: <= 10 s on the 2-core CI machine. What makes it fast: one resample
count matrix (B x n) per split, shared by every card of it (which is also
what pairs them), so each statistic costs one matrix product column.
"""
from __future__ import annotations

import argparse
import time

import numpy as np

from robustbench_sfm import cards as C
from robustbench_sfm.reporting.evidence import Evidence
from robustbench_sfm.reporting.intervals import rank_bands, resample_counts


def make_cards(models: int, n_cards: int, n: int) -> list[dict]:
    rng = np.random.default_rng(0)
    ids = C.ids_sha256([f"img{i}" for i in range(n)])
    difficulty = rng.gamma(3.0, 1.5, n)
    out = []
    for m in range(models):
        for k in range(n_cards):
            v = difficulty * (1 + 0.01 * m) + 0.02 * k + rng.normal(0.0, 0.3, n)
            c = C.make_card(model={"name": f"model{m:02d}", "weights_sha256": f"{m:08x}"},
                            dataset={"name": "kitti", "split": "eigen"},
                            perturbation={"kind": "corruption", "name": f"c{k:03d}", "level": 3.0},
                            protocol={"name": "kitti_eigen", "version": "1"}, seed=0,
                            metrics={"rmse": float(v.mean())}, n_images=n)
            c["per_image"] = {"encoding": C.ENCODING, "n": n, "ids_sha256": ids, "metrics": {"rmse": C.encode(v)}}
            out.append(c)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", type=int, default=20)
    ap.add_argument("--cards", type=int, default=100)
    ap.add_argument("--images", type=int, default=697)
    ap.add_argument("--resamples", type=int, default=10_000)
    a = ap.parse_args()
    cards = make_cards(a.models, a.cards, a.images)
    resample_counts.cache_clear()
    t0 = time.perf_counter()
    ev = Evidence(cards, a.resamples)
    ev.precompute([(c["key"], "rmse") for c in cards])  # every card's interval
    t1 = time.perf_counter()
    reps, ivs = [], []
    for m in range(a.models):
        mine = [(c["key"], "rmse") for c in cards if c["model"]["name"] == f"model{m:02d}"]
        iv, rep = ev.combine(mine, lambda *means: sum(means) / len(means), replicates=True)
        ivs.append(iv)
        reps.append(rep)
    bands = rank_bands(np.stack(reps, axis=1))
    t2 = time.perf_counter()
    print(f"{a.models} models x {a.cards} cards x {a.images} images, {a.resamples} resamples:")
    print(f"  card intervals ({len(cards)}): {t1 - t0:.2f} s")
    print(f"  model means over their cards, jointly resampled, and rank bands: {t2 - t1:.2f} s")
    print(f"  total: {t2 - t0:.2f} s (target <= 10 s)")
    print(f"  e.g. model00 mean {ivs[0].estimate:.3f} [{ivs[0].lo:.3f}, {ivs[0].hi:.3f}], band "
          f"{bands[0][0]}-{bands[0][1]}; model19 band {bands[-1][0]}-{bands[-1][1]}")


if __name__ == "__main__":
    main()
