"""Files written whole or not at all: into a temporary file beside the target, then renamed
onto it (``os.replace``), so a reader, or a process killed midway, never sees half a file."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, BinaryIO

__all__ = ["write_atomically", "write_bytes_atomically"]


def write_atomically(path: str | os.PathLike, write: Callable[[BinaryIO], Any], *,
                     sync: bool = False, make_parent: bool = False) -> None:  # fmt: skip
    """``write(stream)`` into a temporary file beside ``path``, then renamed onto it.

    Parameters
    ----------
    path : path-like
    write : callable(binary stream)
    sync : bool
        Flush the data to disk before the rename (a file that must survive a crash whole).
    make_parent : bool
        Create the parent directories first.
    """
    path = Path(path)
    if make_parent:
        path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as stream:
            write(stream)
            if sync:
                stream.flush()
                os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def write_bytes_atomically(
    path: str | os.PathLike, data: bytes, *, make_parent: bool = False
) -> None:
    """:func:`write_atomically` of ``data``."""
    write_atomically(path, lambda stream: stream.write(data), make_parent=make_parent)
