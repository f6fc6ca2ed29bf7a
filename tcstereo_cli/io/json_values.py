"""Plain JSON values for result files (``results.json``, ``bench.json``).

:func:`jsonable` turns the nested dicts/lists the evaluation and the benchmark build
into values :func:`json.dump` accepts and that strict JSON readers can parse.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj: Any) -> Any:
    """``obj`` with dict keys as strings, tuples as lists, paths as strings (as given, not
    resolved), numpy scalars as Python numbers and NaN / +-inf floats as ``None``;
    anything else is returned unchanged."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v) for v in obj]
    if isinstance(obj, Path):
        return str(obj)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
