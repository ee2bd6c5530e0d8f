"""Per-node candidate grids (DESIGN.md §4 "Grid", paper §5.1).

Each node gets a 3D grid of ``cell``-metre cells around the character (its
local frame: origin at the root's ground projection, facing +Z).  A cell
lists the dodge paths from that node (within the horizon) whose *avoid*
region, placed by the path's root motion, covers the cell.  At a query the
cells that the attack touches are found and the paths of the touched
non-empty cell nearest to the character are the candidates.

Built once with numba (:func:`build_grids`) and saved with the graph as
plain arrays (all int32 unless noted):

``grid_node_offsets (N+1,)``  CSR: node → its non-empty cells
``grid_cells (C,)``           linear cell id ``(iy * nz + iz) * nx + ix``, sorted per node
``grid_cell_offsets (C+1,)``  CSR: cell → paths
``grid_cell_paths (L,)``      ids into the global path table ``gpath_*``
``gpath_*``                   the dodge paths of every node (:class:`PathTable` fields)
"""
from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from .paths import PathTable, enumerate_paths
from .timing import OK as _OK
from .timing import solve_one


@dataclass(frozen=True)
class GridConfig:
    """Grid geometry: ``cell`` metres, ``half_extent`` metres on x and z, ``height`` metres."""

    cell: float = 0.10
    half_extent: float = 2.0
    height: float = 2.1

    @property
    def nx(self) -> int:
        return int(round(2 * self.half_extent / self.cell))

    @property
    def ny(self) -> int:
        return int(round(self.height / self.cell))

    def cell_centres(self, cells: np.ndarray) -> np.ndarray:
        """``(n, 3)`` float64 centres (metres, node frame) of linear cell ids."""
        nx = self.nx
        ix = cells % nx
        iz = (cells // nx) % nx
        iy = cells // (nx * nx)
        return np.stack([(ix + 0.5) * self.cell - self.half_extent, (iy + 0.5) * self.cell,
                         (iz + 0.5) * self.cell - self.half_extent], axis=-1)


def avoid_pixels(avoid_masks: np.ndarray, mask_cfg) -> tuple:
    """Set pixels of each avoid mask: CSR ``(offsets (M+1,), xz_slab (n, 3) float32)``.

    ``xz_slab`` rows are the pixel centre x, z (metres, dodge-edge frame) and the slab index.
    """
    M, S, W = avoid_masks.shape
    res = mask_cfg.res
    bits = np.unpackbits(avoid_masks.view(np.uint8).reshape(M, S, -1), axis=-1,
                         bitorder="little")[..., :res * res]
    xc = (np.arange(res) + 0.5 - res / 2) * mask_cfg.pixel
    offs = [0]
    rows = []
    for m in range(M):
        s, b = np.nonzero(bits[m])
        iz, ix = b // res, b % res
        rows.append(np.stack([xc[ix], xc[iz], s], axis=-1).astype(np.float32))
        offs.append(offs[-1] + len(s))
    data = np.concatenate(rows) if rows else np.zeros((0, 3), np.float32)
    return np.asarray(offs, np.int64), data


@nb.njit(cache=True, nogil=True)
def _cells_of_paths(prefix, mask_of_path, px_offsets, px, cell, half, nx, ny, slab_h, y0):
    """(cell, path) pairs covered by each path's placed avoid region (unique per path)."""
    n_cells = nx * nx * ny
    stamp = np.full(n_cells, -1, np.int64)
    cap = 1024
    out_c = np.empty(cap, np.int32)
    out_p = np.empty(cap, np.int32)
    n = 0
    per_slab = max(1, int(np.ceil(slab_h / cell)))
    for p in range(prefix.shape[0]):
        m = mask_of_path[p]
        if m < 0:
            continue
        c = np.cos(prefix[p, 2])
        s = np.sin(prefix[p, 2])
        for k in range(px_offsets[m], px_offsets[m + 1]):
            x = px[k, 0]
            z = px[k, 1]
            xn = c * x + s * z + prefix[p, 0]
            zn = -s * x + c * z + prefix[p, 1]
            ix = int(np.floor((xn + half) / cell))
            iz = int(np.floor((zn + half) / cell))
            if ix < 0 or ix >= nx or iz < 0 or iz >= nx:
                continue
            sl = int(px[k, 2])
            ylo = y0 + sl * slab_h
            iy0 = int(np.floor(ylo / cell + 1e-6))
            for iy in range(iy0, min(ny, iy0 + per_slab)):
                cid = (iy * nx + iz) * nx + ix
                if stamp[cid] == p:
                    continue
                stamp[cid] = p
                if n >= cap:
                    cap *= 2
                    oc = np.empty(cap, np.int32)
                    op = np.empty(cap, np.int32)
                    oc[:n] = out_c[:n]
                    op[:n] = out_p[:n]
                    out_c = oc
                    out_p = op
                out_c[n] = cid
                out_p[n] = p
                n += 1
    return out_c[:n], out_p[:n]


def build_grids(graph, horizon: float = 2.0, grid: GridConfig | None = None,
                max_paths: int = 5000, progress: bool = False) -> dict:
    """Precompute every node's grid; store the arrays in ``graph.arrays``; return stats.

    Needs the dodge masks (``mask_avoid``, ``edge_mask``) that the region
    engine attaches at build time.
    """
    grid = grid or GridConfig()
    a = graph.arrays
    mcfg = graph.mask_config()
    px_off, px = avoid_pixels(a["mask_avoid"], mcfg)
    tables, node_offs, cells_all, cell_offs, cell_paths = [], [0], [], [0], []
    base = 0
    truncated = 0
    for node in range(graph.n_nodes):
        t = enumerate_paths(a, graph.fps, node, horizon, plain=False, dodge=True,
                            max_paths=max_paths)
        truncated += int(t.truncated)
        tables.append(t)
        mop = np.where(t.dodge_edge >= 0, a["edge_mask"][np.maximum(t.dodge_edge, 0)], -1)
        c, p = _cells_of_paths(t.prefix, mop.astype(np.int32), px_off, px, grid.cell,
                               grid.half_extent, grid.nx, grid.ny, mcfg.slab_height, mcfg.y0)
        order = np.lexsort((p, c))
        c, p = c[order], p[order] + base
        uc, start = np.unique(c, return_index=True)
        cells_all.append(uc.astype(np.int32))
        cell_offs.extend((np.append(start[1:], len(c)) + (cell_offs[-1])).tolist())
        cell_paths.append(p.astype(np.int32))
        node_offs.append(node_offs[-1] + len(uc))
        base += t.n_paths
    gp = PathTable.concat(tables)
    a["grid_node_offsets"] = np.asarray(node_offs, np.int32)
    a["grid_cells"] = (np.concatenate(cells_all) if cells_all else np.zeros(0)).astype(np.int32)
    a["grid_cell_offsets"] = np.asarray(cell_offs, np.int32)
    a["grid_cell_paths"] = (np.concatenate(cell_paths) if cell_paths
                            else np.zeros(0)).astype(np.int32)
    for f in ("offsets", "edges", "start_node", "dodge_edge", "t_pre", "s_up", "s_down",
              "prefix", "total"):
        a["gpath_" + f] = getattr(gp, f)
    nbytes = sum(a[k].nbytes for k in a if k.startswith(("grid_", "gpath_")))
    stats = dict(horizon=horizon, cell=grid.cell, half_extent=grid.half_extent,
                 height=grid.height, paths=gp.n_paths, cells=int(len(a["grid_cells"])),
                 entries=int(len(a["grid_cell_paths"])), bytes=int(nbytes),
                 bytes_per_node=float(nbytes / max(1, graph.n_nodes)),
                 nodes_truncated=truncated)
    graph.meta["grid"] = stats
    return stats


def grid_path_table(a) -> PathTable:
    """The saved global dodge-path table of the grids as a :class:`PathTable`."""
    return PathTable(*(a["gpath_" + f] for f in ("offsets", "edges", "start_node", "dodge_edge",
                                                 "t_pre", "s_up", "s_down", "prefix", "total")))


@nb.njit(cache=True, nogil=True)
def _touched_nearest(att, node_cells, cell, half, nx, ny):
    """Index into ``node_cells`` of the touched non-empty cell nearest the character, or -1.

    ``att (K, 5)`` attack spheres in the node frame; nearest = smallest
    horizontal distance of the cell centre from the root axis (ties: lower y,
    then the first found): the first of :func:`_touched_cells`.
    """
    order, _ = _touched_cells(att, node_cells, cell, half, nx, ny)
    return order[0] if order.shape[0] else -1


def grid_candidates(a, node: int, att_node: np.ndarray, grid: GridConfig) -> np.ndarray:
    """Global path ids of the grid candidates for an attack (node frame), maybe empty."""
    lo, hi = a["grid_node_offsets"][node], a["grid_node_offsets"][node + 1]
    cells = a["grid_cells"][lo:hi]
    j = _touched_nearest(np.ascontiguousarray(att_node, np.float64), cells, grid.cell,
                         grid.half_extent, grid.nx, grid.ny)
    if j < 0:
        return np.zeros(0, np.int32)
    c = lo + j
    co = a["grid_cell_offsets"]
    return a["grid_cell_paths"][co[c]:co[c + 1]]


@nb.njit(cache=True, nogil=True)
def _touched_nearest_batch(att, att_off, nodes, node_offsets, cells, cell, half, nx, ny, out):
    """:func:`_touched_nearest` for every query: ``out[i]`` global cell row or -1."""
    for i in range(nodes.shape[0]):
        lo = node_offsets[nodes[i]]
        hi = node_offsets[nodes[i] + 1]
        j = _touched_nearest(att[att_off[i]:att_off[i + 1]], cells[lo:hi], cell, half, nx, ny)
        out[i] = lo + j if j >= 0 else -1


@nb.njit(cache=True, nogil=True)
def _touched_cells(att, node_cells, cell, half, nx, ny):
    """Every touched non-empty cell of ``node_cells``: ``(indices, keys)`` nearest first.

    Same nearness as :func:`_touched_nearest` (horizontal distance of the cell
    centre from the root axis, ties by height), ties kept in discovery order.
    """
    n = node_cells.shape[0]
    seen = np.zeros(n, np.bool_)
    idx = np.empty(n, np.int64)
    key = np.empty(n)
    m = 0
    for k in range(att.shape[0]):
        x, y, z, r = att[k, 0], att[k, 1], att[k, 2], att[k, 3]
        ix0 = max(0, int(np.floor((x - r + half) / cell)))
        ix1 = min(nx - 1, int(np.floor((x + r + half) / cell)))
        iz0 = max(0, int(np.floor((z - r + half) / cell)))
        iz1 = min(nx - 1, int(np.floor((z + r + half) / cell)))
        iy0 = max(0, int(np.floor((y - r) / cell)))
        iy1 = min(ny - 1, int(np.floor((y + r) / cell)))
        for iy in range(iy0, iy1 + 1):
            for iz in range(iz0, iz1 + 1):
                for ix in range(ix0, ix1 + 1):
                    bx0 = ix * cell - half
                    bz0 = iz * cell - half
                    by0 = iy * cell
                    dx = max(bx0 - x, 0.0, x - (bx0 + cell))
                    dy = max(by0 - y, 0.0, y - (by0 + cell))
                    dz = max(bz0 - z, 0.0, z - (bz0 + cell))
                    if dx * dx + dy * dy + dz * dz > r * r:
                        continue
                    cid = (iy * nx + iz) * nx + ix
                    j = np.searchsorted(node_cells, cid)
                    if j < n and node_cells[j] == cid and not seen[j]:
                        seen[j] = True
                        cx = (ix + 0.5) * cell - half
                        cz = (iz + 0.5) * cell - half
                        idx[m] = j
                        key[m] = np.sqrt(cx * cx + cz * cz) + 1e-6 * iy
                        m += 1
    order = np.argsort(key[:m], kind="mergesort")
    return idx[:m][order], key[:m][order]


@nb.njit(cache=True, nogil=True)
def _timed_batch(att, att_off, nodes, node_offsets, cells, cell_offsets, cell_paths, cell, half,
                 nx, ny, lead, lead_up, lead_down, target, t_pre, s_up, s_down, dodge_edge,
                 dodge_off, p_min, p_max, tol, max_cells):
    """Per query, the paths of the nearest touched cells that some p can time, from
    the first ``max_cells`` cells that have any: ``(ids, counts, cells_tried)``."""
    nq = nodes.shape[0]
    counts = np.zeros(nq, np.int64)
    tried = np.zeros(nq, np.int64)
    cap = 256
    ids = np.empty(cap, np.int32)
    n = 0
    for i in range(nq):
        lo = node_offsets[nodes[i]]
        hi = node_offsets[nodes[i] + 1]
        order, _ = _touched_cells(att[att_off[i]:att_off[i + 1]], cells[lo:hi], cell, half, nx,
                                  ny)
        used = 0
        for o in range(order.shape[0]):
            c = lo + order[o]
            tried[i] += 1
            got = 0
            for q in range(cell_offsets[c], cell_offsets[c + 1]):
                pid = cell_paths[q]
                de = dodge_edge[pid]
                off = dodge_off[de] if de >= 0 else np.nan
                _, code = solve_one(lead[i], lead_up[i], lead_down[i], t_pre[pid], s_up[pid],
                                    s_down[pid], off, target[i], p_min, p_max, tol)
                if code != _OK:
                    continue
                if n >= cap:
                    cap *= 2
                    tmp = np.empty(cap, np.int32)
                    tmp[:n] = ids[:n]
                    ids = tmp
                ids[n] = pid
                n += 1
                got += 1
            if got:
                counts[i] += got
                used += 1
                if used >= max_cells:
                    break
    return ids[:n].copy(), counts, tried


def grid_candidates_timed(a, nodes, atts, grid: GridConfig, gpaths: PathTable, lead, lead_up,
                          lead_down, target, dodge_off, p_min, p_max, tol, max_cells=1):
    """Grid candidates checked for timing at lookup (DESIGN.md §4 "Grid").

    A path comes back only if some p within ``[p_min, p_max]`` brings its
    dodge to the alignment moment ``target`` (s); when the nearest touched
    cell has none that can, the next-nearest is tried; the paths of the first
    ``max_cells`` cells with timed paths are returned.  Per query ``lead``,
    ``lead_up``, ``lead_down`` (s) as :func:`dodge.search.timing.solve_p`
    takes them; ``dodge_off (E,)`` the alignment point's offset in each
    dodge edge (s).  Returns ``(ids, counts, cells_tried)``.
    """
    nodes = np.asarray(nodes, np.int64)
    n = nodes.shape[0]
    if n == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int64), np.zeros(0, np.int64)
    att = np.ascontiguousarray(np.concatenate(atts), np.float64)
    att_off = np.zeros(n + 1, np.int64)
    np.cumsum([len(x) for x in atts], out=att_off[1:])
    f64 = lambda v: np.ascontiguousarray(v, np.float64)  # noqa: E731
    return _timed_batch(att, att_off, nodes, a["grid_node_offsets"], a["grid_cells"],
                        a["grid_cell_offsets"], a["grid_cell_paths"], grid.cell, grid.half_extent,
                        grid.nx, grid.ny, f64(lead), f64(lead_up), f64(lead_down), f64(target),
                        f64(gpaths.t_pre), f64(gpaths.s_up), f64(gpaths.s_down),
                        np.ascontiguousarray(gpaths.dodge_edge, np.int64), f64(dodge_off),
                        float(p_min), float(p_max), float(tol), int(max_cells))


