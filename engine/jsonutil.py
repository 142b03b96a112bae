"""The one JSON sanitiser of fraglab: results, summaries, progress reports -> plain JSON.

JSON has no NaN or infinity and no numpy types; every JSON that fraglab writes (the
analysis summary, the service's summaries and progress reports, ``--json`` output) goes
through :func:`jsonable` first, so it is valid under ``json.dumps(..., allow_nan=False)``.
"""

from __future__ import annotations

import math
from typing import Any, Callable

import numpy as np


def jsonable(obj: Any, fallback: Callable[[Any], Any] | None = None) -> Any:
    """Recursively convert numpy scalars/arrays to Python, tuples to lists, dict keys to
    str, and non-finite floats to None.

    ``fallback``: applied to any other object that is not a JSON type (None: it is left
    as it is, for ``json.dumps`` to judge)."""
    if isinstance(obj, dict):
        return {str(k): jsonable(v, fallback) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [jsonable(v, fallback) for v in obj]
    if isinstance(obj, np.ndarray):
        return jsonable(obj.tolist(), fallback)
    if isinstance(obj, (np.bool_, bool)):
        return bool(obj)
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        f = float(obj)
        return f if math.isfinite(f) else None
    if obj is None or isinstance(obj, (int, str)):
        return obj
    if isinstance(obj, np.generic):
        return jsonable(obj.item(), fallback)
    return fallback(obj) if fallback is not None else obj


__all__ = ["jsonable"]
