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
from concurrent.futures import ThreadPoolExecutor

import numba
import numpy as np

from .. import transform2d as T2
from ..attacks import Attack, AttackBatch, validate_attack_array
from ..backends.numba_be import in_serial_thread, serial_here
from ..errors import QueryError
from ..graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from ..kernel_cache import compile_notice
from .config import SearchConfig
from .grid import (grid_candidates, grid_candidates_batch, grid_candidates_timed,
                   grid_path_table)
from .paths import PathTable, enumerate_paths
from .data import ReactiveData, SearchData
from .prepare import Queries, as_queries, prepare_batch
from .batch import SOURCES, BatchResult, evaluate_batch, merge_rows
from .reactive_eval import evaluate_reactive, search_reactive
from .glance import batch_row
from .result import DodgeResult
from .state import State, States, initial_state

__all__ = ["Engine"]


def _add_ms(ms: dict, key: str, t0: float) -> None:
    """Add the milliseconds since ``t0`` to ``ms[key]`` (stage times add up over blocks)."""
    ms[key] = ms.get(key, 0.0) + (time.perf_counter() - t0) * 1e3


def _attack_batch(attacks) -> AttackBatch:
    """Attacks as one CSR :class:`~dodge.attacks.AttackBatch` (itself if it is one) from
    Attacks or ``(K, 5)`` arrays (each validated, errors naming ``attacks[i]``)."""
    if isinstance(attacks, AttackBatch):
        return attacks
    attacks = list(attacks)
    return AttackBatch.from_attacks(attacks) if attacks else AttackBatch.concat_rows([])


