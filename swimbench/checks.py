"""Checks of values handed to the Python API: a ValueError that names the argument.

Every integer check rejects ``bool``, which Python counts as an int. The command line's own
argument types are in :mod:`swimbench.arguments`.
"""

from __future__ import annotations

import math
import numbers


def is_int(value) -> bool:
    """True for an integer (Python or NumPy) that is not a bool."""
    return isinstance(value, numbers.Integral) and not isinstance(value, bool)


def require_int(name: str, value, least: int = 1) -> int:
    """``value`` as an int if it is an integer >= ``least``, else a ValueError naming ``name``."""
    if not is_int(value) or value < least:
        kind = "a positive integer" if least == 1 else f"an integer >= {least}"
        raise ValueError(f"{name} must be {kind}, got {value!r}")
    return int(value)


def is_finite_number(value) -> bool:
    """True for a finite real number that is not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)
