"""The one JSON encoding (dracon.results) and the Result mixin."""

import json
import math
from dataclasses import dataclass

import numpy as np
import pytest

from dracon.results import Result, jsonable, to_json


def test_encoding_of_non_finite_and_numpy():
    # exact: the documented encoding
    out = jsonable({"a": math.inf, "b": -np.inf, "c": np.nan, "d": np.float64(1.5), "e": np.int64(3),
                    "f": np.array([[1.0, np.inf]]), "g": np.bool_(True), "h": None, 1: (2, 3), "z": 1 + 2j})
    assert out == {"a": "inf", "b": "-inf", "c": "nan", "d": 1.5, "e": 3, "f": [[1.0, "inf"]], "g": True,
                   "h": None, "1": [2, 3], "z": [1.0, 2.0]}
    assert type(out["d"]) is float and type(out["e"]) is int
    json.loads(to_json(out))


def test_unknown_type_is_an_error():
    with pytest.raises(TypeError, match="object"):
        jsonable(object())


@dataclass(frozen=True, repr=False)
class _R(Result):
    x: np.ndarray

    def headline(self):
        return f"{self.x.size} values"

    def summary(self):
        return "line 1\nline 2"

    def to_dict(self):
        return {"x": self.x}


def test_result_mixin():
    r = _R(np.zeros(10000))
    assert repr(r) == "<_R 10000 values>"
    assert str(r) == "line 1\nline 2"
    assert json.loads(to_json(r)) == {"x": [0.0] * 10000}
