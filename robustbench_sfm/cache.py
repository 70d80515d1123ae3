"""The user cache folder (synthetic data, demo checkpoints): $RBSFM_CACHE, else
$XDG_CACHE_HOME/rbsfm, else ~/.cache/rbsfm."""
from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path


def cache_dir(*parts: str) -> Path:
    root = os.environ.get("RBSFM_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
        root = os.path.join(base, "rbsfm")
    path = Path(root).joinpath(*parts)
    path.mkdir(parents=True, exist_ok=True)
    return path


def publish_dir(tmp: Path, final: Path) -> Path:
    """Move a finished temporary folder into place atomically; if another
    process got there first, keep theirs."""
    final.parent.mkdir(parents=True, exist_ok=True)
    try:
        os.replace(tmp, final)
    except OSError:
        if not final.exists():
            raise
        shutil.rmtree(tmp, ignore_errors=True)
    return final


def temp_dir_next_to(final: Path) -> Path:
    final.parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f".{final.name}.", dir=final.parent))
