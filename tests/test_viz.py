"""Tests of dodge.viz: the numbers behind each picture, and that the pictures draw headless.

The region pictures are checked against the engine itself: the slab images
of a chosen dodge must reproduce the engine's Va exactly and show no
attack pixel on the body-always region; the grid's nearest touched cell
must hold exactly the engine's grid candidates.  The plain figures are
checked on hand-made inputs (bar lengths, line end points, bin counts).
"""
from __future__ import annotations

import subprocess
import sys
import textwrap

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import dodge.viz as V
from dodge import transform2d as T2
from dodge.attacks import Attack
from dodge.search.state import State


# --------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def small_graph():
    """A small synthetic graph (2 clips of 25 s at 30 fps) with grids: builds in ~2 s."""
    from dodge.datasets import synthetic_boxer
    from dodge.datasets.synthetic import SyntheticConfig
    from dodge.graph.build import build_graph
    from dodge.search.grid import build_grids
    ms = synthetic_boxer(seed=0, fps=30, config=SyntheticConfig(n_clips=2, clip_seconds=25))
    g = build_graph(ms)
    build_grids(g)
    return ms, g


@pytest.fixture(scope="module")
def queries(small_graph):
    from dodge.demo import random_queries
    _, g = small_graph
    return random_queries(g, 80, seed=3, distance=(5, 8), speed=(4, 7), radius=0.06)


@pytest.fixture(scope="module")
def engine(small_graph):
    from dodge.search.engine import Engine
    return Engine(small_graph[1], backend="numba")


def _dodges(engine, queries, limit=None):
    states, balls = queries
    out = []
    for st, b in zip(states, balls):
        r = engine.dodge(st, b)
        if r.found and r.kind == "dodge":
            out.append((st, b, r))
            if limit and len(out) >= limit:
                break
    assert out, "the small synthetic graph dodged none of the seeded balls"
    return out


# --------------------------------------------------------------------------- slab masks
@pytest.mark.parametrize("prune", ["window", "whole"])
def test_candidate_masks_reproduce_engine_counts(small_graph, queries, prune):
    from dodge.search.config import SearchConfig
    from dodge.search.engine import Engine
    # (reactive candidates are pruned only when asked: prune_entries)
    eng = Engine(small_graph[1], backend="numba",
                 config=SearchConfig(prune=prune, prune_entries=True))
    found = _dodges(eng, queries, limit=6)
    for st, b, r in found:
        m = V.candidate_masks(eng, st, b, r)
        assert m.edge == r.dodge_edge
        assert not m.pruned, "a chosen dodge shows an attack pixel on its body-always region"
        assert m.Va == pytest.approx(r.Va, abs=1e-12)
        c = m.counts()
        assert c["avoid"].sum() <= c["attack"].sum()
        if prune == "whole":
            assert m.n_spheres == len(b)
            assert np.isinf(m.window).all()
        else:
            assert m.n_spheres <= len(b)
            assert m.window[0] < m.window[1]


def test_candidate_masks_of_a_batch_row(engine, queries):
    states, balls = queries
    out = engine.dodge_batch(states[:40], balls[:40])
    rows = np.nonzero(out.found & (out.dodge_edge >= 0))[0]
    assert rows.size
    i = int(rows[0])
    m = V.candidate_masks(engine, states[i], balls[i], engine.result(out, i))
    assert m.Va == pytest.approx(float(out.Va[i]), abs=1e-12)


def test_candidate_masks_refuses_results_without_dodge(engine, queries):
    from dodge.search.result import DodgeResult
    with pytest.raises(ValueError, match="holds no dodge"):
        V.candidate_masks(engine, queries[0][0], queries[1][0], DodgeResult(False, reason="x"))


