"""Files: content hashes, and writing a file so that it appears whole or not at all.

Every file rbsfm writes that another process may read while it is being
written (cards, previews, baselines, checkpoints, exported images) goes
through `atomic_path`: the content is written to a temporary file in the
target's folder and renamed over the target, so a reader or a crash sees the
old state or the whole new file, never half of one.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path


def file_sha256(path: str | os.PathLike, chunk: int = 1 << 20) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk):
            h.update(block)
    return h.hexdigest()


def paths_sha256(paths: Iterable[str | os.PathLike]) -> str:
    """One hash for a set of files (a release folder): hash of (name, hash) pairs."""
    h = hashlib.sha256()
    for p in sorted(Path(x) for x in paths):
        h.update(p.name.encode())
        h.update(file_sha256(p).encode())
    return h.hexdigest()


#: who writes a temporary file: this host and process, in its name, so a later run can tell a dead
#: writer's leftovers (SIGKILL mid-write) from a live writer's file in progress
_OWNER = f"{__import__('socket').gethostname().replace('.', '-')}-{os.getpid()}"


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process: alive
        return True
    return True


def remove_dead_temporaries(root: str | os.PathLike) -> list[Path]:
    """Delete the temporary files under ``root`` that a process of this host wrote and died before
    renaming (a live process's, and another host's, are left alone); returns what was removed."""
    host = _OWNER.rsplit("-", 1)[0]
    removed = []
    for p in Path(root).rglob(".*.tmp") if Path(root).is_dir() else []:
        parts = p.name.rsplit(".", 3)  # .<target name>.<host>-<pid>.<random>.tmp
        who = parts[-3] if len(parts) == 4 else ""
        owner_host, _, pid = who.rpartition("-")
        if owner_host == host and pid.isdigit() and not _alive(int(pid)):
            p.unlink(missing_ok=True)
            removed.append(p)
    return removed


@contextmanager
def atomic_path(path: str | os.PathLike, *, fsync: bool = False) -> Iterator[Path]:
    """A temporary path next to ``path`` to write to; on success it replaces
    ``path`` (fsync'd first if asked), on failure it is removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.{_OWNER}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o644)  # mkstemp's 0600 would follow the file through the rename
    try:
        yield Path(tmp)
        if fsync:
            with open(tmp, "rb+") as f:
                os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_atomic(path: str | os.PathLike, data: str | bytes, *, fsync: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path, fsync=fsync) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
    return Path(path)
