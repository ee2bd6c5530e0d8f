"""Pictures of the search's numbers and of the motion: funnels, stick figures, timelines.

Why this module exists: issue 7 asks that users of the notebooks can *look*
at what the engine does instead of reading dictionaries.  This module draws

* the stage funnel of DESIGN.md §3 "Per query" (candidates → retimable →
  after slab-mask pruning → evaluated → safe) from ``DodgeResult.counts``,
  a list of them, or a batch result's per-stage arrays;
* stick figures of a clip at chosen frames (DESIGN.md §2 conventions: Y up,
  metres), with the evading or striking joints highlighted;
* the annotation timeline of a motion set (DESIGN.md §4 "Annotations").

Region pictures (slab masks, grid cells) are in :mod:`dodge.viz.regions`,
coverage heatmaps in :mod:`dodge.viz.coverage`.  Every function returns a
matplotlib Figure (Agg; nothing opens a window).
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ._figure import COLOURS, figure_for, new_figure

__all__ = ["FUNNEL_STAGES", "annotation_timeline", "funnel_counts", "project_view",
           "stage_funnel", "stick_figures"]

#: (key in ``DodgeResult.counts`` / batch field, label) in pipeline order.
FUNNEL_STAGES = (
    ("candidates", "candidates (grid or enumeration)"),
    ("after_timing", "retimable (p within bounds)"),
    ("after_pruning", "after slab-mask pruning"),
    ("evaluated", "evaluated (Va, Vd, Vt)"),
    ("safe", "safe (clearance kept)"),
    ("safe_dodges", "safe dodges"),
)


# --------------------------------------------------------------------------- funnel
def _stage_rows(counts) -> list:
    """Normalise the accepted inputs to a list of per-query ``{stage: number}`` dicts."""
    if hasattr(counts, "counts") and isinstance(counts.counts, Mapping):
        return [dict(counts.counts)]                       # a DodgeResult
    if isinstance(counts, Mapping):
        vals = list(counts.values())
        if vals and all(np.ndim(v) == 1 for v in vals if not isinstance(v, bool)):
            return _columns_to_rows(counts)                # stage -> array
        return [dict(counts)]
    if hasattr(counts, "candidates") and np.ndim(counts.candidates) == 1:
        cols = {k: getattr(counts, k) for k, _ in FUNNEL_STAGES
                if getattr(counts, k, None) is not None}
        return _columns_to_rows(cols)                      # a batch result
    rows = []
    for i, c in enumerate(counts):
        if hasattr(c, "counts"):
            c = c.counts
        if not isinstance(c, Mapping):
            raise TypeError(f"stage_funnel: counts[{i}] is a {type(c).__name__}, expected a "
                            "dict of stage counts or a DodgeResult")
        rows.append(dict(c))
    return rows


def _columns_to_rows(cols: Mapping) -> list:
    lens = {k: len(np.asarray(v)) for k, v in cols.items()}
    if len(set(lens.values())) > 1:
        raise ValueError(f"stage_funnel: per-stage arrays differ in length: {lens}")
    n = next(iter(lens.values()), 0)
    return [{k: np.asarray(v)[i] for k, v in cols.items()} for i in range(n)]


def funnel_counts(counts) -> dict:
    """Per-stage candidate counts as ``{stage: (n,) float64}`` (one entry per query).

    ``counts``: a :class:`~dodge.DodgeResult`, one ``DodgeResult.counts``
    dict, a sequence of either, a dict of per-stage ``(n,)`` arrays, or a
    batch result with per-stage array fields.  The engine stops at the first
    stage that leaves no candidate and records no later stage: a missing
    stage after a recorded one counts 0.  A query that recorded no stage at
    all (no path from its node) counts 0 everywhere.  Stages that no query
    recorded (e.g. ``safe_dodges`` in a batch) are left out.
    """
    rows = _stage_rows(counts)
    keys = [k for k, _ in FUNNEL_STAGES if any(k in r for r in rows)]
    out = {k: np.zeros(len(rows)) for k in keys}
    for i, r in enumerate(rows):
        for k in keys:
            v = r.get(k, 0)
            try:
                out[k][i] = float(v)
            except (TypeError, ValueError) as exc:
                raise ValueError(f"stage_funnel: query {i} stage {k!r} = {v!r} is not a "
                                 "number") from exc
    return out


def stage_funnel(counts, ax=None, title: str | None = None, log: bool = False):
    """A horizontal bar funnel of candidates per stage (mean over queries).

    Parameters
    ----------
    counts : see :func:`funnel_counts`
    ax : matplotlib Axes, optional (default: a new figure)
    title : str, optional
    log : bool -- logarithmic count axis

    Returns
    -------
    matplotlib.figure.Figure.  Each bar is the mean count of its stage over
    the queries; with more than one query a whisker spans the 10th–90th
    percentile and the label gives the median and the share of queries with
    at least one candidate left.
    """
    data = funnel_counts(counts)
    if not data:
        raise ValueError("stage_funnel: no stage counts given")
    fig, ax = figure_for(ax, size=(7.0, 0.55 * len(data) + 1.2))
    labels = dict(FUNNEL_STAGES)
    keys = list(data)
    n = len(next(iter(data.values())))
    means = np.array([data[k].mean() if n else 0.0 for k in keys])
    y = np.arange(len(keys))[::-1]
    shades = np.linspace(0.35, 0.95, len(keys))
    ax.barh(y, means, color=[(0.2, 0.45 * s + 0.2, 0.6 * s + 0.3) for s in shades],
            edgecolor="none")
    if n > 1:
        lo = np.array([np.percentile(data[k], 10) for k in keys])
        hi = np.array([np.percentile(data[k], 90) for k in keys])
        ax.errorbar(means, y, xerr=[means - np.minimum(lo, means), np.maximum(hi, means) - means],
                    fmt="none", ecolor="0.3", capsize=3, lw=1)
    for yi, k, m in zip(y, keys, means):
        txt = f" {m:.1f}"
        if n > 1:
            txt += f"  (median {np.median(data[k]):.0f}, {100 * np.mean(data[k] > 0):.0f}% > 0)"
        ax.text(m, yi, txt, va="center", ha="left", fontsize=8)
    ax.set_yticks(y, [labels[k] for k in keys])
    ax.set_xlabel("candidates per query" + (" (mean)" if n > 1 else ""))
    if log:
        ax.set_xscale("symlog", linthresh=1)
    ax.set_xlim(0, max(1.0, means.max()) * 1.6)
    ax.set_title(title or (f"stage funnel over {n} queries" if n != 1 else "stage funnel"))
    return fig


# --------------------------------------------------------------------------- stick figures
def project_view(points: np.ndarray, view="front") -> np.ndarray:
    """Orthographic projection of ``(..., 3)`` points (x, y, z metres) to ``(..., 2)`` (u, y).

    ``view`` is an azimuth ``a`` (radians about +Y) of the camera, which sits
    on the horizontal direction ``(sin a, 0, cos a)`` looking back at the
    origin: ``u = cos(a)·x − sin(a)·z`` (the picture's right).  Names:
    ``"front"`` = 0 (face to face with a +Z-facing character: its left, +X,
    on the picture's right), ``"side"`` = −π/2 (from the character's right:
    forward, +Z, to the right) and ``"top"`` (u = x, v = z; not an angle).
    """
    p = np.asarray(points, np.float64)
    if view == "top":
        return np.stack([p[..., 0], p[..., 2]], axis=-1)
    if isinstance(view, str):
        if view not in ("front", "side"):
            raise ValueError(f"view must be 'front', 'side', 'top' or an angle, got {view!r}")
        view = {"front": 0.0, "side": -np.pi / 2}[view]
    a = float(view)
    u = np.cos(a) * p[..., 0] - np.sin(a) * p[..., 2]
    return np.stack([u, p[..., 1]], axis=-1)


def _depth(points, view) -> np.ndarray:
    """Signed distance of ``(..., 3)`` points towards the camera of ``view`` (0 for "top")."""
    p = np.asarray(points, np.float64)
    if view == "top":
        return np.zeros(p.shape[:-1])
    a = {"front": 0.0, "side": -np.pi / 2}[view] if isinstance(view, str) else float(view)
    return np.sin(a) * p[..., 0] + np.cos(a) * p[..., 2]


def stick_figures(clip, frames, view="front", highlight=(), titles=None, attack=None,
                  size_per_figure=2.2, face=True, centre=True, depth_range=0.6):
    """Stick figures of ``clip`` at ``frames``, one panel each, on one common scale.

    Parameters
    ----------
    clip : Clip (world frame, metres)
    frames : sequence of int -- frame indices (negative counts from the end)
    view : see :func:`project_view` ("front", "side", "top" or an angle)
    highlight : joint names whose bones (to their parent) are drawn in red
    titles : optional list of panel titles (default ``"frame f (t s)"``)
    attack : optional Attack or ``(K, 5)`` spheres (world, times from the
        clip's first frame): the spheres within half a frame of each panel's
        time are drawn as circles when they lie within ``depth_range``
        metres of the root along the viewing direction; farther ones are
        only named in a note (an orthographic view would put a ball that is
        still metres away on top of the body)
    face : bool -- draw in the ground frame of the root at ``frames[0]``
        (origin under the root, the root's heading along +Z), so that
        ``"front"`` faces the character whatever its world heading
    centre : bool -- then subtract the mean root ground position of the
        shown frames, so the character stays near u = 0 while its motion
        between the panels remains visible

    Returns
    -------
    matplotlib.figure.Figure
    """
    frames = [int(f) for f in np.atleast_1d(frames)]
    if not frames:
        raise ValueError("stick_figures: frames is empty")
    F = clip.n_frames
    for i, f in enumerate(frames):
        if not -F <= f < F:
            raise ValueError(f"stick_figures: frames[{i}] = {f} is outside the clip's "
                             f"{F} frames")
    frames = [f % F for f in frames]
    sk = clip.skeleton
    for i, name in enumerate(highlight):
        if not sk.has(name):
            raise ValueError(f"stick_figures: highlight[{i}] = {name!r} is not a joint of "
                             f"the skeleton ({', '.join(sk.names)})")
    if titles is not None and len(titles) != len(frames):
        raise ValueError(f"stick_figures: {len(titles)} titles for {len(frames)} frames")
    pos = clip.positions()[frames].astype(np.float64)            # (n, J, 3)
    att = None if attack is None else np.asarray(getattr(attack, "spheres", attack), np.float64)
    if face:
        from .. import transform2d as T2
        from ..motion.quat import yaw_of
        r0 = clip.root_pos[frames[0]].astype(np.float64)
        inv = T2.invert(np.array([r0[0], r0[2], float(yaw_of(clip.rotations[frames[0], 0]))]))
        pos = T2.apply_points(inv, pos)
        if att is not None:
            att = att.copy()
            att[:, :3] = T2.apply_points(inv, att[:, :3])
    shift = np.zeros(3)
    if centre:
        m = pos[:, 0].mean(axis=0)
        shift = np.array([m[0], 0.0, m[2]])
    pos = pos - shift
    P = project_view(pos, view)
    lo = P.reshape(-1, 2).min(axis=0) - 0.15
    hi = P.reshape(-1, 2).max(axis=0) + 0.15
    if view != "top":
        lo[1] = min(lo[1], -0.05)
    hl = {sk.index(n) for n in highlight}
    n = len(frames)
    span = hi - lo
    h = size_per_figure * float(np.clip(span[1] / max(span[0], 1e-6), 0.6, 1.8))
    fig, axes = new_figure(1, n, size=(size_per_figure * n, h + 0.4))
    for k, (ax, f) in enumerate(zip(axes[0], frames)):
        for j in range(1, sk.n_joints):
            pj = sk.parents[j]
            col = COLOURS["highlight"] if j in hl else COLOURS["skeleton"]
            ax.plot([P[k, pj, 0], P[k, j, 0]], [P[k, pj, 1], P[k, j, 1]], "-", color=col,
                    lw=2.2 if j in hl else 1.6, solid_capstyle="round")
        ax.plot(P[k, :, 0], P[k, :, 1], ".", color="0.2", ms=3)
        if view != "top":
            ax.axhline(0.0, color="0.75", lw=1, zorder=0)
        if att is not None and len(att):
            t = f / clip.fps
            near = att[np.abs(att[:, 4] - t) <= 0.5 / clip.fps]
            if len(near):
                depth = _depth(near[:, :3] - pos[k, 0], view)
                shown = np.abs(depth) <= depth_range
                q = project_view(near[shown, :3] - shift, view)
                from matplotlib.patches import Circle
                for (u, v), r in zip(q, near[shown, 3]):
                    ax.add_patch(Circle((u, v), r, color=COLOURS["attack"], alpha=0.8))
                if not shown.all():
                    far = float(np.abs(depth[~shown]).min())
                    side = "nearer the camera" if depth[~shown][0] > 0 else "behind"
                    ax.text(0.03, 0.97, f"attack {far:.1f} m\n{side}", transform=ax.transAxes,
                            va="top", fontsize=7, color=COLOURS["attack"])
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_aspect("equal")
        ax.set_title(titles[k] if titles is not None else f"frame {f} ({f / clip.fps:.2f} s)",
                     fontsize=9)
        ax.tick_params(labelsize=7)
        if k:
            ax.set_yticklabels([])
    axes[0, 0].set_ylabel("z (m)" if view == "top" else "height (m)", fontsize=8)
    return fig


# --------------------------------------------------------------------------- timeline
def _timeline_inputs(source, durations):
    """``(clip names, durations (s) or None, actions)`` from a MotionSet or Annotations."""
    if hasattr(source, "clips") and hasattr(source, "annotations"):      # MotionSet
        names = list(source.names)
        durs = {c.name: c.duration for c in source.clips}
        return names, durs, list(source.annotations)
    if hasattr(source, "select") and hasattr(source, "clip_names"):      # Annotations
        names = list(source.clip_names)
        return names, durations, list(source)
    raise TypeError(f"annotation_timeline: expected a MotionSet or Annotations, got "
                    f"{type(source).__name__}")


def annotation_timeline(source, clips=None, durations=None, ax=None, title=None):
    """The annotated dodges and attacks of each clip on a time axis.

    Parameters
    ----------
    source : MotionSet or Annotations
    clips : optional list of clip names to show (default: every clip)
    durations : optional ``{clip: seconds}`` (a MotionSet supplies its own)
    ax : optional Axes

    Returns
    -------
    matplotlib.figure.Figure: one row per clip; dodges above the row's
    centre line and attacks below, coloured by subtype, each bar spanning
    ``[start, end]`` seconds.
    """
    names, durs, actions = _timeline_inputs(source, durations)
    if clips is not None:
        missing = [c for c in clips if c not in names]
        if missing:
            raise ValueError(f"annotation_timeline: no clip(s) {missing}; clips are {names}")
        names = list(clips)
    fig, ax = figure_for(ax, size=(10.0, 0.7 * len(names) + 1.3))
    subtypes = sorted({a.subtype for a in actions if a.clip in names})
    import matplotlib
    cmap = matplotlib.colormaps["tab10"]
    colour = {s: cmap(i % 10) for i, s in enumerate(subtypes)}
    row = {n: len(names) - 1 - i for i, n in enumerate(names)}
    for a in actions:
        if a.clip not in row:
            continue
        y = row[a.clip] + (0.05 if a.kind == "dodge" else -0.4)
        ax.broken_barh([(a.start, max(a.end - a.start, 1e-3))], (y, 0.35),
                       facecolors=colour[a.subtype], edgecolor="none",
                       alpha=1.0 if (a.grade in (None, "strong")) else 0.55)
    if durs:
        for n in names:
            if n in durs:
                ax.plot([0, durs[n]], [row[n], row[n]], color="0.7", lw=0.8, zorder=0)
    ax.set_yticks([row[n] for n in names], names)
    ax.set_ylim(-0.6, len(names) - 0.4)
    ax.set_xlabel("time (s)")
    ax.set_title(title or "annotations: dodges above each line, attacks below "
                          "(pale = moderate grade)")
    if subtypes:
        from matplotlib.patches import Patch
        ax.legend(handles=[Patch(color=colour[s], label=s) for s in subtypes], loc="upper left",
                  bbox_to_anchor=(1.0, 1.0), fontsize=8, frameon=False)
    return fig
