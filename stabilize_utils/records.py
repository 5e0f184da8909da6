"""Record readers and the CSV number format that sweep.py and the analysis programs share."""

import json
import os
from typing import Optional

from stabilize_utils.cli import ROOT


def compact_number(value) -> str:
    """A CSV value with at most 6 significant digits (keeps records small)."""
    if value is None or isinstance(value, (bool, int)):
        return "" if value is None else str(int(value))
    try:
        number = float(value)
    except ValueError:
        return str(value)
    if number.is_integer() and abs(number) < 1e15 and not any(c in str(value).lower() for c in ".e"):
        return str(int(number))
    return f"{number:.6g}"


def display_path(path: str) -> str:
    """A path as printed: relative to this project's folder when inside it."""
    rel = os.path.relpath(path, ROOT)
    return path if rel.startswith("..") else rel


def read_text(path: str, errors: Optional[str] = None) -> str:
    with open(path, errors=errors) as f:
        return f.read()


def read_json(path: str) -> Optional[dict]:
    """A JSON file's content, or None when it is absent or not JSON."""
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None