def test_dodge_masks_hand_made_sphere(small_graph):
    _, g = small_graph
    e = int(g.dodge_edges()[0])
    cfg = g.mask_config()
    # one sphere in slab 0 (y = 0.15 m, r = 0.05 m), centred on no pixel boundary
    att = np.array([[0.503, 0.15, 0.497, 0.05, 0.4]], np.float32)
    m = V.dodge_masks(g, e, att, backend="numpy")
    assert m.attack.shape == (cfg.n_slabs, cfg.res, cfg.res)
    assert m.attack[1:].sum() == 0
    iz, ix = np.nonzero(m.attack[0])
    x = (ix + 0.5 - cfg.res / 2) * cfg.pixel
    z = (iz + 0.5 - cfg.res / 2) * cfg.pixel
    assert np.all(np.hypot(x - 0.503, z - 0.497) <= 0.05 + 1e-6)
    # every pixel centre inside the cross-section is set (none missed)
    xc = (np.arange(cfg.res) + 0.5 - cfg.res / 2) * cfg.pixel
    inside = np.hypot(xc[None, :] - 0.503, xc[:, None] - 0.497) < 0.05 - 1e-6
    assert np.all(m.attack[0][inside])
    # the body and avoid images are the graph's saved bitsets
    from dodge.geometry.masks import unpack_bits
    row = int(g.arrays["edge_mask"][e])
    assert np.array_equal(m.body, unpack_bits(g.arrays["mask_body"][row], cfg.res))
    # outside the time window nothing is drawn; a placement moves the sphere
    assert V.dodge_masks(g, e, att, window=(0.5, 1.0)).attack.sum() == 0
    moved = V.dodge_masks(g, e, att, placement=np.array([1, 0, -0.2, 0.1], np.float32))
    iz2, ix2 = np.nonzero(moved.attack[0])
    assert ix2.mean() == pytest.approx(ix.mean() - 10, abs=0.01)
    assert iz2.mean() == pytest.approx(iz.mean() + 5, abs=0.01)
    # the numba back end draws the same bits
    assert np.array_equal(V.dodge_masks(g, e, att, backend="numba").attack, m.attack)


def test_dodge_masks_errors(small_graph):
    _, g = small_graph
    plain = int(np.nonzero(g.arrays["edge_mask"] < 0)[0][0])
    with pytest.raises(ValueError, match="holds no dodge"):
        V.dodge_masks(g, plain)
    with pytest.raises(ValueError, match="not an edge"):
        V.dodge_masks(g, g.n_edges)
    e = int(g.dodge_edges()[0])
    with pytest.raises(ValueError, match="window"):
        V.dodge_masks(g, e, window=(1.0, 0.0))
    with pytest.raises(ValueError, match="placement"):
        V.dodge_masks(g, e, placement=[1, 0, 0])
    with pytest.raises(ValueError, match=r"attack\[0\]\.r"):
        V.dodge_masks(g, e, np.array([[0, 1, 0, -0.1, 0]], np.float32))


def test_slab_mask_figure(engine, queries):
    st, b, r = _dodges(engine, queries, limit=1)[0]
    m = V.candidate_masks(engine, st, b, r)
    fig = V.slab_mask_figure(m)
    images = [ax for ax in fig.axes if ax.get_images()]
    assert len(images) == m.config.n_slabs
    c = m.counts()
    for s, ax in enumerate(images):
        assert f"attack {c['attack'][s]} px: {c['avoid'][s]} on avoid" in ax.get_title()
        rgb = ax.get_images()[0].get_array()
        assert rgb.shape == (m.config.res, m.config.res, 3)
        # green pixels (attack ∩ avoid) are exactly the overlap bits of that slab
        green = np.all(np.isclose(rgb, V._figure.COLOURS["good"]), axis=-1)
        assert np.array_equal(green, m.attack[s] & m.avoid[s])
    fig2 = V.slab_mask_figure(m, slabs=[3, 4], crop=False)
    assert len([ax for ax in fig2.axes if ax.get_images()]) == 2
    with pytest.raises(ValueError, match="slabs"):
        V.slab_mask_figure(m, slabs=[m.config.n_slabs])
    import io
    fig.savefig(io.BytesIO(), format="png", dpi=50)


