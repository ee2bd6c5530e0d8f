"""``build_graph``: clips + annotations → a pruned, dodge-aware motion graph.

DESIGN.md §3 (offline pipeline) and §4 "Motion graph", after Kovar,
Gleicher & Pighin 2002: frame distances → transitions (local minima below
a threshold, never inside an annotated action) → nodes at every transition
end point → clip edges and blended transition edges, each in its own local
frame → action and speed flags → the strongly connected component kept →
body spheres and dodge masks (:mod:`dodge.graph.regions`).
"""
from __future__ import annotations

import time
import warnings

import numpy as np

from .. import transform2d as T2
from .._rss import reset_peak, rss_gib
from ..geometry.masks import MaskConfig
from ..motion.annotations import NO_DODGES
from ..motion.skeleton import fk_positions
from ..motion.units import check_units
from . import edges as EG
from .config import GraphConfig
from .model import MotionGraph
from .prune import choose_component
from .regions import attach_regions
from .speed import TRANSITION, edge_flags_of, frame_speed_flags
from .transitions import TransitionConfig, find_transitions

__all__ = ["build_graph"]


class _Progress:
    """Seconds and peak resident memory of each build stage.

    ``peaks[name]``: the process's peak RSS (GiB) while that stage ran (the
    counter is reset at each stage start, Linux only; NaN elsewhere), so a
    stage that holds a large temporary shows it even when it frees it.  A
    caller that reads the counter across ``build_graph`` sees only the peak
    since the last stage: the whole build's is ``graph.meta["peak_rss_gib"]``.
    """

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.times = {}
        self.peaks = {}
        self._rss = reset_peak()
        self._t = time.perf_counter()

    def stage(self, name: str):
        now = time.perf_counter()
        self.times[name] = now - self._t
        cur, peak = rss_gib()
        self.peaks[name] = peak if self._rss else float("nan")
        if self.enabled:
            print(f"  {name:<22s} {self.times[name]:8.2f} s  peak RSS {self.peaks[name]:6.2f} GiB"
                  f" (after {cur:5.2f})", flush=True)
        self._rss = reset_peak()
        self._t = time.perf_counter()


def _action_list(motion_set, clip_index):
    """Every annotated action as a dict (clip index, kind, seconds, frames)."""
    out = []
    fps = motion_set.fps
    for a in motion_set.actions():
        if a.clip not in clip_index:
            continue
        c = clip_index[a.clip]
        first = int(np.floor(a.start * fps + 1e-9))
        last = int(np.ceil(a.end * fps - 1e-9))
        out.append(dict(clip=a.clip, clip_index=c, kind=a.kind, subtype=a.subtype,
                        start=float(a.start), end=float(a.end), first=first, last=last,
                        joints=list(a.joints), index=int(getattr(a, "index", len(out))),
                        kept=False, reason="", edge=-1))
    return out


def _forbidden(actions, n_frames, margin):
    """Per clip a boolean ``(F,)``: True where no transition may start or land."""
    forb = [np.zeros(n, bool) for n in n_frames]
    for a in actions:
        lo = max(0, a["first"] - margin)
        hi = min(n_frames[a["clip_index"]] - 1, a["last"] + margin)
        forb[a["clip_index"]][lo:hi + 1] = True
    return forb


def _inside_action(actions_c, f):
    return any(a["first"] - 0 < f <= a["last"] for a in actions_c)


