"""A pass's journal: what it has measured so far, after every finished chunk of images, so a run that is
interrupted (Ctrl-C, a kill, a lost node) resumes from the last finished chunk and writes the same cards
as an uninterrupted one (every draw is the image's own: measure/inputs.sample_generators).

    <results>/.journal/<digest of the pass>.pt

The digest covers what the pass measures: its cards' keys (model, data, images, perturbations, versions,
seed), the batch size (the chunks) and the number of images. A journal is written atomically after each
chunk, holds only tensors and plain values (written by torch.save, read back with weights_only=True: no
pickled code runs), and is removed once the pass's cards are written. One that cannot be read is ignored
(the pass starts over), never trusted.
"""
from __future__ import annotations

import hashlib
import warnings
from pathlib import Path

from ..files import atomic_path

FORMAT = 1


class Journal:
    def __init__(self, results: str, keys: list[str], batch_size: int, n_images: int):
        blob = "|".join([f"journal-v{FORMAT}", *keys, str(batch_size), str(n_images)])
        self.path = Path(results) / ".journal" / f"{hashlib.sha256(blob.encode()).hexdigest()[:24]}.pt"
        self.keys = list(keys)

    def load(self) -> tuple[int, list[dict]] | None:
        """(chunks done, per-card states) of an interrupted pass, or None."""
        if not self.path.is_file():
            return None
        import torch

        try:
            data = torch.load(self.path, weights_only=True)
            if data.get("format") != FORMAT or data.get("keys") != self.keys:
                return None
            return int(data["chunks"]), list(data["states"])
        except Exception as exc:  # noqa: BLE001 - a damaged journal costs the pass a fresh start, nothing else
            warnings.warn(f"ignoring an unreadable journal {self.path} ({type(exc).__name__}: {exc}); measuring the "
                          "pass from its start", stacklevel=2)
            return None

    def save(self, chunks: int, states: list[dict]) -> None:
        import torch

        with atomic_path(self.path) as tmp:
            torch.save({"format": FORMAT, "keys": self.keys, "chunks": int(chunks), "states": states}, tmp)

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
