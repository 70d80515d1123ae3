"""How far below the worst case are the paper's PGD and pgd_gt? The demo
models on the embedded default's first N test images, at eps 1, 4, 16:
clean, the paper's `pgd`, `pgd_gt`, APGD on the scale-invariant log error at
pgd_gt's gradient budget (Kurakin's iteration count), and the worst-case
ensemble (per image the strongest component; `--budget`), each as RMSE and
abs rel, with forward + backward passes per image and seconds per image.

    python benchmarks/bench_worst_case.py [--models monodepth2,tc,tt_deit,tt_pvt] [--limit 16] [--budget fast]
                                          [--threads N]

``--components pgd,pgd_gt,...,apgd_far,apgd_near`` runs the ensemble with
those components (default: the suite's) and prints how many images each one
won: whether an optional component (the targeted far / near directions) is
worth its cost.

With ``--convergence 10,20,50,100,200,500`` it instead runs APGD on the
protocol's RMSE (the component that wins most images) from the clean image
at each iteration count and prints the RMSE per image and how many images
were still improving at the end (attacks.still_improving): where the
worst case stops climbing, if it does.

With ``--continue-to K`` it runs APGD on the RMSE from the clean image for
100 iterations and continues it as the budgets do (``extend``: runs of 200,
400, ... from the best points while an image is still improving, up to K
iterations in all) and prints each image's best RMSE at 100, 200, 400, ...
iterations of its chain and whether it was still improving at the end: how
long a model needs before its worst case stops climbing (``--budget thorough``
continues to 10,000).

With ``--starts K`` it runs APGD on the RMSE for 100 iterations from the
clean image and from K random points of the ball (AutoAttack's start) and
prints each image's best RMSE per start and their spread: how much the
worst case depends on where a run starts rather than on how long it runs.

With ``--check-autoattack`` it runs the ensemble (``--budget``, eps from
``--eps``) against AutoAttack's APGD written out independently
(tests/reference_autoattack.py: 100 iterations on the protocol's RMSE from
AutoAttack's random start) and prints per image both RMSEs, whether the
ensemble is within 2 % of the reference or above it, and whether it was
still improving. ``--times K`` adds the same ensemble with K times the
iterations, queries and continuation (the issue's "within 1 % at 5x").
"""
from __future__ import annotations

import argparse
import time

import numpy as np
import torch

import attacks
from robustbench_sfm.data.spec import open_dataset
from robustbench_sfm.losses import LossConfig
from robustbench_sfm.measure.attack_losses import attack_loss, gt_error_closure, gt_rmse_closure
from robustbench_sfm.measure.depth_scoring import predict_depth, protocol_of, score_depth
from robustbench_sfm.measure.inputs import load_batch
from robustbench_sfm.measure.worst_case import ensemble
from robustbench_sfm.metrics import METRIC_NAMES
from robustbench_sfm.registry import create_model
from robustbench_sfm.suites import BUDGETS, PGD_PARAMS, worst_case_perturbation
from robustbench_sfm.training.demo_zoo import demo_checkpoint

