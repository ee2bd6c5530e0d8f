"""Region-engine kernels: every back end against the NumPy reference (DESIGN.md §4, §5).

Bitsets and counts must be identical, distances within 1e-5 m
(tests/tolerance.py).  The reference itself is checked on hand-counted cases
and against a literal per-pixel loop.  OpenCL runs with tiny work-groups and
sphere chunks (and a few pairs per work-group) so small inputs cross
work-item, chunk and group boundaries; it skips with the probe's reason when
no device passes, except under ``CI`` (then it fails).
"""
from __future__ import annotations

import os
import subprocess
import sys
import threading

import numpy as np
import pytest

from dodge.backends import get_backend
from dodge.geometry.masks import (
    MaskConfig,
    apply_placement,
    compose,
    identity_placement,
    invert,
    pack_bits,
    placement,
    popcount,
    unpack_bits,
)
from dodge.errors import BackendUnavailable
from tests.backend_util import need_backend
from tests.tolerance import assert_same

F32 = np.float32
BACKENDS = [
    ("numpy", {}),
    ("numba", {}),
    ("opencl", {"work_group_size": 4, "sphere_chunk": 3, "pairs_per_group": 3}),
    ("opencl", {"work_group_size": 8}),
    ("opencl", {"work_group_size": 1, "pairs_per_group": 5}),
]
CFGS = {
    "default": MaskConfig(),
    "res16": MaskConfig(res=16, pixel=0.1, n_slabs=3, slab_height=0.5),
    "res48": MaskConfig(res=48, pixel=0.05, n_slabs=5, y0=-0.2),  # rows straddle words
}


def _id(p):
    name, kw = p
    return name + "".join(f"-{k[0]}{v}" for k, v in kw.items())


@pytest.fixture(params=BACKENDS, ids=[_id(p) for p in BACKENDS])
def backend(request):
    name, kw = request.param
    return need_backend(name, **kw)


@pytest.fixture(scope="module")
def ref():
    return get_backend("numpy")


# --------------------------------------------------------------------------- inputs

def rand_spheres(rng, n, cfg, cols=4, rmax=0.3):
    hw = cfg.half_width
    top = cfg.y0 + cfg.n_slabs * cfg.slab_height
    s = np.empty((n, cols), F32)
    s[:, 0] = rng.uniform(-1.2 * hw, 1.2 * hw, n)
    s[:, 1] = rng.uniform(cfg.y0 - 0.3, top + 0.3, n)
    s[:, 2] = rng.uniform(-1.2 * hw, 1.2 * hw, n)
    s[:, 3] = rng.uniform(0.0, rmax, n)
    if cols == 5:
        s[:, 4] = rng.uniform(0.0, 1.0, n)
    return s


def rand_offsets(rng, n, sets):
    cuts = np.sort(rng.integers(0, n + 1, sets - 1))
    return np.concatenate([[0], cuts, [n]]).astype(np.int32)


def rand_placements(rng, n, spread=0.3):
    yaw = rng.uniform(-np.pi, np.pi, n)
    yaw[: min(n, 3)] = [np.pi, -np.pi + 1e-7, np.pi - 1e-7][: min(n, 3)]
    return placement(rng.uniform(-spread, spread, n), rng.uniform(-spread, spread, n), yaw)


def edge_case_spheres(cfg):
    """Spheres on slab bounds, on pixel centres, at exact-boundary radii, off the window."""
    t = cfg.tables()
    xc, zc, yb = t.xc, t.zc, t.yb
    i, j = cfg.res // 2, cfg.res // 3
    rows = [
        (xc[i], yb[1], zc[j], 0.07),                # centre on a slab bound
        (xc[i], yb[2], zc[i], 0.0),                  # zero radius on a pixel centre, on a bound
        (xc[j], (yb[0] + yb[1]) / 2, zc[j], 0.0),   # zero radius on a pixel centre
        (xc[j] + 1e-3, yb[0] + 0.01, zc[j], 0.0),   # zero radius off-centre: nothing
        (xc[i], 0.5 * (yb[1] + yb[2]), zc[i], xc[i + 3] - xc[i]),  # r hits centres exactly
        (xc[1], yb[1] + 0.05, zc[2], 0.2),           # partly outside the window
        (xc[-1] + 0.05, yb[0] + 0.1, zc[0], 0.1),    # corner, mostly outside
        (10.0, yb[0] + 0.1, 0.0, 0.5),               # wholly outside in x
        (0.0, yb[-1] + 0.5, 0.0, 0.3),               # above all slabs
        (0.0, yb[0] - 0.2, 0.0, 0.25),               # below, reaches slab 0
    ]
    return np.concatenate([np.array(rows, dtype=F32), fma_sensitive_spheres(cfg)])


