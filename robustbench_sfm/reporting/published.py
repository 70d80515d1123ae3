"""The figures the papers publish (published.json, from docs/PROTOCOLS.md §11): read by the tables and the
page, shown apart from measured rows and never ranked with them."""
from __future__ import annotations

import json
from functools import cache
from pathlib import Path


@cache
def _read() -> str:
    return Path(__file__).with_name("published.json").read_text()


def load_published() -> dict:
    """The published rows (a fresh copy per call: callers may edit theirs)."""
    return json.loads(_read())