class Engine:
    """Searches a :class:`~dodge.graph.MotionGraph` for dodges.

    Parameters
    ----------
    graph : MotionGraph (with regions; grids optional)
    backend : str -- region-kernel back end (``"auto"``: OpenCL on a GPU, else
        numba; see :func:`dodge.backends.get_backend`)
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
        self._init_entries()
        #: what every search stage reads (frozen; the stages never see the engine)
        self.data = SearchData(
            config=self.config, backend=self.backend, fps=self.fps, n_edges=graph.n_edges,
            dur=self.dur, edge_end=self._edge_end, edge_flags=a["edge_flags"],
            edge_dst=a["edge_dst"], edge_mask=a["edge_mask"], dodge_t=self._dodge_t,
            spheres=self._spheres, frame_off=self._frame_off, mask_body=self._mask_body,
            mask_avoid=self._mask_avoid, tables=self.tables, reactive=self._rx)
        self._gpaths = grid_path_table(a) if self._has_grid else None
        self._lock = threading.Lock()
        if warm_up:
            compile_notice(self.warm_up)

    def _init_entries(self) -> None:
        """The reactive-entry arrays (computed now if the graph was saved without them)."""
        from ..graph.entries import attach_entries, has_entries
        from .reactive import body_reach
        self.blend_s = 0.0
        self._rx = None
        if not self.config.entries:
            return
        g = self.graph
        if not has_entries(g):
            attach_entries(g)
        a = g.arrays
        self.blend_s = float(g.meta.get("entries", {}).get("blend_frames", 6)) / self.fps
        self._reach, self._top = body_reach(g)
        # the valid entries of every frame, CSR in dodge order (entry_k is mostly -1)
        ek = np.asarray(a["entry_k"])
        fr, dd = np.nonzero(ek >= 0)
        self._rx = ReactiveData(
            fo=np.ascontiguousarray(a["frame_offsets"], np.int64),
            edge_end=self._edge_end, edge_next=np.ascontiguousarray(a["edge_next"], np.int64),
            runup_flags=a["runup_flags"], frame_root=np.ascontiguousarray(a["frame_root"]),
            ek_off=np.searchsorted(fr, np.arange(ek.shape[0] + 1)).astype(np.int64),
            ek_d=dd.astype(np.int64), ek_k=ek[fr, dd].astype(np.int64),
            # float32 as the graph holds it ((TF, D, 4): the largest entry table; the
            # kernel widens each value it reads, so no float64 copy of it is made)
            entry_place=np.ascontiguousarray(a["entry_place"], np.float32),
            entry_dodge_edge=a["entry_dodge_edge"].astype(np.int64),
            runup_off=a["runup_offsets"].astype(np.int64),
            runup_edge=a["runup_edge"].astype(np.int64),
            runup_frame=a["runup_frame"].astype(np.int64),
            runup_k=a["runup_k"].astype(np.int64),
            runup_place=np.ascontiguousarray(a["runup_place"], np.float64),
            chain_off=a["runup_chain_offsets"].astype(np.int64),
            chain_edge=a["runup_chain_edge"].astype(np.int64),
            dodge_t=self._dodge_t, reach=float(self._reach), top=float(self._top),
            blend_s=self.blend_s)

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
        # the batched grid lookup and the reactive candidates, as a query runs them
        if self._has_grid:
            grid_candidates_batch(a, [q["node"]], [q["att"]], self.config.grid)
        if self.config.entries:
            evaluate_reactive(self.data, Queries.from_row(q), False, BatchResult.empty(1),
                              np.arange(1))

    def __repr__(self) -> str:
        cfg = self.config
        gs = self.graph.summary()
        size = f"{gs['nodes']} nodes, {gs['edges']} edges, {gs['dodges_kept']} dodges"
        grids = "with grids" if self._has_grid else "no grids"
        return (f"Engine({size}, {self.fps:g} fps, {grids}; backend={self.backend.name!r}; "
                f"reactive entries {'on' if cfg.entries else 'off'}, horizon {cfg.horizon:g} s, "
                f"p in [{cfg.p_min:g}, {cfg.p_max:g}], clearance {cfg.clearance:g} m, "
                f"align={cfg.align!r})")

    # ------------------------------------------------------------------ helpers
    def initial_state(self, edge=None, transform=(0.0, 0.0, 0.0)) -> State:
        return initial_state(self.graph, edge, transform)

    def joint_position(self, state: State, joint: str = "Head") -> np.ndarray:
        """``(3,)`` float64 world metres of ``joint`` at ``state`` (the pose as it stands).

        Interpolated between the two frames around ``state.time``, like the
        body the search measures attacks against; ``joint`` is a joint name
        (any case), e.g. to aim an attack: ``Attack.ball(origin=head + [0, 0, 6],
        target=head, ...)``.
        """
        names = list(self.graph.skeleton.names)
        low = [n.lower() for n in names]
        if joint not in names and str(joint).lower() not in low:
            raise ValueError(f"joint_position: no joint {joint!r} (the skeleton has "
                             f"{', '.join(names)})")
        j = names.index(joint) if joint in names else low.index(str(joint).lower())
        state.check(self.graph)
        o = self._frame_off
        e = int(state.edge)
        nf = int(o[e + 1] - o[e])
        f = min(max(float(state.time) * self.fps, 0.0), nf - 1.0)
        i0 = int(np.floor(f))
        i1 = min(i0 + 1, nf - 1)
        pos = self.graph.local_positions()
        p = (1 - (f - i0)) * pos[o[e] + i0, j].astype(np.float64) + (f - i0) * pos[o[e] + i1, j]
        return T2.apply_points(np.asarray(state.transform, np.float64), p[None])[0]

    def prepare(self, state: State, attack):
        """Query set-up (stage 1) for one query: see :func:`dodge.search.prepare.prepare_batch`."""
        att = attack.spheres if isinstance(attack, Attack) else validate_attack_array(attack)
        try:
            return prepare_batch(self.data, [state], [att])[0]
        except QueryError as e:
            raise ValueError(e.reason) from None

    def candidates(self, q, exhaustive=False):
        """``(PathTable, source)`` for a prepared query (:meth:`_candidates_batch` of one)."""
        table, _, src = self._candidates_batch(as_queries(q), exhaustive)
        return table, SOURCES[int(src[0])]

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
                               max_paths=cfg.max_paths, timing=timing, plain_until=plain_until,
                               dur=self.dur, edge_end=self._edge_end)

    # ------------------------------------------------------------------ search
    def dodge(self, state: State, attack, exhaustive: bool = False) -> DodgeResult:
        """Search for the best dodge of ``attack`` from ``state``.

        With ``exhaustive=True`` there is no grid and no pruning: every path
        within the horizon is evaluated exactly (the reference that measures
        what the grid and the pruning lose).  This is :meth:`dodge_batch` on
        one query.
        """
        t0 = time.perf_counter()
        ms = {}
        out = self.dodge_batch([state], [attack], exhaustive=exhaustive, _ms=ms)
        res = self.result(out, 0)
        ms["total"] = (time.perf_counter() - t0) * 1e3
        res.stage_ms = ms
        return res

    #: queries that go through the stages together (one launch per kernel); a larger
    #: batch runs block by block, which bounds memory (about 15 kB per query in flight)
    #: and keeps the working set in cache.  Results do not depend on it.
    max_block = 2048

    def dodge_batch(self, states, attacks, exhaustive: bool = False, _ms=None,
                    block: int | None = None) -> BatchResult:
        """Search for many (state, attack) queries at once; results as :class:`BatchResult`.

        ``states`` is a sequence of :class:`State`; ``attacks`` a sequence of
        :class:`~dodge.Attack` / ``(K, 5)`` arrays, or an
        :class:`~dodge.attacks.AttackBatch`.  The candidates of a block of up
        to ``block`` queries (default :attr:`max_block`) go through each stage
        with one launch per kernel (two rounds where grid queries fall back to
        the full enumeration).  Identical to calling :meth:`dodge` one by one.
        """
        ms = {} if _ms is None else _ms
        t = time.perf_counter()
        atts = _attack_batch(attacks)
        states = States.of(states)
        if len(states) != len(atts):
            raise ValueError(f"dodge_batch: {len(states)} states but {len(atts)} attacks")
        n = len(states)
        blk = int(self.max_block if block is None else block)
        if blk < 1:
            raise ValueError(f"dodge_batch: block must be >= 1, got {block}")
        _add_ms(ms, "prepare", t)
        nthr = self._batch_threads(n)
        size = min(blk, -(-n // nthr))
        if n <= size:
            out = self._dodge_block(states, atts, exhaustive, ms, 0)
        else:
            out = self._blocks(states, atts, exhaustive, ms, size, nthr)
        out.fps = self.fps                   # so that out[i] can tell the scaled edges
        return out

    #: batches of at least this many queries run their blocks in parallel threads (numba
    #: back end, one thread per numba thread, each with serial kernels); results do not
    #: depend on it
    thread_min = 256

    def _batch_threads(self, n: int) -> int:
        """How many threads :meth:`dodge_batch` uses for ``n`` queries (1: this one)."""
        if n < self.thread_min or self.backend.name != "numba" or in_serial_thread():
            return 1
        return max(1, min(int(numba.get_num_threads()), -(-n // (self.thread_min // 2))))

    def _blocks(self, states, atts, exhaustive, ms, size, nthr) -> BatchResult:
        """Blocks of ``size`` queries, in this thread or in ``nthr`` threads (numba without
        the GIL, serial kernels in each), joined in query order: the same result."""
        starts = range(0, len(states), size)

        def run(a, sub):
            return self._dodge_block(states[a:a + size], atts[a:a + size], exhaustive, sub, a)

        if nthr == 1:
            return BatchResult.concat([run(a, ms) for a in starts])

        def in_thread(a):
            sub = {}
            with serial_here():
                return run(a, sub), sub

        with ThreadPoolExecutor(nthr) as ex:
            parts = list(ex.map(in_thread, starts))
        for _, sub in parts:
            for k, v in sub.items():
                ms[k] = ms.get(k, 0.0) + v
        return BatchResult.concat([r for r, _ in parts])

    def _dodge_block(self, states, atts, exhaustive, ms, first) -> BatchResult:
        """:meth:`dodge_batch` on one block; ``first``: its first query's index (messages).

        With ``config.entries`` the reactive candidates come first; the graph
        search (the paper's, through nodes) runs for the queries they leave
        without a safe path (and for every query with ``exhaustive``, the
        better of the two kept).
        """
        cfg = self.config
        n = len(states)
        t = time.perf_counter()
        try:
            qs = prepare_batch(self.data, states, atts)
        except QueryError as e:
            if n == 1 and first == 0:           # a single query: the reason alone
                raise ValueError(e.reason) from None
            raise e.shifted(first) from None
        _add_ms(ms, "prepare", t)
        if not cfg.entries:
            return self._graph_block(qs, exhaustive, ms)
        t = time.perf_counter()
        out = BatchResult.empty(n)
        search_reactive(self.data, qs, exhaustive, out)
        out.source[:] = SOURCES.index("reactive")
        _add_ms(ms, "reactive", t)
        todo = np.arange(n) if exhaustive else np.nonzero(~out.found)[0]
        if todo.size and cfg.graph_fallback:
            sub = self._graph_block(qs.take(todo), exhaustive, ms)
            merge_rows(out, todo, sub)
        return out

    def _graph_block(self, qs, exhaustive, ms) -> BatchResult:
        """The graph search (grid, enumeration, fallback) for prepared queries ``qs``."""
        cfg = self.config
        n = len(qs)
        out = BatchResult.empty(n)
        t = time.perf_counter()
        table, qidx, src = self._candidates_batch(qs, exhaustive)
        _add_ms(ms, "candidates", t)
        t = time.perf_counter()
        rows = np.arange(n)
        evaluate_batch(self.data, qs, table, qidx, exhaustive, out, rows)
        out.source[:] = src
        if cfg.fallback == "on_fail" and not exhaustive:
            redo = np.nonzero((src == 0) & ~out.found)[0]
            if redo.size:
                out.grid_candidates[redo] = out.candidates[redo]
                t2 = time.perf_counter()
                tabs = [self.enumerate(qs[i]) for i in redo]
                _add_ms(ms, "candidates", t2)
                qidx2 = np.repeat(np.arange(redo.size), [t_.n_paths for t_ in tabs])
                for f in ("after_timing", "after_pruning", "evaluated", "safe"):
                    getattr(out, f)[redo] = 0
                evaluate_batch(self.data, qs.take(redo), PathTable.concat(tabs), qidx2,
                               False, out, redo)
                out.source[redo] = 1
        _add_ms(ms, "evaluation", t)
        return out

    def _candidates_batch(self, qs, exhaustive):
        """:meth:`candidates` of every query: ``(table, qidx, source codes)``.

        The grid lookups run in one numba call; queries without grid
        candidates enumerate.  The table holds each query's candidates in the
        order :meth:`candidates` gives them, queries in order.
        """
        cfg = self.config
        n = len(qs)
        src = np.full(n, SOURCES.index("exhaustive" if exhaustive else "full"), np.int8)
        counts = np.zeros(n, np.int64)
        tables, owners = [], []
        if not exhaustive and cfg.use_grid and self._has_grid and n:
            if cfg.grid_timing:
                a = self.graph.arrays
                edge, lead = qs.edge, qs.lead
                fl0 = a["edge_flags"][edge]
                col = 1 if cfg.align == "arrival" else 0
                ids, counts, _ = grid_candidates_timed(
                    a, list(qs.node), qs.att_list(), cfg.grid, self._gpaths,
                    lead, np.where(fl0 & SPEEDUP_OK, lead, 0.0),
                    np.where(fl0 & SLOWDOWN_OK, lead, 0.0),
                    qs.t_align,
                    self._dodge_t[:, col], cfg.p_min, cfg.p_max, 0.5 / self.fps,
                    cfg.grid_cells)
            else:
                ids, counts = grid_candidates_batch(self.graph.arrays, list(qs.node),
                                                    qs.att_list(), cfg.grid)
            if ids.size:
                tables.append(self._gpaths.take(ids))
                owners.append(np.repeat(np.arange(n), counts))
            src[counts > 0] = SOURCES.index("grid")
        for i in np.nonzero(counts == 0)[0]:
            tab = self.enumerate(qs[i])
            tables.append(tab)
            owners.append(np.full(tab.n_paths, i, np.int64))
        if not tables:
            return PathTable.concat([]), np.zeros(0, np.int64), src
        table = PathTable.concat(tables)
        qidx = np.concatenate(owners)
        if len(tables) > 1:                  # grid block first, then the enumerated queries
            order = np.argsort(qidx, kind="stable")
            table, qidx = table.take(order), qidx[order]
        return table, qidx, src

    def result(self, out: BatchResult, i: int) -> DodgeResult:
        """Row ``i`` of a :class:`BatchResult` as a :class:`DodgeResult` (at this graph's rate)."""
        return batch_row(out, i, fps=self.fps)

    def evaluate(self, q, table: PathTable, exhaustive=False) -> DodgeResult:
        """Stages 3–5 for one prepared query and a candidate table."""
        out = BatchResult.empty(1)
        evaluate_batch(self.data, as_queries(q), table, np.zeros(table.n_paths, np.int64),
                       exhaustive, out,
                       np.arange(1))
        return self.result(out, 0)

    # ------------------------------------------------------------------ synthesis
    def synthesize(self, state: State, result: DodgeResult, fps: float | None = None,
                   name: str = "dodge"):
        """The motion of a result: the rest of the current edge, then the retimed path.

        Returns a world-frame :class:`~dodge.motion.Clip` at ``fps`` (default
        the graph's), sampled from query time 0 to the end of the path.
        """
        from .synth import synthesize
        return synthesize(self, state, result, fps=fps, name=name)