def fma_sensitive_spheres(cfg, n=8, seed=11):
    """Spheres whose border pixel flips if ``dx*dx + dz*dz`` were fused into an fma.

    Found by search: the per-pixel sum rounded twice (the rule) and once (an
    fma, emulated exactly in float64) fall on either side of ``r*r``.
    """
    t = cfg.tables()
    rng = np.random.default_rng(seed)
    y = F32((t.yb[0] + t.yb[1]) / 2)
    out = []
    while len(out) < n:
        m = 4096
        ix, iz = rng.integers(0, cfg.res, m), rng.integers(0, cfg.res, m)
        cx = (t.xc[ix] + rng.uniform(-0.1, 0.1, m)).astype(F32)
        cz = (t.zc[iz] + rng.uniform(-0.1, 0.1, m)).astype(F32)
        dx, dz = t.xc[ix] - cx, t.zc[iz] - cz
        plain = dx * dx + dz * dz
        fused = (dx.astype(np.float64) * dx + dz * dz).astype(F32)
        r0 = np.sqrt(np.minimum(plain, fused)).astype(F32)
        for r in (np.nextafter(r0, F32(0)), r0, np.nextafter(r0, F32(1))):
            flip = (plain <= r * r) != (fused <= r * r)
            out += [(cx[i], y, cz[i], r[i]) for i in np.nonzero(flip)[0]]
    return np.array(out[:n], F32)


# --------------------------------------------------------------------------- reference

def test_reference_sphere_at_origin_hand_count(ref):
    """r=0.05 at the origin: centres at ±0.01, ±0.03 qualify (0.03²+0.03² ≤ 0.05²), ±0.05 not."""
    cfg = MaskConfig()
    m = ref.rasterise(np.array([[0, 0.15, 0, 0.05]], F32), [0, 1], identity_placement(1), cfg)
    img = unpack_bits(m[0], cfg.res)
    assert img[0].sum() == 16 and img[1:].sum() == 0
    iz, ix = np.nonzero(img[0])
    assert set(ix) == set(iz) == {62, 63, 64, 65}


def test_reference_sphere_straddling_two_slabs(ref):
    """y=0.34, r=0.05: slab 1 contains the centre (16 px); slab 0 sees r²-d²=0.0009 (4 px)."""
    cfg = MaskConfig()
    m = ref.rasterise(np.array([[0, 0.34, 0, 0.05]], F32), [0, 1], identity_placement(1), cfg)
    counts = popcount(m[0])
    assert counts.tolist() == [4, 16, 0, 0, 0, 0, 0]
    on_bound = ref.rasterise(np.array([[0, 0.30, 0, 0.05]], F32), [0, 1],
                             identity_placement(1), cfg)
    assert popcount(on_bound[0]).tolist() == [16, 16, 0, 0, 0, 0, 0]


