"""Dodge search tests (DESIGN.md §4 "Grid" … "Synthesis"; issue 5).

The quality tests run on the real boxing graph (``boxing_graph``) with a
seeded set of 200 balls aimed at the upper body of a character idling in
the graph.  The hit check below is written here, independently of the
engine: capsules along the bones of the synthesised motion (radii from its
own table) and the ball at its own times.
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge.attacks import Attack
from dodge.demo import random_queries
from dodge.search.config import SearchConfig
from dodge.search.engine import Engine
from dodge.search.state import State

# --------------------------------------------------------------- independent hit test
_CAPSULE_RADII = [("head", 0.10), ("neck", 0.05), ("hand", 0.045), ("forearm", 0.045),
                  ("arm", 0.055), ("shoulder", 0.05), ("upleg", 0.075), ("toe", 0.045),
                  ("foot", 0.045), ("leg", 0.055)]


def _radius(name):
    n = name.lower()
    for key, r in _CAPSULE_RADII:
        if key in n:
            return r
    return 0.13  # hips, spine: the trunk


def capsule_hit_distance(clip, att):
    """min over balls of (distance to the nearest bone capsule); <0 means a hit."""
    sk = clip.skeleton
    pos = clip.positions().astype(np.float64)
    f = np.clip(att[:, 4] * clip.fps, 0, clip.n_frames - 1)
    i0 = np.floor(f).astype(int)
    i1 = np.minimum(i0 + 1, clip.n_frames - 1)
    w = (f - i0)[:, None, None]
    P = (1 - w) * pos[i0] + w * pos[i1]                      # (K, J, 3)
    best = np.inf
    for j in range(1, sk.n_joints):
        p = sk.parents[j]
        a, b = P[:, p], P[:, j]
        ab = b - a
        t = np.clip(np.sum((att[:, :3] - a) * ab, -1) / np.maximum(np.sum(ab * ab, -1), 1e-12),
                    0, 1)
        d = np.linalg.norm(att[:, :3] - (a + t[:, None] * ab), axis=-1) - _radius(sk.names[p])
        best = min(best, float(np.min(d - att[:, 3])))
    h = sk.index("Head")
    up = P[:, h] - P[:, sk.parents[h]]
    up /= np.linalg.norm(up, axis=-1, keepdims=True)
    centre = P[:, h] + 0.1 * up
    best = min(best, float(np.min(np.linalg.norm(att[:, :3] - centre, axis=-1) - 0.1 - att[:, 3])))
    return best


# --------------------------------------------------------------- attacks

def test_ball_passes_through_its_target_on_time():
    b = Attack.ball([0, 1.5, 4], [0, 1.5, 0], speed=8.0, fps=120)
    k = np.argmin(np.linalg.norm(b.spheres[:, :3] - [0, 1.5, 0], axis=1))
    assert abs(b.spheres[k, 4] - 0.5) <= 1 / 120 + 1e-6
    g = Attack.ball([0, 1.5, 4], [0, 1.5, 0], speed=8.0, fps=120, gravity=True)
    k = np.argmin(np.abs(g.spheres[:, 4] - 0.5))
    assert np.linalg.norm(g.spheres[k, :3] - [0, 1.5, 0]) < 0.02
    assert g.spheres[k // 2, 1] > 1.5  # an arc above the line


@pytest.mark.parametrize("bad, msg", [
    (np.zeros((0, 5)), "no spheres"),
    (np.zeros((3, 4)), "shape"),
    ([[0, 0, 0, 0.1, 0], [0, 0, 0, np.nan, 0.1]], r"attack\[1\]\.r is not finite"),
    ([[0, 0, 0, 0.1, 0], [0, 0, 0, 0.0, 0.1]], r"attack\[1\]\.r must be > 0"),
    ([[0, 0, 0, 0.1, 0.2], [0, 0, 0, 0.1, 0.1]], r"attack\[1\]\.t"),
    ([[0, 0, 0, 0.1, -1.0]], "negative"),
    ([["a", 0, 0, 0.1, 0]], "dtype"),
])
def test_attack_validation(bad, msg):
    with pytest.raises(ValueError, match=msg):
        Attack(bad)


# --------------------------------------------------------------- search on real data

@pytest.fixture(scope="module")
def engine(boxing_graph):
    return Engine(boxing_graph, backend="numba")


@pytest.fixture(scope="module")
def queries(boxing_graph):
    # fist-sized balls from 5-8 m at 4-7 m/s (0.7-2 s to arrive): enough time for
    # real dodges (the demo's faster balls are mostly undodgeable in time)
    return random_queries(boxing_graph, 200, seed=11, distance=(5.0, 8.0), speed=(4.0, 7.0),
                          radius=0.06)


@pytest.fixture(scope="module")
def results(engine, queries):
    states, balls = queries
    return [engine.dodge(s, b) for s, b in zip(states, balls)]


@pytest.fixture(scope="module")
def exhaustive(engine, queries):
    states, balls = queries
    return [engine.dodge(s, b, exhaustive=True) for s, b in zip(states, balls)]


def test_returned_paths_are_not_hit(engine, queries, results):
    states, balls = queries
    n = 0
    for st, ball, r in zip(states, balls, results):
        if not r.found:
            assert r.reason
            continue
        n += 1
        clip = engine.synthesize(st, r)
        d = capsule_hit_distance(clip, ball.spheres.astype(np.float64))
        assert d >= 0, (r, d)
    print(f"{n} safe paths of {len(balls)}, none hit")
    assert n > 0


def test_default_search_finds_what_exhaustive_finds(results, exhaustive):
    can = [i for i, e in enumerate(exhaustive) if e.found]
    got = [i for i in can if results[i].found]
    dodge_can = [i for i, e in enumerate(exhaustive) if e.kind == "dodge"]
    gaps = [results[i].V - exhaustive[i].V for i in got]
    print(f"exhaustive safe {len(can)} (dodges {len(dodge_can)}), default safe {len(got)}; "
          f"V gap median {np.median(gaps) if gaps else 0:.4f} max {max(gaps) if gaps else 0:.4f}")
    assert len(dodge_can) >= 5
    assert sum(r.kind == "dodge" for r in results) >= 5
    assert len(got) >= 0.8 * len(can)
    for i in got:  # the exhaustive V is the optimum over a superset of candidates
        assert exhaustive[i].V <= results[i].V + 1e-6


@pytest.mark.parametrize("align", ["arrival", "start"])
def test_alignment_moment_is_met_within_a_frame(boxing_graph, align):
    """Where a dodge is found, the synthesised motion is at the dodge's alignment pose at
    t_align."""
    g = boxing_graph
    eng = Engine(g, backend="numba", config=SearchConfig(align=align, entries=False))
    rng = np.random.default_rng(5)
    a = g.arrays
    pos = g.local_positions()
    checked = 0
    for e in g.dodge_edges():
        # an attack at a time the dodge can meet: start from the node before the dodge edge
        into = np.nonzero(a["edge_dst"] == a["edge_src"][e])[0]
        st = State(int(into[0]), 0.0, (0.0, 0.0, 0.0))
        lead = g.edge_duration[st.edge]
        col = 1 if align == "arrival" else 0
        t_nat = lead + a["edge_dodge_t"][e, col]
        t_hit = float(t_nat * rng.uniform(0.85, 1.15))
        # a ball aimed 0.6 m in front of the character so it never hits
        target = np.array([0.0, 1.3, 0.9])
        from dodge import transform2d as T2
        tgt = T2.apply_points(T2.compose(np.asarray(st.transform), [0, 0, 0]), target)
        origin = tgt + np.array([3.0, 0.0, 0.0])
        ball = Attack.ball(origin, tgt, speed=3.0 / t_hit if align == "arrival" else 6.0,
                           t0=0.0 if align == "arrival" else t_hit, fps=240)
        r = eng.dodge(st, ball)
        # (the ball misses the body: the path holds a dodge but is an evasion, Va = 1)
        if not r.found or r.dodge_edge != e:
            continue
        clip = eng.synthesize(st, r, fps=g.fps)
        # find the synthesised frame closest in pose to the dodge's alignment frame
        base = a["frame_offsets"][e]
        f_al = int(round(a["edge_dodge_t"][e, col] * g.fps))
        ref = pos[base + min(f_al, g.edge_nframes[e] - 1)]
        ref = ref - ref[0]
        sp = clip.positions()
        rel = sp - sp[:, :1]
        # compare poses relative to the root, ignoring heading: use heights and radial distances
        radial = (np.linalg.norm(rel[:, :, [0, 2]], axis=-1)
                  - np.linalg.norm(ref[:, [0, 2]], axis=-1))
        d = np.abs(radial).mean(1) + np.abs(rel[:, :, 1] - ref[:, 1]).mean(1)
        k = int(np.argmin(d))
        assert abs(k / g.fps - r.t_align) <= 1.0 / g.fps + 1e-6, (k / g.fps, r.t_align, r.p)
        assert abs(r.t_dodge - r.t_align) <= 0.5 / g.fps + 1e-6
        checked += 1
        if checked >= 8:
            break
    assert checked >= 3


def test_backends_agree(boxing_graph, queries):
    from dodge.backends import available_backends
    states, balls = queries
    avail = available_backends()   # name -> "" when it can run, else the reason
    names = [n for n in ("numpy", "numba", "opencl") if avail.get(n) == ""]
    assert "numpy" in names and "numba" in names
    out = {}
    for name in names:
        eng = Engine(boxing_graph, backend=name)
        out[name] = [eng.dodge(s, b) for s, b in list(zip(states, balls))[:25]]
    ref = out[names[0]]
    for name in names[1:]:
        for r0, r1 in zip(ref, out[name]):
            assert r0.found == r1.found
            if r0.found:
                assert np.array_equal(r0.path, r1.path)
                assert abs(r0.V - r1.V) < 1e-4


def test_synthesized_motion_exports(engine, queries, results, tmp_path):
    from dodge.motion.bvh import load_bvh
    states, balls = queries
    i = next(i for i, r in enumerate(results) if r.found)
    clip = engine.synthesize(states[i], results[i])
    clip.to_bvh(tmp_path / "d.bvh")
    back = load_bvh(tmp_path / "d.bvh")
    assert back.n_frames == clip.n_frames
    assert np.abs(back.positions() - clip.positions()).max() < 1e-3


def test_bad_state_and_attack_beyond_horizon(engine, boxing_graph):
    with pytest.raises(ValueError, match="State.edge"):
        engine.dodge(State(boxing_graph.n_edges + 5), Attack.ball([0, 1, 3], [0, 1, 0], 8))
    st = engine.initial_state()
    late = Attack.ball([0, 1, 3], [0, 1, 0], 8, t0=5.0)
    with pytest.raises(ValueError, match="horizon"):
        engine.dodge(st, late)
