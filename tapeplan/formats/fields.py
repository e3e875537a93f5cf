"""Validated access to the fields of a YAML document (tape and cell files): every error an
InputError that names the file and the dotted field path."""

from __future__ import annotations

import math

import numpy as np

from tapeplan.errors import InputError


class Fields:
    """Field access that raises InputError naming the file and the dotted field path.

    ``Fields(where)`` checks one document (``where`` names it in every message): ``mapping``
    its keys, ``number`` and ``vector`` its values; ``fail`` raises for any other rule."""

    def __init__(self, where: str):
        self.where = where

    def fail(self, field_name: str, what: str):
        raise InputError(f"{self.where}: {field_name} {what}")

    def mapping(self, value, name: str, allowed: set[str], required: set[str] = frozenset()) -> dict:
        if not isinstance(value, dict):
            self.fail(name, f"must be a mapping (got {type(value).__name__})")
        unknown = sorted(set(map(str, value)) - allowed)
        if unknown:
            self.fail(f"{name}.{unknown[0]}" if name else unknown[0],
                      f"is not a known field (known: {', '.join(sorted(allowed))})")
        for key in sorted(required):
            if key not in value:
                self.fail(f"{name}.{key}" if name else key, "is missing")
        return value

    def number(self, value, name: str, positive=False, nonzero=False, nonnegative=False) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.fail(name, f"must be a number (got {value!r})")
        x = float(value)
        if not math.isfinite(x):
            self.fail(name, f"must be finite (got {value!r})")
        if positive and x <= 0:
            self.fail(name, f"must be positive (got {value!r})")
        if nonnegative and x < 0:
            self.fail(name, f"must not be negative (got {value!r})")
        if nonzero and x == 0:
            self.fail(name, "must not be zero")
        return x

    def vector(self, value, name: str, n: int) -> np.ndarray:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            self.fail(name, f"must be a list of {n} numbers (got {value!r})")
        return np.array([self.number(v, f"{name}[{i}]") for i, v in enumerate(value)])
