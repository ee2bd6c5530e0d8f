"""Kovar frame distance and transition candidates (DESIGN.md §4 "Motion graph").

Every back end is checked against the slow references in ``tests/naive.py``
on seeded synthetic motion; one test runs on the real boxing capture.
"""
from __future__ import annotations

import numpy as np
import pytest

from dodge.errors import BackendUnavailable
from dodge.graph.distance import (
    BACKENDS,
    frame_distance,
    kovar_align,
    pair_distance,
    taper_weights,
    window_frames,
)
from dodge.graph.transitions import TransitionConfig, allowed_windows, find_transitions

from .backend_util import unavailable
from .naive import kovar_distance_slow, local_minima_slow, transitions_slow

RTOL, ATOL = 1e-4, 1e-6  # RMS metres: relative, and absolute near zero


_WHY_NOT: dict = {}


def _why_not(name):
    """Why back end ``name`` cannot run here (None: it can); tried once, inside a test."""
    if name not in _WHY_NOT:
        try:
            frame_distance(np.zeros((1, 1, 3)), np.zeros((1, 1, 3)), K=1, backend=name)
            _WHY_NOT[name] = None
        except BackendUnavailable as exc:
            _WHY_NOT[name] = str(exc)
    return _WHY_NOT[name]


@pytest.fixture(autouse=True)
def _backend_usable(request):
    """Skips (fails under CI) a test whose ``backend`` parameter cannot run here."""
    callspec = getattr(request.node, "callspec", None)
    name = callspec.params.get("backend") if callspec is not None else None
    if isinstance(name, str) and name in BACKENDS and _why_not(name):
        unavailable(f"frame_distance back end {name} unavailable here: {_why_not(name)}")


#: every back end; "opencl" is marked and, where it cannot run, skips with the reason
#: (fails under CI) when the test starts, never at collection
BACKEND_NAMES = [pytest.param(n, marks=[pytest.mark.opencl] if n == "opencl" else [])
                 for n in sorted(BACKENDS)]


def assert_close(got, want, rtol=RTOL, atol=ATOL):
    got, want = np.asarray(got, np.float64), np.asarray(want, np.float64)
    bad = ~np.isclose(got, want, rtol=rtol, atol=atol)
    if bad.any():
        idx = np.argwhere(bad)[:5].tolist()
        raise AssertionError(f"{bad.sum()} values differ, e.g. at {idx}: "
                             f"{got[bad][:5]} vs {want[bad][:5]}")


def rigid(P, theta, x0, z0):
    """Apply ``Ry(theta)`` then a ground translation to ``(..., 3)`` points."""
    c, s = np.cos(theta), np.sin(theta)
    out = np.array(P, np.float64, copy=True)
    out[..., 0] = c * P[..., 0] + s * P[..., 2] + x0
    out[..., 2] = -s * P[..., 0] + c * P[..., 2] + z0
    return out


def smooth_clip(rng, F, J=6, fps=15.0):
    """Joint positions ``(F, J, 3)`` float32: sums of slow sinusoids, standing height."""
    t = np.arange(F) / fps
    P = np.zeros((F, J, 3))
    for j in range(J):
        for c in range(3):
            for _ in range(3):
                f = rng.uniform(0.1, 1.2)
                P[:, j, c] += rng.uniform(0.05, 0.3) * np.sin(2 * np.pi * f * t + rng.uniform(0, 7))
        P[:, j, 1] += 0.2 + 0.3 * j
    return P.astype(np.float32)


@pytest.fixture(scope="module")
def clips():
    rng = np.random.default_rng(7)
    A = rng.normal(size=(40, 5, 3)).astype(np.float32)
    B = rigid(rng.normal(size=(33, 5, 3)), 2.1, 4.0, -7.0).astype(np.float32)
    return A, B


# ---------------------------------------------------------------- distance