def _node_frames(F, starts, lands, actions_c, max_len, forb, lead_in=2):
    """Sorted node frames of one clip (transition ends, action splits, max length)."""
    nodes = {0, F - 1} | set(int(s) for s in starts) | set(int(x) for x in lands)
    # keep at most one dodge per edge: split between consecutive dodges at a
    # frame outside every action (nearest to the middle of the gap)
    dodges = sorted((a for a in actions_c if a["kind"] == "dodge"), key=lambda a: a["first"])
    for a, b in zip(dodges, dodges[1:]):
        if b["first"] <= a["last"] or any(a["last"] <= n <= b["first"] for n in nodes):
            continue
        gap = np.arange(a["last"], b["first"] + 1)
        free = [f for f in gap if not _inside_action(actions_c, f)]
        if free:
            mid = (a["last"] + b["first"]) / 2
            nodes.add(int(min(free, key=lambda f: abs(f - mid))))
    # a node just before each dodge start, so the run-up is an edge of its own
    # (retimable) and the dodge edge starts with the dodge
    for a in dodges:
        f = a["first"] - lead_in
        if f > 0 and not _inside_action(actions_c, f):
            nodes.add(int(f))
    if max_len > 0:
        ordered = sorted(nodes)
        for a, b in zip(ordered, ordered[1:]):
            if b - a <= max_len:
                continue
            n_parts = int(np.ceil((b - a) / max_len))
            for k in range(1, n_parts):
                f = a + round(k * (b - a) / n_parts)
                if not _inside_action(actions_c, f):
                    nodes.add(int(f))
    return np.array(sorted(n for n in nodes if 0 <= n < F), np.int32)


