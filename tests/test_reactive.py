"""Reactive dodges (issue 11) on the real boxing graph: entries, reach, avoidance, alignment.

Quality tests, not timings: every figure here is a count or a distance.
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge.bench.reach import (_static_clip, default_moments, earliest_reactive, make_balls,
                               motion_metrics)
from dodge.check import capsule_clearance
from dodge.graph.config import GraphConfig
from dodge.graph.entries import ENTRY_KEYS, attach_entries
from dodge.search.config import SearchConfig
from dodge.search.engine import Engine

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def eng(boxing_graph):
    return Engine(boxing_graph, backend="numba")


@pytest.fixture(scope="module")
def queries(eng):
    """60 default-policy moments and balls at head, chest or hips that hit the standing body."""
    states = default_moments(eng, 90, seed=3)
    balls = make_balls(eng, states, seed=3)
    keep = [i for i, (s, b) in enumerate(zip(states, balls))
            if capsule_clearance(_static_clip(eng, s), b)[0] < 0][:60]
    return [states[i] for i in keep], [balls[i] for i in keep]


def test_entries_reach_every_calm_moment(boxing_graph):
    a = boxing_graph.arrays
    assert all(k in a for k in ENTRY_KEYS)
    calm = a["frame_calm"]
    has = a["entry_k"] >= 0
    assert has[calm].any(axis=1).mean() > 0.9
    assert not has[~calm].any()                       # never from inside an action
    th = boxing_graph.meta["entries"]["threshold"]
    assert np.all(a["entry_dist"][has] <= th + 1e-6)
    # every run-up chain ends with its dodge edge and holds only frames before the start
    ro, co = a["runup_offsets"], a["runup_chain_offsets"]
    for d, de in enumerate(a["entry_dodge_edge"]):
        assert a["edge_dodge"][de] >= 0
        for r in range(ro[d], ro[d + 1]):
            assert a["runup_chain_edge"][co[r + 1] - 1] == de
            assert a["runup_chain_edge"][co[r]] == a["runup_edge"][r]
            assert a["runup_k"][r] >= 1


def test_earliest_dodge_peak_is_within_reaction_time(eng):
    """From random moments of the default policy a dodge peak is reachable in < 0.4 s
    (median) and < 0.6 s (90th percentile); through the graph's nodes it was ~1.2 s."""
    t = np.array([earliest_reactive(eng, s) for s in default_moments(eng, 200, seed=9)])
    assert np.median(t) <= 0.40 and np.percentile(t, 90) <= 0.60, np.percentile(t, [50, 90])


def test_threatening_balls_are_avoided_without_a_hit(eng, queries):
    states, balls = queries
    assert len(states) >= 40
    avoided = dodged = 0
    for s, b in zip(states, balls):
        r = eng.dodge(s, b)
        if not r.found:
            continue
        d, _ = capsule_clearance(eng.synthesize(s, r), b)     # independent of the spheres
        assert d >= 0, (r, d)
        avoided += 1
        dodged += r.kind == "dodge"
        if r.kind == "dodge":
            assert r.Va < 1.0 and r.dodge_edge >= 0          # the ball goes where the body left
    assert avoided >= 0.6 * len(states), (avoided, len(states))
    assert dodged >= 2 / 3 * avoided


def test_default_finds_what_exhaustive_finds(eng, queries):
    states, balls = queries
    out = eng.dodge_batch(states, balls)
    ex = eng.dodge_batch(states, balls, exhaustive=True)
    assert out.found.sum() >= 0.9 * ex.found.sum()
    both = out.found & ex.found
    assert np.all(ex.V[both] <= out.V[both] + 1e-9)         # the optimum over a superset


