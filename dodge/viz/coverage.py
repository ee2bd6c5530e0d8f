"""Coverage of a motion set: which attack directions and heights it can dodge.

Why this module exists: DESIGN.md §1 names "measuring coverage of a motion
set" as a batch use, and issue 7 asks for coverage heatmaps (azimuth ×
height → share dodged and mean Vd).  The numbers and the picture are kept
apart so that a command-line coverage report (issue 6) can reuse the
binning without matplotlib:

* :func:`character_frame` -- the character's ground frame at a state;
* :func:`attack_geometry` -- where each attack comes from, in the
  character's own frame at the query (azimuth of its first sphere, height of
  its closest approach);
* :func:`coverage_table` -- plain arrays: counts, share dodged and mean Vd
  per (height, azimuth) bin;
* :func:`coverage_heatmap` -- the two heatmaps of such a table.
"""
from __future__ import annotations

import numpy as np

from ._figure import as_float_array, new_figure

__all__ = ["attack_geometry", "character_frame", "coverage_heatmap", "coverage_table"]


def character_frame(graph, state) -> np.ndarray:
    """World ``(x, z, yaw)`` (metres, radians) of the character's ground frame at ``state``.

    Origin under the root at the state's current frame (nearest frame of
    ``state.time``), the root's heading along +Z; placed by ``state.transform``.
    """
    from .. import transform2d as T2
    from ..motion.quat import yaw_of
    state.check(graph)
    a = graph.arrays
    o = a["frame_offsets"]
    e = int(state.edge)
    f = int(np.clip(round(state.time * graph.fps), 0, int(o[e + 1] - o[e]) - 1))
    root = a["frame_root"][o[e] + f].astype(np.float64)
    yaw = float(yaw_of(a["frame_rot"][o[e] + f, 0].astype(np.float64)))
    return T2.compose(np.asarray(state.transform, np.float64), np.array([root[0], root[2], yaw]))


def attack_geometry(graph, states, attacks) -> tuple:
    """Azimuth and height of each attack in the character's frame at its query.

    The character's frame is the ground frame of the root at the state's
    current frame (origin under the root, its heading along +Z), placed in
    the world by ``State.transform``.

    Parameters
    ----------
    graph : MotionGraph
    states : sequence of State (n)
    attacks : sequence of Attack or ``(K, 5)`` arrays (n), world frame

    Returns
    -------
    azimuth : (n,) float64 radians in [-π, π): direction the attack comes
        from (its first sphere) about +Y; 0 = straight ahead, +π/2 = from the
        character's left (+X)
    height : (n,) float64 metres: y of the attack sphere that passes closest
        to the root's vertical axis
    """
    from .. import transform2d as T2
    if len(states) != len(attacks):
        raise ValueError(f"attack_geometry: {len(states)} states but {len(attacks)} attacks")
    az = np.empty(len(states))
    h = np.empty(len(states))
    for i, (st, att) in enumerate(zip(states, attacks)):
        sph = np.asarray(getattr(att, "spheres", att), np.float64)
        if sph.ndim != 2 or sph.shape[1] != 5 or not len(sph):
            raise ValueError(f"attack_geometry: attacks[{i}] must be a non-empty (K, 5) array, "
                             f"got shape {sph.shape}")
        char = character_frame(graph, st)
        loc = T2.apply_points(T2.invert(char), sph[:, :3])
        az[i] = np.arctan2(loc[0, 0], loc[0, 2])
        h[i] = loc[int(np.argmin(np.hypot(loc[:, 0], loc[:, 2]))), 1]
    return T2.wrap_angle(az), h


