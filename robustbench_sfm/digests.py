"""Content digests: what computed a number (the weights) and what it was computed on (the files).

A card is found again by its key, so the key must change whenever what the
card measured could have changed. Names do not do that (two plugins left at
the default name, a tree that always unpacks to `kitti_c`), contents do:

- `weights_sha256(modules)`: sha256 over every parameter and buffer of a
  model's torch modules (name, dtype, shape, bytes; sorted by name), after
  loading, whatever the weights' origin. A model without tensors contributes
  its declared fingerprint instead (`ModelAdapter.fingerprint`); with
  neither, there is nothing to identify it by (None: `unverified`).
- `files_sha256(root, paths)`: sha256 over (relative path, size, sha256 of the
  bytes) of a set of files. Each file's sha256 is remembered in the cache
  (`FileHashCache`, SQLite) under its (path, size, mtime_ns, ctime_ns), as
  DVC's state database does, so planning a run over unchanged files hashes
  nothing twice. The ctime is there because a user can set an mtime back
  (`touch -d`, `cp -p`, an archive) but not a ctime: a file rewritten to the
  same size under a restored mtime is read again. `rehash` reads every file.
  `FileHashCache.hashed` counts the files actually read.
"""
from __future__ import annotations

import hashlib
import os
import sqlite3
import threading
from collections.abc import Iterable
from pathlib import Path

DIGEST_VERSION = "1"  # enters every digest: a change of the recipe changes every key, never mixes them


# ----------------------------------------------------------------- weights
def tensors_sha256(named: Iterable[tuple[str, object]]) -> str:
    """sha256 of (name, dtype, shape, bytes) of named tensors, sorted by name."""
    import torch

    h = hashlib.sha256(f"rbsfm-tensors-v{DIGEST_VERSION}".encode())
    for name, t in sorted(named, key=lambda kv: kv[0]):
        t = t.detach()
        if t.device.type != "cpu":
            t = t.cpu()
        flat = t.contiguous().reshape(-1)
        h.update(f"\0{name}\0{str(t.dtype).removeprefix('torch.')}\0{'x'.join(map(str, t.shape))}\0".encode())
        if flat.numel():
            # bytes of any dtype (bfloat16 and bool included: numpy has no bfloat16)
            h.update(memoryview(flat.view(torch.uint8).numpy()))
    return h.hexdigest()


def module_tensors(modules) -> list[tuple[str, object]]:
    """Every parameter and buffer of ``modules`` by name (``i.`` prefixes the
    i-th module's names when there are several; shared tensors under each name)."""
    modules = list(modules)
    out = []
    for i, m in enumerate(modules):
        prefix = f"{i}." if len(modules) > 1 else ""
        out += [(prefix + k, v) for k, v in m.named_parameters(remove_duplicate=False)]
        out += [(prefix + k, v) for k, v in m.named_buffers(remove_duplicate=False) if v is not None]
    return out


def weights_sha256(modules, fingerprint: str | None = None, *, config: dict | None = None,
                   code: str | None = None) -> tuple[str | None, str]:
    """(digest, how it was made) of a model: 'weights' (its tensors), 'fingerprint'
    (a declared fingerprint, no tensors), 'weights+fingerprint', or (None,
    'unverified') when it has neither. ``config`` (what the adapter declares of its
    sizes and architecture, where its tensors do not pin it) and ``code`` (the digest
    of a plugin's source) enter the digest too, and are named in 'how' ('+config',
    '+code'); alone they identify nothing."""
    tensors = module_tensors(modules)
    if not tensors and not fingerprint:
        return None, "unverified"
    how = "+".join(w for w, have in (("weights", tensors), ("fingerprint", fingerprint), ("config", config),
                                      ("code", code)) if have)
    h = hashlib.sha256(tensors_sha256(tensors).encode() if tensors else b"")
    if fingerprint:
        h.update(f"\0fingerprint\0{fingerprint}".encode())
    if config:
        import json

        h.update(f"\0config\0{json.dumps(config, sort_keys=True, default=str)}".encode())
    if code:
        h.update(f"\0code\0{code}".encode())
    return h.hexdigest(), how


