"""Builds from hours of motion (issue 14): the frame library in tiles, the rolling
window sums, coarse to fine and the Dask build.

The tiled scan (``find_transitions``) is checked against the clip-pair scan
that came before it (``find_transitions_pairwise``) and both against the
brute force of ``tests/naive.py`` (``test_distance.py``); the numba rolling
sums against the NumPy reference and the per-pair form on a long, far
travelling clip; the Dask build against the local one on a 2-process
LocalCluster.
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge.errors import BackendUnavailable
from dodge.graph.distance import frame_distance, pair_distance
from dodge.graph.library import FrameLibrary, tile_minima, tiles
from dodge.graph.transitions import (
    TransitionConfig,
    find_transitions,
    find_transitions_pairwise,
)

from .backend_util import unavailable
from .test_distance import BACKEND_NAMES, assert_close, rigid, smooth_clip


@pytest.fixture(autouse=True)
def _backend_usable(request):
    """Skips a test whose ``backend`` parameter cannot run here (tried when the test
    starts, never at collection)."""
    callspec = getattr(request.node, "callspec", None)
    name = callspec.params.get("backend") if callspec is not None else None
    if name == "opencl":
        try:
            frame_distance(np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), K=1, backend=name)
        except BackendUnavailable as exc:
            unavailable(f"frame_distance back end opencl unavailable here: {exc}")


@pytest.fixture(scope="module")
def many_clips():
    """Nine clips (one shorter than the window, one of exactly K frames), with
    planted near copies across and within clips, and two coincident joints."""
    rng = np.random.default_rng(14)
    lens = [90, 3, 61, 5, 140, 47, 75, 33, 120]
    clips = [smooth_clip(rng, F, J=6) + np.float32([rng.uniform(-9, 9), 0, rng.uniform(-9, 9)])
             for F in lens]
    for c in clips:
        c[:, 5] = c[:, 0]  # joint 5 coincides with joint 0 in every frame
    clips[4][60:80] = rigid(clips[0][20:40], 0.6, 1.0, 2.0) + rng.normal(0, 0.004, (20, 6, 3))
    clips[8][10:30] = clips[8][80:100] + rng.normal(0, 0.004, (20, 6, 3))
    clips[6][5:25] = rigid(clips[2][30:50], -1.2, 0.0, -3.0) + rng.normal(0, 0.004, (20, 6, 3))
    for c in clips:
        c[:, 5] = c[:, 0]
    return clips


@pytest.mark.parametrize("block", [29, 1000])
@pytest.mark.parametrize("threshold,neighbourhood", [(0.03, None), (0.5, 2), (0.2, 0)])
def test_tiles_equal_the_clip_pair_scan(many_clips, block, threshold, neighbourhood):
    rng = np.random.default_rng(block)
    exclude = [rng.random(c.shape[0]) < 0.04 for c in many_clips]
    cfg = TransitionConfig(threshold=threshold, neighbourhood=neighbourhood, block=block,
                           exclude=exclude)
    got = find_transitions(many_clips, 15.0, cfg)
    want = find_transitions_pairwise(many_clips, 15.0, cfg)
    assert len(want) > 0
    assert got.as_tuples() == want.as_tuples()
    assert_close(got.dist, want.dist, rtol=1e-5)
    assert_close(got.theta, want.theta, rtol=1e-4, atol=1e-4)
    assert got.stats["pairs_core"] == want.stats["pairs_core"]
    assert got.stats["kept"] == len(got)


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_every_back_end_gives_the_same_tiled_transitions(many_clips, backend):
    cfg = TransitionConfig(threshold=0.05, block=64)
    want = find_transitions(many_clips, 15.0, cfg)
    got = find_transitions(many_clips, 15.0, TransitionConfig(threshold=0.05, block=64,
                                                              backend=backend))
    assert got.as_tuples() == want.as_tuples() and len(want) > 0
    assert_close(got.dist, want.dist, rtol=1e-5)


def test_library_merges_coincident_joints_and_keeps_the_distance(many_clips):
    K = 4
    lib = FrameLibrary(many_clips, K, np.arange(1.0, 7.0), np.ones(K))
    assert lib.joints.tolist() == [0, 1, 2, 3, 4] and lib.wj.tolist() == [7.0, 2, 3, 4, 5]
    a, b = 4, 0
    s4, s0 = int(lib.start[a]), int(lib.start[b])
    D = lib.distance((s4, s4 + 137), (s0, s0 + 87), "numpy")
    want = frame_distance(many_clips[a], many_clips[b], wj=np.arange(1.0, 7.0), K=K)
    assert_close(D, want, rtol=1e-5)
    c, i = lib.local(np.array([s4 + 5, s0]))
    assert c.tolist() == [4, 0] and i.tolist() == [5, 0]
    assert not lib.ok[int(lib.start[1]):int(lib.start[2])].any()  # 3 frames < K


def test_tiles_cover_the_upper_triangle_once():
    G, B = 23, 5
    cover = np.zeros((G, G), int)
    for r0, r1, c0, c1 in tiles(G, B):
        assert r0 <= c0
        cover[r0:r1, c0:c1] += 1
        if r0 != c0:
            cover[c0:c1, r0:r1] += 1
    assert (cover == 1).all()


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_rolling_sums_stay_exact_on_a_long_far_travelling_clip(backend):
    """Worst case for the rolling float64 sums: 6,000 frames walking 600 m, x and z
    hundreds of metres from the clip's mean; a block from deep in the clip
    matches the per-pair form (windows centred one by one)."""
    rng = np.random.default_rng(3)
    F = 6000
    A = smooth_clip(rng, F, J=5, fps=120.0).astype(np.float64)
    A[..., 0] += np.linspace(0, 600, F)[:, None]
    A[..., 2] += np.linspace(0, -300, F)[:, None]
    A = A.astype(np.float32)
    B = A[::-1][:400].copy()
    K = 40
    D = frame_distance(A, B, K=K, backend=backend)  # rows roll over all 5,961 windows
    ii = np.concatenate([rng.integers(0, D.shape[0], 300), np.arange(D.shape[0] - 30,
                                                                       D.shape[0])])
    jj = rng.integers(0, D.shape[1], ii.size)
    assert_close(D[ii, jj], pair_distance(A, B, ii, jj, K=K), rtol=2e-4, atol=1e-5)
    if backend != "numpy":
        ref = frame_distance(A, B, K=K, backend="numpy", rows=(5500, 5961))
        assert_close(D[5500:], ref, rtol=1e-5, atol=1e-6)


def test_tile_minima_mirror_and_halo(many_clips):
    lib = FrameLibrary(many_clips, 4, np.ones(6), np.ones(4))
    tl = tiles(lib.G, 100)
    r0, r1, c0, c1 = next(t for t in tl if t[0] != t[2])
    gi, gj, d, st = tile_minima(lib, (r0, r1, c0, c1), 4, 10.0)
    gi2, gj2, d2, _ = tile_minima(lib, (r0, r1, c0, c1), 4, 10.0, mirror=False)
    assert gi.size == 2 * gi2.size and st["pairs_evaluated"] > 0
    assert set(zip(gi.tolist(), gj.tolist())) == (set(zip(gi2.tolist(), gj2.tolist()))
                                                  | set(zip(gj2.tolist(), gi2.tolist())))


# ---------------------------------------------------------------- coarse to fine


def test_coarse_to_fine_finds_the_planted_copies(many_clips):
    from dodge.graph.coarse import find_transitions_coarse
    clips = [np.repeat(c, 4, axis=0) for c in many_clips]  # 60 fps versions of 15 fps motion
    cfg = TransitionConfig(threshold=0.05, neighbourhood=16)
    native = find_transitions(clips, 60.0, cfg)
    coarse = find_transitions_coarse(clips, 60.0, cfg, coarse_fps=15.0)
    same = set(native.as_tuples()) & set(coarse.as_tuples())
    assert len(native) > 0 and len(same) >= 0.9 * len(native)
    assert coarse.stats["coarse_step"] == 4 and coarse.stats["seeds"] > 0
    assert coarse.stats["pairs_evaluated"] < native.stats["pairs_evaluated"]
    # the one-call numba refinement (box_minima) equals box-by-box tile_minima on numpy
    slow = find_transitions_coarse(clips, 60.0, TransitionConfig(
        threshold=0.05, neighbourhood=16, backend="numpy"), coarse_fps=15.0)
    assert slow.as_tuples() == coarse.as_tuples()
    assert_close(slow.dist, coarse.dist, rtol=1e-5)
    # step 1 is the native scan
    assert find_transitions_coarse(clips, 60.0, cfg, coarse_fps=60.0).as_tuples() == \
        native.as_tuples()
    with pytest.raises(ValueError, match="coarse_fps"):
        find_transitions_coarse(clips, 60.0, cfg, coarse_fps=0.0)


def test_graph_config_coarse_fps_is_checked():
    from dodge.graph.config import GraphConfig
    assert GraphConfig().coarse_fps == 0.0
    with pytest.raises(ValueError, match="coarse_fps"):
        GraphConfig(coarse_fps=-1.0)


# ---------------------------------------------------------------- Dask


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as c:
        yield c


def test_dask_build_equals_the_local_build(client):
    from dodge.datasets.synthetic import SyntheticConfig, synthetic_boxer
    from dodge.graph.build import build_graph
    from dodge.graph.config import GraphConfig
    ms = synthetic_boxer(seed=3, fps=30, config=SyntheticConfig(
        n_clips=2, clip_seconds=12.0, dodges=("duck", "lean"), jabs=1, crosses=1, steps=2, turns=1))
    cfg = GraphConfig(block=128)  # several tiles per worker
    local = build_graph(ms, cfg)
    remote = build_graph(ms, cfg, scheduler=client)
    assert local.summary()["transitions"] > 0
    assert set(local.arrays) == set(remote.arrays)
    for k, v in local.arrays.items():
        np.testing.assert_array_equal(remote.arrays[k], v, err_msg=k)


def test_dask_transitions_by_address_equal_local(client, many_clips):
    cfg = TransitionConfig(threshold=0.05, block=64)
    local = find_transitions(many_clips, 15.0, cfg)
    remote = find_transitions(many_clips, 15.0, cfg, scheduler=client.scheduler.address)
    assert remote.as_tuples() == local.as_tuples() and len(local) > 0
    np.testing.assert_array_equal(remote.dist, local.dist)
    with pytest.raises(TypeError, match="scheduler"):
        find_transitions(many_clips, 15.0, cfg, scheduler=3)


def test_cli_build_with_a_scheduler_writes_the_local_graph(client, tmp_path, capsys):
    from dodge.cli import main
    from dodge.graph.io import load_graph
    args = ["build", "--synthetic", "--fps", "20", "--threshold", "0.12"]
    assert main(args + ["-o", str(tmp_path / "local.dodge")]) == 0
    assert main(args + ["--scheduler", client.scheduler.address,
                        "-o", str(tmp_path / "remote.dodge")]) == 0
    local, remote = load_graph(tmp_path / "local.dodge"), load_graph(tmp_path / "remote.dodge")
    assert local.summary()["transitions"] > 0
    for k, v in local.arrays.items():
        np.testing.assert_array_equal(remote.arrays[k], v, err_msg=k)


# ---------------------------------------------------------------- bounded memory after the scan


def test_blocked_fk_and_spheres_equal_the_whole_arrays():
    """``fk_positions`` and ``body_spheres`` by blocks give the same bits as one
    call over every frame (each frame is computed on its own)."""
    from dodge.datasets.synthetic import synthetic_boxer_clips
    from dodge.geometry.body import body_spheres
    from dodge.motion.skeleton import fk_positions, forward_kinematics
    c = synthetic_boxer_clips(seed=0, fps=30)[0][0]
    root, rot = c.root_pos[:500], c.rotations[:500]
    pos, _, site = forward_kinematics(c.skeleton, root, rot, end_sites=True)
    bp, bs = fk_positions(c.skeleton, root, rot, end_sites=True, block=37)
    assert np.array_equal(bp, pos) and np.array_equal(bs, site, equal_nan=True)
    assert np.array_equal(fk_positions(c.skeleton, root, rot, block=64), pos)
    whole = body_spheres(c.skeleton, root, rot, block=10 ** 6)
    assert np.array_equal(body_spheres(c.skeleton, root, rot, block=29), whole)


def test_build_reports_peak_memory_per_stage():
    from dodge.graph.build import build_graph
    from dodge.graph.config import GraphConfig
    from dodge.motionset import MotionSet
    from dodge.annotations import load_annotations
    from dodge.datasets.synthetic import synthetic_boxer_clips
    clips, doc = synthetic_boxer_clips(seed=1, fps=30)
    ms = MotionSet.from_clips(clips, load_annotations(doc, clips={c.name: c for c in clips}))
    g = build_graph(ms, GraphConfig())
    peaks = g.meta["stage_peak_rss_gib"]
    assert set(peaks) == set(g.meta["stage_seconds"])
    if all(np.isfinite(v) for v in peaks.values()):  # Linux
        assert g.meta["peak_rss_gib"] == max(peaks.values()) > 0
