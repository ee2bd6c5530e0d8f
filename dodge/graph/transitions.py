"""Transition candidates of the motion graph: local minima of the distance matrix.

Why it exists: DESIGN.md §4 "Motion graph" (Kovar, Gleicher & Pighin 2002,
§3.1-3.2) builds transitions where a window of one clip is close to a window
of another (or of the same clip) after alignment.  This module scans the
Kovar distance matrix of every ordered clip pair in blocks of bounded
memory, keeps the local minima below a threshold and drops the ones that
would start or land inside an annotated action.

What a transition ``(a, i, b, j)`` is
-------------------------------------
The character leaves clip ``a`` over its window ``i .. i+K-1`` (those ``K``
frames are blended with frames ``j .. j+K-1`` of clip ``b``, aligned onto
``a`` by ``(theta, x0, z0)``) and then plays on from frame ``b[j+K]``.  So:

* it is *allowed* only if every frame ``a[i : i+K]`` and every frame
  ``b[j : j+K]`` is allowed (``exclude[c][f]`` False);
* within one clip (``a == b``) pairs with ``|i - j| < K`` are dropped (the
  diagonal and its neighbours are trivially similar);
* it is a *local minimum* if ``D[i, j] <= D[i', j']`` for every window pair with
  ``|i'-i| <= n`` and ``|j'-j| <= n`` (``n`` = neighbourhood, clipped to the
  matrix), decided on the whole matrix *before* the filters above;
* it is kept if also ``D[i, j] < threshold`` (RMS metres).

A landing at the very last window (``j = F_b - K``) has no frame ``b[j+K]``
to continue at; it is kept here and left to the graph's pruning to the
strongly connected component.

Blocks: :func:`find_transitions` puts all clips into one frame library
(:mod:`dodge.graph.library`) and scans its matrix of global window starts in
tiles of ``block x block`` on and above the diagonal (the distance and the
rules are symmetric), each computed with a margin of ``n`` rows and columns
(the halo) so that its local-minimum decisions see the same neighbourhood
as on the whole matrix, and each reduced to its candidates as soon as it is
made.  Peak memory is one tile, ``(block + 2n)^2`` float32, plus the library
(``3 F J' + 5 G`` float64 for ``F`` frames) and the back end's strip
buffers: the whole ``N x N`` matrix is never held.  The clip-pair scan it
replaced is :func:`find_transitions_pairwise` (same result, tested).  A
value in a margin can differ from the same value computed in its own block
in the last float64 bits (BLAS rounding depends on the block shape); after
rounding to float32 this almost never shows, and it changes a decision only
between two neighbours equal to within that rounding.  ``scheduler=`` runs
the tiles on a Dask cluster (:mod:`dodge.graph.cluster`).
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .distance import (
    BACKENDS,
    _check_positions,
    frame_distance,
    kovar_align,
    taper_weights,
    window_frames,
)

__all__ = ["TransitionConfig", "Transitions", "allowed_windows", "find_transitions",
           "find_transitions_pairwise"]

WINDOW_WEIGHTS = ("uniform", "taper")


@dataclass(frozen=True, eq=False)
class TransitionConfig:
    """Tunables of :func:`find_transitions`.

    Attributes
    ----------
    window_s : float
        Window length in seconds; ``K = max(1, round(window_s * fps))`` frames.
    threshold : float
        Largest RMS point distance (metres, exclusive) of a kept transition.
    neighbourhood : int or None
        Local minima over ``±neighbourhood`` window starts in both clips
        (frames); ``None`` means ``K``.
    joint_weights : (J,) sequence of float >= 0, or None
        Per joint weights of the point cloud (``None``: all ones).
    window_weights : {"uniform", "taper"}
        Per frame weights of the window (:func:`dodge.graph.distance.taper_weights`).
    block : int
        Window starts per block side (memory bound, see the module docstring).
    backend : str
        :func:`dodge.graph.distance.frame_distance` back end.
    exclude : sequence of (F_c,) bool arrays, or None
        Per clip, True where no transition may start or land (annotated
        action ranges, built by the caller).
    """

    window_s: float = 1.0 / 3.0
    threshold: float = 0.05
    neighbourhood: int | None = None
    joint_weights: tuple | None = None
    window_weights: str = "uniform"
    block: int = 2048
    backend: str = "numba"
    exclude: tuple | None = field(default=None, repr=False)

    def __post_init__(self):
        if not (np.isfinite(self.window_s) and self.window_s > 0):
            raise ValueError(f"TransitionConfig.window_s must be > 0 seconds, got {self.window_s}")
        if not (np.isfinite(self.threshold) and self.threshold > 0):
            raise ValueError(f"TransitionConfig.threshold must be > 0 metres, got {self.threshold}")
        n = self.neighbourhood
        if n is not None and (isinstance(n, bool) or not isinstance(n, (int, np.integer))
                              or n < 0):
            raise ValueError(f"TransitionConfig.neighbourhood must be None or an int >= 0, "
                             f"got {n!r}")
        b = self.block
        if isinstance(b, bool) or not isinstance(b, (int, np.integer)) or b < 1:
            raise ValueError(f"TransitionConfig.block must be an int >= 1, got {b!r}")
        if self.window_weights not in WINDOW_WEIGHTS:
            raise ValueError(f"TransitionConfig.window_weights must be one of {WINDOW_WEIGHTS}, "
                             f"got {self.window_weights!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"TransitionConfig.backend must be one of {sorted(BACKENDS)}, "
                             f"got {self.backend!r}")
        if self.joint_weights is not None:
            w = np.asarray(self.joint_weights, np.float64).reshape(-1)
            bad = np.flatnonzero(~np.isfinite(w) | (w < 0))
            if bad.size:
                raise ValueError(f"TransitionConfig.joint_weights[{bad[0]}] must be finite "
                                 f"and >= 0, got {w[bad[0]]}")
            object.__setattr__(self, "joint_weights", tuple(float(v) for v in w))
        if self.exclude is not None:
            ex = []
            for c, e in enumerate(self.exclude):
                e = np.asarray(e)
                if e.ndim != 1 or e.dtype != np.bool_:
                    raise ValueError(f"TransitionConfig.exclude[{c}] must be a 1-D bool array "
                                     f"(F_c,), got dtype {e.dtype} shape {e.shape}")
                e = e.copy()
                e.setflags(write=False)
                ex.append(e)
            object.__setattr__(self, "exclude", tuple(ex))

    def window_frames(self, fps: float) -> int:
        """``K`` for clips at ``fps`` frames per second."""
        return window_frames(fps, self.window_s)


@dataclass(frozen=True, eq=False)
class Transitions:
    """Kept transitions, struct of arrays, sorted by ``(clip_a, i, clip_b, j)``.

    Attributes
    ----------
    clip_a, i, clip_b, j : (T,) int32
        Leave clip ``clip_a`` at window ``i``, land in ``clip_b`` at window ``j``.
    dist : (T,) float32, metres
        RMS point distance of the two windows after alignment.
    theta, x0, z0 : (T,) float32, radians, metres, metres
        :func:`dodge.graph.distance.kovar_align` of the window of ``clip_b`` onto
        the window of ``clip_a`` (world frames of the two clips): the landing
        clip is placed by ``Ry(theta) q + (x0, 0, z0)``.
    K : int
        Window length in frames.
    stats : dict
        ``pairs_evaluated`` (window pairs computed, margins included),
        ``pairs_core``, ``blocks``, ``candidates`` (below threshold and
        allowed), ``kept``, and ``seconds_distance``, ``seconds_minima``,
        ``seconds_align``, ``seconds_total``.
    """

    clip_a: np.ndarray
    i: np.ndarray
    clip_b: np.ndarray
    j: np.ndarray
    dist: np.ndarray
    theta: np.ndarray
    x0: np.ndarray
    z0: np.ndarray
    K: int
    stats: dict

    _FIELDS = ("clip_a", "i", "clip_b", "j", "dist", "theta", "x0", "z0", "K", "stats")

    def __len__(self) -> int:
        return int(self.i.shape[0])

    def __getitem__(self, name: str):
        """Record-style access, ``tr["clip_a"]`` = ``tr.clip_a`` (the fields above)."""
        if name not in self._FIELDS:
            raise KeyError(f"Transitions has no field {name!r}; fields are {self._FIELDS}")
        return getattr(self, name)

    def as_tuples(self) -> list:
        """``[(clip_a, i, clip_b, j), ...]`` as Python ints (handy in tests)."""
        return list(zip(self.clip_a.tolist(), self.i.tolist(), self.clip_b.tolist(),
                        self.j.tolist()))


def allowed_windows(exclude_c: np.ndarray | None, F: int, K: int) -> np.ndarray:
    """``(F-K+1,)`` bool: window ``i`` has no excluded frame in ``[i, i+K)``."""
    n = max(F - K + 1, 0)
    if exclude_c is None:
        return np.ones(n, bool)
    bad = np.concatenate([[0], np.cumsum(exclude_c.astype(np.int64))])
    return (bad[K:K + n] - bad[:n]) == 0


def _check_clips(positions_list):
    if isinstance(positions_list, np.ndarray) or not hasattr(positions_list, "__len__"):
        raise TypeError("positions_list must be a list of (F_c, J, 3) arrays, one per clip")
    if len(positions_list) == 0:
        raise ValueError("positions_list is empty")
    clips = [_check_positions(p, f"positions_list[{c}]") for c, p in enumerate(positions_list)]
    J = clips[0].shape[1]
    for c, p in enumerate(clips):
        if p.shape[1] != J:
            raise ValueError(f"positions_list[{c}] has {p.shape[1]} joints, clip 0 has {J}")
    return clips, J


def _setup(positions_list, fps, cfg):
    """Checked clips, ``K``, ``n``, ``wj``, ``wk`` and the allowed windows per clip."""
    clips, J = _check_clips(positions_list)
    K = cfg.window_frames(fps)
    n = K if cfg.neighbourhood is None else int(cfg.neighbourhood)
    wj = None if cfg.joint_weights is None else np.asarray(cfg.joint_weights)
    if wj is not None and wj.shape != (J,):
        raise ValueError(f"TransitionConfig.joint_weights has {wj.size} entries for {J} joints")
    wk = taper_weights(K) if cfg.window_weights == "taper" else np.ones(K)
    if cfg.exclude is not None:
        if len(cfg.exclude) != len(clips):
            raise ValueError(f"TransitionConfig.exclude has {len(cfg.exclude)} arrays for "
                             f"{len(clips)} clips")
        for c, (e, p) in enumerate(zip(cfg.exclude, clips)):
            if e.shape != (p.shape[0],):
                raise ValueError(f"TransitionConfig.exclude[{c}] has shape {e.shape}, clip {c} "
                                 f"has {p.shape[0]} frames")
    ok = [allowed_windows(None if cfg.exclude is None else cfg.exclude[c], p.shape[0], K)
          for c, p in enumerate(clips)]
    return clips, J, K, n, wj, wk, ok


def _new_stats():
    return {"pairs_evaluated": 0, "pairs_core": 0, "blocks": 0, "candidates": 0, "kept": 0,
            "seconds_distance": 0.0, "seconds_minima": 0.0, "seconds_align": 0.0}


def find_transitions(positions_list, fps: float, config: TransitionConfig | None = None, *,
                     scheduler=None) -> Transitions:
    """Transition candidates between all ordered clip pairs (module docstring).

    The clips become one :class:`dodge.graph.library.FrameLibrary`; its
    window-pair matrix is computed in tiles of ``config.block`` window starts
    (on and above the diagonal: the distance is symmetric), each reduced to
    its local minima as soon as it is made (:func:`dodge.graph.library.tile_minima`),
    so memory stays bounded whatever the number of frames.

    Parameters
    ----------
    positions_list : list of (F_c, J, 3) float arrays, metres, world frame
        Joint positions of each clip (one skeleton, same joint order).
    fps : float
        Frame rate shared by the clips.
    config : TransitionConfig, optional
    scheduler : None, str or dask.distributed.Client, optional
        ``None``: tiles run here.  Otherwise the tiles run on that Dask
        cluster (a scheduler address or a client;
        :func:`dodge.graph.cluster.map_tiles`); the result is the same.

    Returns
    -------
    Transitions
        ``stats`` also has ``seconds_tiles`` (wall time of the tile scan;
        ``seconds_distance`` and ``seconds_minima`` are summed over tiles, on
        the workers when a scheduler is given).
    """
    from .library import FrameLibrary, tile_minima, tiles

    cfg = TransitionConfig() if config is None else config
    t_all = time.perf_counter()
    clips, J, K, n, wj, wk, ok = _setup(positions_list, fps, cfg)
    st = _new_stats()
    lib = FrameLibrary(clips, K, np.ones(J) if wj is None else wj, wk, ok)
    st["pairs_core"] = lib.window_pairs()
    tl = tiles(lib.G, cfg.block)
    st["blocks"] = len(tl)
    t = time.perf_counter()
    if scheduler is None:
        parts = [tile_minima(lib, tile, n, cfg.threshold, cfg.backend) for tile in tl]
    else:
        from .cluster import map_tiles
        parts = map_tiles(scheduler, lib, tl, n, cfg.threshold, cfg.backend)
    st["seconds_tiles"] = time.perf_counter() - t
    found = _found_from_global(lib, parts, st)
    return _finish(found, clips, K, wj, wk, st, t_all)


def _finish(found, clips, K, wj, wk, st, t_all):
    """The found local minima as :class:`Transitions` (aligned), with the stage times."""
    t = time.perf_counter()
    out = _assemble(found, clips, K, wj, wk)
    st["seconds_align"] = time.perf_counter() - t
    st["kept"] = len(out[0])
    st["seconds_total"] = time.perf_counter() - t_all
    return Transitions(*out, K=K, stats=st)


def _found_from_global(lib, parts, st):
    """Tile results (global windows) -> ``[(a, b, i, j, dist), ...]`` per clip pair."""
    gi = np.concatenate([p[0] for p in parts]) if parts else np.zeros(0, np.int64)
    gj = np.concatenate([p[1] for p in parts]) if parts else np.zeros(0, np.int64)
    d = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0, np.float32)
    for p in parts:
        for k in ("pairs_evaluated", "candidates", "seconds_distance", "seconds_minima"):
            st[k] += p[3][k]
    if gi.size == 0:
        return []
    a, i = lib.local(gi)
    b, j = lib.local(gj)
    found = []
    key = a * (len(lib.start)) + b
    order = np.argsort(key, kind="stable")
    key, a, b, i, j, d = key[order], a[order], b[order], i[order], j[order], d[order]
    cuts = np.flatnonzero(np.diff(key)) + 1
    for s, e in zip(np.concatenate([[0], cuts]), np.concatenate([cuts, [key.size]])):
        found.append((int(a[s]), int(b[s]), i[s:e], j[s:e], d[s:e]))
    return found


def find_transitions_pairwise(positions_list, fps: float,
                              config: TransitionConfig | None = None) -> Transitions:
    """The clip-pair by clip-pair scan (before issue 14): one block of
    ``config.block`` window starts at a time per ordered clip pair, each with
    its ``±n`` margin.  Same result as :func:`find_transitions` (tested); kept
    as its independent check and for the benchmark."""
    cfg = TransitionConfig() if config is None else config
    t_all = time.perf_counter()
    clips, J, K, n, wj, wk, ok = _setup(positions_list, fps, cfg)
    st = _new_stats()
    found = []
    for a, A in enumerate(clips):
        for b, B in enumerate(clips):
            NA, NB = ok[a].size, ok[b].size
            if NA == 0 or NB == 0:
                continue
            for r0 in range(0, NA, cfg.block):
                for c0 in range(0, NB, cfg.block):
                    hit = _block(A, B, a == b, r0, min(NA, r0 + cfg.block), c0,
                                 min(NB, c0 + cfg.block), NA, NB, n, K, wj, wk, cfg,
                                 ok[a], ok[b], st)
                    if hit is not None:
                        found.append((a, b) + hit)
    return _finish(found, clips, K, wj, wk, st, t_all)


def _block(A, B, same, r0, r1, c0, c1, NA, NB, n, K, wj, wk, cfg, oka, okb, st):
    """Local minima of one block; returns ``(i, j, dist)`` arrays or None."""
    from ..backends import _distance_numba as nb
    er0, er1 = max(0, r0 - n), min(NA, r1 + n)
    ec0, ec1 = max(0, c0 - n), min(NB, c1 + n)
    t = time.perf_counter()
    D = frame_distance(A, B, wj, wk, K, cfg.backend, rows=(er0, er1), cols=(ec0, ec1))
    st["seconds_distance"] += time.perf_counter() - t
    st["pairs_evaluated"] += D.size
    st["pairs_core"] += (r1 - r0) * (c1 - c0)
    st["blocks"] += 1
    t = time.perf_counter()
    ci, cj = nb.select_candidates(D, r0 - er0, c0 - ec0, r1 - r0, c1 - c0,
                                  np.float32(cfg.threshold), oka[r0:r1], okb[c0:c1], same,
                                  r0 - c0, K)
    st["candidates"] += ci.size
    hit = None
    if ci.size:
        is_min = np.empty(ci.size, np.bool_)
        R = D.shape[0]  # rows within ±n of a candidate row:
        near = (np.bincount(np.maximum(ci - n, 0), minlength=R + 1)
                - np.bincount(np.minimum(ci + n + 1, R), minlength=R + 1))
        rows = np.flatnonzero(np.cumsum(near[:-1]) > 0)
        if ci.size * (2 * n + 1) ** 2 <= rows.size * D.shape[1] * (2 * n + 1):
            nb.local_minima_direct(D, n, ci, cj, is_min)  # few candidates
        else:
            rowmin = np.empty_like(D)
            nb.row_min_filter(D, n, rows, rowmin)
            nb.local_minima_at(D, rowmin, n, ci, cj, is_min)
        ci, cj = ci[is_min], cj[is_min]
        hit = (ci + er0, cj + ec0, D[ci, cj])
    st["seconds_minima"] += time.perf_counter() - t
    return hit


def _assemble(found, clips, K, wj, wk):
    """Concatenate, sort, and align every kept transition with kovar_align."""
    cols = [[] for _ in range(8)]
    J = clips[0].shape[1]
    w = wk[:, None] * (np.ones(J) if wj is None else wj)[None, :]
    k = np.arange(K)
    for a, b, i, j, d in found:
        if i.size == 0:
            continue
        th, x0, z0 = (np.concatenate(v) for v in zip(*(
            kovar_align(clips[a][i[s:s + 2048, None] + k], clips[b][j[s:s + 2048, None] + k], w)
            for s in range(0, i.size, 2048))))
        for lst, v in zip(cols, (np.full(i.size, a), i, np.full(i.size, b), j, d, th, x0, z0)):
            lst.append(v)
    types = [np.int32] * 4 + [np.float32] * 4
    arrs = [np.concatenate(c).astype(t) if c else np.zeros(0, t) for c, t in zip(cols, types)]
    order = np.lexsort((arrs[3], arrs[2], arrs[1], arrs[0]))
    return [x[order] for x in arrs]
