"""What every analysis command shares: its parser, its one-line errors and exit codes, its atomic output files.

Each command is ``<module>.main(argv: list[str] | None = None) -> int`` (``python -m analysis.<module>`` from the
repository root, ``ipp_analysis.<module>.main`` when installed, ``ipp <command>``): 0 when it ran, 2 on bad input
with one ``error: ...`` line on stderr (argparse's own errors print usage and two lines), 0 after ``--help``.
"""

from __future__ import annotations

import argparse
import functools
import os
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

from . import load


def prog(module: str) -> str:
    """The command name in usage lines: "ipp claims" when the ``ipp`` command runs it (it sets ``sys.argv[0]``),
    else "python -m analysis.claims"."""
    return sys.argv[0] if sys.argv[0].startswith("ipp ") else f"python -m analysis.{module}"


class InputError(ValueError):
    """Bad input for an analysis command (reported as one line, exit 2)."""


class _Done(Exception):
    """argparse finished the command itself (``--help``): main returns its status."""

    def __init__(self, status: int):
        super().__init__(status)
        self.status = status


class Parser(argparse.ArgumentParser):
    """An ArgumentParser whose errors are :class:`InputError` (one line, exit 2) and whose ``--help`` returns from
    ``main`` instead of exiting the interpreter (``ipp`` dispatches to ``main`` in-process). Its subparsers are of
    this class too (argparse makes them of the parent's class)."""

    def error(self, message: str):
        raise InputError(message)

    def exit(self, status: int = 0, message: str | None = None):
        if message:
            print(message, end="", file=sys.stderr)
        raise _Done(status)


EXPECTED = (InputError, load.NoResultsError, load.MixingError)
"""What a command reports as bad input (one line, exit 2): anything else is a bug and keeps its traceback."""


def command(body: Callable[[Sequence[str] | None], int]) -> Callable[[Sequence[str] | None], int]:
    """``main`` from ``body(argv) -> int``: :data:`EXPECTED` errors become one ``error:`` line and exit 2; a
    :class:`Parser`'s ``--help`` returns 0."""

    @functools.wraps(body)
    def main(argv: Sequence[str] | None = None) -> int:
        try:
            return body(argv)
        except _Done as done:
            return done.status
        except EXPECTED as err:
            print(f"error: {err}", file=sys.stderr)
            return 2

    return main


def write_atomic(path: Path, text: str) -> None:
    """Write text (UTF-8) to path through a temporary file in the same folder and a rename (never a half-written
    file)."""
    write_atomic_bytes(path, text.encode("utf-8"))


def write_atomic_bytes(path: Path, data: bytes) -> None:
    """:func:`write_atomic` for bytes (a figure, a copied file)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_output(option: str, path: Path, text: str) -> int:
    """Write a command's output file atomically and say so; 0, or 2 with one ``error:`` line naming ``option``."""
    try:
        write_atomic(path, text)
    except OSError as err:
        print(f"error: {option} {path}: cannot write ({err.strerror or err})", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0
