"""Strict JSON output: NaN and ±inf become ``null`` (JSON has no NaN; ``json.dumps`` would write a bare ``NaN``)."""
from __future__ import annotations

import json
import math
import pathlib


def json_safe(obj):
    """A copy of ``obj`` with every non-finite float replaced by None (dict keys made strings)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def write_json(path, obj) -> None:
    """Write ``obj`` as indented strict JSON."""
    pathlib.Path(path).write_text(json.dumps(json_safe(obj), indent=2, allow_nan=False))
