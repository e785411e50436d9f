"""Keep freed memory in the process (glibc): large query buffers are reused, not faulted in again.

glibc's malloc hands every block above its mmap threshold (128 KB, growing with what is freed,
at most 32 MB) straight to ``mmap`` and gives it back to the kernel on ``free``; the heap's top is
also trimmed back once more than twice that is free. A query batch of the network allocates and
frees activations of many MB per layer, so every batch had the kernel zero and map those pages
again: on this 2-core machine a third of ``reconstruct``'s time was system time, page faults.
:func:`keep_freed_memory` raises both thresholds from inside the process (what
``MALLOC_MMAP_THRESHOLD_`` / ``MALLOC_TRIM_THRESHOLD_`` do from outside), so freed blocks stay
in the heap and the next batch reuses them. The cost: the process keeps its peak heap until it
exits, which a command-line run does anyway.
"""
from __future__ import annotations

import ctypes
import gc
import logging
import sys

log = logging.getLogger(__name__)

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
THRESHOLD = 1 << 30
"""Bytes: blocks up to 1 GB come from the heap, and up to 1 GB of free heap top is kept."""

_done: bool | None = None


def keep_freed_memory() -> bool:
    """Raise glibc's mmap and trim thresholds to :data:`THRESHOLD` (once per process); returns
    whether it took effect (False off glibc, e.g. macOS or musl: nothing changes there)."""
    global _done
    if _done is not None:
        return _done
    _done = False
    if not sys.platform.startswith("linux"):
        return _done
    try:
        libc = ctypes.CDLL("libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc
        return _done
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    _done = bool(mallopt(M_MMAP_THRESHOLD, THRESHOLD)) and bool(mallopt(M_TRIM_THRESHOLD, THRESHOLD))
    log.debug("glibc mmap/trim thresholds raised to %d bytes: %s", THRESHOLD, _done)
    return _done


GC_PAUSED_COMMANDS = frozenset({"reconstruct", "fit", "light", "relight", "bake", "rig", "animate", "composite"})
"""Commands whose start-up runs without Python's cyclic garbage collector (:func:`pause_gc`);
each resumes it once its inputs are loaded (``reconstruct``: in ``pipeline.reconstruct_image``,
after the body fit; ``fit``: after the first photo; ``composite``: once its subjects are loaded
(or reconstructed); the others: after the network or the body is loaded, before their main
work)."""

_gc_paused = False


def pause_gc() -> None:
    """Switch Python's cyclic garbage collector off until :func:`resume_gc` (the ``phorhum``
    executable does it for :data:`GC_PAUSED_COMMANDS`; a library caller's collector is never
    touched).

    Why: the start-up of ``reconstruct`` imports torch, MediaPipe's result reader, Warp and
    trimesh (the last two in the prefetch thread, ``pipeline.prefetch_body_setup``) while the
    main thread fits the body, all in one GIL. The ~320k objects those imports create made the
    collector run its full (oldest-generation) pass five times, each over every object so far:
    34, 60, 123, 132 and 186 ms (gc.callbacks, one run on the example photo), ~0.5 s of the
    run's first three seconds in which nothing else could hold the GIL. Imports leave hardly any
    garbage in cycles (those five passes freed 147 objects)."""
    global _gc_paused
    if gc.isenabled():
        gc.disable()
        _gc_paused = True


def resume_gc() -> None:
    """Undo :func:`pause_gc` (nothing when it did not pause): the objects made so far — the
    imported modules, the network, the body — move to the collector's permanent generation
    (``gc.freeze``), so later passes never walk them again, and the collector runs as usual from
    here. Each command of :data:`GC_PAUSED_COMMANDS` calls it once its start-up is over (where,
    see there)."""
    global _gc_paused
    if _gc_paused:
        _gc_paused = False
        gc.freeze()
        gc.enable()
