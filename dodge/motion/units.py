"""Unit sanity: is a clip in metres?

BVH files carry no unit: CMU boxing is in centimetres, the CMU ASF
conversions in 1/0.45 inch units, Mixamo in centimetres or metres.  A
clip loaded with the wrong ``scale`` gives a standing height of 129 m or
2 cm, and every later stage (body spheres of DESIGN.md §4, attacks in
metres) silently works on nonsense.  :func:`check_units` warns, naming the
``--scale`` option (``scale=`` in Python), when the standing height is
outside :data:`HEIGHT_RANGE`.
"""
from __future__ import annotations

import warnings

import numpy as np

from .skeleton import Clip

__all__ = ["HEIGHT_RANGE", "UnitWarning", "check_units", "standing_height"]

#: Plausible standing heights of a human performer, metres.
HEIGHT_RANGE = (0.5, 2.5)


class UnitWarning(UserWarning):
    """A clip whose size says its lengths are not metres."""


def standing_height(clip: Clip) -> float:
    """Median over frames of the highest joint's height above the lowest, metres.

    Robust to a floor that is not at y = 0 and to crouched frames.
    """
    y = clip.positions()[:, :, 1].astype(np.float64)
    return float(np.median(y.max(axis=1) - y.min(axis=1)))


#: Length units of BVH files met in practice, metres: m, cm, mm, inch, CMU ASF, dm.
_WARNED: set = set()   # (clip name, height) already reported in this process
_UNITS = (1.0, 0.01, 0.001, 0.0254, 0.05644, 0.1)


def _suggest(height_in_file_units: float) -> float:
    """The common unit giving a height in range nearest 1.3 m (the highest joint is
    the head joint, not the top of the head), else a computed one."""
    lo, hi = HEIGHT_RANGE
    ok = [u for u in _UNITS if lo <= height_in_file_units * u <= hi]
    if ok:
        return min(ok, key=lambda u: abs(height_in_file_units * u - 1.3))
    return float(f"{1.3 / height_in_file_units:.2g}")


def check_units(clip: Clip, scale: float = 1.0, source: str | None = None) -> float:
    """Warn (:class:`UnitWarning`) when ``clip`` is not human-sized in metres.

    ``scale`` is the factor the file was read with (to suggest another);
    ``source`` names the file in the message.  Returns the standing height.
    A process warns once per clip name and height: loading a file and then
    building a graph from it (which checks again, for clips made in memory)
    give one warning, not two.
    """
    h = standing_height(clip)
    lo, hi = HEIGHT_RANGE
    key = (clip.name, f"{h:.3g}")
    if np.isfinite(h) and h > 0 and not lo <= h <= hi and key not in _WARNED:
        _WARNED.add(key)
        guess = _suggest(h / scale)
        where = source or clip.name
        warnings.warn(f"{where}: standing height {h:.3g} m is outside {lo:g}-{hi:g} m, so the "
                      f"length unit is probably not {scale:g} m: pass --scale (scale= in Python) "
                      f"with the file's unit in metres, e.g. --scale {guess:g} "
                      "(0.01 for centimetres, 0.05644 for CMU ASF units)",
                      UnitWarning, stacklevel=1)
    return h