def grid_candidates_batch(a, nodes, atts, grid: GridConfig):
    """:func:`grid_candidates` for many queries at once.

    ``nodes (n,)`` int, ``atts`` a list of ``(K_i, 5)`` attack arrays (node
    frames).  Returns ``(ids, counts)``: the global path ids of all queries'
    candidates concatenated in query order, and ``(n,)`` how many each has.
    """
    nodes = np.asarray(nodes, np.int64)
    n = nodes.shape[0]
    if n == 0:
        return np.zeros(0, np.int32), np.zeros(0, np.int64)
    att = np.ascontiguousarray(np.concatenate(atts), np.float64)
    att_off = np.zeros(n + 1, np.int64)
    np.cumsum([len(x) for x in atts], out=att_off[1:])
    c = np.empty(n, np.int64)
    _touched_nearest_batch(att, att_off, nodes, a["grid_node_offsets"], a["grid_cells"],
                           grid.cell, grid.half_extent, grid.nx, grid.ny, c)
    co = a["grid_cell_offsets"]                    # large: index it, never convert it whole
    ok = c >= 0
    cc = np.maximum(c, 0)
    start = np.where(ok, co[cc].astype(np.int64), 0)
    counts = np.where(ok, co[cc + 1].astype(np.int64) - start, 0)
    offs = np.zeros(n + 1, np.int64)
    np.cumsum(counts, out=offs[1:])
    src = np.repeat(start - offs[:-1], counts) + np.arange(offs[-1])
    return a["grid_cell_paths"][src], counts
