"""jsonable: the JSON values written to results.json and bench.json."""

import json
import math
from pathlib import Path

import numpy as np

from tcstereo_cli.io.json_values import jsonable


def test_nested_values_become_plain_json():
    obj = {
        1: (np.int64(3), np.float32(0.5), np.bool_(True)),
        "p": Path("a/b.png"),
        "bad": [math.nan, np.float64(math.inf), -math.inf],
        "s": "x",
        "n": None,
    }
    out = jsonable(obj)
    assert out == {"1": [3, 0.5, True], "p": "a/b.png", "bad": [None, None, None], "s": "x", "n": None}
    assert type(out["1"][0]) is int and type(out["1"][1]) is float and type(out["1"][2]) is bool
    assert json.loads(json.dumps(out, allow_nan=False)) == out