@pytest.mark.parametrize("backend", BACKEND_NAMES)
@pytest.mark.parametrize("weights", ["uniform", "random", "taper"])
@pytest.mark.parametrize("K", [1, 2, 7])
def test_matrix_equals_slow_closed_form(clips, backend, weights, K):
    A, B = clips
    rng = np.random.default_rng(K)
    wj = rng.uniform(0.2, 2.0, 5) if weights != "uniform" else None
    wk = {"uniform": None, "random": rng.uniform(0.1, 1.0, K), "taper": taper_weights(K)}[weights]
    D = frame_distance(A, B, wj=wj, wk=wk, K=K, backend=backend)
    assert D.shape == (40 - K + 1, 33 - K + 1) and D.dtype == np.float32
    for i, j in zip(rng.integers(0, D.shape[0], 12), rng.integers(0, D.shape[1], 12)):
        assert_close(D[i, j], kovar_distance_slow(A, B, i, j, K, wj, wk))


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_backends_agree_on_a_larger_matrix(backend):
    rng = np.random.default_rng(1)
    A, B = smooth_clip(rng, 300, J=9), smooth_clip(rng, 170, J=9) + np.float32(5.0)
    ref = frame_distance(A, B, K=6, backend="numpy")
    got = frame_distance(A, B, K=6, backend=backend)
    assert_close(got, ref, rtol=1e-5)
    ii, jj = rng.integers(0, ref.shape[0], 300), rng.integers(0, ref.shape[1], 300)
    assert_close(pair_distance(A, B, ii, jj, K=6), ref[ii, jj], rtol=1e-5)


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_blocks_equal_the_whole_matrix(backend, clips):
    A, B = clips
    full = frame_distance(A, B, K=3, backend=backend)
    for rows, cols in [((0, 1), (0, 31)), ((5, 38), (7, 8)), (slice(3, 20), range(31)),
                       ((38, 38), (0, 31))]:
        part = frame_distance(A, B, K=3, backend=backend, rows=rows, cols=cols)
        r = rows if isinstance(rows, slice) else slice(*rows) if isinstance(rows, tuple) else rows
        c = slice(*cols) if isinstance(cols, tuple) else slice(cols.start, cols.stop)
        assert_close(part, full[r, c], rtol=1e-6)


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_rigid_copy_is_at_zero_and_align_recovers_the_motion(backend):
    rng = np.random.default_rng(2)
    A = smooth_clip(rng, 60) + np.float32([3.0, 0.0, -2.0])
    B = rigid(A, -0.7, 1.5, 4.0).astype(np.float32)  # B = T0 A
    D = frame_distance(A, B, K=5, backend=backend)
    assert np.all(np.diag(D) < 2e-5)
    assert np.all(np.delete(D, np.arange(0, D.size, D.shape[1] + 1)) > np.diag(D).max())
    theta, x0, z0 = kovar_align(A[10:15], B[10:15], np.ones((5, 6)))
    # T = T0^-1 moves B back onto A
    assert_close(rigid(B[10:15], theta, x0, z0), A[10:15], atol=2e-5)
    assert np.isclose(theta, 0.7, atol=1e-5)


def test_vertical_offset_is_not_aligned_away():
    rng = np.random.default_rng(3)
    A = smooth_clip(rng, 30)
    D = frame_distance(A, A + np.float32([0.0, 0.25, 0.0]), K=4)
    assert_close(np.diag(D), np.full(27, 0.25), rtol=1e-5)


@pytest.mark.parametrize("backend", BACKEND_NAMES)
def test_symmetric(backend, clips):
    A, B = clips
    wk = np.linspace(0.3, 1.0, 4)
    AB = frame_distance(A, B, wk=wk[::-1].copy(), backend=backend)
    BA = frame_distance(B, A, wk=wk[::-1].copy(), backend=backend)
    assert_close(AB, BA.T, rtol=1e-5)
    AA = frame_distance(A, A, K=4, backend=backend)
    assert_close(AA, AA.T, rtol=1e-5)
    assert np.all(np.diag(AA) < 1e-5)


