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
* :func:`coverage_heatmap` -- the two maps of such a table (the outcomes
  of each cell as stacked shares with a legend, or the share safe; mean Vd),
  without numbers stamped on the cells.
"""
from __future__ import annotations

import numpy as np

from ._figure import as_float_array, new_figure

__all__ = ["OUTCOME_COLOURS", "attack_geometry", "character_frame", "coverage_heatmap",
           "coverage_table"]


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


#: colours of the outcomes in :func:`coverage_heatmap` (names of :data:`dodge.coverage.OUTCOMES`)
OUTCOME_COLOURS = {"dodged": "#2a9d4a", "evaded": "#3a7dc9", "never threatening": "#cfcfcf",
                   "hit": "#d8434a"}


def coverage_heatmap(share, mean_vd, az_edges, height_edges, n=None, title=None, shares=None,
                     **_ignored):
    """Two maps over azimuth × height: what happens to the balls, and mean Vd (cm).

    Takes the arrays of :func:`coverage_table` (``coverage_heatmap(**table)``
    works: unused keys are ignored).  No cell is stamped with numbers: the
    colour scale (or the legend) reads the picture.

    Parameters
    ----------
    share : (H, A) float, 0..1 -- share safe (NaN = no query in the bin, drawn grey)
    mean_vd : (H, A) float, metres (NaN = nothing dodged)
    az_edges : (A+1,) radians; height_edges : (H+1,) metres
    n : (H, A) int, optional -- queries per cell; empty cells are hatched
    shares : dict outcome name → (H, A) share, optional (names of
        :data:`OUTCOME_COLOURS`, e.g. from :func:`dodge.coverage.coverage_table`):
        the first map then shows each cell as a stacked bar of the outcomes'
        shares (bottom to top in the dict's order) with a legend, instead of
        the share-safe colour scale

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
    parts = {}
    for name, arr in (shares or {}).items():
        if name not in OUTCOME_COLOURS:
            raise ValueError(f"coverage_heatmap: unknown outcome {name!r} (one of "
                             f"{sorted(OUTCOME_COLOURS)})")
        parts[name] = as_float_array(f"shares[{name!r}]", arr, 2)
        if parts[name].shape != (H, A):
            raise ValueError(f"coverage_heatmap: shares[{name!r}] has shape "
                             f"{parts[name].shape}, expected ({H}, {A})")
    import matplotlib
    fig, axes = new_figure(1, 2, size=(12.0, 4.2))
    deg = np.degrees(ae)
    ax0, ax1 = axes[0]
    if parts:
        _outcome_bars(ax0, parts, deg, he, sh if cnt is None else np.where(cnt > 0, sh, np.nan))
        ax0.set_title("what happens to the balls (share of each cell)")
    else:
        cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.85")
        im = ax0.pcolormesh(deg, he, np.ma.masked_invalid(sh), cmap=cmap, vmin=0.0, vmax=1.0,
                            shading="flat")
        fig.colorbar(im, ax=ax0, label="share survived")
        ax0.set_title("share survived (dodged or evaded)")
    cmap = matplotlib.colormaps["magma_r"].with_extremes(bad="0.85")
    im = ax1.pcolormesh(deg, he, np.ma.masked_invalid(vd * 100.0), cmap=cmap, shading="flat")
    fig.colorbar(im, ax=ax1, label="mean Vd (cm): small = narrow")
    ax1.set_title("mean Vd of the dodged and evaded balls (cm; grey: none)")
    for ax in (ax0, ax1):
        ax.set_xlabel("azimuth the attack comes from (deg; 0 = ahead, +90 = left)")
        ax.set_ylabel("height of closest approach (m)")
        ax.set_xticks(np.linspace(-180, 180, 9))
        ax.set_xlim(deg[0], deg[-1])
        ax.set_ylim(he[0], he[-1])
    if title:
        fig.suptitle(title)
    return fig


def _outcome_bars(ax, parts, deg, he, share):
    """Each cell a stacked bar of the outcome shares (legend below); empty cells hatched."""
    H, A = len(he) - 1, len(deg) - 1
    x = np.broadcast_to(deg[:-1][None, :], (H, A)).ravel()
    w = np.broadcast_to(np.diff(deg)[None, :], (H, A)).ravel()
    y0 = np.broadcast_to(he[:-1][:, None], (H, A)).ravel()
    dh = np.broadcast_to(np.diff(he)[:, None], (H, A)).ravel()
    bottom = np.zeros(H * A)
    empty = ~np.isfinite(share.ravel())
    for name, arr in parts.items():
        v = np.nan_to_num(arr.ravel(), nan=0.0)
        ax.bar(x, v * dh, width=w, bottom=y0 + bottom * dh, align="edge",
               color=OUTCOME_COLOURS[name], linewidth=0, label=name)
        bottom += v
    if empty.any():
        ax.bar(x[empty], dh[empty], width=w[empty], bottom=y0[empty], align="edge",
               color="white", edgecolor="0.7", hatch="//", linewidth=0, label="no ball")
    ax.vlines(deg, he[0], he[-1], colors="white", linewidth=1.2)
    ax.hlines(he, deg[0], deg[-1], colors="white", linewidth=1.2)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.14), ncol=len(parts) + empty.any(),
              frameon=False, fontsize=8)