def brute_force(spheres, offsets, placements, cfg):
    """The rasterisation rule, literally, one pixel at a time in float32 scalars."""
    t = cfg.tables()
    out = np.zeros((len(placements), cfg.n_slabs, cfg.words_per_slab), np.uint32)
    for k in range(len(placements)):
        c, s, tx, tz = (F32(v) for v in placements[k])
        for x, y, z, r in spheres[offsets[k]:offsets[k + 1]]:
            cx = (c * x + s * z) + tx
            cz = ((-s) * x + c * z) + tz
            for sl in range(cfg.n_slabs):
                lo, hi = t.yb[sl], t.yb[sl + 1]
                d = F32(0) if lo <= y <= hi else (lo - y if y < lo else y - hi)
                for iz in range(cfg.res):
                    for ix in range(cfg.res):
                        dx = t.xc[ix] - cx
                        dz = t.zc[iz] - cz
                        if (dx * dx + dz * dz) + d * d <= r * r:
                            b = iz * cfg.res + ix
                            out[k, sl, b // 32] |= np.uint32(1) << np.uint32(b % 32)
    return out


def test_reference_matches_brute_force_loop(ref):
    cfg = CFGS["res16"]
    rng = np.random.default_rng(7)
    sph = np.concatenate([rand_spheres(rng, 25, cfg, rmax=0.5), edge_case_spheres(cfg)])
    off = rand_offsets(rng, len(sph), 5)
    pl = rand_placements(rng, 5)
    got = ref.rasterise(sph, off, pl, cfg)
    assert popcount(got).sum() > 0
    assert_same(got, brute_force(sph, off, pl, cfg), "numpy_ref vs brute force")


# --------------------------------------------------------------------------- rasterise

@pytest.mark.parametrize("cfg_name", list(CFGS))
@pytest.mark.parametrize("seed", [0, 1])
def test_rasterise_random(backend, ref, cfg_name, seed):
    cfg = CFGS[cfg_name]
    rng = np.random.default_rng(seed)
    sph = rand_spheres(rng, 60, cfg)
    off = rand_offsets(rng, 60, 9)
    pl = rand_placements(rng, 9)
    want = ref.rasterise(sph, off, pl, cfg)
    assert popcount(want).sum() > 0
    assert_same(backend.rasterise(sph, off, pl, cfg), want, f"rasterise {backend.name}")


@pytest.mark.parametrize("cfg_name", list(CFGS))
def test_rasterise_edge_cases(backend, ref, cfg_name):
    cfg = CFGS[cfg_name]
    sph = edge_case_spheres(cfg)
    n = len(sph)
    # one sphere per set and an empty set; then all of them twice, rotated near ±π
    off = np.concatenate([np.arange(n + 1), [n]]).astype(np.int32)
    pl = identity_placement(n + 1)
    allset = np.concatenate([sph, sph]).astype(F32)
    off2 = np.array([0, n, n, 2 * n], np.int32)
    pl2 = placement([0.0, 0.1, -0.05], [0.0, 0.0, 0.02], [np.pi - 1e-7, 0.3, -np.pi])
    for s_, o_, p_ in ((sph, off, pl), (allset, off2, pl2)):
        want = ref.rasterise(s_, o_, p_, cfg)
        assert_same(backend.rasterise(s_, o_, p_, cfg), want, f"rasterise edge {backend.name}")
    want = ref.rasterise(sph, off, pl, cfg)
    c = popcount(want)
    assert c[1].tolist() == [0, 1, 1] + [0] * (cfg.n_slabs - 3)  # on a bound: both slabs
    assert c[2].sum() == 1 and c[3].sum() == 0 and c[7].sum() == 0 and c[8].sum() == 0
    assert c[9].sum() > 0 and c[n].sum() == 0  # below reaches slab 0; empty set


def test_rasterise_empty_batches(backend):
    cfg = MaskConfig()
    assert backend.rasterise(np.zeros((0, 4), F32), [0], np.zeros((0, 4), F32),
                             cfg).shape == (0, 7, 512)
    out = backend.rasterise(np.zeros((0, 4), F32), [0, 0, 0], identity_placement(2), cfg)
    assert out.shape == (2, 7, 512) and not out.any()


# --------------------------------------------------------------------------- pair_overlap

def overlap_inputs(seed, cfg, P=13, A=5, M=4):
    rng = np.random.default_rng(seed)
    ref = get_backend("numpy")
    body = ref.rasterise(rand_spheres(rng, 40, cfg, rmax=0.4), rand_offsets(rng, 40, M),
                         rand_placements(rng, M, 0.1), cfg)
    avoid = ref.rasterise(rand_spheres(rng, 40, cfg, rmax=0.4), rand_offsets(rng, 40, M),
                          rand_placements(rng, M, 0.1), cfg)
    att = rand_spheres(rng, 70, cfg, cols=5)
    edge = edge_case_spheres(cfg)
    att = np.concatenate([att, np.c_[edge, np.full(len(edge), 0.5, F32)]]).astype(F32)
    att_off = rand_offsets(rng, len(att), A)
    att_off[2] = att_off[1]  # attack 1 has no sphere
    pa = rng.integers(0, A, P).astype(np.int32)
    pa[0] = 1
    pm = rng.integers(0, M, P).astype(np.int32)
    pp = rand_placements(rng, P)
    t0 = rng.uniform(-0.2, 0.8, P)
    pw = np.stack([t0, t0 + rng.uniform(0, 0.6, P)], 1).astype(F32)
    pw[1] = [-np.inf, np.inf]
    pw[2] = [0.5, 0.5]  # exactly the edge-case spheres' time
    pw[3] = [2.0, 3.0]  # nothing in the window
    return att, att_off, body, avoid, pa, pm, pp, pw


@pytest.mark.parametrize("cfg_name", list(CFGS))
@pytest.mark.parametrize("seed", [0, 1])
def test_pair_overlap_random(backend, ref, cfg_name, seed):
    cfg = CFGS[cfg_name]
    args = overlap_inputs(seed, cfg)
    want = ref.pair_overlap(*args, cfg)
    assert want["attack"].sum() > 0 and want["body"].sum() > 0 and want["avoid"].sum() > 0
    assert want["attack"][0].sum() == 0 and want["attack"][3].sum() == 0
    got = backend.pair_overlap(*args, cfg)
    for k in ("body", "avoid", "attack"):
        assert_same(got[k], want[k], f"pair_overlap[{k}] {backend.name}")


def test_pair_overlap_counts_match_rasterise(ref):
    """The attack count is the popcount of rasterising the windowed attack."""
    cfg = MaskConfig()
    att, att_off, body, avoid, pa, pm, pp, pw = overlap_inputs(3, cfg)
    got = ref.pair_overlap(att, att_off, body, avoid, pa, pm, pp, pw, cfg)
    for p in range(len(pa)):
        s = att[att_off[pa[p]]:att_off[pa[p] + 1]]
        s = s[(s[:, 4] >= pw[p, 0]) & (s[:, 4] <= pw[p, 1])]
        m = ref.rasterise(s[:, :4], [0, len(s)], pp[p:p + 1], cfg)[0]
        assert_same(got["attack"][p], popcount(m).astype(np.int32), "attack count")
        assert_same(got["body"][p], popcount(m & body[pm[p]]).astype(np.int32), "body count")


def test_pair_overlap_empty(backend):
    cfg = MaskConfig()
    att, att_off, body, avoid, pa, pm, pp, pw = overlap_inputs(0, cfg)
    out = backend.pair_overlap(att, att_off, body, avoid, pa[:0], pm[:0], pp[:0], pw[:0], cfg)
    assert all(v.shape == (0, 7) for v in out.values())
    out = backend.pair_overlap(np.zeros((0, 5), F32), [0, 0, 0], body, avoid, [0, 1], [0, 1],
                               identity_placement(2), [[-np.inf, np.inf]] * 2, cfg)
    assert all(v.shape == (2, 7) and not v.any() for v in out.values())


def test_pair_overlap_threads(backend, ref):
    cfg = MaskConfig()
    args = overlap_inputs(5, cfg, P=21)
    want = ref.pair_overlap(*args, cfg)
    results, errors = [None] * 4, []

    def work(i):
        try:
            results[i] = backend.pair_overlap(*args, cfg)
        except Exception as exc:  # noqa: BLE001 - any failure is reported below
            errors.append(exc)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(4)]
    [t.start() for t in threads]
    [t.join() for t in threads]
    assert not errors, errors
    for r in results:
        assert_same(r["body"], want["body"], "threaded body")