def test_kovar_align_batch_and_degenerate():
    rng = np.random.default_rng(4)
    P = rng.normal(size=(3, 2, 4, 6, 3))
    w = rng.uniform(0.5, 1.5, (4, 6))
    th, x0, z0 = kovar_align(P, rigid(P, 0.4, 1.0, 2.0), w)
    assert th.shape == (3, 2)
    assert_close(th, np.full((3, 2), -0.4))
    # all points on the vertical axis: any angle is optimal, theta is 0
    V = np.zeros((2, 3, 3))
    V[..., 1] = rng.uniform(0, 2, (2, 3))
    th, x0, z0 = kovar_align(V, V, np.ones((2, 3)))
    assert th == 0.0 and x0 == 0.0 and z0 == 0.0
    with pytest.raises(ValueError, match="agree"):
        kovar_align(P, P, np.ones((3, 6)))


def test_window_helpers():
    assert window_frames(60) == 20 and window_frames(120) == 40 and window_frames(1) == 1
    t = taper_weights(9)
    assert np.all(t > 0) and np.argmax(t) == 4 and np.allclose(t, t[::-1])
    assert np.allclose(taper_weights(1), [1.0])
    with pytest.raises(ValueError, match="fps"):
        window_frames(0)


def test_bad_inputs_name_the_field(clips):
    A, B = clips
    bad = A.copy()
    bad[3, 2, 1] = np.nan
    with pytest.raises(ValueError, match=r"A\[3, 2, 1\] is not finite"):
        frame_distance(bad, B, K=2)
    with pytest.raises(ValueError, match=r"B: joint positions must be \(F, J, 3\)"):
        frame_distance(A, B[..., :2], K=2)
    with pytest.raises(ValueError, match="joints"):
        frame_distance(A, B[:, :4], K=2)
    with pytest.raises(ValueError, match="K is required|K .window length in frames. is required"):
        frame_distance(A, B)
    with pytest.raises(ValueError, match="fewer than the window"):
        frame_distance(A, B, K=34)
    with pytest.raises(ValueError, match=r"wk must have shape \(3,\)"):
        frame_distance(A, B, K=3, wk=np.ones(4))
    with pytest.raises(ValueError, match=r"wj\[1\] must be finite and >= 0"):
        frame_distance(A, B, K=3, wj=[1, -1, 1, 1, 1])
    with pytest.raises(ValueError, match="all zero"):
        frame_distance(A, B, K=3, wj=np.zeros(5))
    with pytest.raises(ValueError, match="rows .* outside"):
        frame_distance(A, B, K=3, rows=(0, 39))
    with pytest.raises(ValueError, match="contiguous"):
        frame_distance(A, B, K=3, cols=slice(0, 10, 2))
    with pytest.raises(ValueError, match="unknown backend"):
        frame_distance(A, B, K=3, backend="cuda")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DODGE_OPENCL_DEVICE", "no-such-device-anywhere")
        with pytest.raises(BackendUnavailable):
            frame_distance(A, B, K=3, backend="opencl")
    with pytest.raises(ValueError, match=r"j\[0\] = 31 is not a window start"):
        pair_distance(A, B, [0], [31], K=3)


# ---------------------------------------------------------------- transitions


@pytest.fixture(scope="module")
def motion_set():
    """Three clips at 15 fps (K = 5) with noisy rigid re-visits of each other's frames."""
    rng = np.random.default_rng(11)
    c0, c1, c2 = (smooth_clip(rng, F) for F in (70, 90, 55))
    c1[30:55] = rigid(c0[10:35], 0.8, 1.0, -1.0) + rng.normal(0, 0.005, (25, 6, 3))
    c1[70:85] = rigid(c1[5:20], -2.0, 0.3, 0.0) + rng.normal(0, 0.005, (15, 6, 3))
    c2[5:25] = c0[40:60] + rng.normal(0, 0.005, (20, 6, 3))
    return [c0, c1, c2]


