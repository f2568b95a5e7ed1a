"""Checks of user-given values that name the key and what is allowed: the one copy every layer uses."""

from __future__ import annotations

import json
import math
from typing import Any

from linn_bench.core.errors import UsageError


def is_num(x: Any) -> bool:
    """True for an int or a float, not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def show(value: Any) -> str:
    """``value`` as JSON where it can be, for an error message."""
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def interval(lo: float, hi: float, lo_closed: bool) -> str:
    """``(lo, hi]`` or ``[lo, hi]``."""
    return f"{'[' if lo_closed else '('}{lo:g}, {hi:g}]"


def check_range(key: str, value: Any, lo: float, hi: float, lo_closed: bool = True, integer: bool = False) -> None:
    """``value`` must be a finite number (an integer if ``integer``) in the interval.

    Raises:
        UsageError: naming ``key`` and the interval.
    """
    ok = (is_num(value) and math.isfinite(value) and (not integer or isinstance(value, int))
          and (value >= lo if lo_closed else value > lo) and value <= hi)
    if not ok:
        kind = "an integer" if integer else "a finite number"
        raise UsageError(f"{key} must be {kind} in {interval(lo, hi, lo_closed)}, got {show(value)}")


def check_joints(key: str, value: Any, n: int, lo: float = -math.inf, hi: float = math.inf,
                 lo_closed: bool = True) -> None:
    """``value`` must be a list of ``n`` finite numbers, each in the interval.

    Raises:
        UsageError: naming ``key``, the length and the interval.
    """
    ok = (isinstance(value, list) and len(value) == n
          and all(is_num(v) and math.isfinite(v) and (v >= lo if lo_closed else v > lo) and v <= hi for v in value))
    if not ok:
        where = "" if (lo, hi) == (-math.inf, math.inf) else f", each in {interval(lo, hi, lo_closed)}"
        raise UsageError(f"{key} must be a list of {n} finite numbers (one per joint){where}, got {show(value)}")