RMSE, ABS_REL = METRIC_NAMES.index("rmse"), METRIC_NAMES.index("abs_rel")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="monodepth2,tc,tt_deit,tt_pvt")
    ap.add_argument("--limit", type=int, default=16)
    ap.add_argument("--eps", default="1,4,16")
    ap.add_argument("--budget", default="fast", choices=list(BUDGETS))
    ap.add_argument("--batch-size", type=int, default=4)
    ap.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    ap.add_argument("--convergence", default=None, help="iteration counts, e.g. 10,20,50,100,200,500")
    ap.add_argument("--continue-to", type=int, default=None, help="APGD-RMSE from 100 iterations continued up to K")
    ap.add_argument("--starts", type=int, default=None, help="APGD-RMSE-100 from the clean and K random starts")
    ap.add_argument("--check-autoattack", action="store_true", help="the ensemble against AutoAttack's APGD-100")
    ap.add_argument("--times", type=int, default=None, help="with --check-autoattack: also the ensemble at K x")
    ap.add_argument("--components", default=None, help="the ensemble's components (default: the suite's), "
                    "e.g. pgd,pgd_gt,apgd_silog,apgd_rmse,apgd_appearance,square_rmse,apgd_far,apgd_near")
    a = ap.parse_args()
    if a.threads:
        torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    modes = {"convergence": convergence, "continue_to": continued, "starts": from_starts,
             "check_autoattack": check_autoattack}
    for option, mode in modes.items():
        if getattr(a, option):
            return mode(a)
    rows, wins = [], {}
    for name in a.models.split(","):
        model, proto, batches = demo_batches(name, a.limit, a.batch_size)
        for eps in (float(e) for e in a.eps.split(",")):
            acc: dict = {}

            def add(key, preds, batch, seconds, passes, acc=acc, proto=proto):
                m = score_depth(preds, batch.samples, proto)
                d = acc.setdefault(key, {"rmse": [], "abs_rel": [], "s": 0.0, "passes": 0})
                d["rmse"] += m[:, RMSE].tolist()
                d["abs_rel"] += m[:, ABS_REL].tolist()
                d["s"] += seconds
                d["passes"] += passes * len(batch.samples)

            p = worst_case_perturbation(eps, a.budget)
            params = {**p.params, **({"components": a.components.split(",")} if a.components else {})}
            won = wins.setdefault((name, eps), dict.fromkeys(params["components"], 0))
            for b in batches:
                x = b.images
                with torch.no_grad():
                    add("clean", predict_depth(model, x), b, 0.0, 1)
                n_it = attacks.kurakin_iterations(eps)
                loss, _ = attack_loss(model, b, "pgd", PGD_PARAMS, "cpu", LossConfig(), proto)
                t = time.perf_counter()
                adv = attacks.pgd(x, loss, eps, models=model.modules()).x_adv
                with torch.no_grad():
                    add("pgd", predict_depth(model, adv), b, time.perf_counter() - t, 2 * n_it)
                silog = gt_error_closure(model, b, "cpu", proto)
                t = time.perf_counter()
                adv = attacks.pgd(x, silog, eps, models=model.modules()).x_adv
                with torch.no_grad():
                    add("pgd_gt", predict_depth(model, adv), b, time.perf_counter() - t, 2 * n_it)
                t = time.perf_counter()
                # the same number of gradient evaluations as pgd_gt (its start counts as one)
                res = attacks.apgd(x, silog, eps, iterations=max(1, n_it - 1), models=model.modules())
                with torch.no_grad():
                    add("apgd_silog", predict_depth(model, res.x_adv), b, time.perf_counter() - t,
                        2 * res.record.gradient_evaluations)
                t = time.perf_counter()
                _, pred, rec, _ = ensemble(model, b, eps, params, "cpu", LossConfig(), proto, seed=0)
                for w in rec["winners"]:
                    won[w] += 1
                add("ensemble", pred, b, time.perf_counter() - t, rec["passes"]["forward"] + rec["passes"]["backward"])
            n = len(acc["clean"]["rmse"])
            for key, d in acc.items():
                rows.append((name, eps, key, float(np.mean(d["rmse"])), float(np.mean(d["abs_rel"])),
                             d["passes"] / n, d["s"] / n))
            print(f"{name} eps {eps:g}: " + ", ".join(f"{k} {np.mean(v['rmse']):.3f}" for k, v in acc.items()),
                  flush=True)
    print(f"\nworst case vs the single attacks, {a.limit} synthetic test images, budget {a.budget} "
          f"({BUDGETS[a.budget]}), one process")
    print("| model | eps | attack | RMSE | abs rel | fwd+bwd passes / image | s / image |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r[0]} | {r[1]:g} | {r[2]} | {r[3]:.3f} | {r[4]:.4f} | {r[5]:.0f} | {r[6]:.2f} |")
    print("\nAPGD-SILog vs pgd_gt at the same gradient budget, and the ensemble's margin over pgd_gt:")
    by = {(r[0], r[1], r[2]): r for r in rows}
    for name in a.models.split(","):
        for eps in (float(e) for e in a.eps.split(",")):
            g, ap_, en = by[(name, eps, "pgd_gt")], by[(name, eps, "apgd_silog")], by[(name, eps, "ensemble")]
            print(f"  {name} eps {eps:g}: APGD {'>=' if ap_[3] >= g[3] else '<'} PGD ({ap_[3]:.3f} vs {g[3]:.3f}); "
                  f"ensemble - pgd_gt = {en[3] - g[3]:+.3f} m ({100 * (en[3] / g[3] - 1):+.1f} %)")
    print("\nimages won per component (ties go to the earlier component):")
    for (name, eps), won in wins.items():
        print(f"  {name} eps {eps:g}: " + ", ".join(f"{k} {v}" for k, v in won.items()))