# --------------------------------------------------------------------------- pair_min_distance

def distance_inputs(seed, P=11, A=4, E=5, B=6):
    rng = np.random.default_rng(seed)
    nf = rng.integers(1, 9, E)
    nf[0] = 1  # a one-frame edge
    e_off = np.concatenate([[0], np.cumsum(nf)]).astype(np.int32)
    es = np.empty((e_off[-1], B, 4), F32)
    es[..., :3] = rng.uniform(-0.5, 0.5, es[..., :3].shape) + [0, 1.0, 0]
    es[..., 3] = rng.uniform(0.03, 0.15, es.shape[:2])
    att = np.empty((30, 5), F32)
    att[:, :3] = rng.uniform(-1.0, 1.0, (30, 3)) + [0, 1.0, 0]
    att[:, 3] = rng.uniform(0.0, 0.12, 30)
    att[:, 4] = rng.uniform(-0.3, 1.5, 30)
    att_off = rand_offsets(rng, 30, A)
    att_off[1] = 0  # attack 0 is empty
    nseg = rng.integers(1, 4, P)
    s_off = np.concatenate([[0], np.cumsum(nseg)]).astype(np.int32)
    NS = s_off[-1]
    se = rng.integers(0, E, NS).astype(np.int32)
    st0 = np.concatenate([np.sort(rng.uniform(0, 1.0, n)) for n in nseg]).astype(F32)
    sf0 = rng.uniform(0, 6, NS).astype(F32)
    rate = rng.uniform(30, 240, NS).astype(F32)
    sp = rand_placements(rng, NS, 0.4)
    pa = rng.integers(1, A, P).astype(np.int32)
    pa[0] = 0  # only pair 0 has the empty attack
    return att, att_off, es, e_off, s_off, se, st0, sf0, rate, sp, pa


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pair_min_distance_random(backend, ref, seed):
    args = distance_inputs(seed)
    att, _, es, e_off, s_off, se, st0, sf0, rate, sp, pa = args
    dw, tw, bw, kw = ref.pair_min_distance(*args)
    assert np.isinf(dw[0]) and kw[0] == -1 and bw[0] == -1 and np.isnan(tw[0])
    assert np.isfinite(dw[1:]).all() and (dw[1:] < 0).any() and (dw[1:] > 0).any()
    dg, tg, bg, kg = backend.pair_min_distance(*args)
    assert_same(dg, dw, f"min_dist {backend.name}")
    for p in range(len(pa)):
        if kg[p] == kw[p] and bg[p] == bw[p]:
            continue
        # a near-tie may pick another sphere pair: its reference distance must be the minimum
        k, b = int(kg[p]), int(bg[p])
        one = ref.pair_min_distance(att[k:k + 1], [0, 1], es[:, b:b + 1], e_off,
                                    s_off[p:p + 2] - s_off[p], se[s_off[p]:s_off[p + 1]],
                                    st0[s_off[p]:s_off[p + 1]], sf0[s_off[p]:s_off[p + 1]],
                                    rate[s_off[p]:s_off[p + 1]], sp[s_off[p]:s_off[p + 1]], [0])
        assert_same(one[0], dw[p:p + 1], f"distance of the reported pair {p}")
    assert_same(tg, att[np.maximum(kg, 0), 4].astype(F32) * np.where(kg >= 0, 1, np.nan),
                "t_min is the reported sphere's time")


