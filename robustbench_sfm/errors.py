"""Errors the CLI turns into exit codes, and the "did you mean" helper.

Every error a user can cause (a bad name, a bad file, a bad value) is an
`InputError`: the CLI prints its message and exits 2, never a traceback.
"""
from __future__ import annotations

import difflib
from typing import Iterable


class InputError(ValueError):
    """Bad user input: a name, a file, a key or a value. CLI exit code 2."""


class NotAvailableError(InputError):
    """A feature that is part of the contract but cannot run in this setup."""


class JobFailedError(RuntimeError):
    """A job could not finish (its worker kept dying). The cards other jobs
    wrote are kept: running the same command again resumes. CLI exit code 1."""


def unknown_name(kind: str, name: str, valid: Iterable[str]) -> InputError:
    """An error for an unknown `kind` name with suggestions and the valid list."""
    valid = sorted(set(valid))
    close = difflib.get_close_matches(name, valid, n=3, cutoff=0.5)
    hint = f" Did you mean {' or '.join(repr(c) for c in close)}?" if close else ""
    listing = ", ".join(valid) if valid else "(none registered)"
    return InputError(f"unknown {kind} {name!r}.{hint} Valid {kind}s: {listing}")