def demo_batches(name: str, limit: int, batch_size: int):
    """A demo model on its shipped weights, the synthetic protocol and the first ``limit`` test images in batches."""
    model = create_model(name, checkpoint=str(demo_checkpoint(name, progress=False))).eval()
    data = open_dataset("synthetic", "test", size=tuple(model.input_size))
    batches = [b for s in range(0, limit, batch_size)
               for b in load_batch(data, list(range(s, min(s + batch_size, limit))), model.input_size)]
    return model, protocol_of(data), batches


def each_batch(a):
    """(name, model, protocol, eps, index of the batch's first image, batch) for --models x --eps x the batches."""
    for name in a.models.split(","):
        model, proto, batches = demo_batches(name, a.limit, a.batch_size)
        for eps in (float(e) for e in a.eps.split(",")):
            first = 0
            for b in batches:
                yield name, model, proto, eps, first, b
                first += len(b.samples)


def convergence(a) -> None:
    print("| model | eps | APGD iterations | RMSE (mean) | RMSE per image | still improving | s / image |")
    print("|---|---|---|---|---|---|---|")
    for name in a.models.split(","):
        model, proto, batches = demo_batches(name, a.limit, a.batch_size)
        for eps in (float(e) for e in a.eps.split(",")):
            for n in (int(v) for v in a.convergence.split(",")):
                rmse, still, t = [], 0, time.perf_counter()
                for b in batches:
                    res = attacks.apgd(b.images, gt_rmse_closure(model, b, "cpu", proto), eps, iterations=n,
                                       restarts=0, clean_start=True, models=list(model.modules()))
                    with torch.no_grad():
                        rmse += score_depth(predict_depth(model, res.x_adv), b.samples, proto)[:, RMSE].tolist()
                    still += sum(res.record.still_improving())
                s = (time.perf_counter() - t) / len(rmse)
                print(f"| {name} | {eps:g} | {n} | {np.mean(rmse):.3f} | {', '.join(f'{v:.2f}' for v in rmse)} | "
                      f"{still} of {len(rmse)} | {s:.2f} |", flush=True)


def continued(a) -> None:
    marks = [100]
    while marks[-1] * 2 <= a.continue_to:
        marks.append(marks[-1] * 2)
    print(f"| model | eps | image | best RMSE at {', '.join(map(str, marks))} iterations of its chain | "
          "iterations run | still improving | s / image |")
    print("|---|---|---|---|---|---|---|")
    for name, model, proto, eps, first, b in each_batch(a):
        t = time.perf_counter()
        res = attacks.apgd(b.images, gt_rmse_closure(model, b, "cpu", proto), eps, iterations=100, restarts=0,
                           clean_start=True, models=list(model.modules()), extend=a.continue_to - 100)
        s = (time.perf_counter() - t) / len(b.samples)
        still = res.record.still_improving()
        for i in range(len(b.samples)):
            chain = res.record.chain(i)  # the loss is the RMSE itself (ascent sign)
            at = [f"{chain[m]:.2f}" if m < len(chain) else "-" for m in marks]
            print(f"| {name} | {eps:g} | {first + i} | {', '.join(at)} | {len(chain) - 1} | {still[i]} | {s:.0f} |",
                  flush=True)


