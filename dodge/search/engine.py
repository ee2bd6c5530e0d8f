"""The dodge search: :class:`Engine` (DESIGN.md §3 "Per query", §4, paper §5).

Per query: the attack in the frame of the next node → candidate paths from
the node's grid (or every path within the horizon) → the speed ratio p per
candidate → slab-mask pruning (``pair_overlap``) → evaluation (Va from the
same counts, Vd from ``pair_min_distance``, Vt = (1 - p)²) → the smallest V.

The region kernels run on the back end chosen by name (``"numpy"``,
``"numba"``, ``"opencl"`` or ``"auto"``); the engine builds their inputs
itself from the graph (validated once at construction), so per-query calls
go straight to the implementation.
"""
from __future__ import annotations

import threading
import time

import numpy as np

from .. import transform2d as T2
from ..attack import Attack, validate_attack_array
from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from . import timing as TM
from .config import SearchConfig
from .grid import grid_candidates, grid_path_table
from .paths import PathTable, enumerate_paths
from .result import DodgeResult
from .state import State, initial_state

__all__ = ["Engine"]


def _inv_placement(pl: np.ndarray) -> np.ndarray:
    """Inverse of placements ``(n, 4)`` (c, s, tx, tz) → float64 (n, 4)."""
    c, s, tx, tz = pl[:, 0], pl[:, 1], pl[:, 2], pl[:, 3]
    # p' = R^T (p - t); R^T has (c, -s)
    return np.stack([c, -s, -(c * tx - s * tz), -(s * tx + c * tz)], axis=-1)


