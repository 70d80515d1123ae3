"""`monotone_in_eps`: across a model's cards of one attack, the error does not fall as eps grows.

Judged where it is shown (the run's summary, the report and the page) from the cards of every
eps present, never written onto a card: a card is not rewritten after it is written, and a
later run at another eps changes the verdict of every card of that attack. The cards of one
attack on one model run (the same weights, data, images, protocol, suite version and seed) are one
series, with that run's clean card as eps 0 (the same suite's; else another suite's: clean does not
depend on the suite); a series of fewer than two attacked levels says nothing. A patch series
(suites patch and patch-3d: its levels are areas) is judged as `grows_with_area` instead: the region's
depth change in the attack's direction must not fall as the patch grows (0 at area 0).
"""
from __future__ import annotations

import copy
import math
from collections.abc import Iterable

from ..cards import failed_checks
from ..suites import PATCH_SIGNS, SCENE_SIGNS, patch_parts, scene_patch_parts
from ..vocabulary import Kind
from .choice import protocol_of_question

MONOTONE_TOLERANCE = 0.02  # relative: the error at a larger eps may be at most 2% below the previous one
CHECK = "monotone_in_eps"
GROWS = "grows_with_area"  # a patch series' check (its levels are the patch's share of the image)


def monotone_check(points: Iterable[tuple[float, float]], tolerance: float = MONOTONE_TOLERANCE) -> dict:
    """(eps, error) points, clean as eps 0: ok when no step to a larger eps
    lowers the error by more than `tolerance` (relative)."""
    pts = sorted((float(e), float(v)) for e, v in points if v is not None and math.isfinite(v))
    drops = [(b[0], a[1], b[1]) for a, b in zip(pts, pts[1:], strict=False) if b[1] < a[1] * (1 - tolerance)]
    return {"tolerance": tolerance, "eps": [p[0] for p in pts], "rmse": [p[1] for p in pts],
            "drops": [{"eps": e, "from": f, "to": t} for e, f, t in drops], "ok": not drops}


def area_check(cards: list[dict], members: list[int], sign: float) -> dict:
    """`grows_with_area` of one patch series: the region's mean depth change in the attack's direction (m; 0 at
    area 0) does not fall as the patch grows, within the same tolerance."""
    points = [(cards[i]["perturbation"]["level"], (lambda v: None if v is None else sign * v)(
        cards[i]["metrics"].get("patch_ed"))) for i in members] + [(0.0, 0.0)]
    c = monotone_check(points)
    return {"tolerance": c["tolerance"], "area_percent": c["eps"], "ed_in_direction_m": c["rmse"],
            "drops": [{"area_percent": d["eps"], "from": d["from"], "to": d["to"]} for d in c["drops"]],
            "ok": c["ok"]}


def _patch_sign(name: str, params: dict) -> float | None:
    """The attack's direction in depth of a patch card (image space or printed in the scene); None otherwise."""
    if params.get("patch") and patch_parts(name) is not None:
        return PATCH_SIGNS[patch_parts(name)[0]]
    if params.get("scene_patch") and scene_patch_parts(name) is not None:
        return SCENE_SIGNS[scene_patch_parts(name)[1]]
    return None


def _run(card: dict) -> tuple:
    """The model run a card belongs to: the same weights, data, images, seed and protocol, whatever suite
    asked for it (a clean card's numbers do not depend on the suite's version)."""
    m, d = card["model"], card["dataset"]
    protocol = protocol_of_question(card["protocol"]["version"])
    return (m["name"], m.get("weights_sha256"), d["name"], d["split"], d.get("images"), protocol, card["seed"])


def with_monotone_checks(cards: list[dict]) -> list[dict]:
    """The cards, each attack card with `checks.monotone_in_eps` judged across its series (and its
    `flags` following), as copies; every other card as it is. A verdict an older rbsfm wrote onto a
    card is replaced by the one its series gives now (or dropped where the series says nothing)."""
    clean = {}
    series: dict[tuple, list[int]] = {}
    for i, c in enumerate(cards):
        kind = c["perturbation"].get("kind")
        if kind == Kind.CLEAN:  # by its run, and by its run and suite version (preferred: the same suite's)
            clean.setdefault(_run(c), c)
            clean.setdefault((_run(c), c["protocol"]["version"]), c)
        elif kind == Kind.ATTACK:  # one series per attack and suite version
            series.setdefault((_run(c), c["protocol"]["version"], c["perturbation"]["name"]), []).append(i)
    out = list(cards)
    for key, members in series.items():
        sign = _patch_sign(key[2], cards[members[0]]["perturbation"].get("params") or {})
        if sign is not None:  # a patch's levels are areas: its region's depth change must grow with them
            name, check = GROWS, area_check(cards, members, sign)
            judged = len(check["area_percent"]) >= 3
        else:
            base = clean.get(key[:2], clean.get(key[0]))
            points = [(cards[i]["perturbation"]["level"], cards[i]["metrics"].get("rmse")) for i in members]
            if base is not None:
                points.append((0.0, base["metrics"].get("rmse")))
            name, check = CHECK, monotone_check(points)
            judged = len(check["eps"]) >= 3  # fewer than two attacked levels (or no GT): nothing to say
        for i in members:
            checks = dict(cards[i].get("checks") or {})
            if checks.get(name) == (check if judged else None):
                continue
            if judged:
                checks[name] = check
            else:
                checks.pop(name, None)
            card = copy.copy(cards[i])
            card["checks"] = checks
            card["flags"] = failed_checks(checks)
            out[i] = card
    return out
