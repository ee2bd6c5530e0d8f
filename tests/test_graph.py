"""Motion graph tests (DESIGN.md §4 "Motion graph", "Speed flags"; issue 3).

Real-data tests build the default graph of box-1 + box-2 (mirrored) once
per session (``boxing_graph`` in conftest).
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge import transform2d as T2
from dodge.errors import GraphFileError
from dodge.graph.build import build_graph
from dodge.graph.config import GraphConfig
from dodge.graph.io import load_graph
from dodge.graph.prune import components
from dodge.graph.speed import FAST, SLOW, SLOWDOWN_OK, SPEEDUP_OK, STATIC, speed_flags


def test_summary_keeps_dodges_and_attacks(boxing_graph):
    s = boxing_graph.summary()
    for k in ("frames", "transitions", "nodes", "edges", "dodges_kept", "dodges_lost",
              "attacks_kept", "attacks_lost"):
        assert k in s
    assert s["frames"] == 2 * (2795 + 2709)
    assert s["dodges_kept"] >= 10
    assert s["attacks_kept"] > 0
    assert s["dodges_kept"] + s["dodges_lost"] == 44
    for a in boxing_graph.lost_actions():
        assert a["reason"]


def test_graph_is_strongly_connected(boxing_graph):
    a = boxing_graph.arrays
    n, lab = components(boxing_graph.n_nodes, a["edge_src"], a["edge_dst"])
    assert n == 1
    # CSR of out-edges is consistent
    for v in range(0, boxing_graph.n_nodes, 97):
        assert np.all(a["edge_src"][boxing_graph.out_edges_of(v)] == v)


def test_actions_lie_whole_in_one_clip_edge(boxing_graph):
    g = boxing_graph
    a = g.arrays
    fps = g.fps
    for e in g.dodge_edges():
        act = g.actions[a["edge_dodge"][e]]
        assert a["edge_kind"][e] == 0
        t0, t1 = a["edge_dodge_t"][e]
        assert 0 <= t0 < t1 <= g.edge_duration[e] + 1e-6
        assert act["kind"] == "dodge" and act["kept"]
        start = a["edge_frame0"][e] / fps
        assert abs(start + t0 - act["start"]) < 1e-4


def test_no_transition_inside_an_action(boxing_graph):
    g = boxing_graph
    a = g.arrays
    K = g.meta["window_frames"]
    tr = np.nonzero(a["edge_kind"] == 1)[0]
    assert tr.size > 0
    for act in g.actions:
        c = g.clip_names.index(act["clip"])
        lo, hi = act["first"], act["last"]
        leave = tr[a["edge_clip"][tr] == c]
        f = a["edge_frame0"][leave]
        assert not np.any((f + K - 1 >= lo) & (f <= hi)), act
        land = tr[a["edge_clip_to"][tr] == c]
        f = a["edge_frame_to"][land]
        assert not np.any((f + K - 1 >= lo) & (f <= hi)), act


def test_edges_start_at_their_local_origin(boxing_graph):
    g = boxing_graph
    a = g.arrays
    o = a["frame_offsets"][:-1]
    root = a["frame_root"][o]
    assert np.abs(root[:, [0, 2]]).max() < 1e-4
    from dodge.motion import quat as Q
    yaw = Q.yaw_of(a["frame_rot"][o, 0])
    assert np.abs(T2.wrap_angle(yaw)).max() < 1e-4


def _cycle(g, start_node=0, max_len=60):
    """A closed path of edges from ``start_node`` back to it (BFS)."""
    a = g.arrays
    prev = {start_node: None}
    frontier = [start_node]
    for _ in range(max_len):
        nxt = []
        for v in frontier:
            for e in g.out_edges_of(v):
                w = int(a["edge_dst"][e])
                if w == start_node:
                    path = [int(e)]
                    u = v
                    while prev[u] is not None:
                        pe = prev[u]
                        path.append(pe)
                        u = int(a["edge_src"][pe])
                    return path[::-1]
                if w not in prev:
                    prev[w] = int(e)
                    nxt.append(w)
        frontier = nxt
    raise AssertionError("no cycle found")


def test_closed_cycle_comes_back_to_the_composed_transform(boxing_graph):
    g = boxing_graph
    cyc = _cycle(g, int(g.arrays["edge_src"][0]))
    tr = g.path_transforms(cyc + cyc, (0.3, -0.2, 0.4))
    lap = T2.compose(T2.invert(tr[0]), tr[len(cyc)])
    assert np.allclose(T2.compose(tr[len(cyc)], lap), tr[-1], atol=1e-5)
    clip = g.walk(cyc + cyc, (0.3, -0.2, 0.4))
    n = clip.n_frames // 2
    pos = clip.positions()
    moved = T2.apply_points(lap, pos[:n] - np.array([0, 0, 0]))
    # the second lap is the first moved by the lap transform (in the world frame)
    first_local = T2.apply_points(T2.invert(tr[0]), pos[:n])
    second_local = T2.apply_points(T2.invert(tr[len(cyc)]), pos[n:])
    assert np.abs(first_local - second_local).max() < 1e-4
    assert moved.shape == pos[:n].shape


def test_random_walk_has_no_pops(boxing_graph, boxing_set):
    g = boxing_graph
    ids = g.random_edges(60.0, seed=3)
    clip = g.walk(ids)
    pos = clip.positions()
    jump = np.linalg.norm(np.diff(pos, axis=0), axis=-1).max(axis=1)  # (F-1,) metres
    bounds = np.cumsum(g.edge_nframes[ids])[:-1] - 1        # frame before each boundary
    at_bound = jump[bounds]
    src = max(np.linalg.norm(np.diff(c.positions(), axis=0), axis=-1).max()
              for c in boxing_set.clips)
    print(f"boundary jumps: median {np.median(at_bound) * 100:.2f} cm, p95 "
          f"{np.percentile(at_bound, 95) * 100:.2f} cm, max {at_bound.max() * 100:.2f} cm; "
          f"largest source frame-to-frame jump {src * 100:.2f} cm")
    assert clip.duration >= 59.0
    assert at_bound.max() <= 2 * src


def test_walk_rejects_disconnected_paths(boxing_graph):
    g = boxing_graph
    a = g.arrays
    e0 = 0
    bad = int(np.nonzero(a["edge_src"] != a["edge_dst"][e0])[0][0])
    with pytest.raises(ValueError, match="ends at node"):
        g.walk([e0, bad])
    with pytest.raises(ValueError, match="is not an edge"):
        g.walk([g.n_edges])


def test_speed_flags_rules():
    cfg = GraphConfig()
    fps = 60.0
    t = np.arange(60) / fps
    still = np.zeros((60, 1, 3), np.float32)
    slow = still.copy()
    slow[:, 0, 0] = 0.1 * t          # 10 cm/s: 2.5 cm per 0.25 s window
    fast = still.copy()
    fast[:, 0, 0] = 1.5 * t          # 1.5 m/s: 37 cm per window
    eff = np.concatenate([still, slow, fast])
    off = np.array([0, 60, 120, 180], np.int32)
    f = speed_flags(eff, off, fps, cfg)
    assert f[0] & STATIC and f[0] & SPEEDUP_OK and f[0] & SLOWDOWN_OK
    assert f[1] & SLOW and not f[1] & STATIC and f[1] & SPEEDUP_OK and not f[1] & SLOWDOWN_OK
    assert f[2] & FAST and f[2] & SLOWDOWN_OK and not f[2] & SPEEDUP_OK


def test_save_load_round_trip(boxing_graph, tmp_path):
    p = tmp_path / "g.dodge"
    boxing_graph.save(p)
    g2 = load_graph(p)
    assert set(g2.arrays) == set(boxing_graph.arrays)
    for k, v in boxing_graph.arrays.items():
        assert np.array_equal(v, g2.arrays[k], equal_nan=v.dtype.kind == "f"), k
    assert g2.summary() == boxing_graph.summary()
    assert g2.skeleton.names == boxing_graph.skeleton.names


def test_corrupt_graph_files(boxing_graph, tmp_path):
    p = tmp_path / "g.dodge"
    boxing_graph.save(p)
    data = p.read_bytes()
    (tmp_path / "trunc.dodge").write_bytes(data[: len(data) // 2])
    with pytest.raises(GraphFileError, match="trunc.dodge"):
        load_graph(tmp_path / "trunc.dodge")
    flipped = bytearray(data)
    flipped[len(data) // 3] ^= 0x10
    (tmp_path / "flip.dodge").write_bytes(bytes(flipped))
    with pytest.raises(GraphFileError):
        load_graph(tmp_path / "flip.dodge")
    (tmp_path / "junk.dodge").write_bytes(b"not a graph at all")
    with pytest.raises(GraphFileError, match="not a dodge graph"):
        load_graph(tmp_path / "junk.dodge")
    with pytest.raises(GraphFileError, match="no such"):
        load_graph(tmp_path / "missing.dodge")


def test_wrong_version_is_refused(boxing_graph, tmp_path, monkeypatch):
    from dodge.graph import io
    p = tmp_path / "v.dodge"
    monkeypatch.setattr(io, "VERSION", 999)
    boxing_graph.save(p)
    monkeypatch.undo()
    with pytest.raises(GraphFileError, match="version 999"):
        load_graph(p)


def test_prune_modes_on_synthetic(synthetic_set):
    g_l = build_graph(synthetic_set, GraphConfig(prune="largest"))
    g_d = build_graph(synthetic_set, GraphConfig(prune="most_dodges"))
    g_n = build_graph(synthetic_set, GraphConfig(prune="none"))
    assert g_d.summary()["dodges_kept"] >= g_l.summary()["dodges_kept"]
    assert g_n.summary()["edges"] >= g_l.summary()["edges"]
    assert g_n.summary()["dodges_lost"] == 0


def test_build_rejects_mixed_skeletons(boxing):
    from dodge.motionset import load_motion_set
    ms = load_motion_set([boxing / "box-1.bvh", boxing / "box-3.bvh"], scale=0.01)
    with pytest.raises(ValueError, match="retarget_to"):
        build_graph(ms)


def test_no_cycle_is_a_clear_error(synthetic_set):
    from dodge.motionset import MotionSet
    one = MotionSet.from_clips([synthetic_set.clips[0].slice(0, 200)])
    with pytest.raises(ValueError, match="no strongly connected component"):
        build_graph(one, GraphConfig(threshold=1e-4))


def test_other_real_data_builds_and_dodges(mocap):
    """CMU 76_03 + 77_09 (31 joints, CMU units, 120 fps) on one skeleton at 60 fps."""
    from dodge.motionset import load_motion_set
    from dodge.search.engine import Engine
    from dodge.search.grid import build_grids
    from dodge.demo import random_queries
    ms = load_motion_set([mocap / "cmu-76-avoid" / "76_03.bvh",
                          mocap / "cmu-77-duck" / "77_09.bvh"],
                         annotations=[mocap / "cmu-76-avoid" / "annotations.json",
                                      mocap / "cmu-77-duck" / "annotations.json"],
                         scale=0.05644, fps=60, mirror=True, retarget_to="first")
    g = build_graph(ms)
    assert g.summary()["dodges_kept"] >= 4
    build_grids(g)
    eng = Engine(g, backend="numba")
    states, balls = random_queries(g, 100, 1, distance=(5, 8), speed=(4, 7), radius=0.06)
    out = eng.dodge_batch(states, balls)
    assert (out.kind == 1).sum() >= 5


def test_speed_flags_do_not_depend_on_the_split(synthetic_set):
    """Issue 11: flags are measured on fixed windows of the source clip, so splitting
    the clip edges differently gives every source frame the same flags."""
    def by_source(g):
        a = g.arrays
        fo = a["frame_offsets"]
        out = {}
        for e in np.nonzero(a["edge_kind"] == 0)[0]:
            for i in range(fo[e + 1] - fo[e]):
                out[(int(a["edge_clip"][e]), int(a["edge_frame0"][e]) + i)] = \
                    int(a["frame_flags"][fo[e] + i])
        return out
    g1 = build_graph(synthetic_set, GraphConfig(max_edge_s=0.5, prune="none", entries=False))
    g2 = build_graph(synthetic_set, GraphConfig(max_edge_s=0.2, prune="none", entries=False))
    assert g2.n_edges > g1.n_edges
    f1, f2 = by_source(g1), by_source(g2)
    common = set(f1) & set(f2)
    assert len(common) > 0.9 * len(f1)
    assert all(f1[k] == f2[k] for k in common)
    # and both speed-up and slow-down are possible somewhere in long edges too
    a = g1.arrays
    long_ = np.nonzero(g1.edge_duration >= 0.25)[0]
    assert np.any(a["edge_flags"][long_] & SPEEDUP_OK) or np.any(a["frame_flags"] & SPEEDUP_OK)