def build_graph(motion_set, config: GraphConfig | None = None, progress: bool = False,
                engine_config=None, scheduler=None, body_model=None,
                mask_config=None) -> MotionGraph:
    """Build a motion graph from a :class:`~dodge.motionset.MotionSet`.

    Parameters
    ----------
    motion_set : MotionSet
        Clips on one skeleton at one frame rate, with annotations.
    config : GraphConfig
        Build parameters (defaults of DESIGN.md §4).
    progress : bool
        Print each stage and its time.
    body_model : dodge.geometry.body.BodyModel or None
        Body-sphere table of the region data saved with the graph (default
        ``BodyModel()``).
    mask_config : dodge.geometry.masks.MaskConfig or None
        Slab-mask geometry of the dodge masks (default ``MaskConfig()``).
    engine_config : BodyModel or MaskConfig or None
        Older spelling: either of the two above.
    scheduler : None, str or dask.distributed.Client
        Where the distance tiles are computed: here (``None``) or on that
        Dask cluster (an address such as ``"tcp://host:8786"``, or a client);
        the graph is the same (:func:`dodge.graph.cluster.map_tiles`,
        ``docs/large-builds.md``).

    Returns
    -------
    MotionGraph
        Pruned as ``config.prune`` says; ``graph.summary()`` and
        ``graph.lost_actions()`` report what was kept.
    """
    cfg = config or GraphConfig()
    prog = _Progress(progress)
    clips = list(motion_set.clips)
    if not clips:
        raise ValueError("build_graph: the motion set has no clips")
    skel = clips[0].skeleton
    for c in clips[1:]:
        if not c.skeleton.same_topology(skel) or not np.allclose(c.skeleton.offsets, skel.offsets,
                                                                  atol=1e-5):
            raise ValueError(f"build_graph: clip {c.name!r} has another skeleton than "
                             f"{clips[0].name!r}; load the set with retarget_to=")
        if abs(c.fps - clips[0].fps) > 1e-6:
            raise ValueError(f"build_graph: clip {c.name!r} is at {c.fps} fps, "
                             f"{clips[0].name!r} at {clips[0].fps}; load the set with fps=")
    fps = clips[0].fps
    K = cfg.window_frames(fps)
    clip_index = {c.name: i for i, c in enumerate(clips)}
    n_frames = [c.n_frames for c in clips]
    actions = _action_list(motion_set, clip_index)

    # 1. positions and the distance matrix → transitions
    positions = [c.positions() for c in clips]
    for c in clips:
        check_units(c)
    if not any(a["kind"] == "dodge" for a in actions):
        warnings.warn(NO_DODGES, UserWarning, stacklevel=2)
    prog.stage("forward kinematics")
    forb = _forbidden(actions, n_frames, int(round(cfg.action_margin_s * fps)))
    wj = None
    if cfg.joint_weights:
        wj = np.array([float(cfg.joint_weights.get(n, 1.0)) for n in skel.names], np.float32)
    tcfg = TransitionConfig(window_s=cfg.window_s, threshold=cfg.threshold,
                            neighbourhood=max(1, int(round(cfg.neighbourhood_s * fps))),
                            joint_weights=wj, block=cfg.block, backend=cfg.distance_backend,
                            exclude=forb)
    if cfg.coarse_fps:
        from .coarse import find_transitions_coarse
        tr = find_transitions_coarse(positions, fps, tcfg, cfg.coarse_fps, scheduler=scheduler)
    else:
        tr = find_transitions(positions, fps, tcfg, scheduler=scheduler)
    prog.stage("distance + transitions")
    t_ca, t_i = np.asarray(tr["clip_a"]), np.asarray(tr["i"])
    t_cb, t_j = np.asarray(tr["clip_b"]), np.asarray(tr["j"])
    ok = (t_j + K) <= (np.asarray(n_frames)[t_cb] - 1)
    t_ca, t_i, t_cb, t_j = t_ca[ok], t_i[ok], t_cb[ok], t_j[ok]
    t_dist = np.asarray(tr["dist"])[ok]
    t_align = np.stack([np.asarray(tr["x0"])[ok], np.asarray(tr["z0"])[ok],
                        np.asarray(tr["theta"])[ok]], axis=-1).astype(np.float64)
    n_found = int(ok.sum())
    keep = _cap_transitions(t_ca, t_i, t_cb, t_j, t_dist, cfg.max_out, cfg.max_in,
                            max(1, int(round(cfg.neighbourhood_s * fps))))
    t_ca, t_i, t_cb, t_j, t_dist, t_align = (x[keep] for x in
                                             (t_ca, t_i, t_cb, t_j, t_dist, t_align))

    # 2. nodes
    max_len = int(round(cfg.max_edge_s * fps)) if cfg.max_edge_s > 0 else 0
    node_frames = []
    for c in range(len(clips)):
        acts_c = [a for a in actions if a["clip_index"] == c]
        node_frames.append(_node_frames(n_frames[c], t_i[t_ca == c], t_j[t_cb == c] + K,
                                        acts_c, max_len, forb[c]))
    node_base = np.cumsum([0] + [len(n) for n in node_frames])
    node_clip = np.concatenate([np.full(len(n), c, np.int32) for c, n in enumerate(node_frames)])
    node_frame = np.concatenate(node_frames).astype(np.int32)

    def node_id(c, f):
        k = np.searchsorted(node_frames[c], f)
        assert node_frames[c][k] == f
        return node_base[c] + k

    # 3. edges: frames in local frames, end transforms
    E_src, E_dst, E_kind, E_clip, E_f0, E_clip_to, E_f_to, E_cost = ([] for _ in range(8))
    roots, rots, ends, trans = [], [], [], []
    # per-joint translations (position channels on non-root joints, as in
    # 6-channel Mixamo / Bandai Namco rigs) travel with the frames
    has_tr = any(c.translations is not None for c in clips)
    local_t = [_local_translations(c) for c in clips] if has_tr else None
    ground = [EG.ground_frames(c.root_pos, c.rotations[:, 0]) for c in clips]
    for c, clip in enumerate(clips):
        nf = node_frames[c]
        for a, b in zip(nf[:-1], nf[1:]):
            origin = ground[c][a]
            rp, rot = EG.to_local(clip.root_pos[a:b], clip.rotations[a:b], origin)
            # float32 at once (what the graph keeps): the pieces of every edge frame
            # are not held twice in float64
            roots.append(rp.astype(np.float32, copy=False))
            rots.append(rot.astype(np.float32, copy=False))
            if has_tr:
                trans.append(local_t[c][a:b].astype(np.float32, copy=False))
            ends.append(T2.compose(T2.invert(origin), ground[c][b]))
            E_src.append(node_id(c, a)); E_dst.append(node_id(c, b)); E_kind.append(0)
            E_clip.append(c); E_f0.append(a); E_clip_to.append(c); E_f_to.append(b)
            E_cost.append(0.0)
    for k in range(len(t_i)):
        ca, i, cb, j = int(t_ca[k]), int(t_i[k]), int(t_cb[k]), int(t_j[k])
        A, B = clips[ca], clips[cb]
        rpb, rotb = EG.place(B.root_pos[j:j + K + 1], B.rotations[j:j + K + 1], t_align[k])
        rp, rot = EG.blend_transition(A.root_pos[i:i + K].astype(np.float64),
                                      A.rotations[i:i + K], rpb[:K], rotb[:K])
        origin = EG.ground_frames(rp[:1], rot[:1, 0])[0]
        land = EG.ground_frames(rpb[K:K + 1], rotb[K:K + 1, 0])[0]
        lrp, lrot = EG.to_local(rp, rot, origin)
        roots.append(lrp.astype(np.float32, copy=False))
        rots.append(lrot.astype(np.float32, copy=False))
        if has_tr:
            trans.append(EG.blend_translations(local_t[ca][i:i + K],
                                               local_t[cb][j:j + K]).astype(np.float32, copy=False))
        ends.append(T2.compose(T2.invert(origin), land))
        E_src.append(node_id(ca, i)); E_dst.append(node_id(cb, j + K)); E_kind.append(1)
        E_clip.append(ca); E_f0.append(i); E_clip_to.append(cb); E_f_to.append(j)
        E_cost.append(float(t_dist[k]))
    prog.stage("edges + blends")

    E = len(E_src)
    counts = np.array([len(r) for r in roots], np.int64)
    arrays = dict(
        node_clip=node_clip, node_frame=node_frame,
        edge_src=np.asarray(E_src, np.int32), edge_dst=np.asarray(E_dst, np.int32),
        edge_kind=np.asarray(E_kind, np.int8), edge_clip=np.asarray(E_clip, np.int32),
        edge_frame0=np.asarray(E_f0, np.int32), edge_clip_to=np.asarray(E_clip_to, np.int32),
        edge_frame_to=np.asarray(E_f_to, np.int32), edge_cost=np.asarray(E_cost, np.float32),
        frame_offsets=np.concatenate([[0], np.cumsum(counts)]).astype(np.int32),
        frame_root=np.concatenate(roots),
        frame_rot=np.concatenate(rots),
        edge_end=np.asarray(ends, np.float32).reshape(E, 3),
    )
    if has_tr:
        ft = np.concatenate(trans)
        ft[:, 0] = arrays["frame_root"]
        arrays["frame_trans"] = ft
    del roots, rots, trans, local_t, ground

    # 4. action flags: each action lies whole in one clip edge
    edge_dodge = np.full(E, -1, np.int32)
    edge_attack = np.full(E, -1, np.int32)
    edge_dodge_t = np.full((E, 2), np.nan, np.float32)
    edge_attack_t = np.full((E, 2), np.nan, np.float32)
    is_clip = arrays["edge_kind"] == 0
    for ai, a in enumerate(actions):
        c = a["clip_index"]
        cand = np.nonzero(is_clip & (arrays["edge_clip"] == c)
                          & (arrays["edge_frame0"] <= a["first"])
                          & (arrays["edge_frame_to"] >= a["last"]))[0]
        if cand.size == 0:
            a["reason"] = "no single clip edge holds the whole range (it runs past the clip end?)"
            continue
        e = int(cand[0])
        a["edge"] = e
        t0 = arrays["edge_frame0"][e] / fps
        if a["kind"] == "dodge":
            if edge_dodge[e] >= 0:
                a["reason"] = "another dodge shares its edge"
                continue
            edge_dodge[e] = ai
            edge_dodge_t[e] = (a["start"] - t0, a["end"] - t0)
        else:
            if edge_attack[e] >= 0:
                continue  # a combination: the edge keeps its first attack's times
            edge_attack[e] = ai
            edge_attack_t[e] = (a["start"] - t0, a["end"] - t0)
    arrays.update(edge_dodge=edge_dodge, edge_attack=edge_attack,
                  edge_dodge_t=edge_dodge_t, edge_attack_t=edge_attack_t)

    # 5. speed flags: per frame, over windows of the source motion (clip edges: the
    # source clip, so a split never changes them; transitions: their own frames)
    eff = [skel.index(n) for n in cfg.end_effectors if skel.has(n)]
    if not eff:
        eff = [j for j in range(skel.n_joints) if not skel.children(j)]
    clip_flags = [frame_speed_flags(p[:, eff], fps, cfg) for p in positions]
    fo = arrays["frame_offsets"]
    frame_flags = np.zeros(int(fo[-1]), np.uint8)
    trans = np.nonzero(arrays["edge_kind"] == 1)[0]
    local_pos = fk_positions(skel, arrays["frame_root"], arrays["frame_rot"],
                             arrays.get("frame_trans")) if trans.size else None
    for e in range(E):
        n = int(fo[e + 1] - fo[e])
        if arrays["edge_kind"][e] == 0:
            f0 = int(arrays["edge_frame0"][e])
            frame_flags[fo[e]:fo[e + 1]] = clip_flags[int(arrays["edge_clip"][e])][f0:f0 + n]
        else:
            frame_flags[fo[e]:fo[e + 1]] = frame_speed_flags(local_pos[fo[e]:fo[e + 1]][:, eff],
                                                             fps, cfg)
    del local_pos
    arrays["frame_flags"] = frame_flags
    flags = edge_flags_of(frame_flags, fo)
    flags[arrays["edge_kind"] == 1] |= TRANSITION
    arrays["edge_flags"] = flags
    prog.stage("flags")

    # 6. prune to a strongly connected component
    keep_e, comp_info = choose_component(arrays, cfg.prune, fps)
    pre = dict(nodes=int(len(node_clip)), edges=E, transitions_found=n_found)
    arrays, remap = _subgraph(arrays, keep_e)
    for a in actions:
        if a["edge"] >= 0 and not a["reason"]:
            if remap[a["edge"]] >= 0:
                a["kept"] = True
                a["edge"] = int(remap[a["edge"]])
                key = "edge_dodge" if a["kind"] == "dodge" else "edge_attack"
                if arrays[key][a["edge"]] < 0:
                    arrays[key][a["edge"]] = actions.index(a)
            else:
                a["reason"] = (f"its edge is outside the kept strongly connected component "
                               f"(prune={cfg.prune!r}: no path back from it)")
                a["edge"] = -1
        elif not a["kept"]:
            a["edge"] = -1
    prog.stage("prune (SCC)")

    # 7. region data (body spheres, dodge masks)
    graph_meta = dict(config=_config_dict(cfg), window_frames=K,
                      summary=dict(frames=int(sum(n_frames)), clips=len(clips),
                                   input_seconds=float(sum(n_frames) / fps), **pre,
                                   scc=comp_info),
                      stage_seconds=prog.times)
    graph = MotionGraph(arrays, fps, skel, [c.name for c in clips], actions, graph_meta)
    if engine_config is not None:
        if isinstance(engine_config, MaskConfig):
            mask_config = mask_config or engine_config
        else:
            body_model = body_model or engine_config
    attach_regions(graph, body_model, mask_config)
    prog.stage("body spheres + masks")
    if cfg.entries:
        from .entries import attach_entries
        graph.meta["entry_stats"] = attach_entries(graph, cfg)
        prog.stage("reactive entries")
    graph.meta["stage_seconds"] = prog.times
    graph.meta["stage_peak_rss_gib"] = prog.peaks
    # the whole build's peak (the counter was reset at every stage start)
    graph.meta["peak_rss_gib"] = max(prog.peaks.values(), default=float("nan"))
    return graph


