"""The results folder: one JSON card file per measurement, written atomically.

The card is the source of truth (its schema: cards.py); tables, heatmaps,
leaderboards and regression checks are all rendered from cards. A card's
file name carries its job key (a hash of what was asked), so a re-run finds
finished jobs and skips them, and a killed run leaves either a whole card or
none. `load_cards(dir)` gives every card as a DataFrame row.
"""
from __future__ import annotations

import json
import os
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from .cards import CardError, NewerSchemaError, flatten_card, validate_card
from .files import write_atomic

CARD_SUFFIX = ".json"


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


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number a card can hold (a card writes NaN as null)")


def read_card(path: str | os.PathLike) -> dict:
    """The card in ``path``, or CardError (the card is damaged: it counts as missing, and a run measures it
    again): not UTF-8 JSON, a NaN / Infinity constant (no rbsfm writes one: an edit), a schema break, a
    card that disagrees with itself, or one whose key is not the one its file name carries (another card
    copied over it)."""
    try:
        with open(path, "rb") as f:
            card = json.loads(f.read().decode("utf-8"), parse_constant=_no_constant)
    except UnicodeDecodeError as exc:
        raise CardError(f"{path}: not valid JSON: not UTF-8 text ({exc})") from None
    except ValueError as exc:  # JSONDecodeError, and a NaN constant
        raise CardError(f"{path}: not valid JSON ({exc})") from None
    except OSError as exc:
        raise CardError(f"{path}: cannot read ({exc})") from exc
    card = validate_card(card, str(path))
    named = key_of_path(Path(path))
    if is_key(named) and card.get("key") != named:
        raise CardError(f"{path}: holds the card {card.get('key')!r} under the name of card {named!r} (copied over "
                        "it?)")
    return card


def is_key(text: str) -> bool:
    """Whether ``text`` is a job key (24 hex digits)."""
    return len(text) == 24 and all(c in "0123456789abcdef" for c in text)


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
        from .files import remove_dead_temporaries

        self.root = Path(root)
        remove_dead_temporaries(self.root)  # a killed writer's leftovers (never a live one's)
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

    def by_key(self, key: str) -> dict | None:
        """The card with this job key among those listed (or written) here, or None."""
        path = self._listed.get(key)
        return None if path is None else read_card(path)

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


def load_cards(results_dir: str | os.PathLike, errors: list | None = None):
    """All cards under ``results_dir`` as a pandas DataFrame, one row per card,
    metrics as float columns (``errors``: as for load_cards_list)."""
    import pandas as pd

    rows = [flatten_card(c) for c in load_cards_list(results_dir, errors)]
    return pd.DataFrame(rows)
