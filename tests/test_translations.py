"""Per-joint position channels flow through FK everywhere (issue 15).

A CMU clip is rewritten with 6 channels on every joint: the position
channels carry the true bone offsets and the OFFSET lines are halved, so any
stage that runs FK with the offsets instead of ``clip.translations`` puts
joints centimetres off.  The graph, its body spheres, walks, the player and
synthesis must give the same positions as the graph of the original file.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from dodge.attacks import Attack
from dodge.geometry.body import body_spheres
from dodge.motion.bvh import load_bvh, write_bvh
from dodge.motion.skeleton import Clip, Skeleton
from dodge.motionset import load_motion_set
from dodge.search.state import State

START, STOP = 0.0, 1e9   # seconds of box-1 kept (all of it)


def six_channel(clip: Clip) -> Clip:
    """``clip`` with XYZ position channels on every joint (values = offsets)
    and OFFSETs halved."""
    sk = clip.skeleton
    J = sk.n_joints
    six = Skeleton(sk.names, sk.parents, sk.offsets * 0.5, sk.end_sites, sk.rot_orders,
                   ("XYZ",) * J)
    tr = np.repeat(sk.offsets[None].astype(np.float64), clip.n_frames, axis=0)
    tr[:, 0] = clip.root_pos
    return Clip(clip.name, clip.fps, six, clip.root_pos, clip.rotations, tr)


@pytest.fixture(scope="module")
def pair(boxing, tmp_path_factory):
    """(original, rewritten) one-clip motion sets of the first seconds of box-1."""
    d = tmp_path_factory.mktemp("six")
    src = load_bvh(boxing / "box-1.bvh", scale=0.01)
    short = src.slice(int(START * src.fps), min(src.n_frames, int(STOP * src.fps)))
    write_bvh(short, d / "box-1.bvh", scale=0.01)
    (d / "six").mkdir()
    write_bvh(six_channel(short), d / "six" / "box-1.bvh", scale=0.01)
    doc = json.loads((boxing / "annotations.json").read_text())
    kept = {}
    for kind in ("dodges", "attacks"):
        kept[kind] = [dict(r, start=r["start"] - START, end=r["end"] - START)
                      for r in doc["clips"]["box-1"][kind]
                      if r["start"] >= START and r["end"] <= min(STOP, src.duration)]
    ann = d / "annotations.json"
    ann.write_text(json.dumps(dict(format=doc["format"], clips={"box-1": kept})))
    a = load_motion_set([d / "box-1.bvh"], annotations=ann, scale=0.01)
    b = load_motion_set([d / "six" / "box-1.bvh"], annotations=ann, scale=0.01)
    return a, b


def test_rewritten_file_has_translations_and_same_fk(pair):
    a, b = (s.clips[0] for s in pair)
    assert a.translations is None and b.translations is not None
    assert set(b.skeleton.pos_orders) == {"XYZ"}
    np.testing.assert_allclose(b.positions(), a.positions(), atol=2e-5)
    # FK with the offsets alone is far off: the test can fail
    wrong = b.replace(translations=None).positions()
    assert np.abs(wrong - a.positions()).max() > 0.05
    sa = body_spheres(a.skeleton, a.root_pos, a.rotations)
    sb = body_spheres(b.skeleton, b.root_pos, b.rotations, translations=b.translations)
    np.testing.assert_allclose(sb, sa, atol=2e-5)


@pytest.fixture(scope="module")
def graphs(pair):
    from dodge.graph.build import build_graph
    return tuple(build_graph(s) for s in pair)


def test_graph_frames_spheres_and_walks_match(graphs, tmp_path):
    ga, gb = graphs
    assert "frame_trans" not in ga.arrays and "frame_trans" in gb.arrays
    assert ga.n_edges == gb.n_edges and ga.summary()["dodges_kept"] == gb.summary()["dodges_kept"]
    np.testing.assert_array_equal(ga.arrays["edge_src"], gb.arrays["edge_src"])
    np.testing.assert_allclose(gb.local_positions(), ga.local_positions(), atol=5e-5)
    np.testing.assert_allclose(gb.arrays["sphere_frames"], ga.arrays["sphere_frames"], atol=5e-5)
    np.testing.assert_array_equal(gb.arrays["edge_flags"], ga.arrays["edge_flags"])
    np.testing.assert_array_equal(gb.arrays["mask_avoid"], ga.arrays["mask_avoid"])
    ids = ga.random_edges(3.0, seed=1)
    np.testing.assert_allclose(gb.walk(ids, (0.3, 0.1, 0.5)).positions(),
                               ga.walk(ids, (0.3, 0.1, 0.5)).positions(), atol=5e-5)
    # saved and loaded, the translations stay
    from dodge.graph.io import load_graph
    gb.save(tmp_path / "six.dodge")
    back = load_graph(tmp_path / "six.dodge")
    np.testing.assert_array_equal(back.arrays["frame_trans"], gb.arrays["frame_trans"])


def test_player_and_synthesis_match(graphs):
    from dodge import Engine
    from dodge.player import Player
    ea, eb = (Engine(g, backend="numpy") for g in graphs)
    pa, pb = Player(ea, seed=3), Player(eb, seed=3)
    for _ in range(40):
        pa.step(1 / 30)
        pb.step(1 / 30)
        assert pa.state.edge == pb.state.edge
        np.testing.assert_allclose(pb.pose(), pa.pose(), atol=5e-5)
    g = graphs[0]
    a = g.arrays
    found = 0
    for e in g.dodge_edges():
        into = np.nonzero(a["edge_dst"] == a["edge_src"][e])[0]
        st = State(int(into[0]), 0.0, (0.0, 0.0, 0.0))
        t_hit = float(g.edge_duration[st.edge] + a["edge_dodge_t"][e, 1])
        for target in ([0.0, 1.5, 0.0], [0.0, 1.6, 0.1]):   # at the head, from the side
            ball = Attack.ball(np.add(target, [3.0, 0.0, 0.0]), target, speed=3.0 / t_hit,
                               t0=0.0, fps=240)
            ra, rb = ea.dodge(st, ball), eb.dodge(st, ball)
            assert (ra.found, ra.reason) == (rb.found, rb.reason)
            if ra.found:
                found += 1
                assert ra.path.tolist() == rb.path.tolist()
                np.testing.assert_allclose(eb.synthesize(st, rb).positions(),
                                           ea.synthesize(st, ra).positions(), atol=5e-5)
    assert found, "no dodge found: the synthesis comparison did not run"
