"""Query set-up: the culled closest-approach pass equals the exhaustive one (prepare.py)."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.search.prepare import _closest


def _exhaustive(att, att_off, body):
    n = len(att_off) - 1
    kb, db = np.empty(n, np.int64), np.empty(n)
    for q in range(n):
        best, k_ = np.inf, att_off[q]
        for k in range(att_off[q], att_off[q + 1]):
            d = (np.sqrt(((att[k, :3] - body[q, :, :3]) ** 2).sum(-1)) - att[k, 3]
                 - body[q, :, 3]).min()
            if d < best:
                best, k_ = d, k
        kb[q], db[q] = k_, best
    return kb, db


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_closest_equals_the_exhaustive_pass(seed):
    rng = np.random.default_rng(seed)
    n, B = 200, 17
    body = np.concatenate([rng.uniform(-0.4, 0.4, (n, B, 3)) + [0, 1, 0],
                           rng.uniform(0.03, 0.1, (n, B, 1))], -1)
    cnt = rng.integers(0, 40, n)
    cnt[0] = 0                                          # an empty attack
    off = np.concatenate([[0], np.cumsum(cnt)])
    m = int(off[-1])
    att = np.concatenate([rng.uniform(-2, 2, (m, 3)) + [0, 1, 0], rng.uniform(0.02, 0.2, (m, 1)),
                          np.sort(rng.uniform(0, 2, (m, 1)), axis=0)], -1)
    att[off[3] + 1] = att[off[3]]                       # an exact tie: the first row wins
    kw, dw = _exhaustive(att, off, body)
    kg, dg = _closest(att, off, body)
    assert np.array_equal(kw, kg)
    assert np.array_equal(dw, dg)
    assert kg[0] == off[0] and np.isinf(dg[0])
