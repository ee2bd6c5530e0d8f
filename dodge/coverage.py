"""``dodge coverage``: which attack directions and heights a motion set can dodge (DESIGN.md §1).

DESIGN.md §1 names "measuring coverage of a motion set" as a batch job.
A :func:`dodge.attacks.sweep` of level balls (every azimuth × height ×
speed) is thrown at the character idling in K seeded states (standing at
the origin facing +Z, :func:`dodge.score.idle_states`); the queries run
through the resumable :func:`dodge.score.score` (so a long coverage run can
be interrupted and resumed, locally or on a Dask cluster).  Each query has
one outcome (:data:`OUTCOMES`, issue 15):

* *never threatening*: the ball misses the body as it stands at the query
  (``d_now > 0``: the distance, metres, between the attack's spheres and the
  standing pose's body spheres, stage 1 of the search; no move needed);
* *dodged*: it would hit, and the search found a dodge it passes through
  (``kind == "dodge"``: Va < 1);
* *evaded*: it would hit, and a safe path was found that it misses otherwise
  (``kind == "evade"``);
* *hit*: it would hit, and no safe path was found.

The results are aggregated per (azimuth, height) cell over speeds and
states into the share of each outcome, the share survived (a safe path was
found, as before) and the mean Vd (the minimum distance between the attack
and the body, metres: small = narrow) of the safe ones.  Written as a PNG
(drawn by :func:`dodge.viz.coverage.coverage_heatmap` where it is installed)
and a JSON of the same numbers.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

__all__ = ["OUTCOMES", "add_parser", "coverage_from_results", "coverage_table", "outcomes",
           "standing_distance", "write_coverage"]

#: outcome codes of :func:`outcomes` (index = code)
OUTCOMES = ("never threatening", "dodged", "evaded", "hit")
NEVER, DODGED, EVADED, HIT = range(4)


def outcomes(result, d_now=None) -> np.ndarray:
    """``(n,) int8`` outcome code (:data:`OUTCOMES`) of each query of ``result``.

    ``d_now`` : (n,) metres, the distance of each attack to the body as it
    stands at the query (:func:`standing_distance`); ``> 0`` is never
    threatening.  ``None``: every ball counts as threatening (unknown).
    """
    kind = np.asarray(result.kind)
    code = np.where(kind == 1, DODGED, np.where(kind == 2, EVADED, HIT)).astype(np.int8)
    code[~np.asarray(result.found, bool)] = HIT
    if d_now is not None:
        d = np.asarray(d_now, np.float64).reshape(-1)
        if d.shape != code.shape:
            raise ValueError(f"outcomes: d_now has shape {d.shape}, expected {code.shape}")
        code[d > 0] = NEVER
    return code


def standing_distance(engine, states, attacks, block: int = 4096) -> np.ndarray:
    """``(n,)`` metres: each attack's distance to the body as it stands at its query.

    The ``d_now`` of :meth:`dodge.Engine.prepare` (attack spheres against the
    current pose's body spheres, interpolated between frames; negative =
    they overlap), computed in blocks with the batched stage 1.
    ``engine`` : an :class:`~dodge.Engine`, or a MotionGraph (then a NumPy
    engine without warm-up is made for it).
    """
    from .search.engine import Engine, _attack_batch
    from .search.prepare import prepare_batch
    if not isinstance(engine, Engine):
        from .search.config import SearchConfig
        engine = Engine(engine, backend="numpy", warm_up=False,
                        config=SearchConfig(entries=False, use_grid=False))
    states = list(states)
    atts = _attack_batch(attacks)
    if len(states) != len(atts):
        raise ValueError(f"standing_distance: {len(states)} states but {len(atts)} attacks")
    out = np.empty(len(states))
    for a in range(0, len(states), block):
        qs = prepare_batch(engine.data, states[a:a + block], atts[a:a + block])
        out[a:a + len(qs)] = qs.d_now
    return out


def _edges(centres: np.ndarray, half: float) -> np.ndarray:
    """Bin edges around ascending ``centres`` (midpoints; half a step past the ends;
    ``± half`` around a single centre)."""
    if centres.size == 1:
        return np.array([centres[0] - half, centres[0] + half])
    mid = 0.5 * (centres[1:] + centres[:-1])
    return np.concatenate([[2 * centres[0] - mid[0]], mid, [2 * centres[-1] - mid[-1]]])


def coverage_table(result, azimuth, height, d_now=None) -> dict:
    """Per (height, azimuth) cell: queries, outcomes (:data:`OUTCOMES`), share safe, mean Vd.

    Parameters
    ----------
    result : BatchResult of ``n`` queries
    azimuth : (n,) radians, the sweep azimuth of each query's attack
    height : (n,) metres, the sweep height of each query's attack
    d_now : (n,) metres, optional -- :func:`standing_distance` of each query;
        without it no ball counts as never threatening

    Returns
    -------
    dict: ``azimuth_deg (A,)`` cell centres in [-180, 180) ascending,
    ``height_m (H,)``, ``az_edges (A+1,)`` radians, ``height_edges (H+1,)`` m,
    ``n (H, A)`` int64, ``dodged (H, A)`` int64 (safe: found), ``share (H, A)``
    (safe / n), ``outcome_n (4, H, A)`` int64 (queries of each outcome),
    ``share_never``, ``share_dodge``, ``share_evade``, ``share_hit`` (H, A)
    (each outcome / n; they add up to 1), ``mean_vd (H, A)`` metres over the
    dodged and evaded queries (NaN where none) and ``threat_known`` (bool:
    ``d_now`` given).
    """
    az = np.asarray(azimuth, np.float64).reshape(-1)
    h = np.asarray(height, np.float64).reshape(-1)
    n = result.n
    if az.shape != (n,) or h.shape != (n,):
        raise ValueError(f"coverage_table: azimuth {az.shape} and height {h.shape} must be ({n},)")
    code = outcomes(result, d_now)
    deg = np.round(((np.degrees(az) + 180.0) % 360.0) - 180.0, 6)
    ua, ia = np.unique(deg, return_inverse=True)
    uh, ih = np.unique(np.round(h, 6), return_inverse=True)
    shape = (uh.size, ua.size)
    cnt = np.zeros(shape, np.int64)
    safe = np.zeros(shape, np.int64)
    oc = np.zeros((len(OUTCOMES),) + shape, np.int64)
    vd = np.zeros(shape)
    np.add.at(cnt, (ih, ia), 1)
    np.add.at(safe, (ih, ia), result.found.astype(np.int64))
    np.add.at(oc, (code, ih, ia), 1)
    avoided = np.asarray(result.found, bool) & (code != NEVER)
    nv = np.zeros(shape, np.int64)
    np.add.at(nv, (ih, ia), avoided.astype(np.int64))
    np.add.at(vd, (ih, ia), np.where(avoided, result.Vd, 0.0))
    with np.errstate(invalid="ignore", divide="ignore"):
        share = np.where(cnt > 0, safe / cnt, np.nan)
        shares = np.where(cnt > 0, oc / cnt, np.nan)
        mean_vd = np.where(nv > 0, vd / np.maximum(nv, 1), np.nan)
    return dict(azimuth_deg=ua, height_m=uh, az_edges=np.radians(_edges(ua, 7.5)),
                height_edges=_edges(uh, 0.05), n=cnt, dodged=safe, share=share, outcome_n=oc,
                share_never=shares[NEVER], share_dodge=shares[DODGED],
                share_evade=shares[EVADED], share_hit=shares[HIT], mean_vd=mean_vd,
                threat_known=d_now is not None)


def coverage_from_results(path) -> dict:
    """The table of a ``dodge score --sweep`` results file (it has the sweep columns; with a
    ``d_now`` column, as ``dodge coverage`` writes, never-threatening balls are told apart)."""
    from .score import load_results
    res, extra = load_results(path)
    if "col_azimuth_deg" not in extra or "col_height" not in extra:
        raise ValueError(f"{path}: no sweep columns (col_azimuth_deg, col_height): score a "
                         "sweep (dodge score --sweep, or a Sweep attack file)")
    return coverage_table(res, np.radians(extra["col_azimuth_deg"]), extra["col_height"],
                          d_now=extra.get("col_d_now"))


def _json_num(a):
    a = np.asarray(a, np.float64)
    return [None if not np.isfinite(v) else round(float(v), 6) for v in a.ravel()] if a.ndim == 1 \
        else [_json_num(r) for r in a]


def _overall(table) -> dict:
    n = int(table["n"].sum())
    oc = table["outcome_n"].reshape(len(OUTCOMES), -1).sum(axis=1)
    d = dict(queries=n, safe=int(table["dodged"].sum()),
             share_safe=float(table["dodged"].sum() / max(n, 1)))
    for name, c in zip(OUTCOMES, oc):
        key = name.replace(" ", "_")
        d[key] = int(c)
        d["share_" + key] = float(c / max(n, 1))
    return d


def summary_line(table) -> str:
    """``"N balls: x% dodged, y% evaded, z% never threatening, w% hit"`` of a table."""
    o = _overall(table)
    parts = [f"{o['share_dodged']:.0%} dodged", f"{o['share_evaded']:.0%} evaded"]
    if table.get("threat_known", True):
        parts.append(f"{o['share_never_threatening']:.0%} never threatening")
    parts.append(f"{o['share_hit']:.0%} hit")
    return f"{o['queries']} balls: " + ", ".join(parts)


def write_coverage(table: dict, out, title: str | None = None, info: dict | None = None):
    """Write ``OUT.png`` (outcome shares per cell, mean Vd) and ``OUT.json``; return the paths.

    The JSON (``dodge-coverage/1``) holds per (height, azimuth) cell ``n``,
    ``safe`` and ``share_safe`` (found), ``share_dodge`` (kind dodge and
    threatening, / n), the outcome counts ``never_threatening``, ``dodged``,
    ``evaded``, ``hit`` and their shares ``share_*``, ``mean_vd_m``, and the
    ``overall`` counts and shares; ``threat_known`` says whether the balls'
    distance to the standing body was known (else none is never threatening).
    """
    from ._atomic import atomic_write
    from .viz.coverage import coverage_heatmap
    s = str(out)
    for suf in (".png", ".json"):
        s = s.removesuffix(suf)
    png, js = Path(s + ".png"), Path(s + ".json")
    shares = {name: table[k] for name, k in zip(OUTCOMES, ("share_never", "share_dodge",
                                                            "share_evade", "share_hit"))}
    if not table.get("threat_known", True):
        shares.pop("never threatening")
    fig = coverage_heatmap(table["share"], table["mean_vd"], table["az_edges"],
                           table["height_edges"], n=table["n"], title=title, shares=shares)
    atomic_write(png, lambda tmp: fig.savefig(tmp, dpi=110, format="png"))
    n = table["n"]
    doc = dict(format="dodge-coverage/1", title=title, info=info or {},
               azimuth_deg=_json_num(table["azimuth_deg"]), height_m=_json_num(table["height_m"]),
               rows="height", cols="azimuth", n=n.tolist(), safe=table["dodged"].tolist(),
               share_safe=_json_num(table["share"]), share_dodge=_json_num(table["share_dodge"]),
               threat_known=bool(table.get("threat_known", True)))
    for code, name in enumerate(OUTCOMES):
        doc[name.replace(" ", "_")] = table["outcome_n"][code].tolist()
    doc.update(share_never_threatening=_json_num(table["share_never"]),
               share_evaded=_json_num(table["share_evade"]),
               share_hit=_json_num(table["share_hit"]))
    doc.update(mean_vd_m=_json_num(table["mean_vd"]), overall=_overall(table))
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
        runner = make_runner(args, graph)
        # the balls' distance to the body as it stands: > 0 is never threatening
        cols["d_now"] = standing_distance(getattr(runner, "engine", None) or graph, states,
                                          attacks).round(6)
        res = score(runner, states, attacks, str(args.out) + "-scores",
                    chunk_size=args.chunk_size, progress=not args.no_progress, columns=cols,
                    restart=args.restart, keep_chunks=args.keep_chunks, graph=graph)
        table = coverage_table(res, np.radians(cols["azimuth_deg"]), cols["height"],
                               d_now=cols["d_now"])
        info = dict(graph=args.graph or "cached synthetic boxer", graph_sha256=graph_fingerprint(
            graph), states=len(set(cols["state"].tolist())), speeds_mps=list(args.speeds),
            distance_m=args.sweep_distance, radius_m=args.radius, seed=args.seed)
    line = summary_line(table)
    title = f"{args.title}\n{line}" if args.title else f"coverage: {line}"
    png, js = write_coverage(table, args.out, title=title, info=info)
    print(f"{title}\nwrote {png} and {js}")
    return 0


def add_parser(sub):
    from .score import add_common_args, add_sweep_args
    p = sub.add_parser("coverage", help="coverage map: share dodged, evaded, never "
                       "threatening and hit, and mean Vd per "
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