@pytest.mark.parametrize("P", [20, 150])          # serial twin and parallel kernel (numba)
def test_pair_min_distance_many_body_spheres(backend, ref, P):
    """40 body spheres (several culling blocks of the numba kernel), long attacks."""
    args = list(distance_inputs(7, P=P, A=6, E=8, B=40))
    dw, tw, bw, kw = ref.pair_min_distance(*args)
    dg, tg, bg, kg = backend.pair_min_distance(*args)
    assert_same(dg, dw, f"min_dist {backend.name}")
    tie = (kg != kw) | (bg != bw)
    assert tie.sum() <= 1, "only near-ties may pick another sphere pair"


@pytest.mark.parametrize("seed", [0, 3])
def test_pair_min_distance_stop_below(backend, ref, seed):
    """``stop_below``: pairs below it are reported as ``-inf``/NaN/-1, the others exactly."""
    args = distance_inputs(seed, P=120, A=6, E=6, B=12)
    exact = ref.pair_min_distance(*args)
    stop = float(np.median(exact[0][np.isfinite(exact[0])]))
    want = ref.pair_min_distance(*args, stop_below=stop)
    from dodge.backends.numpy_ref import mark_stopped
    for w, m in zip(want, mark_stopped(tuple(x.copy() for x in exact), stop)):
        assert np.array_equal(w, m, equal_nan=True)
    below = exact[0] < stop
    assert below.any() and (~below).any()
    assert np.all(np.isneginf(want[0][below])) and np.all(want[2][below] == -1)
    got = backend.pair_min_distance(*args, stop_below=stop)
    # a pair within the tolerance of the threshold may fall on either side
    edge = np.abs(exact[0].astype(np.float64) - stop) <= 1e-5
    for g, w, what in zip(got, want, ("min_dist", "t_min", "body", "att")):
        if what == "min_dist":
            assert_same(g[~edge], w[~edge], f"{what} {backend.name}")
        else:
            same = (g == w) | (np.isnan(g) & np.isnan(w)) if g.dtype.kind == "f" else g == w
            assert (same | edge | ~below).all(), what
    with pytest.raises(ValueError, match="stop_below"):
        backend.pair_min_distance(*args, stop_below="x")


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("P", [30, 120])          # serial twin and parallel kernel (numba)
def test_pair_min_distance_caps(backend, ref, seed, P):
    """``caps``: pairs beyond their cap are reported as ``+inf``/NaN/-1, the others exactly
    (together with ``stop_below``, as the search calls it)."""
    args = distance_inputs(seed, P=P, A=6, E=6, B=12)
    exact = ref.pair_min_distance(*args)
    rng = np.random.default_rng(seed)
    fin = exact[0][np.isfinite(exact[0])]
    caps = rng.uniform(float(fin.min()), float(fin.max()), len(exact[0]))
    caps[::7] = np.inf
    stop = float(np.quantile(fin, 0.2))
    want = ref.pair_min_distance(*args, stop_below=stop, caps=caps)
    from dodge.backends.numpy_ref import mark_capped, mark_stopped
    for w, m in zip(want, mark_capped(mark_stopped(tuple(x.copy() for x in exact), stop), caps)):
        assert np.array_equal(w, m, equal_nan=True)
    far = exact[0].astype(np.float64) > caps
    assert far.any() and (~far & (exact[0] >= stop)).any()
    got = backend.pair_min_distance(*args, stop_below=stop, caps=caps)
    # a pair within the tolerance of its cap or of stop may fall on either side
    edge = ((np.abs(exact[0].astype(np.float64) - caps) <= 1e-5)
            | (np.abs(exact[0].astype(np.float64) - stop) <= 1e-5))
    assert_same(got[0][~edge], want[0][~edge], f"min_dist {backend.name}")
    for g, w in zip(got[1:], want[1:]):
        same = (g == w) | (np.isnan(g) & np.isnan(w)) if g.dtype.kind == "f" else g == w
        near_tie = (exact[0] >= stop) & ~far       # exact pairs may pick a near-tie sphere
        assert (same | edge | near_tie).all()
    with pytest.raises(ValueError, match="caps"):
        backend.pair_min_distance(*args, caps=caps[:-1])


