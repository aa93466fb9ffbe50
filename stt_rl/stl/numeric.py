"""Numbers in formulas and spec files: the range they must keep, and their shortest text.

Signals, tubes and robustness are float32 in JAX, so a number of a formula (a bound, a
coefficient, a box bound, a ball's centre or radius) must be a finite float32:
``|v| <= FLOAT32_MAX``. A larger one would turn into inf in the monitor and the reward and give a
robustness of -inf or nan, silently. Times (interval ends, horizons) are at most ``MAX_SECONDS``
(1e6 s): the environments and tubes keep t in float32, which past 1e6 s resolves only 1/16 s.
"""
from __future__ import annotations

import math
from typing import Any

from .errors import SpecError

__all__ = ["FLOAT32_MAX", "MAX_SECONDS", "VALUE_RANGE", "TIME_RANGE", "fmt_num", "range_problem",
           "check_value", "check_time", "read_number", "read_interval"]

FLOAT32_MAX = 3.4028234663852886e38  # numpy.finfo(numpy.float32).max
MAX_SECONDS = 1e6
VALUE_RANGE = "numbers must be finite, with |v| <= 3.4e38 (the float32 range)"
TIME_RANGE = "times must lie in [0, 1e6] s"


def fmt_num(v: float) -> str:
    """Shortest text that parses back to exactly ``v`` (integers without a trailing .0)."""
    v = float(v)
    if v == 0.0:
        return "0"
    if v.is_integer() and abs(v) < 1e15:
        return str(int(v))
    return repr(v)


def range_problem(v: float) -> str | None:
    """Why ``v`` cannot be a number of a formula, or None when it can."""
    if math.isnan(v):
        return "nan is not a number"
    if not abs(v) <= FLOAT32_MAX:
        return f"{fmt_num(v)} is out of range: {VALUE_RANGE}"
    return None


def check_value(v: Any, what: str) -> float:
    """``v`` as a float within the float32 range; ValueError naming ``what`` otherwise."""
    v = float(v)
    problem = range_problem(v)
    if problem:
        raise ValueError(f"{what}: {problem}")
    return v


def check_time(v: Any, what: str) -> float:
    """``v`` as a time in seconds, in [0, MAX_SECONDS]; ValueError naming ``what`` otherwise."""
    v = float(v)
    if math.isnan(v) or not 0.0 <= v <= MAX_SECONDS:
        raise ValueError(f"{what} {fmt_num(v)} s is out of range: {TIME_RANGE}")
    return v


def read_number(v: Any, key: str, path: str | None) -> float:
    """A number from a TOML value (not a bool), finite and in range; SpecError naming ``key``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise SpecError(f"expected a number, got {type(v).__name__} {v!r}", key=key, path=path)
    try:
        v = float(v)
    except OverflowError:  # an int beyond every float
        raise SpecError(f"{v} is out of range: {VALUE_RANGE}", key=key, path=path) from None
    problem = range_problem(v)
    if problem:
        raise SpecError(f"expected a number: {problem}", key=key, path=path)
    return v


def read_interval(v: Any, key: str, path: str | None, *, what: str) -> tuple[float, float]:
    """``[lo, hi]`` from a TOML value, with lo <= hi; SpecError naming ``key`` and ``what``."""
    if not isinstance(v, (list, tuple)) or len(v) != 2:
        raise SpecError(f"expected [lo, hi] for {what}, got {v!r}", key=key, path=path)
    lo, hi = read_number(v[0], key, path), read_number(v[1], key, path)
    if lo > hi:
        raise SpecError(f"empty interval [{fmt_num(lo)}, {fmt_num(hi)}] for {what}: lo > hi",
                        key=key, path=path)
    return lo, hi