def test_reactive_dodge_meets_the_attack_within_a_frame(eng, queries):
    """The synthesised motion is at the dodge's alignment pose at t_dodge, and t_dodge is
    the attack's alignment moment shifted by one of the configured shifts (± half a frame)."""
    g = eng.graph
    a = g.arrays
    pos = g.local_positions()
    shifts = np.asarray(eng.config.align_shifts)
    checked = 0
    for s, b in zip(*queries):
        r = eng.dodge(s, b)
        if not r.found or r.dodge_edge < 0:
            continue
        assert np.min(np.abs(r.t_dodge - r.t_align - shifts)) <= 0.5 / g.fps + 1e-6
        e = r.dodge_edge
        clip = eng.synthesize(s, r, fps=g.fps)
        f_al = int(round(a["edge_dodge_t"][e, 1] * g.fps))
        ref = pos[a["frame_offsets"][e] + min(f_al, g.edge_nframes[e] - 1)]
        sp = clip.positions()
        k = int(round(r.t_dodge * g.fps))
        rel = sp[k] - sp[k, :1]
        refr = ref - ref[:1]
        # same pose up to the heading: compare heights and radial distances from the root
        dr = np.abs(np.linalg.norm(rel[:, [0, 2]], axis=-1) - np.linalg.norm(refr[:, [0, 2]],
                                                                             axis=-1))
        assert dr.max() < 0.05 and np.abs(rel[:, 1] - refr[:, 1]).max() < 0.05
        checked += 1
        if checked >= 10:
            break
    assert checked >= 5


def test_entry_blends_show_no_pop(eng, queries, boxing_set):
    """The largest per-frame joint displacement of synthesised dodges stays within 1.5x
    the source clips' largest at the same rate."""
    src = 0.0
    for c in boxing_set.clips:
        src = max(src, motion_metrics(c, [])[0])
    worst = 0.0
    for s, b in list(zip(*queries))[:30]:
        r = eng.dodge(s, b)
        if r.found and r.dodge_edge >= 0:
            worst = max(worst, motion_metrics(eng.synthesize(s, r), [])[0])
    assert 0 < worst <= 1.5 * src, (worst, src)


def test_engine_adds_entries_to_an_old_graph(boxing_graph):
    g = boxing_graph
    saved = {k: g.arrays.pop(k) for k in ENTRY_KEYS}
    try:
        e = Engine(g, backend="numpy", warm_up=False)
        assert all(k in g.arrays for k in ENTRY_KEYS)
        assert np.array_equal(g.arrays["entry_k"], saved["entry_k"])
        assert e.blend_s > 0
    finally:
        g.arrays.update(saved)


def test_paper_search_stays_available(boxing_graph, queries):
    eng = Engine(boxing_graph, backend="numba", config=SearchConfig(entries=False))
    s, b = queries[0][0], queries[1][0]
    r = eng.dodge(s, b)
    assert r.source in ("grid", "full")


def test_entry_config_errors():
    with pytest.raises(ValueError, match="entry_threshold"):
        GraphConfig(entry_threshold=0)
    with pytest.raises(ValueError, match="entry_blend_s"):
        GraphConfig(entry_blend_s=0.5, entry_runup_s=0.3)
    with pytest.raises(ValueError, match="per_dodge"):
        SearchConfig(per_dodge=-1)


def test_attach_entries_follows_its_threshold(boxing_graph):
    g = boxing_graph
    saved = {k: g.arrays[k] for k in ENTRY_KEYS}
    meta = dict(g.meta["entries"])
    try:
        loose = attach_entries(g, GraphConfig(entry_threshold=0.3))
        tight = attach_entries(g, GraphConfig(entry_threshold=0.05))
        assert tight["mean_dodges_per_frame"] < loose["mean_dodges_per_frame"]
        assert np.all(g.arrays["entry_dist"][g.arrays["entry_k"] >= 0] <= 0.05 + 1e-6)
    finally:
        g.arrays.update(saved)
        g.meta["entries"] = meta


def test_two_thread_enumeration_gives_the_same_batch(eng, monkeypatch):
    """Large batches enumerate in two threads; the result is the one-call result."""
    import dodge.search.reactive_eval as RE
    from dodge.distributed import results_equal
    states = default_moments(eng, 300, seed=21)
    balls = make_balls(eng, states, seed=21)
    monkeypatch.setattr(RE, "PARALLEL_MIN", 10 ** 9)
    one = eng.dodge_batch(states, balls)
    monkeypatch.setattr(RE, "PARALLEL_MIN", 2)
    two = eng.dodge_batch(states, balls)
    assert results_equal(one, two)