def test_pair_min_distance_hand_case(backend):
    """One body sphere moving along local +x, 1 m per frame, played at 1 frame/s."""
    es = np.array([[[f, 1.0, 0.0, 0.1]] for f in range(5)], F32)  # (5, 1, 4)
    att = np.array([[0.0, 1.0, 3.0, 0.2, 2.5]], F32)  # at z = 3
    sp = placement(0.5, 0.0, np.pi / 2)  # yaw π/2: x' = z + 0.5, z' = -x
    d, t, b, k = backend.pair_min_distance(att, [0, 1], es, [0, 5], [0, 1], [0], [0.0], [0.0],
                                           [1.0], sp[None], [0])
    # body at local (2.5, 1, 0) → query (0.5 + 0, 1, -2.5); distance to (0, 1, 3) minus radii
    want = np.hypot(0.5, 5.5) - 0.3
    assert_same(d, np.array([want], F32), "hand distance")
    assert t[0] == F32(2.5) and b[0] == 0 and k[0] == 0


def test_pair_min_distance_empty(backend):
    args = list(distance_inputs(0))
    args[4] = np.array([0], np.int32)  # no pairs
    args[5:10] = [a[:0] for a in args[5:10]]
    args[10] = args[10][:0]
    out = backend.pair_min_distance(*args)
    assert all(len(o) == 0 for o in out)


# --------------------------------------------------------------------------- checks, registry

