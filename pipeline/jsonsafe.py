"""Values made JSON-safe: the one sanitiser for metadata and result files.

Numpy arrays and scalars become plain Python exactly (``tolist`` / ``item``), tuples become lists and dict keys
strings. ``nonfinite_as_none`` also turns nan and +-inf into ``None`` (JSON ``null``): Python's ``json`` writes them
as ``NaN`` / ``Infinity``, which strict JSON readers reject, so result files meant for other tools ask for it.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np


def to_jsonable(value: Any, *, nonfinite_as_none: bool = False) -> Any:
    """``value`` as plain Python (dicts with str keys, lists, floats, ints, bools, str, None) for ``json.dumps``."""
    if isinstance(value, dict):
        return {str(k): to_jsonable(v, nonfinite_as_none=nonfinite_as_none) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_jsonable(v, nonfinite_as_none=nonfinite_as_none) for v in value]
    if isinstance(value, np.ndarray):
        return to_jsonable(value.tolist(), nonfinite_as_none=nonfinite_as_none)
    if isinstance(value, np.generic):
        value = value.item()
    if nonfinite_as_none and isinstance(value, float) and not math.isfinite(value):
        return None
    return value
