"""JSON-ready conversion of result dicts (numpy arrays and scalars, non-finite floats)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np


def to_jsonable(x):
    """``x`` with numpy arrays as lists, numpy scalars as Python numbers and NaN/±inf as None.

    Mappings become dicts with string keys, tuples lists; other objects are kept if JSON knows
    them and turned into strings otherwise.
    """
    if isinstance(x, Mapping):
        return {str(k): to_jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [to_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return to_jsonable(x.tolist())
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        v = float(x)
        return v if np.isfinite(v) else None
    if x is None or isinstance(x, str):
        return x
    return str(x)


__all__ = ["to_jsonable"]
