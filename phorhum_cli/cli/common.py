"""Helpers shared by the command modules: the rich console, progress bars, tables."""
from __future__ import annotations

from contextlib import contextmanager
from typing import Callable, Iterator

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

console = Console(stderr=True)

ProgressFn = Callable[[str, int, int], None]
"""Core progress callback: (task description, done, total)."""


@contextmanager
def progress_callback() -> Iterator[ProgressFn]:
    """Yield a ``(desc, done, total)`` callback that drives a rich progress bar per task."""
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
                        TimeElapsedColumn(), TimeRemainingColumn(), console=console, transient=False)
    tasks: dict[str, int] = {}
    started = [False]

    def cb(desc: str, done: int, total: int) -> None:
        if not started[0]:  # shown from the first report on: an early error stays one line
            progress.start()
            started[0] = True
        if desc not in tasks:
            tasks[desc] = progress.add_task(desc, total=max(total, 1))
        progress.update(tasks[desc], completed=done, total=max(total, 1))

    try:
        yield cb
    finally:
        if started[0]:
            progress.stop()


EXPOSURE_HELP = ("Factor on the light's shading, or auto: a light brighter than any the network was trained "
                 "on (a sunny scene photo) is scaled into the training exposure range, others are kept.")

LIGHT_FROM_HELP = ("Where a photo's light is read: auto (the person's crop if the photo shows one, as reconstruct "
                   "reads it, else the whole scene), person or scene.")


def parse_exposure(value: str) -> float | None:
    """``--exposure``: None for ``auto``, else a positive finite number (ConfigError / LightError)."""
    from phorhum_cli.errors import ConfigError
    from phorhum_cli.light.code import check_exposure

    if value.strip().lower() == "auto":
        return None
    try:
        x = float(value)
    except ValueError:
        raise ConfigError(f"--exposure {value!r}: give auto or a positive number (e.g. 0.5 to halve the light)") from None
    check_exposure(x)
    return x


def exposure_line(record: dict) -> str:
    """One line on where the light was read and the exposure applied (relight.json / group JSON)."""
    where = {"person": "the person in the photo", "scene": "the whole scene photo"}.get(record.get("light_from"),
                                                                                       "the light file")
    exp = record.get("exposure") or {}
    gain = float(exp.get("gain", 1.0))
    if exp.get("mode") == "given":
        how = f"exposure x{gain:.2f} (--exposure)"
    elif gain < 1.0:
        how = f"exposure x{gain:.2f}: the light is brighter than any the network was trained on (--exposure 1 keeps it)"
    else:
        how = "exposure x1.00"
    return f"light: read from {where}; {how}"


def print_paths(label: str, paths) -> None:
    """Print each path whole on a line of its own (``label: path``), after a summary table: an
    80-column table cuts long paths short, and a user needs to see where the results went."""
    for p in paths:
        console.print(f"{label}: {p}", soft_wrap=True, highlight=False)