# ----------------------------------------------------------------- files
class FileHashCache:
    """sha256 of files, remembered under (absolute path, size, mtime_ns) in a
    SQLite file; safe across threads and processes (SQLite's own locking; a
    cache that cannot be written only costs re-hashing)."""

    def __init__(self, path: str | os.PathLike | None = None, rehash: bool = False):
        if path is None:
            from .cache import cache_dir

            path = cache_dir("digests") / "files.sqlite"
        self.path = Path(path)
        self.hashed = 0  # files read and hashed by this object (not found in the cache)
        self.rehash = rehash  # read every file, whatever the cache says (and remember what was read)
        self._lock = threading.Lock()

    def _connect(self) -> sqlite3.Connection:
        db = sqlite3.connect(self.path, timeout=30)
        # files_v2: keyed on ctime too (the v1 table, without it, is left unread)
        db.execute("CREATE TABLE IF NOT EXISTS files_v2 (path TEXT PRIMARY KEY, size INTEGER, mtime_ns INTEGER, "
                   "ctime_ns INTEGER, sha256 TEXT)")
        return db

    def sha256_many(self, paths: list[str]) -> list[tuple[str, int]]:
        """(sha256, size) of each file (absolute paths; stat'ed, looked up, hashed only when unknown)."""
        from .files import file_sha256

        stats = []
        for p in paths:
            st = os.stat(p)
            stats.append((p, st.st_size, st.st_mtime_ns, st.st_ctime_ns))
        with self._lock:
            try:
                db = self._connect()
                known = _rows(db, [s[0] for s in stats])
            except sqlite3.Error:
                db, known = None, {}
            out, fresh = [], []
            for path, size, mtime, ctime in stats:
                row = known.get(path)
                if not self.rehash and row is not None and tuple(row[:3]) == (size, mtime, ctime):
                    out.append((row[3], size))
                    continue
                digest = file_sha256(path)
                self.hashed += 1
                fresh.append((path, size, mtime, ctime, digest))
                out.append((digest, size))
            if db is not None:
                try:
                    with db:
                        db.executemany("INSERT OR REPLACE INTO files_v2 VALUES (?, ?, ?, ?, ?)", fresh)
                except sqlite3.Error:
                    pass  # a read-only cache: the digests are right, only not remembered
                db.close()
        return out


def _rows(db: sqlite3.Connection, paths: list[str], chunk: int = 500) -> dict[str, tuple]:
    """path -> (size, mtime_ns, ctime_ns, sha256) of the known paths (queried in chunks: SQLite caps a
    query's parameters)."""
    out = {}
    for i in range(0, len(paths), chunk):
        part = paths[i : i + chunk]
        query = (f"SELECT path, size, mtime_ns, ctime_ns, sha256 FROM files_v2 WHERE path IN "
                 f"({','.join('?' * len(part))})")
        out.update({r[0]: r[1:] for r in db.execute(query, part)})
    return out


_DEFAULT: FileHashCache | None = None


def default_cache(rehash: bool = False) -> FileHashCache:
    """The process's cache object (over $RBSFM_CACHE/digests/files.sqlite); ``rehash``: one that reads
    every file (`--rehash`) and remembers what it read."""
    global _DEFAULT
    from .cache import cache_dir

    path = cache_dir("digests") / "files.sqlite"
    if rehash:
        return FileHashCache(path, rehash=True)
    if _DEFAULT is None or _DEFAULT.path != path:
        _DEFAULT = FileHashCache(path)
    return _DEFAULT


def files_sha256(root: str | os.PathLike, paths: Iterable[str | os.PathLike],
                 cache: FileHashCache | None = None) -> str:
    """One digest of a set of files under ``root``: sha256 over their relative
    paths (sorted, '/'-separated), sizes and sha256s. A path outside ``root``
    keeps its absolute form."""
    # plain absolute paths (os.path, not Path.resolve: a realpath per file is most of a re-plan's cost)
    root = os.path.abspath(root)
    unique = sorted({os.path.abspath(p) for p in paths})
    digests = (cache or default_cache()).sha256_many(unique)
    h = hashlib.sha256(f"rbsfm-files-v{DIGEST_VERSION}".encode())
    prefix = root.rstrip(os.sep) + os.sep
    for p, (digest, size) in zip(unique, digests, strict=True):
        rel = p[len(prefix):] if p.startswith(prefix) else p
        h.update(f"\0{rel.replace(os.sep, '/')}\0{size}\0{digest}".encode())
    return h.hexdigest()
