"""Results appear whole or not at all: a folder is built under a hidden name beside its target
and renamed into place only when everything in it has been written."""
from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def staged_dir(target: Path) -> Iterator[Path]:
    """Yield an empty hidden folder beside ``target``. On success it replaces ``target`` (an
    existing one is removed: callers check ``--overwrite`` first); on any error it is deleted,
    so a failed or interrupted command leaves no partial output."""
    target = Path(target)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        yield tmp
        if target.exists():
            shutil.rmtree(target)
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
