"""Plain-JSON conversion of results: numpy types to Python, non-finite numbers to ``null``.

JSON has no infinity: an infinite norm (unstable loop) or margin (no crossover) is written
as ``null``; the accompanying ``stable`` flags say which.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["jsonable"]


def jsonable(obj: Any, *, keep_nonfinite: bool = False) -> Any:
    """Recursively convert ``obj`` into JSON-serialisable Python objects (with
    ``keep_nonfinite``, infinities and NaN stay floats: for a codec that writes them, as
    :func:`pidpole_core.pieces.encode` does).

    Examples
    --------
    >>> jsonable({"a": np.float64(1.5), "b": float("inf"), "c": np.arange(2), "d": 1 + 2j})
    {'a': 1.5, 'b': None, 'c': [0, 1], 'd': [1.0, 2.0]}
    """
    if isinstance(obj, Mapping):
        return {str(k): jsonable(v, keep_nonfinite=keep_nonfinite) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, keep_nonfinite=keep_nonfinite) for v in obj]
    if isinstance(obj, np.ndarray):
        if obj.dtype.kind in "biu" or (
            obj.dtype.kind == "f"
            and obj.dtype.itemsize <= 8  # longdouble items stay numpy's
            and (keep_nonfinite or np.isfinite(obj).all())
        ):
            return obj.tolist()  # already Python's bools, ints and floats: no pass per item
        return jsonable(obj.tolist(), keep_nonfinite=keep_nonfinite)
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (complex, np.complexfloating)):
        parts = (float(obj.real), float(obj.imag))
        return [jsonable(v, keep_nonfinite=keep_nonfinite) for v in parts]
    if isinstance(obj, (float, np.floating)):
        value = float(obj)
        return value if keep_nonfinite or math.isfinite(value) else None
    return obj