# --------------------------------------------------------------------------- grid
def test_grid_cell_counts_and_nearest_cell(small_graph, engine, queries):
    from dodge.search.grid import grid_candidates
    _, g = small_graph
    a = g.arrays
    states, balls = queries
    checked = 0
    for st, b in zip(states[:30], balls[:30]):
        q = engine.prepare(st, b)
        node = q["node"]
        cells, cen, counts = V.grid_cell_counts(g, node)
        lo, hi = a["grid_node_offsets"][node], a["grid_node_offsets"][node + 1]
        assert counts.sum() == a["grid_cell_offsets"][hi] - a["grid_cell_offsets"][lo]
        assert np.all(np.abs(cen[:, [0, 2]]) < engine.config.grid.half_extent)
        ids = grid_candidates(a, node, q["att"], engine.config.grid)
        tc, dist = V.grid_touched_cells(g, node, q["att"])
        assert np.all(np.diff(dist) >= -1e-9)
        if not ids.size:
            assert tc.size == 0
            continue
        # the engine's candidates are the paths of a nearest touched cell
        near = tc[np.isclose(dist, dist[0], atol=1e-9)]
        co = a["grid_cell_offsets"]
        lists = [sorted(a["grid_cell_paths"][co[lo + j]:co[lo + j + 1]].tolist())
                 for j in np.searchsorted(cells, near)]
        assert sorted(ids.tolist()) in lists
        checked += 1
    assert checked >= 3


def test_grid_cells_figure(small_graph, engine, queries):
    _, g = small_graph
    q = engine.prepare(queries[0][0], queries[1][0])
    fig = V.grid_cells_figure(g, q["node"], q["att"])
    top, side = fig.axes[0], fig.axes[1]
    img = np.ma.filled(top.get_images()[0].get_array(), 0)
    _, _, counts = V.grid_cell_counts(g, q["node"])
    assert img.max() == counts.max()
    assert "non-empty cells" in fig.get_suptitle()
    assert len(top.patches) > len(side.patches) - 1 > 0     # body circles, attack, cells
    with pytest.raises(ValueError, match="not a node"):
        V.grid_cell_counts(g, g.n_nodes)

    from types import SimpleNamespace
    with pytest.raises(ValueError, match="no grids"):
        V.grid_cell_counts(SimpleNamespace(arrays={}, meta={}), 0)


# --------------------------------------------------------------------------- funnel
def test_funnel_counts_fills_stages_after_an_empty_one():
    d = V.funnel_counts([{"candidates": 5, "after_timing": 3, "after_pruning": 0},
                         {"candidates": 2, "after_timing": 2, "after_pruning": 2,
                          "evaluated": 2, "safe": 1}, {}])
    assert list(d) == ["candidates", "after_timing", "after_pruning", "evaluated", "safe"]
    assert d["candidates"].tolist() == [5, 2, 0]
    assert d["evaluated"].tolist() == [0, 2, 0]
    assert d["safe"].tolist() == [0, 1, 0]
    cols = V.funnel_counts({"candidates": np.array([4, 6]), "safe": np.array([1, 0])})
    assert cols["candidates"].tolist() == [4, 6] and cols["safe"].tolist() == [1, 0]
    with pytest.raises(TypeError, match=r"counts\[1\]"):
        V.funnel_counts([{"candidates": 1}, 7])
    with pytest.raises(ValueError, match="differ in length"):
        V.funnel_counts({"candidates": np.array([1, 2]), "safe": np.array([1])})


def test_stage_funnel_bars_are_stage_means(engine, queries):
    states, balls = queries
    rs = [engine.dodge(s, b) for s, b in zip(states[:20], balls[:20])]
    fig = V.stage_funnel(rs)
    ax = fig.axes[0]
    widths = [p.get_width() for p in ax.patches]
    d = V.funnel_counts(rs)
    assert widths == pytest.approx([d[k].mean() for k in d])
    labels = [t.get_text() for t in ax.get_yticklabels()]
    top = labels[int(np.argmax(ax.get_yticks()))]
    assert top == dict(V.FUNNEL_STAGES)["candidates"]          # top bar = first stage
    # a batch result gives the same per-stage numbers as the single queries
    out = engine.dodge_batch(states[:20], balls[:20])
    db = V.funnel_counts(out)
    for k in db:
        assert db[k].tolist() == d[k].tolist()
    assert V.stage_funnel(rs[0]).axes[0].patches


