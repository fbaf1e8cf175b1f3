"""How the run store writes a design's cells and reads them back, in every table: a design's key
(the exact bytes of its float64 vector) and a vector of floats as JSON text, NaN and infinities
(no JSON numbers) as null."""
from __future__ import annotations

import json
import math
from typing import Any

import numpy as np


def design_key(x: Any) -> str:
    """The exact identity of a design vector (its float64 bytes)."""
    return np.asarray(x, dtype="<f8").tobytes().hex()


def floats_text(values: Any) -> str:
    """JSON of a float vector, as json.dumps writes it (float.__repr__, ", " between), written
    by hand: a run writes six of these a design, a robust run three a sample."""
    array = np.asarray(values, dtype=float)
    if array.ndim != 1:  # a caller's bug: the text would be nested, and read back as damaged
        raise ValueError(f"a vector of floats to store, not an array of shape {array.shape}")
    items = array.tolist()
    text = ", ".join(map(repr, items))
    if "n" in text:  # nan or inf: a finite float's repr has no n
        text = ", ".join(repr(v) if math.isfinite(v) else "null" for v in items)
    return f"[{text}]"


def floats_of(text: str | None) -> np.ndarray:
    """The vector floats_text wrote (NULL or empty text: an empty one); ValueError for any other text."""
    if not text:
        return np.array([])
    values = json.loads(text)
    if not isinstance(values, list) or not all(v is None or isinstance(v, (int, float)) for v in values):
        raise ValueError(f"{text[:40]!r} is not a list of numbers")
    return np.array([np.nan if v is None else v for v in values], dtype=float)
