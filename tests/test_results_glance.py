"""Results that read at a glance (issue 15): BatchResult rows, DataFrame, reprs.

Each row a :class:`BatchResult` gives must equal :meth:`Engine.result` of
the same row (field by field), the DataFrame must hold the arrays with the
codes as text, and no repr may print an array.
"""
from __future__ import annotations

import sys

import numpy as np
import pytest

from dodge.search.batch import KINDS, SOURCES, BatchResult
from dodge.search.result import DodgeResult


@pytest.fixture(scope="module")
def small_graph():
    """A small synthetic graph (2 clips of 25 s at 30 fps) with grids."""
    from dodge.datasets import synthetic_boxer
    from dodge.datasets.synthetic import SyntheticConfig
    from dodge.graph.build import build_graph
    from dodge.search.grid import build_grids
    ms = synthetic_boxer(seed=0, fps=30, config=SyntheticConfig(n_clips=2, clip_seconds=25))
    g = build_graph(ms)
    build_grids(g)
    return g


@pytest.fixture(scope="module")
def engine(small_graph):
    from dodge.search.engine import Engine
    return Engine(small_graph, backend="numba")


@pytest.fixture(scope="module")
def batch(engine, small_graph):
    from dodge.demo import random_queries
    states, balls = random_queries(small_graph, 60, seed=3, distance=(5, 8), speed=(4, 7),
                                   radius=0.06)
    out = engine.dodge_batch(states, balls)
    assert 0 < out.found.sum() < out.n, "want found and not-found rows"
    return out


def _same(a: DodgeResult, b: DodgeResult):
    for k in ("found", "reason", "kind", "dodge_edge", "source", "counts"):
        assert getattr(a, k) == getattr(b, k), k
    for k in ("p", "Va", "Vd", "Vt", "V", "min_distance", "t_min", "t_align", "t_dodge",
              "entry_t"):
        assert np.array_equal(getattr(a, k), getattr(b, k), equal_nan=True), k
    assert np.array_equal(a.dodge_window, b.dodge_window, equal_nan=True)
    assert np.array_equal(a.path, b.path) and np.array_equal(a.scaled_edges, b.scaled_edges)
    assert a.segments.keys() == b.segments.keys()
    for k in a.segments:
        assert np.array_equal(a.segments[k], b.segments[k]), k


def test_len_and_index_equal_engine_result(engine, batch):
    assert len(batch) == batch.n == 60
    assert batch.fps == engine.fps
    rows = list(batch)                               # __len__ + __getitem__ iterate
    assert len(rows) == batch.n
    for i in range(batch.n):
        _same(batch[i], engine.result(batch, i))
    _same(batch[-1], engine.result(batch, batch.n - 1))
    assert any(r.kind == "dodge" for r in rows)
    assert {r.found for r in rows} == {True, False}
    with pytest.raises(IndexError, match="out of range for 60"):
        batch[60]
    with pytest.raises(TypeError, match="integers"):
        batch["0"]


def test_row_of_a_result_read_back_needs_fps(engine, batch, tmp_path):
    from dodge.score import load_results, save_results
    save_results(tmp_path / "r.npz", batch)
    back, _ = load_results(tmp_path / "r.npz")
    i = int(np.nonzero(back.found)[0][0])
    with pytest.raises(ValueError, match=r"fps=graph.fps"):
        back[i]
    _same(back.row(i, fps=engine.fps), engine.result(batch, i))
    j = int(np.nonzero(~back.found)[0][0])
    assert back[j].found is False                   # a row without a result needs no fps