class Engine:
    """Searches a :class:`~dodge.graph.MotionGraph` for dodges.

    Parameters
    ----------
    graph : MotionGraph (with regions; grids optional)
    backend : str -- region-kernel back end (``"auto"``: OpenCL if a device
        exists, else numba)
    config : SearchConfig
    """

    def __init__(self, graph, backend: str = "auto", config: SearchConfig | None = None,
                 warm_up: bool = True, **backend_options):
        from ..backends import get_backend
        self.graph = graph
        self.config = config or SearchConfig()
        self.backend = get_backend(backend, **backend_options)
        a = graph.arrays
        for k in ("sphere_frames", "mask_body", "mask_avoid", "edge_mask"):
            if k not in a:
                raise ValueError(f"Engine: the graph has no {k!r}; build it with dodge.build_graph "
                                 "(which attaches the region data)")
        self.fps = float(graph.fps)
        self.dur = np.diff(a["frame_offsets"]).astype(np.float64) / self.fps
        self.tables = graph.mask_config().tables()
        self._spheres = np.ascontiguousarray(a["sphere_frames"], np.float32)
        if not np.all(np.isfinite(self._spheres)):
            raise ValueError("Engine: graph sphere_frames holds non-finite values")
        self._frame_off = np.ascontiguousarray(a["frame_offsets"], np.int32)
        self._mask_body = np.ascontiguousarray(a["mask_body"], np.uint32)
        self._mask_avoid = np.ascontiguousarray(a["mask_avoid"], np.uint32)
        self._edge_end = a["edge_end"].astype(np.float64)
        self._dodge_t = np.nan_to_num(a["edge_dodge_t"].astype(np.float64), nan=0.0)
        self._has_grid = "grid_cells" in a
        self._gpaths = grid_path_table(a) if self._has_grid else None
        self._lock = threading.Lock()
        if warm_up:
            self.warm_up()

    def warm_up(self) -> None:
        """Compile / build every kernel once (numba JIT, OpenCL programs) outside timings."""
        a = self.graph.arrays
        st = self.initial_state()
        node_pos = T2.apply_points(st.next_transform(self.graph),
                                   np.array([[0.0, 1.4, 0.6], [0.0, 1.4, 0.0]]))
        ball = np.column_stack([node_pos, [0.1, 0.1], [0.2, 0.4]]).astype(np.float32)
        q = self.prepare(st, ball)
        table = enumerate_paths(a, self.fps, q["node"], self.config.horizon, max_paths=64)
        if self._has_grid:
            grid_candidates(a, q["node"], q["att"], self.config.grid)
        # force every stage to run on a few candidates, whatever their timing
        self.evaluate(q, table, exhaustive=True)
        # and every kernel, with the exact argument types the queries use
        att32 = np.ascontiguousarray(q["att"], np.float32)
        off = np.array([0, len(att32)], np.int32)
        if len(self._mask_body):
            one = np.zeros(1, np.int32)
            self.backend.impl.pair_overlap(
                att32, off, self._mask_body, self._mask_avoid, one, one,
                np.array([[1, 0, 0, 0]], np.float32), np.array([[0, 1]], np.float32), self.tables)
        e = np.array([q["edge"]], np.int32)
        f = np.zeros(1, np.float32)
        self.backend.impl.pair_min_distance(
            att32, off, self._spheres, self._frame_off, np.array([0, 1], np.int32), e, f, f,
            np.full(1, self.fps, np.float32), np.array([[1, 0, 0, 0]], np.float32),
            np.zeros(1, np.int32))

    # ------------------------------------------------------------------ helpers
    def initial_state(self, edge=None, transform=(0.0, 0.0, 0.0)) -> State:
        return initial_state(self.graph, edge, transform)

    def _body_at(self, edge: int, frame: float) -> np.ndarray:
        """Body spheres ``(B, 4)`` of ``edge`` at fractional ``frame``, edge-local."""
        o = self._frame_off
        n = o[edge + 1] - o[edge]
        f = min(max(frame, 0.0), n - 1)
        i0 = int(np.floor(f))
        i1 = min(i0 + 1, n - 1)
        w = f - i0
        s = self._spheres
        return (1 - w) * s[o[edge] + i0].astype(np.float64) + w * s[o[edge] + i1]

    def prepare(self, state: State, attack):
        """Common query set-up: the attack in the next node's frame and the timing anchors."""
        att = attack.spheres if isinstance(attack, Attack) else validate_attack_array(attack)
        state.check(self.graph)
        cfg = self.config
        if att[0, 4] > cfg.horizon:
            raise ValueError(f"attack[0].t = {att[0, 4]:.3f} s is beyond the search horizon "
                             f"({cfg.horizon} s): nothing to dodge yet")
        e = int(state.edge)
        lead = max(0.0, self.dur[e] - state.time)
        w_node = state.next_transform(self.graph)
        inv = T2.invert(w_node)
        att_node = att.astype(np.float64).copy()
        att_node[:, :3] = T2.apply_points(inv, att[:, :3])
        cur_place = T2.to_placement(T2.invert(self._edge_end[e])).astype(np.float64)
        # the body as it stands now, in the node frame
        body = self._body_at(e, state.time * self.fps)
        c, s, tx, tz = cur_place
        bx = c * body[:, 0] + s * body[:, 2] + tx
        bz = -s * body[:, 0] + c * body[:, 2] + tz
        d = (np.sqrt((att_node[:, None, 0] - bx) ** 2 + (att_node[:, None, 1] - body[:, 1]) ** 2
                     + (att_node[:, None, 2] - bz) ** 2) - att_node[:, None, 3] - body[:, 3])
        k_arr = int(np.argmin(d.min(axis=1)))
        t_align = float(att_node[k_arr, 4]) if cfg.align == "arrival" else float(att_node[0, 4])
        return dict(att=att_node, lead=lead, node=int(self.graph.arrays["edge_dst"][e]),
                    edge=e, f0=state.time * self.fps, cur_place=cur_place, t_align=t_align,
                    w_node=w_node, d_now=float(d.min()))

    def candidates(self, q, exhaustive=False):
        """``(PathTable, source)`` for a prepared query."""
        cfg = self.config
        a = self.graph.arrays
        if not exhaustive and cfg.use_grid and self._has_grid:
            ids = grid_candidates(a, q["node"], q["att"], cfg.grid)
            if ids.size:
                return self._gpaths.take(ids), "grid"
        table = self.enumerate(q)
        return table, ("exhaustive" if exhaustive else "full")

    def enumerate(self, q) -> PathTable:
        """Every path from the query's node within the horizon that could matter.

        Dodge paths that no p in bounds can align, and plain paths past the
        attack's last sphere, are left out: evaluating them could not change
        the result (they would be dropped, or equal a shorter path).
        """
        cfg = self.config
        a = self.graph.arrays
        fl0 = int(a["edge_flags"][q["edge"]])
        lead = q["lead"]
        col = 1 if cfg.align == "arrival" else 0
        timing = dict(target=q["t_align"], p_min=cfg.p_min, p_max=cfg.p_max, tol=0.5 / self.fps,
                      lead_fast=lead / cfg.p_max if fl0 & SPEEDUP_OK else lead,
                      lead_slow=lead / cfg.p_min if fl0 & SLOWDOWN_OK else lead,
                      dodge_off=self._dodge_t[:, col])
        plain_until = float(q["att"][-1, 4]) - lead + 1.0 / self.fps
        return enumerate_paths(a, self.fps, q["node"], cfg.horizon, plain=True, dodge=True,
                               max_paths=cfg.max_paths, timing=timing, plain_until=plain_until)

    # ------------------------------------------------------------------ search
    def dodge(self, state: State, attack, exhaustive: bool = False) -> DodgeResult:
        """Search for the best dodge of ``attack`` from ``state``.

        With ``exhaustive=True`` there is no grid and no pruning: every path
        within the horizon is evaluated exactly (the reference that measures
        what the grid and the pruning lose).
        """
        cfg = self.config
        a = self.graph.arrays
        ms = {}
        t0 = time.perf_counter()
        q = self.prepare(state, attack)
        ms["prepare"] = (time.perf_counter() - t0) * 1e3
        t1 = time.perf_counter()
        table, source = self.candidates(q, exhaustive)
        ms["candidates"] = (time.perf_counter() - t1) * 1e3
        counts = dict(candidates=table.n_paths)
        res = self.evaluate(q, table, exhaustive=exhaustive, counts=counts, ms=ms)
        if source == "grid" and not res.found and cfg.fallback == "on_fail":
            # the grid's cell had candidates but none survived: enumerate everything
            t2 = time.perf_counter()
            table = self.enumerate(q)
            ms["candidates"] += (time.perf_counter() - t2) * 1e3
            grid_counts = counts
            counts = dict(candidates=table.n_paths, grid_candidates=grid_counts["candidates"])
            res = self.evaluate(q, table, exhaustive=False, counts=counts, ms=ms)
            source = "full"
        res.source = source
        res.t_align = q["t_align"]
        res.counts = counts
        ms["total"] = (time.perf_counter() - t0) * 1e3
        res.stage_ms = ms
        if table.truncated:
            res.counts["truncated"] = True
        return res

    def evaluate(self, q, table: PathTable, exhaustive=False, counts=None, ms=None) -> DodgeResult:
        """Stages 3–5 on a candidate table (see module docstring)."""
        cfg = self.config
        a = self.graph.arrays
        counts = {} if counts is None else counts
        ms = {} if ms is None else ms
        t = time.perf_counter()
        if table.n_paths == 0:
            return DodgeResult(False, reason="no path from the next node within the horizon")
        col = 1 if cfg.align == "arrival" else 0
        is_dodge = table.dodge_edge >= 0
        off = np.where(is_dodge, self._dodge_t[np.maximum(table.dodge_edge, 0), col], np.nan)
        target = np.full(table.n_paths, q["t_align"])
        fl0 = int(a["edge_flags"][q["edge"]])
        lead_up = q["lead"] if fl0 & SPEEDUP_OK else 0.0
        lead_down = q["lead"] if fl0 & SLOWDOWN_OK else 0.0
        p, code = TM.solve_p(q["lead"], lead_up, lead_down, table.t_pre, table.s_up,
                             table.s_down, off, target, cfg.p_min, cfg.p_max, 0.5 / self.fps)
        keep = code == 0
        counts["after_timing"] = int(keep.sum())
        if not keep.any():
            return self._fail("no candidate can be retimed to meet the attack "
                              f"(p outside [{cfg.p_min}, {cfg.p_max}] or nothing to scale)", ms, t)
        table = table.take(np.nonzero(keep)[0])
        p = p[keep]
        is_dodge = table.dodge_edge >= 0
        tl = TM.build_timelines(table.offsets, table.edges, p, self.dur, a["edge_flags"],
                                self._edge_end, self.fps, q["edge"], q["f0"], q["lead"],
                                q["cur_place"], self._dodge_t, table.dodge_edge)
        seg_off, seg_edge, seg_t0, seg_f0, seg_rate, seg_place, dwin, dplace, end_t = tl
        ms["timing"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        n = table.n_paths
        att32 = np.ascontiguousarray(q["att"], np.float32)
        att_off = np.array([0, len(att32)], np.int32)
        # stage 4: pruning (dodge paths only)
        Va = np.ones(n)
        alive = np.ones(n, bool)
        di = np.nonzero(is_dodge)[0]
        if di.size:
            pm = a["edge_mask"][table.dodge_edge[di]].astype(np.int32)
            pl = _inv_placement(dplace[di]).astype(np.float32)
            if cfg.prune == "whole":
                win = np.tile(np.array([-np.inf, np.inf], np.float32), (di.size, 1))
            else:
                win = dwin[di].astype(np.float32)
            cnt = self.backend.impl.pair_overlap(att32, att_off, self._mask_body, self._mask_avoid,
                                                 np.zeros(di.size, np.int32), pm,
                                                 np.ascontiguousarray(pl), np.ascontiguousarray(win),
                                                 self.tables)
            body = cnt["body"].sum(axis=1)
            avoid = cnt["avoid"].sum(axis=1)
            attk = cnt["attack"].sum(axis=1)
            Va[di] = np.where(attk > 0, 1.0 - avoid / np.maximum(attk, 1), 1.0)
            if not exhaustive:
                alive[di[body > 0]] = False
        counts["after_pruning"] = int(alive.sum())
        ms["pruning"] = (time.perf_counter() - t) * 1e3
        t = time.perf_counter()
        if not alive.any():
            return self._fail("every candidate's body-always region meets the attack", ms, t)
        # stage 5: minimum distances of the survivors
        ii = np.nonzero(alive)[0]
        sub_off = np.concatenate([[0], np.cumsum(seg_off[ii + 1] - seg_off[ii])]).astype(np.int32)
        sel = np.concatenate([np.arange(seg_off[k], seg_off[k + 1]) for k in ii])
        md, tmin, bidx, aidx = self.backend.impl.pair_min_distance(
            att32, att_off, self._spheres, self._frame_off, sub_off,
            np.ascontiguousarray(seg_edge[sel]), seg_t0[sel].astype(np.float32),
            seg_f0[sel].astype(np.float32), seg_rate[sel].astype(np.float32),
            np.ascontiguousarray(seg_place[sel], np.float32), np.zeros(ii.size, np.int32))
        md = md.astype(np.float64)
        Vd = md
        Vt = (1.0 - p[ii]) ** 2
        V = cfg.wa * Va[ii] + cfg.wd * Vd + cfg.wt * Vt
        safe = md >= cfg.clearance
        counts["evaluated"] = int(ii.size)
        counts["safe"] = int(safe.sum())
        counts["safe_dodges"] = int((safe & is_dodge[ii]).sum())
        ms["evaluation"] = (time.perf_counter() - t) * 1e3
        if not safe.any():
            return self._fail(f"every candidate comes closer than {cfg.clearance} m "
                              "to the attack (hit)", ms, t)
        Vs = np.where(safe, V, np.inf)
        # prefer a real dodge over a plain path when both are safe (ties by V)
        k = int(np.argmin(Vs))
        best = ii[k]
        path = table.path(best).copy()
        pk = float(p[best])
        flags = a["edge_flags"][path]
        scal = TM.scalable_mask(flags, pk)
        if table.dodge_edge[best] >= 0:
            scal[-1] = False
        res = DodgeResult(True, kind="dodge" if table.dodge_edge[best] >= 0 else "evade",
                          path=path, dodge_edge=int(table.dodge_edge[best]), p=pk,
                          scaled_edges=np.concatenate([
                              [q["edge"]] if TM.scalable_mask(np.array([fl0]), pk)[0] else [],
                              path[scal]]).astype(np.int32),
                          Va=float(Va[best]), Vd=float(Vd[k]),
                          Vt=float(Vt[k]), V=float(V[k]), min_distance=float(md[k]),
                          t_min=float(tmin[k]))
        if res.dodge_edge >= 0:
            col = 1 if cfg.align == "arrival" else 0
            res.t_dodge = float(dwin[best, col])
        s0, s1 = seg_off[best], seg_off[best + 1]
        res.segments = dict(edge=seg_edge[s0:s1].copy(), t0=seg_t0[s0:s1].copy(),
                            f0=seg_f0[s0:s1].copy(), rate=seg_rate[s0:s1].copy(),
                            place=seg_place[s0:s1].copy(), end_t=float(end_t[best]),
                            w_node=np.asarray(q["w_node"]))
        return res

    def _fail(self, reason, ms, t):
        ms.setdefault("evaluation", (time.perf_counter() - t) * 1e3)
        return DodgeResult(False, reason=reason)

    # ------------------------------------------------------------------ synthesis
    def synthesize(self, state: State, result: DodgeResult, fps: float | None = None,
                   name: str = "dodge"):
        """The motion of a result: the rest of the current edge, then the retimed path.

        Returns a world-frame :class:`~dodge.motion.Clip` at ``fps`` (default
        the graph's), sampled from query time 0 to the end of the path.
        """
        from .synth import synthesize
        return synthesize(self, state, result, fps=fps, name=name)
