"""Grid candidates checked for timing at lookup (issue 11, DESIGN.md §4 "Grid")."""
from __future__ import annotations

import numpy as np
import pytest

from dodge.demo import random_queries
from dodge.graph.speed import SLOWDOWN_OK, SPEEDUP_OK
from dodge.search import timing as TM
from dodge.search.config import SearchConfig
from dodge.search.engine import Engine
from dodge.search.grid import _touched_cells, grid_candidates, grid_candidates_timed

pytestmark = pytest.mark.realdata


@pytest.fixture(scope="module")
def eng(boxing_graph):
    return Engine(boxing_graph, backend="numba", config=SearchConfig(entries=False))


def _timing(eng, qs):
    a = eng.graph.arrays
    edge = np.array([q["edge"] for q in qs])
    lead = np.array([q["lead"] for q in qs])
    fl0 = a["edge_flags"][edge]
    return (lead, np.where(fl0 & SPEEDUP_OK, lead, 0.0), np.where(fl0 & SLOWDOWN_OK, lead, 0.0),
            np.array([q["t_align"] for q in qs]))


def test_timed_lookup_returns_only_alignable_paths_from_the_nearest_cells(eng):
    g = eng.graph
    a = g.arrays
    cfg = eng.config
    states, balls = random_queries(g, 40, seed=4, distance=(5.0, 8.0), speed=(4.0, 7.0),
                                   radius=0.06)
    qs = [eng.prepare(s, b) for s, b in zip(states, balls)]
    lead, up, down, target = _timing(eng, qs)
    off = eng._dodge_t[:, 1]
    ids, counts, tried = grid_candidates_timed(
        a, [q["node"] for q in qs], [q["att"] for q in qs], cfg.grid, eng._gpaths, lead, up,
        down, target, off, cfg.p_min, cfg.p_max, 0.5 / eng.fps)
    gp = eng._gpaths
    start = np.concatenate([[0], np.cumsum(counts)])
    answered = 0
    for i, q in enumerate(qs):
        mine = ids[start[i]:start[i + 1]]
        # every returned path can be aligned by some p within bounds
        p, code = TM.solve_p(np.full(mine.size, lead[i]), np.full(mine.size, up[i]),
                             np.full(mine.size, down[i]), gp.t_pre[mine], gp.s_up[mine],
                             gp.s_down[mine], off[gp.dodge_edge[mine]],
                             np.full(mine.size, target[i]), cfg.p_min, cfg.p_max, 0.5 / eng.fps)
        assert np.all(code == 0)
        # and they all lie in one touched cell, the first of the nearness order with any
        lo, hi = a["grid_node_offsets"][q["node"]], a["grid_node_offsets"][q["node"] + 1]
        order, _ = _touched_cells(np.ascontiguousarray(q["att"], np.float64),
                                  a["grid_cells"][lo:hi], cfg.grid.cell, cfg.grid.half_extent,
                                  cfg.grid.nx, cfg.grid.ny)
        assert tried[i] <= len(order)
        if mine.size:
            answered += 1
            c = lo + order[tried[i] - 1]
            co = a["grid_cell_offsets"]
            assert set(mine.tolist()) <= set(a["grid_cell_paths"][co[c]:co[c + 1]].tolist())
        # the untimed lookup is the nearest touched cell's whole list
        plain = grid_candidates(a, q["node"], q["att"], cfg.grid)
        if order.size:
            c0 = lo + order[0]
            co = a["grid_cell_offsets"]
            assert np.array_equal(np.sort(plain), np.sort(a["grid_cell_paths"][co[c0]:co[c0 + 1]]))
    assert answered > 0


def test_timed_grid_answers_more_queries_than_the_papers(boxing_graph):
    g = boxing_graph
    states, balls = random_queries(g, 40, seed=7, distance=(5.0, 8.0), speed=(4.0, 7.0),
                                   radius=0.06)
    paper = dict(align="start", prune="whole", fallback="on_empty", entries=False)
    timed = Engine(g, backend="numba", config=SearchConfig(**paper)).dodge_batch(states, balls)
    plain = Engine(g, backend="numba",
                   config=SearchConfig(grid_timing=False, **paper)).dodge_batch(states, balls)
    assert timed.found.sum() >= plain.found.sum()