def from_starts(a) -> None:
    print(f"| model | eps | image | best RMSE from the clean start | from {a.starts} random starts | best | "
          "spread (max - min) / max | s / image |")
    print("|---|---|---|---|---|---|---|---|")
    for name, model, proto, eps, first, b in each_batch(a):
        t = time.perf_counter()
        res = attacks.apgd(b.images, gt_rmse_closure(model, b, "cpu", proto), eps, iterations=100,
                           restarts=a.starts, clean_start=True, models=list(model.modules()),
                           generator=torch.Generator().manual_seed(first))
        s = (time.perf_counter() - t) / len(b.samples)
        for i in range(len(b.samples)):
            per_run = [res.record.best_curve(run, i)[-1] for run in range(len(res.record.starts))]
            print(f"| {name} | {eps:g} | {first + i} | {per_run[0]:.2f} | {', '.join(f'{v:.2f}' for v in per_run[1:])} "
                  f"| {max(per_run):.2f} | {(max(per_run) - min(per_run)) / max(per_run):.1%} | {s:.0f} |", flush=True)


def check_autoattack(a) -> None:
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
    from reference_autoattack import reference_apgd, reference_start

    scaled = f" | ensemble at {a.times}x | {a.budget} / {a.times}x | still improving at {a.times}x" if a.times else ""
    print(f"| model | eps | image | ensemble ({a.budget}) | AutoAttack APGD-100 | ensemble / APGD "
          f"| within 2 % or above | still improving | winner | passes / image | s / image{scaled} |")
    print("|---|---|---|---|---|---|---|---|---|---|---|" + "---|" * (3 if a.times else 0))
    for name, model, proto, eps, first, b in each_batch(a):
        t = time.perf_counter()
        _, pred, rec, _ = ensemble(model, b, eps, worst_case_perturbation(eps, a.budget).params, "cpu",
                                   LossConfig(), proto, seed=0)
        s = (time.perf_counter() - t) / len(b.samples)
        mine = score_depth(pred, b.samples, proto)[:, RMSE]
        with torch.enable_grad():
            start = reference_start(b.images, eps, torch.Generator().manual_seed(1000 + first))
            ref_x, _, _ = reference_apgd(b.images, gt_rmse_closure(model, b, "cpu", proto), eps, 100, start)
        with torch.no_grad():
            ref = score_depth(predict_depth(model, ref_x), b.samples, proto)[:, RMSE]
        passes = (rec["passes"]["forward"] + rec["passes"]["backward"])
        if a.times:
            params = dict(worst_case_perturbation(eps, a.budget).params)
            for k in ("apgd_iterations", "square_queries", "apgd_extend"):
                params[k] = a.times * int(params.get(k, 0))
            _, pred_k, rec_k, _ = ensemble(model, b, eps, params, "cpu", LossConfig(), proto, seed=0)
            more = score_depth(pred_k, b.samples, proto)[:, RMSE]
        for i in range(len(b.samples)):
            extra = f" | {more[i]:.3f} | {mine[i] / more[i]:.3f} | {rec_k['still_improving'][i]}" if a.times else ""
            print(f"| {name} | {eps:g} | {first + i} | {mine[i]:.3f} | {ref[i]:.3f} | {mine[i] / ref[i]:.3f} | "
                  f"{'yes' if mine[i] >= 0.98 * ref[i] else 'NO'} | {rec['still_improving'][i]} | "
                  f"{rec['winners'][i]} | {passes} | {s:.1f}{extra} |", flush=True)


if __name__ == "__main__":
    main()
