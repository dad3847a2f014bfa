"""Summary figures of error samples, the one way every evaluation reports them."""

from __future__ import annotations

import numpy as np


def mean_p95(values: np.ndarray, name: str, unit: str, scale: float = 1.0
             ) -> dict[str, float | None]:
    """``{name}_mean_{unit}`` and ``{name}_p95_{unit}`` of the finite ``values`` times
    ``scale``; both None when no value is finite (nothing was measured: never NaN, never a
    made-up zero)."""
    v = np.asarray(values, dtype=float).ravel()
    v = v[np.isfinite(v)] * scale
    if len(v) == 0:
        return {f"{name}_mean_{unit}": None, f"{name}_p95_{unit}": None}
    return {f"{name}_mean_{unit}": float(v.mean()),
            f"{name}_p95_{unit}": float(np.percentile(v, 95))}


def figure(value: float | None, spec: str = ".1f") -> str:
    """A figure for a table or a line of text: ``-`` where there is none."""
    return "-" if value is None else format(value, spec)
