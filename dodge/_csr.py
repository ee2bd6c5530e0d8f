"""CSR helpers shared by the struct-of-arrays containers (attacks, queries, timelines).

A CSR array is ``data`` rows plus ``offsets (n+1,)``: item ``i`` owns rows
``data[offsets[i]:offsets[i+1]]``.
"""
from __future__ import annotations

import numpy as np


def gather(offsets, idx) -> tuple:
    """``(rows, new_offsets)`` to take items ``idx`` (in that order) of a CSR array:
    ``data[rows]`` with ``new_offsets (len(idx)+1,) int64`` is the new CSR array."""
    o = np.asarray(offsets)
    idx = np.asarray(idx, np.int64)
    lens = o[idx + 1] - o[idx]
    new = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    rows = np.repeat(o[idx] - new[:-1], lens) + np.arange(new[-1])
    return rows, new