def test_local_minimum_reference_on_a_tiny_matrix():
    D = np.array([[3, 1, 2, 2], [4, 5, 6, 2], [0, 7, 8, 9]], np.float32)
    # ties count: the two 2s at the right edge are both minima of their neighbourhoods
    assert local_minima_slow(D, 1).tolist() == [[False, True, False, True],
                                                [False, False, False, True],
                                                [True, False, False, False]]
    assert local_minima_slow(D, 0).all()


@pytest.mark.parametrize("n", [0, 1, 3])
def test_both_local_minimum_kernels_equal_the_scan(n):
    from dodge.backends import _distance_numba as nb
    rng = np.random.default_rng(n)
    D = rng.integers(0, 6, (23, 17)).astype(np.float32)  # many ties
    want = local_minima_slow(D, n)
    ii, jj = (v.ravel().astype(np.int64) for v in np.indices(D.shape))
    direct, filtered = np.empty(ii.size, bool), np.empty(ii.size, bool)
    nb.local_minima_direct(D, n, ii, jj, direct)
    rowmin = np.full_like(D, np.nan)
    nb.row_min_filter(D, n, np.arange(23, dtype=np.int64), rowmin)
    nb.local_minima_at(D, rowmin, n, ii, jj, filtered)
    assert direct.reshape(D.shape).tolist() == want.tolist()
    assert filtered.reshape(D.shape).tolist() == want.tolist()


_SLOW: dict = {}


@pytest.mark.parametrize("backend", BACKEND_NAMES)
@pytest.mark.parametrize("block,neighbourhood,threshold", [(23, None, 10.0), (7, 2, 10.0),
                                                          (1000, 3, 0.05), (16, 0, 0.03)])
def test_transitions_equal_brute_force_across_block_borders(motion_set, backend, block,
                                                            neighbourhood, threshold):
    rng = np.random.default_rng(block)
    exclude = [rng.random(p.shape[0]) < 0.03 for p in motion_set]
    cfg = TransitionConfig(threshold=threshold, neighbourhood=neighbourhood, block=block,
                           backend=backend, exclude=exclude)
    tr = find_transitions(motion_set, 15.0, cfg)
    if block not in _SLOW:  # the brute force does not depend on the back end
        _SLOW[block] = transitions_slow(motion_set, 15.0, cfg)
    want = _SLOW[block]
    assert len(want) > 0
    assert tr.as_tuples() == want
    assert tr.stats["kept"] == len(tr) and tr.stats["pairs_core"] == sum(
        (p.shape[0] - 4) * (q.shape[0] - 4) for p in motion_set for q in motion_set)
    K = tr.K
    for a, i, b, j in want:  # excluded frames never appear
        assert not exclude[a][i:i + K].any() and not exclude[b][j:j + K].any()
        assert a != b or abs(i - j) >= K


def test_planted_near_copy_is_found_with_its_alignment(motion_set):
    rng = np.random.default_rng(5)
    A, B = smooth_clip(rng, 120), smooth_clip(rng, 150)
    K = 5
    T0 = (1.1, -2.0, 0.5)
    B[70:70 + K] = rigid(A[40:40 + K], *T0) + rng.normal(0, 1e-3, (K, 6, 3))
    cfg = TransitionConfig(threshold=0.02, block=32)
    tr = find_transitions([A, B], 15.0, cfg)
    got = tr.as_tuples()
    assert (0, 40, 1, 70) in got and (1, 70, 0, 40) in got
    k = got.index((0, 40, 1, 70))
    assert tr.dist[k] < 3e-3 and tr["dist"] is tr.dist and tr["K"] == K
    with pytest.raises(KeyError, match="fields are"):
        tr["nope"]
    # the landing window, moved by (theta, x0, z0), lies on the leaving one
    moved = rigid(B[70:75], tr.theta[k], tr.x0[k], tr.z0[k])
    assert np.sqrt(((moved - A[40:45]) ** 2).sum(-1).mean()) == pytest.approx(tr.dist[k], abs=1e-5)
    assert tr.theta[k] == pytest.approx(-1.1, abs=1e-2)
    # excluding one landing frame removes exactly that transition's windows
    ex = [np.zeros(len(A), bool), np.zeros(len(B), bool)]
    ex[1][74] = True
    tr2 = find_transitions([A, B], 15.0, TransitionConfig(threshold=0.02, block=32, exclude=ex))
    assert (0, 40, 1, 70) not in tr2.as_tuples() and (1, 70, 0, 40) not in tr2.as_tuples()


