"""Body spheres and dodge regions on the real graph (issue 4, DESIGN.md §4)."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.backends import get_backend
from dodge.geometry.body import BodyModel, body_spheres, sphere_layout
from dodge.geometry.masks import identity_placement, popcount
from dodge.graph.regions import dodge_frame_range

from .backend_util import need_backend

#: every back end; one that cannot run here skips in its test (fails under CI), never at
#: collection
BACKENDS = ["numpy", "numba", "opencl"]


def test_spheres_cover_their_capsules(boxing_set):
    """Random points inside each bone's capsule lie inside the union of the spheres."""
    clip = boxing_set.clips[0]
    sk = clip.skeleton
    model = BodyModel()
    lay = sphere_layout(sk, model)
    sph = body_spheres(sk, clip.root_pos[:5], clip.rotations[:5], lay, model)[2]  # frame 2
    pos = clip.positions()[2].astype(np.float64)
    rng = np.random.default_rng(0)
    from dodge.geometry.body import body_part
    for j in range(1, sk.n_joints):
        p = sk.parents[j]
        part = body_part(sk.names[p])
        if part == "head":
            continue
        r = model.radii[part]
        a, b = pos[p], pos[j]
        t = rng.uniform(0, 1, 200)[:, None]
        u = rng.normal(size=(200, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        pts = a + t * (b - a) + u * rng.uniform(0, 0.999 * r, (200, 1))
        d = np.linalg.norm(pts[:, None] - sph[None, :, :3], axis=-1) - sph[None, :, 3]
        assert (d.min(axis=1) <= 1e-6).all(), sk.names[p]


def test_head_sphere_above_the_head_joint(boxing_graph):
    lay = sphere_layout(boxing_graph.skeleton)
    assert "head" in lay.part
    k = lay.part.index("head")
    sph = boxing_graph.arrays["sphere_frames"][0]
    head = boxing_graph.local_positions()[0, boxing_graph.skeleton.index("Head")]
    assert 0.08 < sph[k, 1] - head[1] < 0.12
    assert abs(sph[k, 3] - 0.11) < 1e-6


def test_dodge_masks_are_consistent(boxing_graph):
    g = boxing_graph
    a = g.arrays
    be = get_backend("numba")
    cfg = g.mask_config()
    B = a["sphere_frames"].shape[1]
    dodges = g.dodge_edges()
    assert len(dodges) == len(a["mask_body"]) and len(dodges) >= 10
    # a long dodge that travels (box-1 12.75-13.88 s: the root moves 0.4 m in 1.1 s)
    # may leave no pixel covered at every frame; nearly all keep a body-always core
    sizes = np.array([popcount(a["mask_body"][a["edge_mask"][e]]).sum() for e in dodges])
    assert np.mean(sizes > 50) >= 0.9
    for e in dodges[:12]:
        m = a["edge_mask"][e]
        body, avoid = a["mask_body"][m], a["mask_avoid"][m]
        assert not np.any(body & avoid)
        assert popcount(avoid).sum() > 0
        f0, f1 = dodge_frame_range(g, int(e))
        base = a["frame_offsets"][e]
        first = be.rasterise(a["sphere_frames"][base + f0], np.array([0, B], np.int32),
                             identity_placement(1), cfg)[0]
        last = be.rasterise(a["sphere_frames"][base + f1], np.array([0, B], np.int32),
                            identity_placement(1), cfg)[0]
        assert np.array_equal(body & first, body) and np.array_equal(body & last, body)
        assert np.array_equal(avoid, first & ~body)


@pytest.mark.parametrize("backend", [b for b in BACKENDS if b != "numpy"])
def test_real_dodge_edges_rasterise_identically(boxing_graph, backend):
    g = boxing_graph
    a = g.arrays
    cfg = g.mask_config()
    B = a["sphere_frames"].shape[1]
    rows = []
    for e in g.dodge_edges()[:6]:
        f0, f1 = dodge_frame_range(g, int(e))
        base = a["frame_offsets"][e]
        rows.append(a["sphere_frames"][base + f0: base + f1 + 1: 4])
    sph = np.concatenate(rows).reshape(-1, 4)
    n = len(sph) // B
    offs = (np.arange(n + 1) * B).astype(np.int32)
    rng = np.random.default_rng(1)
    yaw = rng.uniform(-np.pi, np.pi, n)
    pl = np.stack([np.cos(yaw), np.sin(yaw), rng.uniform(-0.3, 0.3, n),
                   rng.uniform(-0.3, 0.3, n)], -1).astype(np.float32)
    ref = get_backend("numpy").rasterise(sph, offs, pl, cfg)
    got = need_backend(backend).rasterise(sph, offs, pl, cfg)
    assert np.array_equal(ref, got)


def test_build_graph_passes_its_region_settings_on(synthetic_set):
    """build_graph's body_model / mask_config reach the region data (issue 13's mend)."""
    from dodge.geometry.body import BodyModel
    from dodge.geometry.masks import MaskConfig
    from dodge.graph.build import build_graph
    from dodge.graph.config import GraphConfig
    mc = MaskConfig(res=64)
    bm = BodyModel(head_lift=0.2, radii={"head": 0.13})
    g = build_graph(synthetic_set, GraphConfig(entries=False), mask_config=mc, body_model=bm)
    assert g.mask_config().res == 64
    assert g.arrays["mask_body"].shape[1:] == mc.mask_shape
    assert g.body_model() == bm                   # the body model reached attach_regions too
    assert g.meta["regions"]["body_model"]["head_lift"] == 0.2
    g2 = build_graph(synthetic_set, GraphConfig(entries=False), engine_config=mc)
    assert g2.mask_config().res == 64
