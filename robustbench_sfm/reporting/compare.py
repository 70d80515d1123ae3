"""`rbsfm compare --results DIR A B`: is A more robust than B, and by how much?

For every card of A whose twin of B answers the same question (the card
identity without the model: dataset key, split, images, perturbation,
level, corruption depth, stored tree, protocol / suite / harness versions,
seed) on the same sample ids,
the difference A - B of a metric with its paired 95 % interval (BCa over the
images, both cards resampled together), and whether the interval resolves it
(excludes 0); then each model's robustness drop (perturbed - clean) with its
interval. A model is named as in the leaderboard: its name, or name@sha256
prefix when the folder holds several checkpoints of it.
"""
from __future__ import annotations

import json

from ..cards import IDENTITY, identity
from ..errors import InputError
from ..metrics.table import HIGHER, better, metric
from ..results import load_cards_list
from ..vocabulary import Kind, Origin
from .choice import STALE, chosen_cards, chosen_pairs
from .evidence import Evidence
from .intervals import APPROXIMATE, RESAMPLES, SMALL_SAMPLE
from .text_tables import markdown_table, text_table


def _pick(cards: list[dict], name: str) -> list[dict]:
    model, _, sha = name.partition("@")
    mine = [c for c in cards if c["model"]["name"] == model and str(c["model"].get("weights_sha256") or "")
            .startswith(sha)]
    if not mine:
        known = sorted({c["model"]["name"] for c in cards})
        raise InputError(f"no cards of model {name!r} in the results folder (models there: {', '.join(known)})")
    shas = sorted({str(c["model"].get("weights_sha256"))[:8] for c in mine})
    if len(shas) > 1:
        raise InputError(f"model {name!r} has cards of {len(shas)} sets of weights ({', '.join(shas)}): name one as "
                         f"{model}@SHA")
    return [c for c in mine if c["model"].get("weights") != Origin.RANDOM]


#: what a card of A and one of B must share to be compared: the whole identity but the model's and the images
#: (two cards on other images of one split are compared on the images both scored: evidence.shared_images)
WHERE = tuple(k for k in IDENTITY if k not in ("model", "weights_sha256", "images"))
#: what a perturbed card and the clean card it drops from share (the clean card: of any suite)
BASE = tuple(k for k in WHERE if k not in ("perturbation", "level", "corruption_depth", "corrupted_from",
                                           "protocol_version"))


def _where(c: dict, fields: tuple = WHERE) -> tuple:
    i = identity(c)
    return tuple(i[k] for k in fields)


def _suite_position(c: dict) -> tuple:
    """Where a card's perturbation stands in its suite (clean first; unknown suites: by name)."""
    from ..suites import SUITES

    name = c["perturbation"]["name"]
    suite = SUITES.get((c.get("suite") or {}).get("name"))
    order = list(dict.fromkeys(p.name for p in suite.perturbations)) if suite else []
    return (c["perturbation"]["kind"] != Kind.CLEAN, order.index(name) if name in order else len(order), name)


def _suite(c: dict) -> str:
    s = c.get("suite") or {}
    return f"{s.get('name')} v{s.get('version')}" if s.get("name") else str(c["protocol"].get("version"))


def compare_models(results: str, a: str, b: str, metric_name: str | None = None, resamples: int = RESAMPLES
                   ) -> dict:
    """{'rows': per shared perturbation the difference A - B, 'drops': per
    model the perturbed - clean differences}, every number with its interval.
    ``metric_name``: default rmse, or stability_rmse where only that is measured of both (label-free)."""
    cards = load_cards_list(results)
    ca, cb = _pick(cards, a), _pick(cards, b)
    known = sorted({m for c in ca + cb for m in c["metrics"]})
    if metric_name is None:  # rmse where both models have it, else (both label-free) stability_rmse
        both = {m for c in ca for m in c["metrics"]} & {m for c in cb for m in c["metrics"]}
        metric_name = "stability_rmse" if "rmse" not in both and "stability_rmse" in both else "rmse"
    if metric_name not in known:
        from ..errors import unknown_name

        raise unknown_name("metric", metric_name, known)
    ev = Evidence(ca + cb, resamples)
    rows = []

    def order(c):  # data, then the suite's own order of its perturbations (clean first), then the rest
        i = identity(c)
        return (i["dataset"], i["split"], i["images"] or "", _suite_position(c), i["level"] or 0.0,
                str(i["corruption_depth"]), str(i["corrupted_from"]), i["protocol_version"], i["seed"])

    # one pair of cards per question both answer (choice.chosen_pairs: one suite version, current first,
    # the most shared images)
    for c, other in sorted(chosen_pairs(ca, cb), key=lambda pair: order(pair[0])):
        if c["metrics"].get(metric_name) is None or other["metrics"].get(metric_name) is None:
            continue
        d = ev.difference(c["key"], other["key"], metric_name)
        rows.append({"dataset": c["dataset"]["name"], "split": c["dataset"]["split"],
                     "perturbation": c["perturbation"]["name"], "level": c["perturbation"].get("level"),
                     "suite": _suite(c), "n": d.n or c["n_images"], "a": c["metrics"][metric_name],
                     "b": other["metrics"][metric_name], "difference": d,
                     "stale": bool(c.get("_stale") or other.get("_stale"))})
    drops = []
    for name, mine in ((a, chosen_cards(ca)), (b, chosen_cards(cb))):
        clean: dict = {}
        for c in sorted(mine, key=lambda c: -int(c.get("n_images") or 0)):  # the clean card on the most images
            if c["perturbation"]["name"] == "clean":
                clean.setdefault(_where(c, BASE), c)
        for c in mine:
            base = clean.get(_where(c, BASE))
            if c["perturbation"]["kind"] == Kind.CLEAN or base is None or c["metrics"].get(metric_name) is None:
                continue
            drops.append({"model": name, "perturbation": c["perturbation"]["name"],
                          "level": c["perturbation"].get("level"),
                          "drop": ev.difference(c["key"], base["key"], metric_name), "stale": bool(c.get("_stale"))})
    if not rows:
        raise InputError(f"{a} and {b} have no cards on the same images and perturbations in {results}")
    return {"a": a, "b": b, "metric": metric_name, "rows": rows, "drops": drops}


