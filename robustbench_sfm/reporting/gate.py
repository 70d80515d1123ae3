"""`rbsfm check`: a CI gate on robustness numbers.

A baseline is data: a versioned JSON file with one entry per card (its full
identity, its metric values, its number of images) and the aggregate scores
(aggregates.py) of each model run, written from cards by
`rbsfm check --results DIR --save-baseline FILE`. `rbsfm check --baseline
FILE --results DIR` compares the current cards with it:

- an entry matches the card with the same job key (model, weights digest,
  dataset key, split, perturbation, level, protocol / suite / harness
  versions, seed); `--match model` drops the weights digest, to judge a
  retrained checkpoint of the same model against the old numbers;
- an entry whose card exists only under other protocol or suite versions is
  **stale** (its numbers answer another question): never compared;
- each metric has its own tolerance (METRICS: errors relative, accuracies
  and %-errors of K absolute), overridable in the baseline file and with
  `--tolerance rmse=0.02,a1=0.005` (a bare number sets all; 0 is exact),
  also per perturbation kind (`attack:0.01`: attack cards, whose sign
  gradients amplify float round-off, get a looser rule than the rest).

Exit codes: 0 ok (improvements are listed, not failures), 1 a regression, a
missing card or changed weights, 2 an input error (unreadable baseline
or card, unknown metric, nothing matches), 3 only stale entries (update the
baseline with `--update`).
"""
from __future__ import annotations

import json
import math
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..cards import IDENTITY as CARD_IDENTITY
from ..cards import OPTIONAL_IDENTITY, CardError, identity
from ..errors import EXIT_FAIL, EXIT_OK, EXIT_STALE, InputError
from ..files import write_atomic
from ..metrics.table import baseline_aggregates, gated
from ..results import load_cards_list
from ..suites import perturbation_kind
from ..vocabulary import Origin, Status
from .aggregates import AGGREGATE_KIND, GROUP, group_aggregates
from .text_tables import markdown_table, text_table

BASELINE_FORMAT, BASELINE_SCHEMA = "rbsfm-baseline", 2  # 2: entries keep their cards' per-image values
BASELINE_READS = (1, 2)  # a schema-1 baseline still gates, with the fixed rule
RULES = ("fixed", "noise")


@dataclass(frozen=True)
class MetricRule:
    better: str  # lower | higher | closer_to_zero (signed % errors)
    mode: str  # rel | abs
    tolerance: float


#: the default rule of every gated metric, from the metric table (metrics/table.py)
METRICS: dict[str, MetricRule] = {n: MetricRule(m.better, m.tolerance_mode, m.tolerance) for n, m in gated().items()}
#: what matches a baseline entry to a card: the card identity; its protocol version decides staleness
IDENTITY = tuple(k for k in CARD_IDENTITY if k != "protocol_version")


# ----------------------------------------------------------------- tolerances
#: perturbation kinds a tolerance can be scoped to (`attack:rmse=0.01`, `attack:0.01`)
SCOPES = ("clean", "corruption", "attack")


