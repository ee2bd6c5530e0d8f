"""``dodge coverage``: which attack directions and heights a motion set can dodge (DESIGN.md §1).

DESIGN.md §1 names "measuring coverage of a motion set" as a batch job.
A :func:`dodge.attacks.sweep` of level balls (every azimuth × height ×
speed) is thrown at the character idling in K seeded states (standing at
the origin facing +Z, :func:`dodge.score.idle_states`); the queries run
through the resumable :func:`dodge.score.score` (so a long coverage run can
be interrupted and resumed, locally or on a Dask cluster); the results are
aggregated per (azimuth, height) cell over speeds and states into the share
of attacks the character survives (a safe path was found: a dodge or an
evasion), the share met by a dodge move, and the mean Vd (the minimum
distance between the attack and the body, metres: small = narrow) of the
safe ones.  Written as a PNG heatmap (drawn by
:func:`dodge.viz.coverage.coverage_heatmap` where it is installed) and a
JSON of the same numbers.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["add_parser", "coverage_from_results", "coverage_table", "write_coverage"]


def _edges(centres: np.ndarray, half: float) -> np.ndarray:
    """Bin edges around ascending ``centres`` (midpoints; half a step past the ends;
    ``± half`` around a single centre)."""
    if centres.size == 1:
        return np.array([centres[0] - half, centres[0] + half])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def coverage_table(result, azimuth, height) -> dict:
    """Per (height, azimuth) cell: queries, share safe, share dodged by a dodge move, mean Vd.

    Parameters
    ----------
    result : BatchResult of ``n`` queries
    azimuth : (n,) radians, the sweep azimuth of each query's attack
    height : (n,) metres, the sweep height of each query's attack

    Returns
    -------
    dict: ``azimuth_deg (A,)`` cell centres in [-180, 180) ascending,
    ``height_m (H,)``, ``az_edges (A+1,)`` radians, ``height_edges (H+1,)`` m,
    ``n (H, A)`` int64, ``dodged (H, A)`` int64 (safe), ``share (H, A)``
    (safe / n), ``share_dodge (H, A)`` (kind == dodge / n) and ``mean_vd (H, A)``
    metres over the safe queries (NaN where none).
    """
    az = np.asarray(azimuth, np.float64).reshape(-1)
    h = np.asarray(height, np.float64).reshape(-1)
    n = result.n
    if az.shape != (n,) or h.shape != (n,):
        raise ValueError(f"coverage_table: azimuth {az.shape} and height {h.shape} must be ({n},)")
    deg = np.round(((np.degrees(az) + 180.0) % 360.0) - 180.0, 6)
    ua, ia = np.unique(deg, return_inverse=True)
    uh, ih = np.unique(np.round(h, 6), return_inverse=True)
    shape = (uh.size, ua.size)
    cnt = np.zeros(shape, np.int64)
    safe = np.zeros(shape, np.int64)
    dodge = np.zeros(shape, np.int64)
    vd = np.zeros(shape)
    np.add.at(cnt, (ih, ia), 1)
    np.add.at(safe, (ih, ia), result.found.astype(np.int64))
    np.add.at(dodge, (ih, ia), (result.kind == 1).astype(np.int64))
    np.add.at(vd, (ih, ia), np.where(result.found, result.Vd, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(cnt > 0, safe / cnt, np.nan)
        share_d = np.where(cnt > 0, dodge / cnt, np.nan)
        mean_vd = np.where(safe > 0, vd / np.maximum(safe, 1), np.nan)
    return dict(azimuth_deg=ua, height_m=uh, az_edges=np.radians(_edges(ua, 7.5)),
                height_edges=_edges(uh, 0.05), n=cnt, dodged=safe, share=share, share_dodge=share_d,
                mean_vd=mean_vd)


def coverage_from_results(path) -> dict:
    """The table of a ``dodge score --sweep`` results file (it has the sweep columns)."""
    from .score import load_results
    res, extra = load_results(path)
    if "col_azimuth_deg" not in extra or "col_height" not in extra:
        raise ValueError(f"{path}: no sweep columns (col_azimuth_deg, col_height): score a "
                         "sweep (dodge score --sweep, or a Sweep attack file)")
    return coverage_table(res, np.radians(extra["col_azimuth_deg"]), extra["col_height"])


def _plot_fallback(table, title):
    """Two heatmaps with plain matplotlib (when dodge.viz.coverage is not available)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(11.0, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    deg = np.degrees(table["az_edges"])
    for ax, arr, lab, cm, lim in ((axes[0], table["share"], "share dodged", "viridis", (0, 1)),
                                  (axes[1], table["mean_vd"] * 100, "mean Vd (cm)", "magma_r",
                                   (None, None))):
        im = ax.pcolormesh(deg, table["height_edges"], np.ma.masked_invalid(arr), cmap=cm,
                           vmin=lim[0], vmax=lim[1])
        fig.colorbar(im, ax=ax, label=lab)
        ax.set_xlabel("azimuth the attack comes from (deg; 0 = ahead)")
        ax.set_ylabel("height (m)")
        ax.set_title(lab)
    if title:
        fig.suptitle(title)
    return fig


def _json_num(a):
    a = np.asarray(a, np.float64)
    return [None if not np.isfinite(v) else round(float(v), 6) for v in a.ravel()] if a.ndim == 1 \
        else [_json_num(r) for r in a]


def write_coverage(table: dict, out, title: str | None = None, info: dict | None = None):
    """Write ``OUT.png`` (heatmaps: share dodged, mean Vd) and ``OUT.json``; return the paths."""
    from ._atomic import atomic_write
    s = str(out)
    for suf in (".png", ".json"):
        s = s.removesuffix(suf)
    png, js = Path(s + ".png"), Path(s + ".json")
    try:
        from .viz.coverage import coverage_heatmap
        fig = coverage_heatmap(table["share"], table["mean_vd"], table["az_edges"],
                               table["height_edges"], n=table["n"], title=title)
    except ImportError:
        fig = _plot_fallback(table, title)
    atomic_write(png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    n = table["n"]
    doc = dict(format="dodge-coverage/1", title=title, info=info or {},
               azimuth_deg=_json_num(table["azimuth_deg"]), height_m=_json_num(table["height_m"]),
               rows="height", cols="azimuth", n=n.tolist(), safe=table["dodged"].tolist(),
               share_safe=_json_num(table["share"]), share_dodge=_json_num(table["share_dodge"]),
               mean_vd_m=_json_num(table["mean_vd"]),
               overall=dict(queries=int(n.sum()), safe=int(table["dodged"].sum()),
                            share_safe=float(table["dodged"].sum() / max(n.sum(), 1))))
    body = ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}" for k, v in doc.items())
    text = "{\n" + body + "\n}\n"
    atomic_write(js, lambda tmp: Path(tmp).write_text(text))
    return png, js


def run_coverage(args) -> int:
    from .cliargs import require_extra
    require_extra("matplotlib", "notebooks", "dodge coverage (the PNG heatmap)")
    if args.scheduler:
        require_extra("distributed", "dask", "dodge coverage --scheduler")
    from .score import (
        cross_queries,
        graph_fingerprint,
        load_graph_arg,
        make_runner,
        score,
        sweep_from_args,
    )
    if args.results:
        table = coverage_from_results(args.results)
        info = dict(results=str(args.results))
    else:
        graph = load_graph_arg(args)
        sw = sweep_from_args(args)
        states, attacks, cols = cross_queries(graph, sw, args)
        res = score(make_runner(args, graph), states, attacks, str(args.out) + "-scores",
                    chunk_size=args.chunk_size, progress=not args.no_progress, columns=cols,
                    restart=args.restart, keep_chunks=args.keep_chunks, graph=graph)
        table = coverage_table(res, np.radians(cols["azimuth_deg"]), cols["height"])
        info = dict(graph=args.graph or "cached synthetic boxer", graph_sha256=graph_fingerprint(
            graph), states=len(set(cols["state"].tolist())), speeds_mps=list(args.speeds),
            distance_m=args.sweep_distance, radius_m=args.radius, seed=args.seed)
    title = args.title or (f"coverage: {int(table['n'].sum())} balls, share dodged "
                           f"{table['dodged'].sum() / max(table['n'].sum(), 1):.0%}")
    png, js = write_coverage(table, args.out, title=title, info=info)
    print(f"{title}\nwrote {png} and {js}")
    return 0


def add_parser(sub):
    from .score import add_common_args, add_sweep_args
    p = sub.add_parser("coverage", help="coverage map: share dodged and mean Vd per "
                       "(azimuth, height) of a ball sweep (PNG + JSON)")
    p.add_argument("--out", "-o", default="coverage", help="output prefix (OUT.png, OUT.json; "
                   "the scores go to OUT-scores.npz/.csv)")
    p.add_argument("--results", default=None, help="aggregate an existing `dodge score --sweep` "
                   "results file instead of scoring")
    p.add_argument("--title", default=None)
    add_common_args(p)
    p.set_defaults(states=16, radius=0.06)          # the paper's 6 cm balls, 16 idle poses
    add_sweep_args(p)
    p.set_defaults(func=run_coverage)
    return p
