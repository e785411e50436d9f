"""Reading the JSON files users hand us (layouts, light codes, dataset records) with one-line,
typed errors instead of tracebacks."""
from __future__ import annotations

import json
from pathlib import Path

from ..errors import PhorhumError


def read_json(path: str | Path, error: type[PhorhumError], what: str, fix: str) -> object:
    """Parse ``path``; raise ``error`` naming ``what`` the file is and ``fix`` (what to do) when
    it is missing, not text, or not JSON."""
    path = Path(path)
    if not path.is_file():
        raise error(f"{what} {path} does not exist; {fix}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise error(f"{what} {path} is not valid JSON ({exc.__class__.__name__}: {exc}); {fix}") from None