def test_validation_errors(ref):
    cfg = MaskConfig()
    s = np.zeros((2, 4), F32)
    with pytest.raises(ValueError, match=r"spheres must have shape \(\*, 4\)"):
        ref.rasterise(np.zeros((2, 3), F32), [0, 2], identity_placement(1), cfg)
    with pytest.raises(ValueError, match=r"set_offsets must be non-decreasing: set_offsets\[2\]"):
        ref.rasterise(s, [0, 2, 1, 2], identity_placement(3), cfg)
    with pytest.raises(ValueError, match=r"set_offsets\[-1\] = 1"):
        ref.rasterise(s, [0, 1], identity_placement(1), cfg)
    with pytest.raises(ValueError, match=r"spheres\[1\] has a negative radius -1"):
        ref.rasterise(np.array([[0, 0, 0, 1], [0, 0, 0, -1]], F32), [0, 2],
                      identity_placement(1), cfg)
    with pytest.raises(ValueError, match=r"spheres\[0, 1\] = nan"):
        ref.rasterise(np.array([[0, np.nan, 0, 1]], F32), [0, 1], identity_placement(1), cfg)
    with pytest.raises(ValueError, match="set_offsets must have an integer dtype"):
        ref.rasterise(s, np.array([0.0, 2.0]), identity_placement(1), cfg)
    att, att_off, body, avoid, pa, pm, pp, pw = overlap_inputs(0, cfg)
    bad = pa.copy()
    bad[4] = 99
    with pytest.raises(ValueError, match=r"pair_attack\[4\] = 99 is out of range \[0, 5\)"):
        ref.pair_overlap(att, att_off, body, avoid, bad, pm, pp, pw, cfg)
    with pytest.raises(ValueError, match="body_masks must be uint32"):
        ref.pair_overlap(att, att_off, body.astype(np.int64), avoid, pa, pm, pp, pw, cfg)
    w = pw.copy()
    w[5] = [1.0, 0.0]
    with pytest.raises(ValueError, match=r"pair_window\[5\].*t0 > t1"):
        ref.pair_overlap(att, att_off, body, avoid, pa, pm, pp, w, cfg)
    args = list(distance_inputs(0))
    s_off = args[4].copy()
    s_off[3] = s_off[2]
    args2 = args[:4] + [s_off] + args[5:]
    with pytest.raises(ValueError, match="pair 2 has no path segment"):
        ref.pair_min_distance(*args2)
    st0 = args[6].copy()
    j = int(np.nonzero(np.diff(args[4]) > 1)[0][0])
    st0[args[4][j] + 1] = st0[args[4][j]] - 1
    with pytest.raises(ValueError, match="seg_t0 must not decrease"):
        ref.pair_min_distance(*(args[:6] + [st0] + args[7:]))
    with pytest.raises(ValueError, match="multiple of 128"):
        MaskConfig(res=8)


def opencl_or_skip():
    """A small-work-group OpenCL back end; skips without a device (fails under CI)."""
    return need_backend("opencl", work_group_size=4)


def _passing_index() -> int:
    """Index of the first device that passes the probe (device 0 may be one that fails)."""
    from dodge.backends import _opencl_runtime as R
    return next(i for i, _, res in R.probe_all() if res.ok)


def test_registry():
    with pytest.raises(ValueError, match="unknown back end 'cuda'"):
        get_backend("cuda")
    assert get_backend("numpy") is get_backend("numpy")
    assert get_backend("auto").name in ("opencl", "numba")
    opencl_or_skip()
    with pytest.raises(BackendUnavailable, match="no OpenCL device matches 'no-such-device'"):
        get_backend("opencl", device="no-such-device")
    with pytest.raises(BackendUnavailable, match="index 99 out of range"):
        get_backend("opencl", device=99)


def test_auto_falls_back_to_numba_without_a_warning(monkeypatch, caplog):
    """No OpenCL device: numba, the intended CPU back end, is chosen quietly (issue 15)."""
    import dodge.backends as B
    monkeypatch.delenv("DODGE_OPENCL_DEVICE", raising=False)
    monkeypatch.setattr(B, "_opencl_auto_device", lambda: (None, "test: no device"))
    with caplog.at_level("INFO", logger="dodge.backends"):
        assert get_backend("auto").name == "numba"
        assert get_backend("auto", work_group_size=4).name == "numba"
    assert not [r for r in caplog.records if r.levelno >= 30]
    assert any("test: no device" in r.getMessage() for r in caplog.records)


def test_auto_prefers_a_gpu_and_numba_on_a_cpu(monkeypatch):
    import dodge.backends as B
    monkeypatch.delenv("DODGE_OPENCL_DEVICE", raising=False)
    monkeypatch.setattr(B, "_opencl_auto_device", lambda: (object(), ""))
    monkeypatch.setattr(B, "_is_gpu", lambda dev: False)
    assert get_backend("auto").name == "numba"            # OpenCL on the CPU only: numba
    opencl_or_skip()
    ok = _passing_index()
    assert get_backend("auto", device=ok).name == "opencl"  # a named device is used
    monkeypatch.setattr(B, "_is_gpu", lambda dev: True)
    assert get_backend("auto").name == "opencl"            # a GPU is used


def test_opencl_device_from_environment(monkeypatch):
    opencl_or_skip()
    monkeypatch.setenv("DODGE_OPENCL_DEVICE", "no-such-device")
    with pytest.raises(BackendUnavailable, match="no OpenCL device matches 'no-such-device'"):
        get_backend("opencl")
    monkeypatch.setenv("DODGE_OPENCL_DEVICE", str(_passing_index()))
    assert get_backend("opencl").name == "opencl"