def _tolerance_value(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise InputError(f"--tolerance {what}: not a number: {text!r}") from None
    if value < 0 or not math.isfinite(value):
        raise InputError(f"--tolerance {what}: must be a finite number >= 0, got {text}")
    return value


def parse_tolerance(spec: str | None) -> dict[str, float]:
    """'rmse=0.02,a1=0.005' -> {metric: tolerance}; a bare number sets every
    metric. A part may be scoped to the cards of one perturbation kind:
    'attack:rmse=0.01' or 'attack:0.01' (every metric of attack cards), stored
    as 'attack:rmse'. A scoped tolerance wins over an unscoped one of the same
    source (file or command line)."""
    if spec is None or not str(spec).strip():
        return {}
    out: dict[str, float] = {}
    for part in str(spec).split(","):
        part = part.strip()
        scope, colon, rest = part.partition(":")
        if not colon:
            scope, rest = "", part
        elif scope not in SCOPES:
            raise InputError(f"--tolerance {part!r}: a scope is one of {', '.join(SCOPES)}, got {scope!r}")
        prefix = f"{scope}:" if scope else ""
        name, sep, val = rest.partition("=")
        name = name.strip()
        if not sep:
            try:
                float(name)
            except ValueError:
                raise InputError(f"--tolerance: expected METRIC=VALUE or a number, got {part!r}") from None
            value = _tolerance_value(name, part)
            out.update({prefix + m: value for m in METRICS})
            continue
        if name not in METRICS:
            from ..errors import unknown_name

            raise unknown_name("metric", name, METRICS)
        out[prefix + name] = _tolerance_value(val.strip(), name)
    return out


def check_tolerance_keys(tolerances: dict, source: str) -> None:
    for key in tolerances:
        scope, _, metric = key.rpartition(":")
        if metric not in METRICS or (scope and scope not in SCOPES):
            raise InputError(f"{source}: tolerance for unknown metric {key!r}")


class Rules(dict):
    """metric -> its MetricRule for cards of any kind (defaults, then the
    baseline file's tolerances, then the command line's), and `for_kind`
    with the tolerances scoped to a perturbation kind."""

    def __init__(self, *layers: dict):
        self._layers = layers
        super().__init__({m: self.for_kind(m, None) for m in METRICS})

    def for_kind(self, metric: str, kind: str | None) -> MetricRule:
        rule, tol = METRICS[metric], METRICS[metric].tolerance
        for layer in self._layers:
            tol = layer.get(metric, tol)
            if kind is not None:
                tol = layer.get(f"{kind}:{metric}", tol)
        return MetricRule(rule.better, rule.mode, float(tol))


def rules(file_tolerances: dict, cli_tolerances: dict) -> Rules:
    """Defaults, then the baseline file's tolerances, then the command line's."""
    return Rules(file_tolerances, cli_tolerances)


def verdict(rule: MetricRule, base: float, cur: float) -> Status:
    """ok | regression | improvement for one value."""
    if rule.better == "closer_to_zero":
        base, cur, better = abs(base), abs(cur), "lower"
    else:
        better = rule.better
    margin = rule.tolerance * abs(base) if rule.mode == "rel" else rule.tolerance
    delta = cur - base if better == "lower" else base - cur  # > 0: worse
    if delta > margin:
        return Status.REGRESSION
    if -delta > margin:
        return Status.IMPROVEMENT
    return Status.OK


# ----------------------------------------------------------------- baselines
def _readable_cards(results: str | os.PathLike) -> list[dict]:
    root = Path(results)
    if not root.is_dir():
        raise InputError(f"results folder {root} does not exist (run `rbsfm run --results {root}` first)")
    try:
        return load_cards_list(root)
    except CardError as exc:  # a CI job must see an input error (2), never "regression" (1)
        raise InputError(f"cannot read card {exc}") from exc


def _entry(card: dict) -> dict:
    """A baseline entry: the card's identity, what else describes it, its
    gated metrics, and their per-image values (for `--rule noise`)."""
    entry = {
        "key": card["key"], **identity(card), "weights": card["model"].get("weights"),
        "kind": card["perturbation"].get("kind"),
        "suite": (card.get("suite") or {}).get("name"), "suite_version": (card.get("suite") or {}).get("version"),
        "n_images": card["n_images"],
        "metrics": {k: v for k, v in card["metrics"].items() if k in METRICS and v is not None},
    }
    pi = card.get("per_image")
    if pi:
        kept = {m: v for m, v in (pi.get("metrics") or {}).items() if m in entry["metrics"]}
        if kept:
            entry["per_image"] = {**{k: v for k, v in pi.items() if k != "metrics"}, "metrics": kept}
    return entry


#: the aggregates a baseline holds (absolute robustness; metrics/table.py says which and why)
GATED_AGGREGATES = baseline_aggregates()


def _aggregate_rows(entries: list[dict]) -> list[dict]:
    if not entries:
        return []
    flat = pd.DataFrame([{"key": e["key"], **{k: e.get(k) for k in IDENTITY}, "n_images": e.get("n_images", 0),
                          "kind": e.get("kind") or perturbation_kind(e["perturbation"]), **e["metrics"]}
                         for e in entries])
    rows = group_aggregates(flat)
    rows = rows[rows["aggregate"].isin(GATED_AGGREGATES)] if not rows.empty else rows
    return [] if rows.empty else [
        {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()}
        for r in rows[rows["value"].notna()].drop(columns=["missing"]).to_dict("records")]


def make_baseline(cards: list[dict], tolerances: dict | None = None) -> dict:
    """A baseline from cards; cards of random weights are excluded (listed with the reason)."""
    kept = [c for c in cards if c["model"].get("weights") != Origin.RANDOM]
    excluded = [{"key": c["key"], "model": c["model"].get("name"), "perturbation": c["perturbation"].get("name"),
                 "level": c["perturbation"].get("level"), "reason": "random weights (--random-weights)"}
                for c in cards if c["model"].get("weights") == Origin.RANDOM]
    entries = sorted((_entry(c) for c in kept), key=lambda e: (e["model"], e["dataset"], e["split"],
                                                               e["perturbation"], e["level"] or -1.0, e["key"]))
    return {"format": BASELINE_FORMAT, "schema_version": BASELINE_SCHEMA,
            "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "tolerances": dict(tolerances or {}),
            "entries": entries, "aggregates": _aggregate_rows(entries), "excluded": excluded}


def write_baseline(path: str | os.PathLike, baseline: dict) -> Path:
    return write_atomic(path, json.dumps(baseline, indent=1, sort_keys=True, allow_nan=False) + "\n")


def read_baseline(path: str | os.PathLike) -> dict:
    path = Path(path)
    if not path.is_file():
        raise InputError(f"baseline file {path} does not exist (write one with --save-baseline)")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise InputError(f"cannot read baseline {path}: {exc}") from exc
    if not isinstance(data, dict) or data.get("format") != BASELINE_FORMAT:
        raise InputError(f"{path} is not an rbsfm baseline (no \"format\": \"{BASELINE_FORMAT}\"); "
                         "write one with `rbsfm check --results DIR --save-baseline FILE`")
    if data.get("schema_version") not in BASELINE_READS:
        raise InputError(f"baseline {path} has schema version {data.get('schema_version')!r}; this rbsfm reads "
                         f"versions {', '.join(map(str, BASELINE_READS))} (re-save it with --save-baseline)")
    for i, e in enumerate(data.get("entries", [])):
        missing = [k for k in ("key", *IDENTITY, "protocol_version", "metrics")
                   if k not in e and k not in OPTIONAL_IDENTITY]
        if missing or not isinstance(e.get("metrics"), dict):
            raise InputError(f"baseline {path}: entry {i} lacks {', '.join(missing) or 'a metrics object'}")
        unknown = [m for m in e["metrics"] if m not in METRICS]
        if unknown:
            raise InputError(f"baseline {path}: entry {i} ({e['model']} {e['perturbation']}@{e['level']}) has "
                             f"unknown metric(s) {', '.join(unknown)}")
    check_tolerance_keys(data.get("tolerances", {}), f"baseline {path}")
    return data


def upgraded(baseline: dict, current: list[dict]) -> dict:
    """A schema-1 baseline in schema 2's terms, once, before anything is matched: its entries and
    aggregates do not say which images they scored (`images`); each takes the images of the current
    cards of its identity that scored as many images (none: all of the split, as schema 2 writes it).
    The entries keep their lack of per-image values: the noise rule then falls back to the fixed one."""
    if baseline.get("schema_version", BASELINE_SCHEMA) != 1:
        return baseline
    rest = tuple(k for k in IDENTITY if k not in ("weights_sha256", "images"))
    images = {}
    for c in current:
        images.setdefault((*(c.get(k) for k in rest), c.get("n_images")), c.get("images"))
    entries = [{**e, "images": images.get((*(e.get(k) for k in rest), e.get("n_images")))}
               for e in baseline.get("entries", [])]
    run = ("model", "dataset", "split", "seed")
    of_run = {tuple(e.get(k) for k in run): e["images"] for e in entries}
    aggregates = [{**a, "images": of_run.get(tuple(a.get(k) for k in run))} for a in baseline.get("aggregates", [])]
    return {**baseline, "schema_version": BASELINE_SCHEMA, "entries": entries, "aggregates": aggregates}


# ----------------------------------------------------------------- comparison
@dataclass
class Finding:
    status: Status
    what: str  # model dataset/split perturbation@level, or the aggregate
    metric: str = ""
    baseline: float | None = None
    current: float | None = None
    tolerance: float | None = None
    note: str = ""
    lo: float | None = None  # --rule noise: the paired 95 % interval of current - baseline
    hi: float | None = None

    @property
    def failing(self) -> bool:
        return self.status in (Status.REGRESSION, Status.MISSING, Status.CHECKPOINT_CHANGED)


def _what(e: dict) -> str:
    lvl = "" if e.get("level") is None else f"@{e['level']:g}"
    return f"{e['model']} {e['dataset']}/{e['split']} {e['perturbation']}{lvl}"


class CardIndex:
    """The current cards' entries, found by a baseline entry's identity:
    with the same protocol version (comparable), under other versions only
    (stale), or only with another checkpoint (changed). ``match`` 'model'
    leaves the checkpoint hash out of the identity."""

    def __init__(self, current: list[dict], match: str = "full"):
        if match not in ("full", "model"):
            raise InputError(f"--match: expected 'full' or 'model', got {match!r}")
        self.fields = tuple(IDENTITY) if match == "full" else tuple(k for k in IDENTITY if k != "weights_sha256")
        self.loose = tuple(k for k in IDENTITY if k != "weights_sha256")
        self.by: dict = {}
        for e in current:
            for name, fields in (("version", self.fields), ("identity", self.fields), ("model", self.loose)):
                self.by.setdefault(self._key(name, fields, e), []).append(e)

    @staticmethod
    def _key(name: str, fields: tuple, e: dict) -> tuple:
        return (name, *(e.get(k) for k in fields)) + ((e["protocol_version"],) if name == "version" else ())

    def _find(self, name: str, fields: tuple, e: dict) -> list[dict]:
        return self.by.get(self._key(name, fields, e), [])

    def same(self, e: dict) -> list[dict]:
        return self._find("version", self.fields, e)

    def other_versions(self, e: dict) -> list[dict]:
        return self._find("identity", self.fields, e)

    def other_checkpoints(self, e: dict) -> list[dict]:
        return self._find("model", self.loose, e)


def noise_interval(e: dict, cur: dict, metric: str):
    """The paired interval of (current - baseline) of a metric over the same
    images, from the entries' per-image values; or why there is none."""
    from ..cards import decode
    from .intervals import paired_interval

    pe, pc = e.get("per_image") or {}, cur.get("per_image") or {}
    if metric not in (pe.get("metrics") or {}) or metric not in (pc.get("metrics") or {}):
        return "no per-image values (a schema-1 baseline or card): the fixed rule decides"
    if pe.get("ids_sha256") != pc.get("ids_sha256"):
        return "the baseline and the card scored different images: the fixed rule decides"
    a, b = decode(pc["metrics"][metric]), decode(pe["metrics"][metric])
    if METRICS[metric].better == "closer_to_zero":
        a, b = np.abs(a), np.abs(b)
    iv = paired_interval(a, b, key=f"gate|{pe['ids_sha256']}|{metric}")
    return iv if iv.available else f"{iv.why}: the fixed rule decides"


def compare_entry(e: dict, cur: dict, rule_of: Rules, rule: str = "fixed") -> list[Finding]:
    """Every metric of a baseline entry against its card's entry. Under the
    noise rule a value beyond tolerance is a regression (or an improvement)
    only when the paired interval of the difference excludes 0 too."""
    out = []
    for m, base in e["metrics"].items():
        now = cur["metrics"].get(m)
        if now is None:
            out.append(Finding(Status.MISSING, _what(e), m, base, None, note="metric absent from the card"))
            continue
        r = rule_of.for_kind(m, e.get("kind") or perturbation_kind(e["perturbation"]))
        status = verdict(r, base, now)
        found = Finding(status, _what(e), m, base, now, r.tolerance)
        if rule == "noise":
            iv = noise_interval(e, cur, m)
            if isinstance(iv, str):
                found.note = iv
            else:
                found.lo, found.hi = iv.lo, iv.hi
                if status != Status.OK and not iv.excludes(0.0):
                    found.status = Status.WITHIN_NOISE
                    found.note = f"beyond tolerance, but the {status} is not resolved"
        out.append(found)
    return out


def match_entry(e: dict, index: CardIndex, rule_of: Rules, rule: str = "fixed") -> tuple[list[Finding], list[dict]]:
    """(findings, the current entries it accounts for) of one baseline entry."""
    hits = index.same(e)
    if hits:
        return compare_entry(e, hits[0], rule_of, rule), hits
    others = index.other_versions(e)
    if others:
        return [Finding(Status.STALE, _what(e), note=f"baseline protocol {e['protocol_version']}, cards have "
                        f"{', '.join(sorted({o['protocol_version'] for o in others}))}")], others
    others = index.other_checkpoints(e)
    if others:
        return [Finding(Status.CHECKPOINT_CHANGED, _what(e), note=f"baseline weights {str(e['weights_sha256'])[:12]}, "
                        f"cards have {', '.join(sorted({str(o['weights_sha256'])[:12] for o in others}))} "
                        "(--match model compares a retrained checkpoint)")], []
    return [Finding(Status.MISSING, _what(e), note="no result card")], []


def compare_aggregates(baseline: dict, matched: list[dict], rule_of: Rules, match: str) -> list[Finding]:
    """The baseline's aggregate scores against the same aggregates of the
    matched cards (missing when some of their cards are)."""
    fields = [g for g in GROUP if g != "weights_sha256" or match == "full"]
    rows = _aggregate_rows(matched)
    current = {tuple(a.get(k) for k in fields) + (a.get("images"), a["aggregate"]): a for a in rows}
    out = []
    for a in baseline.get("aggregates", []):
        what = f"{a['model']} {a['dataset']}/{a['split']} {a['aggregate']}"
        now = current.get(tuple(a.get(k) for k in fields) + (a.get("images"), a["aggregate"]))
        if now is not None:
            r = rule_of.for_kind(a["aggregate"], AGGREGATE_KIND.get(a["aggregate"]))
            out.append(Finding(verdict(r, a["value"], now["value"]), what, a["aggregate"], a["value"], now["value"],
                               r.tolerance))
        elif matched:
            out.append(Finding(Status.MISSING, what, a["aggregate"], a["value"],
                               note="incomplete: some of its cards are missing"))
    return out


def compare(baseline: dict, cards: list[dict], *, tolerance: str | None = None, match: str = "full",
            source: str = "<baseline>", rule: str = "fixed") -> list[Finding]:
    """Every finding of comparing ``cards`` with ``baseline``: per entry, per
    aggregate, and the cards the baseline does not know (new). ``rule``
    'noise' also asks every card metric's paired interval (compare_entry);
    aggregates keep the fixed rule."""
    if rule not in RULES:
        raise InputError(f"--rule: expected one of {', '.join(RULES)}, got {rule!r}")
    rule_of = rules(baseline.get("tolerances", {}), parse_tolerance(tolerance))
    current = [_entry(c) for c in cards if c["model"].get("weights") != Origin.RANDOM]
    baseline = upgraded(baseline, current)
    index = CardIndex(current, match)
    entries = baseline.get("entries", [])
    findings, used = [], set()
    for e in entries:
        found, accounted = match_entry(e, index, rule_of, rule)
        findings += found
        used.update(c["key"] for c in accounted)
    if entries and not used and not any(f.status == Status.CHECKPOINT_CHANGED for f in findings):
        raise InputError(f"none of the {len(entries)} entries of baseline {source} match a card "
                         f"(wrong --results folder, or cards of other models?)")
    findings += compare_aggregates(baseline, [c for c in current if c["key"] in used], rule_of, match)
    known = used | {e["key"] for e in entries}
    findings += [Finding(Status.NEW, _what(c), note="no baseline entry") for c in current if c["key"] not in known]
    return findings


def exit_code(findings: list[Finding]) -> int:
    if any(f.failing for f in findings):
        return EXIT_FAIL
    if any(f.status == Status.STALE for f in findings):
        return EXIT_STALE
    return EXIT_OK


# ----------------------------------------------------------------- verdicts
SHOWN = (Status.REGRESSION, Status.MISSING, Status.CHECKPOINT_CHANGED, Status.STALE, Status.IMPROVEMENT,
         Status.WITHIN_NOISE, Status.NEW)


def _num(v) -> str:
    return "" if v is None else f"{v:.4g}"


def _change(f: Finding) -> str:
    if f.baseline is None or f.current is None:
        return ""
    if f.baseline and METRICS.get(f.metric, METRICS["rmse"]).mode == "rel":
        return f"{100 * (f.current - f.baseline) / abs(f.baseline):+.1f}%"
    return f"{f.current - f.baseline:+.4g}"


def render(findings: list[Finding], fmt: str = "text", baseline: str | None = None) -> str:
    """The verdict: a table of everything that is not plain ok, and a summary line
    that says of what: N of M baseline values within tolerance (baseline FILE)."""
    shown = sorted((f for f in findings if f.status in SHOWN), key=lambda f: (SHOWN.index(f.status), f.what, f.metric))
    counts = {str(s): sum(f.status == s for f in findings) for s in (Status.OK, *SHOWN)}
    judged = sum(n for s, n in counts.items() if s != Status.NEW)
    summary = (f"{counts['ok']} of {judged} baseline values within tolerance"
               + (f" (baseline {baseline})" if baseline else "")
               + "".join(f", {n} {s.replace('_', ' ')}" for s, n in counts.items() if n and s != Status.OK))
    if fmt == "json":
        return json.dumps({"exit_code": exit_code(findings), "counts": counts,
                           "findings": [asdict(f) for f in shown]}, indent=1)
    noise = any(f.lo is not None for f in findings)
    head = ["status", "card", "metric", "baseline", "current", "change", "tolerance",
            *(["95 % interval of the change"] if noise else []), "note"]
    rows = [[f.status, f.what, f.metric, _num(f.baseline), _num(f.current), _change(f), _num(f.tolerance),
             *([f"[{f.lo:+.4g}, {f.hi:+.4g}]" if f.lo is not None else ""] if noise else []), f.note]
            for f in shown]
    if fmt == "md":
        return (markdown_table(head, rows) + "\n\n" if rows else "") + f"**rbsfm check**: {summary}"
    if fmt != "text":
        raise InputError(f"--format: expected text, md or json, got {fmt!r}")
    return (text_table(head, rows) + "\n" if rows else "") + f"rbsfm check: {summary}"


def run_check(baseline: str, results: str = "results", tolerance: str | None = None,
              match: str = "full", rule: str = "fixed") -> tuple[int, list[Finding]]:
    """(exit code, findings) of comparing the cards under ``results`` with ``baseline``."""
    data = read_baseline(baseline)
    findings = compare(data, _readable_cards(results), tolerance=tolerance, match=match, source=str(baseline),
                       rule=rule)
    return exit_code(findings), findings


def save_baseline(results: str, path: str, tolerance: str | None = None, keep_tolerances: dict | None = None
                  ) -> dict:
    cards = _readable_cards(results)
    if not cards:
        raise InputError(f"no result cards under {results}/ to make a baseline from")
    tolerances = {**(keep_tolerances or {}), **parse_tolerance(tolerance)}
    baseline = make_baseline(cards, tolerances)
    if not baseline["entries"]:
        raise InputError(f"every card under {results}/ ran with random weights: nothing to put in a baseline")
    write_baseline(path, baseline)
    return baseline
