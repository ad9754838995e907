"""An output folder (``--out``) that can be written to, or one line saying why not.

``cpod run``, ``cpod eval``, ``cpod keygen`` and the services write into a folder they create. A path through
a file, a file in the folder's place, or a folder nobody may write to used to surface as a traceback
(NotADirectoryError, FileExistsError, PermissionError), sometimes only at the end of a run.
:func:`writable_folder` makes the folder up front and raises :class:`OutFolderError`, whose message names
the flag, the path and the problem.
"""

from __future__ import annotations

import os
from pathlib import Path


class OutFolderError(ValueError):
    """An output folder that cannot be made or written to; the message is one line."""


def _first_existing(path: Path) -> Path:
    for p in [path, *path.parents]:
        if p.exists():
            return p
    return Path(".")


def writable_folder(path: Path, flag: str = "--out") -> Path:
    """Make ``path`` (and its parents) a folder this process can write to; raises OutFolderError."""
    path = Path(path)
    there = _first_existing(path)
    if not there.is_dir():
        what = "is a file, not a folder" if there == path else f"cannot be made: {there} is a file, not a folder"
        raise OutFolderError(f"{flag} {path}: {what}")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutFolderError(f"{flag} {path}: cannot be made: {e.strerror or e}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutFolderError(f"{flag} {path}: not writable")
    return path


def is_empty(path: Path) -> bool:
    return not Path(path).is_dir() or not any(Path(path).iterdir())
