"""Output folders written all at once.

A run's files are written into a hidden sibling folder and moved into place
only when all of them are there, so an error (or Ctrl-C) leaves no
half-written output folder behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path


@contextlib.contextmanager
def staged_folder(out: Path) -> Iterator[Path]:
    """Yields an empty staging folder next to ``out`` (its parents created).

    On a normal exit the staged entries are moved into ``out``; on any
    exception, ``KeyboardInterrupt`` included, the staging folder is removed
    and ``out`` is left as it was.
    """
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".partial", dir=out.parent)
    )
    try:
        os.chmod(staging, 0o755)  # mkdtemp's 0700 would carry over to out
        yield staging
        _commit(staging, out)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise


def _commit(staging: Path, out: Path) -> None:
    """Moves the staged folder into place (renamed when ``out`` does not
    exist; entry by entry, replacing ours only, when it does)."""
    if not out.exists():
        os.replace(staging, out)
        return
    for entry in staging.iterdir():
        target = out / entry.name
        if target.is_dir() and not target.is_symlink():
            shutil.rmtree(target)
        os.replace(entry, target)
    staging.rmdir()
