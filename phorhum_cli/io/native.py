"""Silence native libraries (MediaPipe's absl/glog/TFLite, Warp's CUDA probe) that print straight
to file descriptor 2, bypassing Python: user-facing commands print one line per error only."""
from __future__ import annotations

import os
import sys
import threading
from collections.abc import Iterator
from contextlib import contextmanager

_lock = threading.Lock()
_state = {"depth": 0, "fd": -1, "saved": -1}
"""Nesting across threads: the first block in redirects fd 2, the last one out restores it.
(Each block saving and restoring fd 2 on its own would, when two threads overlap, let the later
one restore the /dev/null the earlier one installed: stderr would stay silenced for good.)"""


@contextmanager
def quiet_native_stderr() -> Iterator[None]:
    """Send fd 2 to /dev/null while the block runs; Python exceptions still propagate.

    Safe to nest and to use from several threads at once (the reconstruction's prefetch thread
    initialises Warp while the main thread runs MediaPipe)."""
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):  # captured stderr (pytest, CliRunner)
        yield
        return
    with _lock:
        if _state["depth"] == 0:
            sys.stderr.flush()
            saved = os.dup(fd)
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, fd)
            os.close(devnull)
            _state.update(fd=fd, saved=saved)
        _state["depth"] += 1
    try:
        yield
    finally:
        with _lock:
            _state["depth"] -= 1
            if _state["depth"] == 0:
                os.dup2(_state["saved"], _state["fd"])
                os.close(_state["saved"])
                _state.update(fd=-1, saved=-1)


def init_warp() -> None:
    """Initialise Warp (the body field's and mesh queries' kernels, Anny's cache building) once, quietly.

    Warp prints its banner through Python unless its log level is above INFO
    (``warp.config.quiet`` no longer does it in Warp 1.20) and a "no CUDA driver" note from C
    straight to fd 2. Redirecting ``sys.stdout`` instead would be process-wide and swallow the
    main thread's output when the body is built in the reconstruction's prefetch thread; fd 2
    is silenced only for the native call (``quiet_native_stderr`` nests across threads).
    """
    import warp as wp

    wp.config.quiet = True
    if wp.config.log_level < wp.LOG_WARNING:
        wp.config.log_level = wp.LOG_WARNING
    with quiet_native_stderr():
        wp.init()