# --------------------------------------------------------------------------- coverage
def test_coverage_table_by_hand():
    az = np.radians([-170, -10, 10, 100, 100, 190.0])   # 190 deg wraps to -170
    h = np.array([1.0, 1.0, 1.6, 1.6, 1.6, 1.0])
    dodged = np.array([True, False, True, True, False, True])
    vd = np.array([0.10, 9.0, 0.30, 0.05, 9.0, 0.20])
    t = V.coverage_table(az, h, dodged, vd, az_bins=4, height_bins=np.array([0.9, 1.3, 1.7]))
    # bins: azimuth [-180,-90) [-90,0) [0,90) [90,180); heights [0.9,1.3) [1.3,1.7)
    assert t["n"].tolist() == [[2, 1, 0, 0], [0, 0, 1, 2]]
    assert t["dodged"].tolist() == [[2, 0, 0, 0], [0, 0, 1, 1]]
    assert t["share"][0, 0] == 1.0 and t["share"][0, 1] == 0.0 and t["share"][1, 3] == 0.5
    assert np.isnan(t["share"][0, 2])
    assert t["mean_vd"][0, 0] == pytest.approx(0.15)        # -170 and 190 = -170 (wrapped)
    assert t["mean_vd"][1, 3] == pytest.approx(0.05)        # the undodged 9.0 is left out
    assert np.isnan(t["mean_vd"][0, 1])
    fig = V.coverage_heatmap(**t)
    meshes = [c for ax in fig.axes for c in ax.collections]
    assert len(meshes) >= 2
    with pytest.raises(ValueError, match="height has 2 values"):
        V.coverage_table(az, h[:2], dodged)
    with pytest.raises(ValueError, match="not finite"):
        V.coverage_table([np.nan], [1.0], [True])
    with pytest.raises(ValueError, match="shape"):
        V.coverage_heatmap(t["share"][:, :2], t["mean_vd"], t["az_edges"], t["height_edges"])


def test_attack_geometry_in_character_frame(small_graph):
    _, g = small_graph
    st = State(5, 0.1, (1.0, -2.0, 0.7))
    char = V.character_frame(g, st)
    for az_deg, hgt in ((0.0, 1.5), (90.0, 1.2), (-135.0, 0.9)):
        a = np.radians(az_deg)
        origin = T2.apply_points(char, np.array([4 * np.sin(a), hgt, 4 * np.cos(a)]))
        target = T2.apply_points(char, np.array([0.0, hgt, 0.0]))
        ball = Attack.ball(origin, target, speed=5.0, radius=0.05)
        az, h = V.attack_geometry(g, [st], [ball])
        assert np.degrees(az[0]) == pytest.approx(az_deg, abs=1e-4)   # float32 spheres
        assert h[0] == pytest.approx(hgt, abs=1e-5)
    with pytest.raises(ValueError, match="1 states but 2 attacks"):
        V.attack_geometry(g, [st], [ball, ball])


# --------------------------------------------------------------------------- motion
def test_project_view():
    p = np.array([[1.0, 2.0, 3.0]])
    assert V.project_view(p, "front").tolist() == [[1.0, 2.0]]
    assert V.project_view(p, "side") == pytest.approx(np.array([[3.0, 2.0]]))
    assert V.project_view(p, "top").tolist() == [[1.0, 3.0]]
    assert V.project_view(p, np.pi) == pytest.approx(np.array([[-1.0, 2.0]]))
    with pytest.raises(ValueError, match="view"):
        V.project_view(p, "back")


