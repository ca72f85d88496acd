"""Small statistics shared by the pipeline, the scorer, the dashboards and the benches."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np


def percentile(values: Iterable[float], q: float) -> float:
    """Return the q-th percentile of `values` (NaN when there are none)."""
    data = np.asarray(list(values), dtype=np.float64)
    data = data[np.isfinite(data)]
    return float(np.percentile(data, q)) if data.size else float("nan")