def _verdict(d, metric_name: str, a: str, b: str) -> str:
    if not d.available:
        return f"no interval ({d.why})"
    if d.approximate:  # fewer than 30 images: the interval's coverage is below 95 %, so nothing is resolved
        return f"not resolved (n = {d.n} < {SMALL_SAMPLE})"
    if not d.excludes(0.0):
        return "within noise"
    lower_better = better(metric_name) != HIGHER
    a_better = (d.estimate < 0) == lower_better
    return f"{a if a_better else b} better"


def render(result: dict, fmt: str = "text") -> str:
    a, b, m = result["a"], result["b"], result["metric"]
    if fmt == "json":
        return json.dumps({**result, "rows": [{**r, "difference": r["difference"].as_dict()} for r in result["rows"]],
                           "drops": [{**r, "drop": r["drop"].as_dict()} for r in result["drops"]]}, indent=1)
    label = metric(m).describe() if metric(m) else m
    head = ["data / split", "perturbation", "images", a, b, f"{a} - {b}", "95 % interval", "verdict"]
    body = []
    seen: dict = {}
    for r in result["rows"]:
        seen.setdefault((r["dataset"], r["split"], r["perturbation"], r["level"]), set()).add(r.get("suite"))
    for r in result["rows"]:
        d = r["difference"]
        lvl = "" if r["level"] is None else f"@{r['level']:g}"
        if len(seen[(r["dataset"], r["split"], r["perturbation"], r["level"])]) > 1 or r.get("stale"):
            lvl += f" ({r['suite']})"  # the same perturbation under several suite versions: say which
        if r.get("stale"):
            lvl += f" {STALE}stale: no card of the current version"
        body.append([f"{r['dataset']}/{r['split']}", r["perturbation"] + lvl, str(r["n"]), f"{r['a']:.4f}",
                     f"{r['b']:.4f}", f"{d.estimate:+.4f}",
                     f"{APPROXIMATE if d.approximate else ''}[{d.lo:+.4f}, {d.hi:+.4f}]" if d.available else "-",
                     _verdict(d, m, a, b)])
    verdicts = [_verdict(r["difference"], m, a, b) for r in result["rows"]]
    a_better, b_better = verdicts.count(f"{a} better"), verdicts.count(f"{b} better")
    small = sum(r["difference"].approximate for r in result["rows"])
    rest = len(verdicts) - a_better - b_better
    summary = (f"{label}: {a} vs {b} on {len(body)} perturbation(s): {a} better on {a_better}, worse on {b_better}, "
               f"{rest} within noise or without an interval (resolved: the paired 95 % interval of the difference "
               f"excludes 0, on at least {SMALL_SAMPLE} images)"
               + (f"; {small} on fewer than {SMALL_SAMPLE} images ({APPROXIMATE}: approximate, never resolved)"
                  if small else ""))
    drop_head = ["model", "perturbation", "drop (perturbed - clean)", "95 % interval"]
    drop_body = [[r["model"], r["perturbation"] + ("" if r["level"] is None else f"@{r['level']:g}"),
                  f"{r['drop'].estimate:+.4f}",
                  f"[{r['drop'].lo:+.4f}, {r['drop'].hi:+.4f}]" if r["drop"].available else "-"]
                 for r in result["drops"]]
    if fmt == "md":
        return (f"{markdown_table(head, body)}\n\n{markdown_table(drop_head, drop_body)}\n\n"
                f"**rbsfm compare**: {summary}")
    if fmt != "text":
        raise InputError(f"--format: expected text, md or json, got {fmt!r}")
    drops = text_table(drop_head, drop_body) if drop_body else ""
    return f"{text_table(head, body)}\n\n{drops}\nrbsfm compare: {summary}"