def _local_translations(clip):
    """``(F, J, 3)`` float64 metres: the clip's per-joint translations, its
    offsets where it has none (rows 1..J-1 are parent-frame, so the edges'
    local frames leave them unchanged; row 0 is rewritten to ``frame_root``)."""
    if clip.translations is not None:
        return clip.translations.astype(np.float64)
    off = clip.skeleton.offsets.astype(np.float64)
    return np.broadcast_to(off, (clip.n_frames,) + off.shape)


def _cap_transitions(ca, i, cb, j, dist, max_out, max_in, radius):
    """Keep the best transitions, at most ``max_out`` leaving and ``max_in`` landing
    within ``radius`` frames of any one frame (greedy by distance).

    Periodic motion (a guard bounce) has a lattice of near-equal local minima;
    without a cap the graph fills with interchangeable transitions and the
    number of paths within a horizon explodes.
    """
    order = np.argsort(dist, kind="stable")
    keep = np.zeros(len(dist), bool)
    out_used: dict = {}
    in_used: dict = {}
    for k in order:
        ko = (int(ca[k]), int(i[k]) // radius)
        ki = (int(cb[k]), int(j[k]) // radius)
        if ((max_out and out_used.get(ko, 0) >= max_out)
                or (max_in and in_used.get(ki, 0) >= max_in)):
            continue
        keep[k] = True
        out_used[ko] = out_used.get(ko, 0) + 1
        in_used[ki] = in_used.get(ki, 0) + 1
    return keep


def _config_dict(cfg):
    from dataclasses import asdict
    d = asdict(cfg)
    d["end_effectors"] = list(d["end_effectors"])
    return d


def _subgraph(arrays, keep_e):
    """Keep edges ``keep_e`` (bool (E,)) and the nodes they touch; renumber."""
    E = len(keep_e)
    src, dst = arrays["edge_src"], arrays["edge_dst"]
    used = np.zeros(len(arrays["node_clip"]), bool)
    used[src[keep_e]] = True
    used[dst[keep_e]] = True
    node_map = np.full(len(used), -1, np.int32)
    node_map[used] = np.arange(int(used.sum()), dtype=np.int32)
    remap = np.full(E, -1, np.int32)
    kept = np.nonzero(keep_e)[0]
    # order edges by source node so out-edges are contiguous (CSR)
    order = kept[np.argsort(node_map[src[kept]], kind="stable")]
    remap[order] = np.arange(len(order), dtype=np.int32)
    out = {}
    out["node_clip"] = arrays["node_clip"][used]
    out["node_frame"] = arrays["node_frame"][used]
    fo = arrays["frame_offsets"]
    for k, v in arrays.items():
        if k.startswith("edge_"):
            out[k] = v[order]
    out["edge_src"] = node_map[src[order]]
    out["edge_dst"] = node_map[dst[order]]
    counts = (fo[1:] - fo[:-1])[order]
    idx = np.concatenate([np.arange(fo[e], fo[e + 1]) for e in order]) if len(order) else \
        np.zeros(0, np.int64)
    for k, v in arrays.items():
        if k.startswith("frame_") and k != "frame_offsets":
            out[k] = v[idx]
    out["frame_offsets"] = np.concatenate([[0], np.cumsum(counts)]).astype(np.int32)
    n = int(used.sum())
    out["out_offsets"] = np.searchsorted(out["edge_src"], np.arange(n + 1)).astype(np.int32)
    out["out_edges"] = np.arange(len(order), dtype=np.int32)
    out["edge_dodge"] = np.full(len(order), -1, np.int32)
    out["edge_attack"] = np.full(len(order), -1, np.int32)
    for key in ("edge_dodge_t", "edge_attack_t"):
        out[key] = arrays[key][order]
    return out, remap
