"""The one tolerance helper of the test suite (the reikna habit, STYLE.md).

Integer, unsigned and boolean arrays (bitsets, counts, indices) must be
identical; float arrays must agree within the tolerance of their dtype
(DESIGN.md §5: distances within 1e-5 m), with infinities and NaNs in the
same places.  A failure lists the first differing indices and values.
"""
from __future__ import annotations

import numpy as np

#: absolute tolerance by dtype of the *expected* array.
TOLERANCE = {np.dtype(np.float32): 1e-5, np.dtype(np.float64): 1e-9}


def assert_same(actual, expected, what: str = "array", atol: float | None = None,
                max_report: int = 10) -> None:
    """Assert ``actual`` equals ``expected`` (exactly, or within the dtype tolerance)."""
    a = np.asarray(actual)
    e = np.asarray(expected)
    if a.shape != e.shape:
        raise AssertionError(f"{what}: shape {a.shape} != expected {e.shape}")
    if e.dtype.kind in "fc":
        tol = TOLERANCE.get(e.dtype, 1e-9) if atol is None else atol
        a64 = a.astype(np.float64)
        e64 = e.astype(np.float64)
        both_nan = np.isnan(a64) & np.isnan(e64)
        same_inf = np.isinf(e64) & (a64 == e64)
        with np.errstate(invalid="ignore"):
            close = np.abs(a64 - e64) <= tol
        bad = ~(both_nan | same_inf | close)
        how = f"beyond atol={tol:g}"
    else:
        if a.dtype != e.dtype:
            raise AssertionError(f"{what}: dtype {a.dtype} != expected {e.dtype}")
        bad = a != e
        how = "not identical"
    if bad.any():
        idx = np.argwhere(bad)
        lines = [f"  {tuple(int(i) for i in ix)}: got {a[tuple(ix)]!r}, expected {e[tuple(ix)]!r}"
                 for ix in idx[:max_report]]
        more = "" if len(idx) <= max_report else f"\n  ... and {len(idx) - max_report} more"
        raise AssertionError(f"{what}: {len(idx)} of {bad.size} elements {how}:\n"
                             + "\n".join(lines) + more)
