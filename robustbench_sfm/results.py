"""Result cards: one JSON file per (model, checkpoint, dataset, split,
perturbation, level, protocol, seed), written atomically.

The card is the source of truth; tables, heatmaps, leaderboards and
regression checks are all rendered from cards. A card's file name carries its
job key (a hash of what was asked), so a re-run finds finished jobs and skips
them, and a killed run leaves either a whole card or none.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import platform
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .errors import InputError
from .files import write_atomic

SCHEMA_VERSION = 1
CARD_SUFFIX = ".json"
#: fields that define a job; anything else on a card is an outcome
KEY_FIELDS = (
    "model", "checkpoint_sha256", "dataset", "split", "perturbation", "level",
    "protocol_version", "seed",
)
#: required top-level card fields and their types
REQUIRED = {
    "schema_version": int,
    "key": str,
    "model": dict,
    "dataset": dict,
    "perturbation": dict,
    "protocol": dict,
    "seed": int,
    "metrics": dict,
    "n_images": int,
}


class CardError(InputError):
    """A card file that is unreadable or breaks the schema (names the file)."""


class NewerSchemaError(CardError):
    """A card written by a newer rbsfm than this one: refused, never overwritten."""


def job_key(
    *,
    model: str,
    checkpoint_sha256: str | None,
    dataset: str,
    split: str,
    perturbation: str,
    level: Any,
    protocol_version: str,
    seed: int,
) -> str:
    """Stable hex key of a job: same question, same key, on any machine."""
    payload = {
        "model": model,
        "checkpoint_sha256": checkpoint_sha256,
        "dataset": dataset,
        "split": split,
        "perturbation": perturbation,
        "level": None if level is None else float(level),
        "protocol_version": str(protocol_version),
        "seed": int(seed),
    }
    blob = json.dumps(payload, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:24]


def library_versions() -> dict[str, str]:
    import numpy
    import torch

    from . import __version__

    return {
        "robustbench_sfm": __version__,
        "python": platform.python_version(),
        "torch": torch.__version__,
        "numpy": numpy.__version__,
    }


def _floats(obj: Any) -> Any:
    """Plain JSON types: numpy scalars become floats/ints; NaN/inf become None
    (JSON has no NaN, and a card must be readable by any JSON parser)."""
    if isinstance(obj, dict):
        return {str(k): _floats(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_floats(v) for v in obj]
    if hasattr(obj, "item") and not isinstance(obj, (str, bytes)):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def make_card(
    *,
    model: dict,
    dataset: dict,
    perturbation: dict,
    protocol: dict,
    seed: int,
    metrics: dict,
    n_images: int,
    suite: dict | None = None,
    timings: dict | None = None,
    energy: dict | None = None,
    extra: dict | None = None,
) -> dict:
    """Assemble a card. ``model`` needs 'name' and 'checkpoint_sha256';
    ``dataset`` 'name' and 'split'; ``perturbation`` 'name' and 'level';
    ``protocol`` 'name' and 'version'."""
    key = job_key(
        model=model["name"],
        checkpoint_sha256=model.get("checkpoint_sha256"),
        dataset=dataset["name"],
        split=dataset["split"],
        perturbation=perturbation["name"],
        level=perturbation.get("level"),
        protocol_version=protocol["version"],
        seed=seed,
    )
    card = {
        "schema_version": SCHEMA_VERSION,
        "key": key,
        "model": model,
        "dataset": dataset,
        "perturbation": perturbation,
        "protocol": protocol,
        "suite": suite or {},
        "seed": int(seed),
        "metrics": metrics,
        "n_images": int(n_images),
        "timings": timings or {},
        "energy": energy or {"joules": None, "source": "unavailable", "reason": "not measured"},
        "versions": library_versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    if extra:
        card.update(extra)
    return _floats(card)


def validate_card(card: Any, source: str = "<card>") -> dict:
    if not isinstance(card, dict):
        raise CardError(f"{source}: a card must be a JSON object")
    for name, typ in REQUIRED.items():
        if name not in card:
            raise CardError(f"{source}: missing field {name!r}")
        if not isinstance(card[name], typ) or isinstance(card[name], bool):
            raise CardError(f"{source}: field {name!r} must be {typ.__name__}, got {type(card[name]).__name__}")
    if card["schema_version"] > SCHEMA_VERSION:
        raise NewerSchemaError(
            f"{source}: card schema version {card['schema_version']} is newer than the version this rbsfm "
            f"reads ({SCHEMA_VERSION}); upgrade robustbench-sfm"
        )
    for k, v in card["metrics"].items():
        if v is not None and not isinstance(v, (int, float)):
            raise CardError(f"{source}: metric {k!r} must be a number or null, got {v!r}")
    return card


def _safe(part: Any) -> str:
    s = str(part)
    return "".join(c if c.isalnum() or c in "-_.+" else "_" for c in s) or "_"


def card_path(results_dir: str | os.PathLike, card: dict) -> Path:
    """<results>/<model>/<dataset>-<split>/<perturbation>@<level>-<key>.json"""
    pert = card["perturbation"]
    level = pert.get("level")
    lvl = "" if level is None else f"@{level:g}" if isinstance(level, float) else f"@{level}"
    return (
        Path(results_dir)
        / _safe(card["model"]["name"])
        / f"{_safe(card['dataset']['name'])}-{_safe(card['dataset']['split'])}"
        / f"{_safe(pert['name'])}{_safe(lvl)}-{card['key']}{CARD_SUFFIX}"
    )


def write_card(card: dict, results_dir: str | os.PathLike) -> Path:
    """Write atomically: a temp file in the target folder, fsync, rename.
    A reader (or a crash) sees the old state or the whole new card, never half."""
    validate_card(card)
    return write_atomic(card_path(results_dir, card), json.dumps(card, indent=2, sort_keys=True, allow_nan=False),
                        fsync=True)


def iter_card_files(results_dir: str | os.PathLike) -> Iterable[Path]:
    root = Path(results_dir)
    if not root.exists():
        return []
    # temp files start with '.' and end in .tmp: never cards
    return sorted(p for p in root.rglob(f"*{CARD_SUFFIX}") if not p.name.startswith("."))


def read_card(path: str | os.PathLike) -> dict:
    try:
        with open(path) as f:
            card = json.load(f)
    except json.JSONDecodeError as exc:
        raise CardError(f"{path}: not valid JSON ({exc})") from exc
    except OSError as exc:
        raise CardError(f"{path}: cannot read ({exc})") from exc
    return validate_card(card, str(path))


def load_cards_list(results_dir: str | os.PathLike, errors: list | None = None,
                    with_paths: bool = False) -> list[dict]:
    """Every card under ``results_dir``. With ``errors`` (a list), unreadable
    cards are skipped and recorded there as (path, reason); without, the
    first one raises CardError naming its file. ``with_paths`` adds each
    card's file as `_path` (to find what was saved beside it)."""
    cards = []
    for p in iter_card_files(results_dir):
        try:
            cards.append(read_card(p))
            if with_paths:
                cards[-1]["_path"] = str(p)
        except CardError as exc:
            if errors is None:
                raise
            errors.append((p, str(exc)))
    return cards