def test_to_pandas_columns(batch):
    pd = pytest.importorskip("pandas")
    df = batch.to_pandas()
    assert isinstance(df, pd.DataFrame) and len(df) == batch.n
    f = batch.found
    assert df["found"].tolist() == f.tolist()
    assert df["kind"].tolist() == [KINDS[k] or "none" for k in batch.kind]
    assert set(df["kind"]) <= {"dodge", "evade", "none"}
    assert df["source"].tolist() == [SOURCES[s] for s in batch.source]
    for k in ("V", "Va", "Vd", "Vt", "p", "min_distance", "t_dodge"):
        assert np.array_equal(df[k].to_numpy()[f], getattr(batch, k)[f]), k
        assert df[k][~f].isna().all(), k
    assert np.array_equal(df["t_align"].to_numpy(), batch.t_align, equal_nan=True)
    assert np.array_equal(df["dodge_start"].to_numpy()[f], batch.dodge_window[f, 0])
    assert np.array_equal(df["dodge_end"].to_numpy()[f], batch.dodge_window[f, 1])
    d = df["kind"] == "dodge"
    assert (df["dodge_start"][d] < df["dodge_end"][d]).all()
    for k in ("candidates", "after_timing", "after_pruning", "evaluated", "safe"):
        assert df[k].tolist() == getattr(batch, k).tolist(), k
    for i in range(batch.n):
        assert df["path_edges"][i] == batch.path(i).tolist()
    assert (df["reason"][f] == "").all() and (df["reason"][~f] != "").all()


def test_to_pandas_names_the_install(batch, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)          # import pandas -> ImportError
    with pytest.raises(ImportError, match="pip install pandas"):
        batch.to_pandas()


def test_batch_repr_is_short(batch):
    r = repr(batch)
    nf, nd, ne = int(batch.found.sum()), int((batch.kind == 1).sum()), int((batch.kind == 2).sum())
    assert r.startswith("BatchResult(60 queries: ")
    assert f"{nf} found ({nf / 60:.0%})" in r and f"{nd} dodged" in r and f"{ne} evaded" in r
    assert "array" not in r and "[" not in r and "\n" not in r and len(r) < 300
    h = batch._repr_html_()
    assert h.count("<tr>") <= 12 and "<table>" in h and "array" not in h
    assert f"<td>found</td><td>{nf}</td>" in h and f"<td>dodged</td><td>{nd}</td>" in h
    assert repr(BatchResult.empty(0)) == "BatchResult(0 queries)"
    e = BatchResult.empty(3)
    assert "0 found (0%)" in repr(e) and "3 not found (100%)" in repr(e)


def test_dodge_result_repr_and_html(batch):
    i = int(np.nonzero(batch.kind == 1)[0][0])
    r = batch[i]
    s = repr(r)
    assert s.startswith("DodgeResult(dodge, ") and "dodge_window=(" in s and "t_align=" in s
    w = r.dodge_window
    assert f"{w[0]:.3f}, {w[1]:.3f}" in s
    h = r._repr_html_()
    assert "<td>kind</td><td>dodge</td>" in h and f"{w[0]:.3f} – {w[1]:.3f}" in h
    nf = batch[int(np.nonzero(~batch.found)[0][0])]
    assert "found</td><td>no" in nf._repr_html_() and nf.reason in repr(nf)


def test_engine_repr(engine, small_graph):
    s = repr(engine)
    gs = small_graph.summary()
    assert s.startswith(f"Engine({gs['nodes']} nodes, {gs['edges']} edges, ")
    assert "backend='numba'" in s and "with grids" in s and "30 fps" in s
    assert "clearance 0.02 m" in s and "object at" not in s
    assert repr(small_graph).startswith(f"MotionGraph({gs['nodes']} nodes")


def test_joint_position_is_the_pose_as_it_stands(engine, small_graph):
    """Engine.joint_position at a state = the synthesized motion's first frame there."""
    from dodge.attacks import Attack
    st = engine.initial_state(transform=(0.4, -0.3, 0.7))
    head = engine.joint_position(st, "head")
    names = list(small_graph.skeleton.names)
    j = [n.lower() for n in names].index("head")
    ball = Attack.ball(origin=head + [0, 0, 6], target=head, speed=5.0, radius=0.06)
    r = engine.dodge(st, ball)
    assert r.found
    clip = engine.synthesize(st, r)
    assert np.allclose(clip.positions()[0, j], head, atol=1e-4)
    assert engine.prepare(st, ball)["d_now"] < 0                     # it would hit
    with pytest.raises(ValueError, match="no joint 'Tail'"):
        engine.joint_position(st, "Tail")
