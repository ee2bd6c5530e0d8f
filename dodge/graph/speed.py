"""Speed flags of frames and edges (DESIGN.md §4 "Speed flags", paper §4.2).

Motion may be played faster where its end effectors barely move (it looks
the same sped up) and slower where they move fast (a slowed punch or step
still reads as one).  Flags belong to *frames* of the source motion and are
measured over fixed windows centred on each frame (issue 11), so splitting
an edge never changes what may be retimed: *slow* if no effector moves
``slow_m`` within the ``speed_window_s`` window, *fast* if one moves
``fast_m`` within it, *static* if none moves ``static_m`` within the longer
``static_window_s`` window.  Slow or static → may be sped up; fast or
static → may be slowed down.  An edge's flags are those all its frames
share (SPEEDUP_OK / SLOWDOWN_OK / SLOW / STATIC: every frame; FAST: any).
"""
from __future__ import annotations

import math

import numba as nb
import numpy as np

SLOW, FAST, STATIC, SPEEDUP_OK, SLOWDOWN_OK, TRANSITION = 1, 2, 4, 8, 16, 32
FLAG_NAMES = {SLOW: "slow", FAST: "fast", STATIC: "static", SPEEDUP_OK: "speedup_ok",
              SLOWDOWN_OK: "slowdown_ok", TRANSITION: "transition"}


def speed_flags(eff_pos: np.ndarray, frame_offsets: np.ndarray, fps: float, cfg) -> np.ndarray:
    """``(E,)`` uint8 flag bits for every edge, each edge measured on its own frames.

    ``eff_pos (TF, k, 3)`` float32 metres: end-effector positions of all edge
    frames in their edges' local frames; ``frame_offsets (E+1,)`` CSR.  The
    graph build measures clip edges on their source clips instead
    (:func:`frame_speed_flags`), so their flags do not depend on the split.
    """
    fr = np.concatenate([frame_speed_flags(eff_pos[frame_offsets[e]:frame_offsets[e + 1]], fps,
                                           cfg) for e in range(len(frame_offsets) - 1)]) \
        if len(frame_offsets) > 1 else np.zeros(0, np.uint8)
    return edge_flags_of(fr, frame_offsets)


@nb.njit(cache=True)
def _window_motion(p, h):
    """``(F,)``: largest distance (m) any effector moves between two frames of the
    window ``[f-h, f+h]`` (clamped to the motion) around each frame ``f``.

    ``p (F, k, 3)`` metres, one contiguous motion.
    """
    F, k, _ = p.shape
    out = np.zeros(F)
    for f in range(F):
        lo = max(0, f - h)
        hi = min(F - 1, f + h)
        best = 0.0
        for i in range(lo, hi + 1):
            for j in range(i + 1, hi + 1):
                for e in range(k):
                    d = math.sqrt((p[j, e, 0] - p[i, e, 0]) ** 2 + (p[j, e, 1] - p[i, e, 1]) ** 2
                                  + (p[j, e, 2] - p[i, e, 2]) ** 2)
                    if d > best:
                        best = d
        out[f] = best
    return out


def frame_speed_flags(eff_pos: np.ndarray, fps: float, cfg) -> np.ndarray:
    """``(F,)`` uint8 flags of every frame of one contiguous motion.

    ``eff_pos (F, k, 3)`` metres: end-effector positions (any fixed frame).
    Windows are centred on each frame and clamped at the motion's ends.
    """
    p = np.ascontiguousarray(eff_pos, np.float64)
    h = max(1, int(round(cfg.speed_window_s * fps / 2)))
    hs = max(h, int(round(cfg.static_window_s * fps / 2)))
    wm = _window_motion(p, h)
    sm = _window_motion(p, hs)
    f = np.zeros(len(p), np.uint8)
    f[wm < cfg.slow_m] |= SLOW
    f[wm >= cfg.fast_m] |= FAST
    f[sm < cfg.static_m] |= STATIC
    f[(f & (SLOW | STATIC)) != 0] |= SPEEDUP_OK
    f[(f & (FAST | STATIC)) != 0] |= SLOWDOWN_OK
    return f


def edge_flags_of(frame_flags: np.ndarray, frame_offsets: np.ndarray) -> np.ndarray:
    """``(E,)`` uint8 edge flags from per-frame flags (module docstring)."""
    E = len(frame_offsets) - 1
    out = np.zeros(E, np.uint8)
    all_bits = SLOW | STATIC | SPEEDUP_OK | SLOWDOWN_OK
    for e in range(E):
        fr = frame_flags[frame_offsets[e]:frame_offsets[e + 1]]
        if fr.size == 0:
            continue
        out[e] = (np.bitwise_and.reduce(fr) & all_bits) | (np.bitwise_or.reduce(fr) & FAST)
    return out
