"""Atomic file writes: a reader sees the old file or the whole new one, never a part.

The content goes to a temporary file in the target's folder (same filesystem, so the rename is atomic),
is flushed and fsynced, gets the mode that ``open`` would have given it, and then replaces the target
with ``os.replace``. On any error the temporary file is removed and the target is left as it was.
Used for every result the package writes (evaluation JSON, arrays and figures, bench reports, policy exports);
checkpoints, being folders, use the same steps in ``ppo/checkpoint.py``.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from typing import IO, Any


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write(path: str, write: Callable[[IO], Any], binary: bool = False, fsync: bool = True) -> None:
    """Call ``write(f)`` on a temporary file, then move it to ``path`` (folders are created)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".tmp_{os.path.basename(path)}.", dir=folder)
    try:
        with os.fdopen(fd, "wb" if binary else "w") as f:
            write(f)
            f.flush()
            if fsync:
                os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would have given the file
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.remove(tmp)
        raise


def write_json(path: str, obj: Any, indent: int = 2, fsync: bool = True) -> None:
    """``obj`` as JSON (with a final newline), atomically."""
    def write(f: IO) -> None:
        json.dump(obj, f, indent=indent)
        f.write("\n")

    atomic_write(path, write, fsync=fsync)
