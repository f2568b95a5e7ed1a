"""Small text helpers shared by the commands: warnings on stderr and numbers in tables."""

from __future__ import annotations

import math
import sys

#: What a table shows where a value is missing or not finite.
DASH = "—"


def warn(message: str) -> None:
    """One warning line on stderr, prefixed ``linn-bench: warning:``."""
    print(f"linn-bench: warning: {message}", file=sys.stderr, flush=True)


def fmt_number(x: float) -> str:
    """A table cell: four significant digits, or :data:`DASH` for a value that is not finite."""
    return DASH if not math.isfinite(x) else f"{x:.4g}"