def test_stick_figures_draw_the_skeleton(small_graph):
    ms, _ = small_graph
    clip = ms.clips[0]
    frames = [0, 30, -1]
    pos = clip.positions()
    r30 = pos[30, 0]
    att = np.array([[r30[0], 1.5, r30[2] + 0.3, 0.1, 1.0],      # frame 30, 0.3 m ahead: drawn
                    [r30[0], 1.5, r30[2] + 3.0, 0.1, 1.0],      # 3 m ahead: only noted
                    [r30[0], 1.5, r30[2], 0.1, 2.0]])           # t = 2.0 s: no panel
    fig = V.stick_figures(clip, frames, view="front", highlight=("Head",), face=False,
                          centre=False, attack=att)
    assert len(fig.axes) == 3
    sk = clip.skeleton
    for ax, f in zip(fig.axes, [0, 30, clip.n_frames - 1]):
        bones = ax.lines[:sk.n_joints - 1]
        for j, ln in zip(range(1, sk.n_joints), bones):
            xs, ys = ln.get_data()
            pj = sk.parents[j]
            assert xs == pytest.approx([pos[f, pj, 0], pos[f, j, 0]], abs=1e-6)
            assert ys == pytest.approx([pos[f, pj, 1], pos[f, j, 1]], abs=1e-6)
        head = bones[sk.index("Head") - 1]
        assert head.get_color() == V._figure.COLOURS["highlight"]
    assert len(fig.axes[1].patches) == 1      # the near sphere at t = 1.0 s = frame 30
    assert fig.axes[1].patches[0].center == pytest.approx((r30[0], 1.5))
    assert "3.0 m" in fig.axes[1].texts[0].get_text()
    assert len(fig.axes[0].patches) == 0 and not fig.axes[0].texts
    # facing: in the root's own frame the first figure's root sits at u = 0
    fig2 = V.stick_figures(clip, [100], face=True, centre=False)
    xs, _ = fig2.axes[0].lines[0].get_data()
    assert xs[0] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ValueError, match=r"frames\[1\]"):
        V.stick_figures(clip, [0, clip.n_frames])
    with pytest.raises(ValueError, match="highlight"):
        V.stick_figures(clip, [0], highlight=("Tail",))


def test_annotation_timeline(small_graph):
    ms, _ = small_graph
    fig = V.annotation_timeline(ms)
    ax = fig.axes[0]
    n_bars = sum(len(c.get_paths()) for c in ax.collections)
    assert n_bars == len(ms.annotations)
    order = np.argsort(-np.asarray(ax.get_yticks()))                  # top row first
    labels = [t.get_text() for t in ax.get_yticklabels()]
    assert [labels[i] for i in order] == list(ms.names)
    one = V.annotation_timeline(ms.annotations, clips=[ms.names[0]])
    assert sum(len(c.get_paths()) for c in one.axes[0].collections) == \
        len(ms.annotations.for_clip(ms.names[0]))
    with pytest.raises(ValueError, match="no clip"):
        V.annotation_timeline(ms, clips=["nope"])
    with pytest.raises(TypeError):
        V.annotation_timeline(42)


def test_notebook_animation_is_offline(small_graph, tmp_path):
    ms, _ = small_graph
    clip = ms.clips[0].slice(0, 20)
    anim = V.notebook_animation(clip, np.array([[0, 1.5, 1, 0.1, 0.1]]), caption="c & d")
    html = anim._repr_html_()
    assert html.startswith("<iframe srcdoc=")
    assert "&lt;canvas" in html and "<canvas" not in html       # escaped into the attribute
    assert "src=" not in anim.html and "http" not in anim.html  # nothing fetched
    p = anim.save(tmp_path / "a.html")
    assert p.read_text(encoding="utf-8") == anim.html


def test_viz_never_imports_pyplot():
    code = textwrap.dedent("""
        import sys, numpy as np
        import dodge.viz as V
        V.stage_funnel({"candidates": 3, "after_timing": 1})
        t = V.coverage_table([0.0], [1.0], [True], [0.1], az_bins=2, height_bins=1)
        V.coverage_heatmap(**t)
        assert "matplotlib.pyplot" not in sys.modules, "dodge.viz imported pyplot"
        print("ok")
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=False)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok"

