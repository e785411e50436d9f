"""Results appear whole or not at all: a folder is built under a hidden name beside its target
and renamed into place only when everything in it has been written.

Temporary names come from :func:`mkstemp` / :func:`mkdtemp` here, not from :mod:`tempfile`
directly: tempfile makes files 0600 and folders 0700 (right for secrets, wrong for results),
and the rename keeps that mode. Ours are chmod-ed to what ``open()`` / ``mkdir()`` would give
under the user's umask (0644 / 0755 under umask 022), like any other tool's output.
"""
from __future__ import annotations

import os
import shutil
import tempfile
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """Return the process umask (e.g. 0o022) without changing it.

    POSIX can only read the umask by setting it, so this sets a restrictive 0o077 for an
    instant (a file another thread creates meanwhile errs on the private side) and restores it.
    """
    with _UMASK_LOCK:
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


def umask_mode(folder: bool = False) -> int:
    """Return the mode a new file (0o666) or folder (0o777) gets under the current umask."""
    return (0o777 if folder else 0o666) & ~current_umask()


def mkstemp(**kwargs) -> tuple[int, str]:
    """:func:`tempfile.mkstemp` (same arguments), but the file's mode follows the umask."""
    fd, path = tempfile.mkstemp(**kwargs)
    try:
        os.fchmod(fd, umask_mode())
    except BaseException:
        os.close(fd)
        os.unlink(path)
        raise
    return fd, path


def mkdtemp(**kwargs) -> str:
    """:func:`tempfile.mkdtemp` (same arguments), but the folder's mode follows the umask."""
    path = tempfile.mkdtemp(**kwargs)
    try:
        os.chmod(path, umask_mode(folder=True))
    except BaseException:
        os.rmdir(path)
        raise
    return path


@contextmanager
def staged_dir(target: Path) -> Iterator[Path]:
    """Yield an empty hidden folder beside ``target``. On success it replaces ``target`` (an
    existing one is removed: callers check ``--overwrite`` first); on any error it is deleted,
    so a failed or interrupted command leaves no partial output."""
    target = Path(target)
    tmp = Path(mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    try:
        yield tmp
        if target.exists():
            shutil.rmtree(target)
        os.replace(tmp, target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
