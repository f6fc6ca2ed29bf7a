"""Plain JSON values for result files (``results.json``, ``bench.json``, a run's ``run.json``).

:func:`jsonable` turns the nested dicts/lists the evaluation and the benchmark build
into values :func:`json.dump` accepts and that strict JSON readers can parse.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj: Any, resolve_paths: bool = False) -> Any:
    """``obj`` with mapping keys as strings, tuples as lists, paths as strings (as given, or made
    absolute with ``resolve_paths``, as a run's record keeps them), numpy scalars as Python numbers
    and NaN / +-inf floats as ``None``; anything else is returned unchanged."""
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v, resolve_paths) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, resolve_paths) for v in obj]
    if isinstance(obj, Path):
        return str(obj.resolve() if resolve_paths else obj)
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj
