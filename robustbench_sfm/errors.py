"""Errors the CLI turns into exit codes, the exit codes themselves, and the
"did you mean" helper.

Every error a user can cause (a bad name, a bad file, a bad value) is an
`InputError`: the CLI prints its message and exits 2, never a traceback.
"""
from __future__ import annotations

import difflib
from collections.abc import Iterable

#: exit codes of every `rbsfm` command (the CLI and the gate share them)
EXIT_OK = 0  # done; for `rbsfm check`: every baseline value within tolerance
EXIT_FAIL = 1  # a regression, a missing card, a changed checkpoint, or a job that could not finish
EXIT_INPUT = 2  # usage or input error: a bad name, file, key or value
EXIT_STALE = 3  # `rbsfm check`: the baseline's cards exist only under other protocol / suite versions
EXIT_INTERRUPTED = 130  # Ctrl-C (finished cards are kept)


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
