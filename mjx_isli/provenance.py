"""Which code produced a result: the git commit of the checkout (when there is one) and a SHA-256 over
the package's sources, which identifies the code also where there is no git, as on the GPU machine's
copy of the working tree. Recorded by ``isli bench`` (``git``) and in every checkpoint's metadata
(``code``)."""

from __future__ import annotations

import hashlib
import subprocess
from pathlib import Path
from typing import Any

PACKAGE = Path(__file__).resolve().parent
ROOT = PACKAGE.parent


def source_sha256() -> str:
    """SHA-256 over the package's ``*.py`` files, each with its path relative to the repository."""
    digest = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        digest.update(path.relative_to(ROOT).as_posix().encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def code_identity(package_only: bool = False) -> dict[str, Any]:
    """``commit`` and ``dirty`` (tracked files differ from it; with ``package_only``, files of the package
    only) of the checkout, None where git or .git is not there, and ``source_sha256``."""
    source = {"source_sha256": source_sha256()}
    try:
        top = subprocess.run(["git", "rev-parse", "--show-toplevel"], cwd=ROOT, capture_output=True,
                             text=True, timeout=10)
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, text=True,
                              timeout=10)
        scope = ["--", PACKAGE.name] if package_only else []
        status = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", *scope], cwd=ROOT,
                                capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None, **source}
    # a copied tree (git archive) inside another checkout must not report that checkout's commit
    if head.returncode or top.returncode or Path(top.stdout.strip()).resolve() != ROOT:
        return {"commit": None, "dirty": None, **source}
    dirty = None if status.returncode else bool(status.stdout.strip())
    return {"commit": head.stdout.strip(), "dirty": dirty, **source}
