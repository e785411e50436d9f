"""The ``phorhum`` command: one Typer app composed of one module per command.

Command modules import the heavy core (torch, trimesh, ...) inside their functions, so
``phorhum --help`` stays fast. Core errors (``PhorhumError``) become one line on stderr and
exit code 2 here, and nowhere else.
"""
from __future__ import annotations

import importlib
import os
import sys

import typer

app = typer.Typer(
    name="phorhum",
    help="One photo of a dressed person -> a complete 3D human (geometry, albedo, shading, light).",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

# name -> module in phorhum_cli.cli; each module defines ``register(app)``.
COMMANDS = ["reconstruct", "detect", "fit", "bake", "light", "relight", "composite", "view",
            "rig", "animate", "synth", "train", "evaluate", "info"]


def _register_all() -> None:
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"phorhum_cli.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"phorhum_cli.cli.{name}":
                continue  # command not built yet
            raise
        mod.register(app)


_register_all()


def main() -> None:
    """Console entry point: run the app, turning PhorhumError into one line and exit code 2.

    Usage errors (unknown option, missing argument) are Typer's own: usage text, exit code 2.
    """
    from phorhum_cli.errors import PhorhumError
    from phorhum_cli.io.images import forget_created_dirs, remove_created_dirs
    from phorhum_cli.io.memory import keep_freed_memory

    keep_freed_memory()  # before any command's work: the fit and detection allocate too
    forget_created_dirs()
    try:
        app()
    except PhorhumError as exc:
        remove_created_dirs()  # no empty output folder left behind by a command that failed
        typer.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        remove_created_dirs()
        typer.echo("interrupted", err=True)
        sys.exit(130)


FAST_EXIT = {"reconstruct", "fit", "detect", "bake", "light", "relight", "composite", "view", "rig",
             "animate", "info"}
"""Commands whose process, once they succeeded, ends without the interpreter's teardown."""


def run() -> None:
    """The ``phorhum`` executable and ``python -m phorhum_cli``: :func:`main`, and after a
    command of :data:`FAST_EXIT` that succeeded, ``os._exit(0)`` once stdout, stderr and the
    logs are flushed.

    Why: tearing the interpreter down (freeing Anny's and the network's tensors, unloading
    MediaPipe's and Warp's native libraries, joining idle thread pools) took 0.6-1.0 s of every
    ``reconstruct`` on this 2-core machine, about a tenth of it, after every file was written and
    renamed into place. Those commands leave nothing for exit handlers to do: their outputs are
    complete and closed before :func:`main` returns, their temporary folders are removed by
    their own code, and the one worker process they may start (``reconstruct``'s early detection,
    ``body.detection``) has ended or been stopped before :func:`main` returns. ``train``, ``synth`` and ``evaluate``
    (worker processes, process groups, minutes of work) and every failure exit normally.
    :func:`main` itself never does this: the tests run it in-process.

    The start-up of the commands in ``io.memory.GC_PAUSED_COMMANDS`` runs without Python's
    cyclic garbage collector (``io.memory.pause_gc``); each turns it back on once its inputs are
    loaded (see there)."""
    if len(sys.argv) > 1:
        from phorhum_cli.io.memory import GC_PAUSED_COMMANDS, pause_gc

        if sys.argv[1] in GC_PAUSED_COMMANDS:
            pause_gc()
    try:
        main()
        code = 0
    except SystemExit as exc:
        code = exc.code
    if code in (0, None) and len(sys.argv) > 1 and sys.argv[1] in FAST_EXIT:
        import logging

        logging.shutdown()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(0)
    sys.exit(code)