def key_of_path(path: Path) -> str:
    """The job key a card's file name ends with (`...-<key>.json`)."""
    return path.name[: -len(CARD_SUFFIX)].rsplit("-", 1)[-1]


class ResultsStore:
    """The cards of one results folder, for a run that looks many of them up.

    A card lives at a path derived from its own identity (`card_path`), so
    finding a job's card is one stat of that path; the folder is listed once,
    when the store opens, to also find cards that were copied in under other
    names. Nothing is cached across runs, so there is no index file that can
    disagree with the folder. A damaged card counts as missing (the job runs
    again and the new card replaces it); a card of a newer schema is refused."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self._listed = {key_of_path(p): p for p in iter_card_files(self.root)}
        self._damaged: dict[str, Path] = {}

    def lookup(self, stub: dict) -> dict | None:
        """The finished card of the job ``stub`` describes (a card without
        outcomes: model, dataset, perturbation, key), or None."""
        key = stub["key"]
        for path in dict.fromkeys(p for p in (card_path(self.root, stub), self._listed.get(key)) if p):
            if not path.exists():
                continue
            try:
                return read_card(path)
            except NewerSchemaError:
                raise
            except CardError as exc:
                import warnings

                warnings.warn(f"damaged card {path} ({exc}); measuring it again", stacklevel=2)
                self._damaged[key] = path
        return None

    def drop_replaced_damaged(self) -> None:
        """Delete the damaged copies (found under other names) of cards that
        jobs have since written at their own path; `write` does this for the
        cards it writes itself."""
        for key, old in list(self._damaged.items()):
            fresh = self.root.glob(f"**/*-{key}{CARD_SUFFIX}")
            if any(p != old for p in fresh):
                old.unlink(missing_ok=True)
                del self._damaged[key]

    def write(self, card: dict) -> Path:
        path = write_card(card, self.root)
        old = self._damaged.pop(card["key"], None)
        if old is not None and old != path:
            old.unlink(missing_ok=True)  # the damaged copy under another name
        self._listed[card["key"]] = path
        return path


def find_card(results_dir: str | os.PathLike, key: str) -> Path | None:
    """The card file with this job key, if one exists (one listing; a run uses ResultsStore)."""
    root = Path(results_dir)
    if not root.exists():
        return None
    for p in root.rglob(f"*-{key}{CARD_SUFFIX}"):
        if not p.name.startswith("."):
            return p
    return None


def flatten_card(card: dict) -> dict:
    row = {
        "key": card["key"],
        "model": card["model"].get("name"),
        "checkpoint_sha256": card["model"].get("checkpoint_sha256"),
        "weights": card["model"].get("weights"),
        "dataset": card["dataset"].get("name"),
        "split": card["dataset"].get("split"),
        "perturbation": card["perturbation"].get("name"),
        "kind": card["perturbation"].get("kind"),
        "level": card["perturbation"].get("level"),
        "protocol": card["protocol"].get("name"),
        "protocol_version": card["protocol"].get("version"),
        "suite": card.get("suite", {}).get("name"),
        "suite_version": card.get("suite", {}).get("version"),
        "seed": card["seed"],
        "n_images": card["n_images"],
    }
    for k, v in card["metrics"].items():
        row[k] = float("nan") if v is None else float(v)
    for k, v in card.get("timings", {}).items():
        if isinstance(v, (int, float)):
            row[f"time_{k}"] = float(v)
    row["dataset_kind"] = card["dataset"].get("kind")
    row["dataset_size"] = "x".join(map(str, card["dataset"].get("size", []))) or None
    row["device"] = (card.get("timings") or {}).get("device")
    row["rbsfm_version"] = (card.get("versions") or {}).get("robustbench_sfm")
    row["flags"] = ",".join(card.get("flags", []))
    row["preview"] = card.get("preview")
    row["created"] = card.get("created")
    energy = card.get("energy") or {}
    row["energy_j"] = energy.get("joules")
    row["energy_source"] = energy.get("source")
    return row


def load_cards(results_dir: str | os.PathLike, errors: list | None = None):
    """All cards under ``results_dir`` as a pandas DataFrame, one row per card,
    metrics as float columns (``errors``: as for load_cards_list)."""
    import pandas as pd

    rows = [flatten_card(c) for c in load_cards_list(results_dir, errors)]
    return pd.DataFrame(rows)
