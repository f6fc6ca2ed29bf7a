"""Numbers written in text files (pose files, calibration text): decimal ASCII only.

Python's ``float`` reads more than a file format means by a number: ``1_0`` is 10, the
Arabic-Indic ``١`` is 1, and surrounding spaces are dropped. A pose or calibration file that
holds such a token was not written by the tools whose formats we read, so it is refused as a
malformed number instead of read as a value its writer may not have meant.
"""

from __future__ import annotations

import re

__all__ = ["DECIMAL", "text_number"]

#: a decimal number as C's ``strtod`` and numpy's text writers spell it, or nan / inf (which the
#: callers refuse with their own, clearer message)
DECIMAL = re.compile(r"[+-]?(?:(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?|nan|inf(?:inity)?)", re.ASCII | re.IGNORECASE)


def text_number(token: str) -> float:
    """``token`` as a float when it is a decimal ASCII number (``-1.5``, ``2e-3``, ``.5``, ``nan``).

    >>> text_number("-2.5e-1")
    -0.25

    Raises:
        ValueError: anything else (``1_0``, ``0x10``, non-ASCII digits, inner or outer spaces).
    """
    if DECIMAL.fullmatch(token) is None:
        raise ValueError(f"not a decimal number: {token!r}")
    return float(token)
