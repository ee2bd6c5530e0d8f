"""BatchResult as one struct of arrays (issue 13): CSR timelines over the rows, concat,
pack / unpack of the dodge-results/1 layout, merge_rows, without an engine."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dodge.search.results import (PACKED_KEYS, BatchResult, merge_rows, pack, results_equal,
                                  unpack)

REF = Path(__file__).resolve().parent / "data" / "reference_batch.npz"


@pytest.fixture(scope="module")
def packed():
    with np.load(REF) as z:
        return {k[4:]: z[k] for k in z.files if k.startswith("res_")}


def _same(a: dict, b: dict):
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype, k
        assert np.array_equal(a[k], b[k], equal_nan=a[k].dtype.kind == "f"), k


def test_unpack_pack_round_trip_and_csr_over_rows(packed):
    r = unpack(packed)
    _same(pack(r), packed)
    assert set(pack(r)) == PACKED_KEYS
    assert r.seg_offsets.shape == (r.n + 1,) and r.seg_offsets.dtype == np.int64
    lens = np.diff(r.seg_offsets)
    assert (lens[~r.found] == 0).all() and (lens[r.found] > 0).all()
    assert np.isnan(r.seg_end_t[~r.found]).all() and np.isfinite(r.seg_end_t[r.found]).all()
    j = int(np.nonzero(r.seg_entry_seg >= 0)[0][0])
    tl = r.timeline(j)
    k = int(np.searchsorted(packed["seg_rows"], j))
    s0, s1 = packed["seg_offsets"][k:k + 2]
    np.testing.assert_array_equal(tl["place"], packed["seg_place"][s0:s1])
    assert tl["entry_seg"] == int(packed["seg_entry_seg"][k]) and "blend_s" in tl


def test_concat_of_uneven_parts_is_the_whole(packed):
    r = unpack(packed)
    cuts = [0, 1, 97, 98, 350, r.n]
    parts = [_rows(r, a, b) for a, b in zip(cuts[:-1], cuts[1:])]
    got = BatchResult.concat(parts)
    assert results_equal(got, r)
    assert results_equal(BatchResult.concat([pack(p) for p in parts]), r)
    with pytest.raises(ValueError, match="no results"):
        BatchResult.concat([])


def _rows(r, a, b):
    """Rows a:b of r as a result of their own (through pack: the timelines CSR cut)."""
    d = pack(r)
    out = {k: d[k][a:b] for k in d if d[k].shape[:1] == (r.n,)}
    po = d["path_offsets"]
    out["path_offsets"] = (po[a:b + 1] - po[a]).astype(np.int32)
    out["path_edges"] = d["path_edges"][po[a]:po[b]]
    sel = (d["seg_rows"] >= a) & (d["seg_rows"] < b)
    m0, m1 = np.nonzero(sel)[0][[0, -1]] if sel.any() else (0, -1)
    so = d["seg_offsets"]
    out["seg_rows"] = (d["seg_rows"][sel] - a).astype(np.int32)
    out["seg_offsets"] = so[m0:m1 + 2] - so[m0]
    for k in ("edge", "t0", "f0", "rate", "place"):
        out["seg_" + k] = d["seg_" + k][so[m0]:so[m1 + 1]]
    for k in ("end_t", "entry_seg", "entry_t", "blend_s"):
        out["seg_" + k] = d["seg_" + k][sel]
    return unpack(out)


def test_merge_rows_takes_the_better_choice(packed):
    r = unpack(packed)
    idx = np.arange(40)
    base = _rows(r, 0, 40)
    other = _rows(r, 40, 80)
    other.V[:] = np.where(np.arange(40) % 2 == 0, -1.0, np.inf)   # better on even rows
    out = _rows(r, 0, 40)
    merge_rows(out, idx, other)
    take = other.found & (~base.found | (other.V < base.V))
    assert take.any() and not take.all()
    for i in idx:
        src, j = (other, i) if take[i] else (base, i)
        assert np.array_equal(out.path(i), src.path(j))
        a, b = out.timeline(i), src.timeline(j)
        assert sorted(a) == sorted(b)
        for k in a:
            assert np.array_equal(a[k], b[k], equal_nan=True), k
    np.testing.assert_array_equal(out.candidates, base.candidates + other.candidates)


def test_unpack_reads_rows_out_of_order_and_files_without_entries(packed):
    d = dict(packed)
    m = len(d["seg_rows"])
    order = np.arange(m)[::-1]
    so = d["seg_offsets"]
    lens = np.diff(so)[order]
    d["seg_offsets"] = np.concatenate([[0], np.cumsum(lens)]).astype(np.int64)
    pos = np.concatenate([np.arange(so[i], so[i + 1]) for i in order])
    for k in ("edge", "t0", "f0", "rate", "place"):
        d["seg_" + k] = d["seg_" + k][pos]
    for k in ("rows", "end_t", "entry_seg", "entry_t", "blend_s"):
        d["seg_" + k] = d["seg_" + k][order]
    _same(pack(unpack(d)), packed)
    for k in ("seg_entry_seg", "seg_entry_t", "seg_blend_s"):
        del d[k]
    r = unpack(d)
    assert (r.seg_entry_seg == -1).all() and np.isnan(r.seg_blend_s).all()