def coverage_table(azimuth, height, dodged, vd=None, az_bins=12, height_bins=6,
                   height_range=None) -> dict:
    """Bin queries by (height, azimuth): counts, share dodged and mean Vd.

    Parameters
    ----------
    azimuth : (n,) radians (wrapped into [-π, π))
    height : (n,) metres
    dodged : (n,) bool -- the query counts as covered (e.g. ``found``, or
        ``kind == "dodge"``)
    vd : (n,) metres, optional -- Vd (minimum distance) of each query; only
        the dodged queries' values enter the mean
    az_bins : int, or an ascending array of bin edges in radians
    height_bins : int, or an ascending array of edges in metres
    height_range : (lo, hi) metres for integer ``height_bins`` (default:
        the data's range)

    Returns
    -------
    dict of arrays: ``az_edges (A+1,)`` radians, ``height_edges (H+1,)``
    metres, ``n (H, A)`` int64 queries per bin, ``dodged (H, A)`` int64,
    ``share (H, A)`` float64 (NaN where a bin is empty) and ``mean_vd
    (H, A)`` float64 metres (NaN where nothing was dodged).  Values outside
    the height edges are left out (``n`` sums to fewer queries).
    """
    az = as_float_array("azimuth", azimuth, 1)
    hh = as_float_array("height", height, 1)
    dd = np.asarray(dodged)
    if dd.ndim != 1:
        raise ValueError(f"dodged must be 1-D, got shape {dd.shape}")
    dd = dd.astype(bool)
    n = len(az)
    for name, arr in (("height", hh), ("dodged", dd)):
        if len(arr) != n:
            raise ValueError(f"coverage_table: {name} has {len(arr)} values, azimuth has {n}")
    v = None if vd is None else as_float_array("vd", vd, 1)
    if v is not None and len(v) != n:
        raise ValueError(f"coverage_table: vd has {len(v)} values, azimuth has {n}")
    bad = ~np.isfinite(az) | ~np.isfinite(hh)
    if bad.any():
        i = int(np.nonzero(bad)[0][0])
        raise ValueError(f"coverage_table: azimuth[{i}] / height[{i}] is not finite")
    az = (az + np.pi) % (2 * np.pi) - np.pi
    if np.ndim(az_bins) == 0:
        if int(az_bins) < 1:
            raise ValueError(f"coverage_table: az_bins must be >= 1, got {az_bins}")
        ae = np.linspace(-np.pi, np.pi, int(az_bins) + 1)
    else:
        ae = as_float_array("az_bins", az_bins, 1)
    if np.ndim(height_bins) == 0:
        if int(height_bins) < 1:
            raise ValueError(f"coverage_table: height_bins must be >= 1, got {height_bins}")
        lo, hi = height_range if height_range is not None else (
            (hh.min(), hh.max()) if n else (0.0, 2.0))
        if hi <= lo:
            hi = lo + 1e-6
        he = np.linspace(lo, hi, int(height_bins) + 1)
    else:
        he = as_float_array("height_bins", height_bins, 1)
    for name, e in (("az_bins", ae), ("height_bins", he)):
        if len(e) < 2 or np.any(np.diff(e) <= 0):
            raise ValueError(f"coverage_table: {name} edges must be ascending, at least two")
    counts, _, _ = np.histogram2d(hh, az, bins=[he, ae])
    hit, _, _ = np.histogram2d(hh[dd], az[dd], bins=[he, ae])
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(counts > 0, hit / counts, np.nan)
        if v is not None:
            ok = dd & np.isfinite(v)
            s, _, _ = np.histogram2d(hh[ok], az[ok], bins=[he, ae], weights=v[ok])
            c, _, _ = np.histogram2d(hh[ok], az[ok], bins=[he, ae])
            mean_vd = np.where(c > 0, s / np.maximum(c, 1), np.nan)
        else:
            mean_vd = np.full(counts.shape, np.nan)
    return {"az_edges": ae, "height_edges": he, "n": counts.astype(np.int64),
            "dodged": hit.astype(np.int64), "share": share, "mean_vd": mean_vd}


def coverage_heatmap(share, mean_vd, az_edges, height_edges, n=None, title=None, **_ignored):
    """Two heatmaps over azimuth × height: share dodged and mean Vd (cm).

    Takes the arrays of :func:`coverage_table` (``coverage_heatmap(**table)``
    works: unused keys are ignored).

    Parameters
    ----------
    share : (H, A) float, 0..1 (NaN = no query in the bin, drawn grey)
    mean_vd : (H, A) float, metres (NaN = nothing dodged)
    az_edges : (A+1,) radians; height_edges : (H+1,) metres
    n : (H, A) int, optional -- printed in each cell of the first map

    Returns
    -------
    matplotlib.figure.Figure
    """
    sh = as_float_array("share", share, 2)
    vd = as_float_array("mean_vd", mean_vd, 2)
    ae = as_float_array("az_edges", az_edges, 1)
    he = as_float_array("height_edges", height_edges, 1)
    H, A = len(he) - 1, len(ae) - 1
    for name, arr in (("share", sh), ("mean_vd", vd)):
        if arr.shape != (H, A):
            raise ValueError(f"coverage_heatmap: {name} has shape {arr.shape}, the edges give "
                             f"({H}, {A})")
    cnt = None if n is None else np.asarray(n)
    if cnt is not None and cnt.shape != (H, A):
        raise ValueError(f"coverage_heatmap: n has shape {cnt.shape}, expected ({H}, {A})")
    import matplotlib
    fig, axes = new_figure(1, 2, size=(11.0, 3.8))
    deg = np.degrees(ae)
    panels = ((sh, "share dodged", "viridis", 0.0, 1.0),
              (vd * 100.0, "mean Vd of the dodges (cm)", "magma_r", None, None))
    for ax, (arr, lab, cm, vmin, vmax) in zip(axes[0], panels):
        cmap = matplotlib.colormaps[cm].with_extremes(bad="0.85")
        im = ax.pcolormesh(deg, he, np.ma.masked_invalid(arr), cmap=cmap, vmin=vmin, vmax=vmax,
                           shading="flat")
        fig.colorbar(im, ax=ax, label=lab)
        ax.set_xlabel("azimuth the attack comes from (deg; 0 = ahead, +90 = left)")
        ax.set_ylabel("height of closest approach (m)")
        ax.set_xticks(np.linspace(-180, 180, 9))
        ax.set_title(lab)
    if cnt is not None:
        xc = 0.5 * (deg[1:] + deg[:-1])
        yc = 0.5 * (he[1:] + he[:-1])
        for i in range(H):
            for j in range(A):
                if cnt[i, j]:
                    dark = not (np.isfinite(sh[i, j]) and sh[i, j] > 0.6)
                    axes[0, 0].text(xc[j], yc[i], str(int(cnt[i, j])), ha="center",
                                    va="center", fontsize=6, color="w" if dark else "k")
    if title:
        fig.suptitle(title)
    return fig
