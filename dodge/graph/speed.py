"""Speed flags of each edge (DESIGN.md §4 "Speed flags", paper §4.2).

An edge may be played faster when its end effectors barely move (it looks
the same sped up) and slower when they move fast (a slowed punch or step
still reads as one).  Measured in the edge's local frame over windows of
``speed_window_s``: *slow* if no effector moves ``slow_m`` within any
window, *fast* if some effector moves ``fast_m`` within a window, *static*
if none moves ``static_m`` over the whole edge.  Slow or static → may be
sped up; fast or static → may be slowed down.
"""
from __future__ import annotations

import numpy as np

SLOW, FAST, STATIC, SPEEDUP_OK, SLOWDOWN_OK, TRANSITION = 1, 2, 4, 8, 16, 32
FLAG_NAMES = {SLOW: "slow", FAST: "fast", STATIC: "static", SPEEDUP_OK: "speedup_ok",
              SLOWDOWN_OK: "slowdown_ok", TRANSITION: "transition"}


def window_motion(p: np.ndarray, w: int) -> float:
    """Largest distance (m) any point moves between two frames ≤ ``w`` apart.

    ``p`` is ``(n, k, 3)`` metres (n frames, k effectors, edge frame).
    """
    n = p.shape[0]
    best = 0.0
    for lag in range(1, min(w, n - 1) + 1):
        d = np.linalg.norm(p[lag:] - p[:-lag], axis=-1)
        best = max(best, float(d.max()))
    return best


def total_motion(p: np.ndarray) -> float:
    """Largest distance (m) between any two frames of any one effector."""
    n = p.shape[0]
    best = 0.0
    for a in range(0, n, 512):  # chunked so long edges stay in bounded memory
        d = np.linalg.norm(p[a:a + 512, None] - p[None, :], axis=-1)
        best = max(best, float(d.max()) if d.size else 0.0)
    return best


def speed_flags(eff_pos: np.ndarray, frame_offsets: np.ndarray, fps: float, cfg) -> np.ndarray:
    """``(E,)`` uint8 flag bits for every edge.

    ``eff_pos (TF, k, 3)`` float32 metres: end-effector positions of all edge
    frames in their edges' local frames; ``frame_offsets (E+1,)`` CSR.
    A window extends one frame past the edge where the next edge continues
    smoothly, so it is measured within the edge only.
    """
    w = max(1, int(round(cfg.speed_window_s * fps)))
    E = len(frame_offsets) - 1
    out = np.zeros(E, np.uint8)
    for e in range(E):
        p = eff_pos[frame_offsets[e]:frame_offsets[e + 1]].astype(np.float64)
        wm = window_motion(p, w)
        # total motion >= window motion, so it only needs computing when small
        tm = wm if wm >= cfg.static_m else total_motion(p)
        f = 0
        if wm < cfg.slow_m:
            f |= SLOW
        if wm >= cfg.fast_m:
            f |= FAST
        if tm < cfg.static_m:
            f |= STATIC
        if f & (SLOW | STATIC):
            f |= SPEEDUP_OK
        if f & (FAST | STATIC):
            f |= SLOWDOWN_OK
        out[e] = f
    return out