def test_allowed_windows():
    ex = np.zeros(12, bool)
    ex[5] = True
    assert allowed_windows(ex, 12, 3).tolist() == [True, True, True, False, False, False,
                                                   True, True, True, True]
    assert allowed_windows(None, 2, 3).size == 0


def test_transition_config_errors(motion_set):
    with pytest.raises(ValueError, match="threshold"):
        TransitionConfig(threshold=0)
    with pytest.raises(ValueError, match="neighbourhood"):
        TransitionConfig(neighbourhood=-1)
    with pytest.raises(ValueError, match="block"):
        TransitionConfig(block=0)
    with pytest.raises(ValueError, match="backend"):
        TransitionConfig(backend="gpu")
    with pytest.raises(ValueError, match=r"joint_weights\[2\]"):
        TransitionConfig(joint_weights=[1, 1, np.nan])
    with pytest.raises(ValueError, match=r"exclude\[0\] must be a 1-D bool"):
        TransitionConfig(exclude=[np.zeros(5)])
    with pytest.raises(ValueError, match="3 clips"):
        find_transitions(motion_set, 15.0, TransitionConfig(exclude=[np.zeros(70, bool)]))
    with pytest.raises(ValueError, match=r"exclude\[1\] has shape"):
        find_transitions(motion_set, 15.0, TransitionConfig(
            exclude=[np.zeros(70, bool), np.zeros(3, bool), np.zeros(55, bool)]))
    with pytest.raises(ValueError, match="6 joints"):
        find_transitions(motion_set, 15.0, TransitionConfig(joint_weights=[1.0] * 5))
    with pytest.raises(ValueError, match=r"positions_list\[1\] has 5 joints"):
        find_transitions([motion_set[0], motion_set[1][:, :5]], 15.0)
    short = find_transitions([motion_set[0][:3]], 15.0)  # fewer frames than K: no windows
    assert len(short) == 0 and short.i.dtype == np.int32


# ---------------------------------------------------------------- real data


def _boxing_positions(path, frames):
    try:
        from dodge.motion.bvh import load_bvh
        return load_bvh(path, scale=0.01).positions()[:frames]
    except ImportError:
        pybvh = pytest.importorskip("pybvh")
        return (pybvh.read_bvh_file(str(path)).joint_positions()[:frames] * 0.01).astype(
            np.float32)


@pytest.mark.realdata
def test_real_boxing_backends_and_slow_reference_agree(boxing):
    A = _boxing_positions(boxing / "box-1.bvh", 400)
    B = _boxing_positions(boxing / "box-2.bvh", 300)
    K = 20
    ref = frame_distance(A, B, K=K, backend="numpy")
    for name in (n for n in sorted(BACKENDS) if _why_not(n) is None):
        assert_close(frame_distance(A, B, K=K, backend=name), ref, rtol=1e-5)
    rng = np.random.default_rng(0)
    for i, j in zip(rng.integers(0, ref.shape[0], 3), rng.integers(0, ref.shape[1], 3)):
        assert_close(ref[i, j], kovar_distance_slow(A, B, i, j, K, check=False))
    assert 0.01 < np.median(ref) < 1.0  # real poses: centimetres to decimetres apart