def test_opencl_builds_with_werror():
    be = opencl_or_skip()
    progs = be.impl.build_all(("-Werror",))
    assert set(progs) == {"raster.cl", "overlap.cl", "distance.cl"}


def test_placement_helpers():
    p = placement(0.3, -0.2, np.pi / 2)
    assert_same(apply_placement(p, np.array([[0, 0, 1.0]])), np.array([[1.3, 0, -0.2]], F32),
                "yaw turns +Z to +X")
    a, b = placement(0.1, 0.2, 2.9), placement(-0.4, 0.7, -1.3)
    pts = np.random.default_rng(0).uniform(-1, 1, (5, 3)).astype(F32)
    assert_same(apply_placement(compose(a, b), pts), apply_placement(a, apply_placement(b, pts)),
                "compose", atol=1e-6)
    assert_same(apply_placement(invert(a), apply_placement(a, pts)), pts, "invert", atol=1e-6)
    img = np.random.default_rng(1).random((3, 16, 16)) < 0.3
    assert (unpack_bits(pack_bits(img), 16) == img).all()
    assert pack_bits(np.eye(16, dtype=bool)[None])[0, 0] == 1 | (1 << 17)


def test_numba_bodies_without_jit(tmp_path):
    """The numba kernels run as plain Python (NUMBA_DISABLE_JIT=1) and agree with the spec."""
    code = (
        "import numpy as np\n"
        "from tests.test_kernels import *\n"
        "cfg = CFGS['res16']\n"
        "a = overlap_inputs(0, cfg, P=5)\n"
        "nb, rf = get_backend('numba'), get_backend('numpy')\n"
        "g, w = nb.pair_overlap(*a, cfg), rf.pair_overlap(*a, cfg)\n"
        "assert all((g[k] == w[k]).all() for k in w)\n"
        "d = distance_inputs(1, P=3)\n"
        "assert np.allclose(nb.pair_min_distance(*d)[0], rf.pair_min_distance(*d)[0], atol=1e-5)\n"
        "print('ok')\n"
    )
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    r = subprocess.run([sys.executable, "-c", code], env=env, cwd=root, capture_output=True,
                       text=True, timeout=300, check=False)
    assert r.returncode == 0 and "ok" in r.stdout, r.stderr[-3000:]


def test_opencl_build_failure_carries_the_log(tmp_path, monkeypatch):
    be = opencl_or_skip()
    from dodge.backends._opencl_runtime import KernelBuildError
    (tmp_path / "broken.cl").write_text("__kernel void k(__global int *a) { a[0] = nope; }\n")
    monkeypatch.setenv("DODGE_KERNEL_DIR", str(tmp_path))
    with pytest.raises(KernelBuildError, match="broken.cl") as info:
        be.impl.rt.build("broken.cl")
    assert "nope" in info.value.log


def test_opencl_keeps_large_arrays_on_the_device(ref):
    """The graph's large arrays are uploaded once and reused; another array is not mixed up."""
    be = opencl_or_skip()
    rt = be.impl.rt
    cfg = MaskConfig()
    att, att_off, body, avoid, pa, pm, pp, pw = overlap_inputs(4, cfg, P=30, M=4)
    big_b = np.ascontiguousarray(np.tile(body, (40, 1, 1)))    # 160 masks: 2.3 MB
    big_v = np.ascontiguousarray(np.tile(avoid, (40, 1, 1)))
    assert big_b.nbytes >= rt.KEEP_MIN_BYTES
    args = (att, att_off, big_b, big_v, pa, pm + 4 * 17, pp, pw)
    want = ref.pair_overlap(*args, cfg)
    for _ in range(2):
        got = be.pair_overlap(*args, cfg)
        for k in want:
            assert_same(got[k], want[k], f"kept {k}")
    kept = [v[0] for v in rt._kept.values()]
    assert any(a is big_b for a in kept) and any(a is big_v for a in kept)
    other = np.ascontiguousarray(big_v[::-1])                  # new content, new array
    args2 = (att, att_off, other, big_v, pa, pm, pp, pw)
    want2, got2 = ref.pair_overlap(*args2, cfg), be.pair_overlap(*args2, cfg)
    for k in want2:
        assert_same(got2[k], want2[k], f"fresh {k}")
