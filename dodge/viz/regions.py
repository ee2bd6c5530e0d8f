"""Pictures of the engine's regions: slab masks of a candidate and the grid of a node.

Why this module exists: the pruning and the grid (DESIGN.md §4 "Regions and
slab masks", "Pruning", "Grid"; paper §4.3, §5.1, §5.3) are bitsets and CSR
tables that nobody can judge by printing them.  This module rebuilds, for
one candidate, exactly the images the engine counted -- the body-always
and avoid masks saved with the graph and the attack rasterised by the back
end's ``rasterise`` into the dodge edge's frame with the same float32
placement and time window as ``pair_overlap`` -- and draws them per slab;
and it draws a node's grid cells with their candidate counts.

Mask images are ``(n_slabs, res, res)`` bool indexed ``[slab, iz, ix]``;
pixel ``(ix, iz)`` has its centre at ``x = (ix + 0.5 - res/2) * pixel``,
``z = (iz + 0.5 - res/2) * pixel`` metres in the dodge edge's local frame
(:mod:`dodge.geometry.masks`).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._figure import COLOURS, new_figure

__all__ = ["CandidateMasks", "candidate_masks", "dodge_masks", "grid_cell_counts",
           "grid_cells_figure", "grid_touched_cells", "slab_mask_figure"]


@dataclass(frozen=True)
class CandidateMasks:
    """The slab images of one dodge edge and one attack, in the dodge edge's frame.

    Attributes
    ----------
    edge : int -- the dodge edge; ``mask_row`` its row in ``mask_body``/``mask_avoid``
    body, avoid, attack : (n_slabs, res, res) bool, [slab, iz, ix], dodge-edge frame
    window : (2,) float64 seconds (query time) -- attack spheres counted
    n_spheres : int -- attack spheres inside the window
    config : MaskConfig
    """

    edge: int
    mask_row: int
    body: np.ndarray
    avoid: np.ndarray
    attack: np.ndarray
    window: np.ndarray
    n_spheres: int
    config: object

    def counts(self) -> dict:
        """Per slab pixel counts ``(n_slabs,)`` int64: ``body`` = |attack ∩ body-always|,
        ``avoid`` = |attack ∩ avoid|, ``attack`` = |attack| (``pair_overlap``'s numbers)."""
        ax = (1, 2)
        return {"body": (self.attack & self.body).sum(axis=ax),
                "avoid": (self.attack & self.avoid).sum(axis=ax),
                "attack": self.attack.sum(axis=ax)}

    @property
    def Va(self) -> float:
        """The engine's Va from these images: 1 − |attack ∩ avoid| / |attack| (1 if no attack)."""
        c = {k: int(v.sum()) for k, v in self.counts().items()}
        return 1.0 - c["avoid"] / c["attack"] if c["attack"] else 1.0

    @property
    def pruned(self) -> bool:
        """True when one attack pixel meets the body-always region (the candidate is dropped)."""
        return bool((self.attack & self.body).any())


def _inverse_placement(pl) -> np.ndarray:
    """Parent → local of placements ``(c, s, tx, tz)``: the engine's float64 formula, as float32."""
    pl = np.asarray(pl, np.float64)
    c, s, tx, tz = pl[..., 0], pl[..., 1], pl[..., 2], pl[..., 3]
    inv = np.stack([c, -s, -(c * tx - s * tz), -(s * tx + c * tz)], axis=-1)
    return inv.astype(np.float32)


def dodge_masks(graph, edge: int, attack=None, placement=None, window=None,
                backend="numpy") -> CandidateMasks:
    """The body-always, avoid and attack images of dodge ``edge``.

    Parameters
    ----------
    graph : MotionGraph with regions
    edge : int -- a dodge edge (``graph.arrays["edge_mask"][edge] >= 0``)
    attack : Attack or ``(K, 5)`` spheres (x, y, z, r metres; t seconds) in
        the frame ``placement`` maps from; None for no attack
    placement : (4,) float32 ``(c, s, tx, tz)`` attack frame → dodge-edge
        frame (default identity: the attack is already in the edge frame)
    window : (t0, t1) seconds -- only spheres with ``t0 <= t <= t1`` count
        (default: all); compared in float32 like the kernels
    backend : back-end name or :class:`~dodge.backends.Backend` whose
        ``rasterise`` draws the attack
    """
    from ..backends import Backend, get_backend
    from ..geometry.masks import identity_placement, unpack_bits
    a = graph.arrays
    if "edge_mask" not in a:
        raise ValueError("dodge_masks: the graph has no region data (edge_mask); build it "
                         "with dodge.build_graph")
    if not 0 <= int(edge) < graph.n_edges:
        raise ValueError(f"dodge_masks: edge = {edge} is not an edge (0..{graph.n_edges - 1})")
    row = int(a["edge_mask"][int(edge)])
    if row < 0:
        raise ValueError(f"dodge_masks: edge {edge} holds no dodge (edge_mask[{edge}] = -1)")
    cfg = graph.mask_config()
    res = cfg.res
    body = unpack_bits(a["mask_body"][row], res)
    avoid = unpack_bits(a["mask_avoid"][row], res)
    be = backend if isinstance(backend, Backend) else get_backend(backend)
    pl = identity_placement() if placement is None else np.asarray(placement, np.float32)
    if pl.shape != (4,):
        raise ValueError(f"dodge_masks: placement must be (4,) (c, s, tx, tz), got {pl.shape}")
    win = np.array([-np.inf, np.inf] if window is None else window, np.float64)
    if win.shape != (2,) or np.isnan(win).any() or win[0] > win[1]:
        raise ValueError(f"dodge_masks: window must be (t0, t1) with t0 <= t1, got {window}")
    if attack is None:
        sph = np.zeros((0, 5), np.float32)
    else:
        from ..attacks import validate_attack_array
        sph = validate_attack_array(getattr(attack, "spheres", attack), "dodge_masks: attack")
    w32 = win.astype(np.float32)
    sel = sph[(sph[:, 4] >= w32[0]) & (sph[:, 4] <= w32[1])]
    bits = be.rasterise(np.ascontiguousarray(sel[:, :4]), np.array([0, len(sel)], np.int32),
                        pl[None], cfg)[0]
    return CandidateMasks(int(edge), row, body, avoid, unpack_bits(bits, res), win, len(sel), cfg)


def candidate_masks(engine, state, attack, result) -> CandidateMasks:
    """The images the engine counted for the dodge it chose in ``result``.

    The attack is taken into the next node's frame as :meth:`Engine.prepare`
    does, then into the dodge edge's frame with the inverse of the dodge
    segment's placement (float32, as the pruning stage), and rasterised
    with the engine's back end; the time window is the retimed dodge range
    (``SearchConfig.prune="window"``) or the whole attack (``"whole"``).
    So ``candidate_masks(...).Va == result.Va`` and, for a search that prunes
    (graph candidates, not exhaustive), ``pruned`` is False.
    """
    if not getattr(result, "found", False) or getattr(result, "dodge_edge", -1) < 0:
        raise ValueError("candidate_masks: the result holds no dodge "
                         f"({getattr(result, 'reason', '') or getattr(result, 'kind', '')})")
    seg = result.segments
    e = int(result.dodge_edge)
    k = np.nonzero(np.asarray(seg["edge"]) == e)[0]
    if not k.size:
        raise ValueError(f"candidate_masks: the result's timeline has no segment of its dodge "
                         f"edge {e}")
    k = int(k[-1])
    q = engine.prepare(state, attack)
    pl = _inverse_placement(np.asarray(seg["place"][k], np.float64))
    if engine.config.prune == "whole":
        win = (-np.inf, np.inf)
    else:
        win = tuple(float(v) for v in np.asarray(result.dodge_window, np.float32))
    return dodge_masks(engine.graph, e, np.asarray(q["att"], np.float32), pl, win,
                       backend=engine.backend)


def _image(m: CandidateMasks, s: int) -> np.ndarray:
    """RGB ``(res, res, 3)`` of slab ``s``: body, avoid, attack and their overlaps."""
    img = np.ones(m.body.shape[1:] + (3,))
    b, v, t = m.body[s], m.avoid[s], m.attack[s]
    img[v] = COLOURS["avoid"]
    img[b] = COLOURS["body"]
    img[t & ~b & ~v] = COLOURS["attack"]
    img[t & v] = COLOURS["good"]
    img[t & b] = COLOURS["hit"]
    return img


def slab_mask_figure(masks: CandidateMasks, slabs=None, crop: bool = True, title=None):
    """One panel per slab: body-always, avoid, attack and the overlaps.

    Colours: body-always dark grey, avoid light blue, attack orange,
    attack ∩ avoid green (what Va rewards), attack ∩ body-always red (a
    hit: the pruning drops the candidate).  Axes are x and z metres in the
    dodge edge's frame (the character faces +Z).  ``slabs`` selects slab
    indices (default all); ``crop`` zooms every panel to the union of set
    pixels.  Returns a matplotlib Figure.
    """
    cfg = masks.config
    S = masks.body.shape[0]
    slabs = list(range(S)) if slabs is None else [int(s) for s in slabs]
    for i, s in enumerate(slabs):
        if not 0 <= s < S:
            raise ValueError(f"slab_mask_figure: slabs[{i}] = {s} is not a slab (0..{S - 1})")
    if not slabs:
        raise ValueError("slab_mask_figure: no slab selected")
    half = cfg.half_width
    ext = (-half, half, -half, half)
    lo, hi = -half, half
    lo_z, hi_z = -half, half
    if crop:
        anyset = (masks.body | masks.avoid | masks.attack)[slabs].any(axis=0)
        if anyset.any():
            iz, ix = np.nonzero(anyset)
            px = cfg.pixel
            lo, hi = (ix.min() - 3) * px - half, (ix.max() + 4) * px - half
            lo_z, hi_z = (iz.min() - 3) * px - half, (iz.max() + 4) * px - half
    cnt = masks.counts()
    ncols = min(4, len(slabs))
    nrows = int(np.ceil(len(slabs) / ncols))
    fig, axes = new_figure(nrows, ncols, size=(3.0 * ncols, 3.0 * nrows + 0.5))
    for ax in axes.ravel()[len(slabs):]:
        ax.set_axis_off()
    for ax, s in zip(axes.ravel(), slabs):
        ax.imshow(_image(masks, s), origin="lower", extent=ext, interpolation="nearest")
        ax.set_xlim(lo, hi)
        ax.set_ylim(lo_z, hi_z)
        y0 = cfg.y0 + s * cfg.slab_height
        ax.set_title(f"slab {s}: {y0:.1f}–{y0 + cfg.slab_height:.1f} m\n"
                     f"attack {cnt['attack'][s]} px: {cnt['avoid'][s]} on avoid, "
                     f"{cnt['body'][s]} on body", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (m)", fontsize=7)
        ax.set_ylabel("z (m, forward)", fontsize=7)
    from matplotlib.patches import Patch
    legend = [Patch(color=COLOURS[k], label=lab) for k, lab in
              (("body", "body-always"), ("avoid", "avoid"), ("attack", "attack"),
               ("good", "attack ∩ avoid"), ("hit", "attack ∩ body-always"))]
    fig.legend(handles=legend, loc="outside lower center", ncols=5, fontsize=8, frameon=False)
    fig.suptitle(title or (f"dodge edge {masks.edge}: slab masks, {masks.n_spheres} attack "
                           f"spheres in [{masks.window[0]:.2f}, {masks.window[1]:.2f}] s, "
                           f"Va = {masks.Va:.3f}"), fontsize=10)
    return fig


# --------------------------------------------------------------------------- grid
def _grid_config(graph, grid=None):
    from ..search.grid import GridConfig
    if grid is not None:
        return grid
    m = graph.meta.get("grid", {})
    keys = ("cell", "half_extent", "height")
    return GridConfig(**{k: m[k] for k in keys if k in m})


def grid_cell_counts(graph, node: int, grid=None) -> tuple:
    """The non-empty grid cells of ``node`` and their candidate counts.

    Returns ``cells (C,) int32`` (linear ids ``(iy*nz + iz)*nx + ix``),
    ``centres (C, 3) float64`` (metres, node frame) and ``counts (C,)
    int32`` (dodge paths listed in each cell).  ``grid`` defaults to the
    geometry the grids were built with (``graph.meta["grid"]``).
    """
    a = graph.arrays
    if "grid_cells" not in a:
        raise ValueError("grid_cell_counts: the graph has no grids; run dodge.build_grids(graph)")
    if not 0 <= int(node) < graph.n_nodes:
        raise ValueError(f"grid_cell_counts: node = {node} is not a node "
                         f"(0..{graph.n_nodes - 1})")
    g = _grid_config(graph, grid)
    lo, hi = a["grid_node_offsets"][node], a["grid_node_offsets"][node + 1]
    cells = a["grid_cells"][lo:hi].astype(np.int32)
    co = a["grid_cell_offsets"]
    counts = (co[lo + 1:hi + 1] - co[lo:hi]).astype(np.int32)
    return cells, g.cell_centres(cells), counts


def grid_touched_cells(graph, node: int, attack_node, grid=None) -> tuple:
    """Non-empty cells of ``node`` that the attack touches, nearest to the character first.

    ``attack_node (K, 5)``: spheres in the node's frame (``Engine.prepare``'s
    ``"att"``).  A cell is touched when a sphere meets the cell's box; the
    order is by horizontal distance of the cell centre from the root axis,
    then height (the grid's rule), then id.  Returns ``(cells (T,) int32,
    distance (T,) float64 metres)``; the engine's candidates are the paths
    of the first cell (of one of the cells tied with it).
    """
    g = _grid_config(graph, grid)
    cells, cen, _ = grid_cell_counts(graph, node, g)
    att = np.asarray(attack_node, np.float64).reshape(-1, 5)
    if not len(cells) or not len(att):
        return np.zeros(0, np.int32), np.zeros(0)
    lo = cen - g.cell / 2
    hi = cen + g.cell / 2
    d = np.maximum(np.maximum(lo[None] - att[:, None, :3], 0.0), att[:, None, :3] - hi[None])
    touched = ((d ** 2).sum(-1) <= att[:, None, 3] ** 2).any(axis=0)
    c, ce = cells[touched], cen[touched]
    dist = np.hypot(ce[:, 0], ce[:, 2])
    order = np.lexsort((c, ce[:, 1], np.round(dist, 9)))
    return c[order], dist[order]


def grid_cells_figure(graph, node: int, attack_node=None, grid=None, body=True, crop=0.4,
                      title=None):
    """Top (x–z) and side (x–y) views of a node's grid cells coloured by candidate count.

    Each view shows, per column of cells, the largest count along the
    hidden axis.  With ``attack_node (K, 5)`` (node frame) the spheres are
    drawn, the touched non-empty cells outlined and the nearest one (whose
    paths become the candidates) marked red.  ``body`` draws the body
    spheres of the node's first out-edge at its first frame (grey).
    ``crop`` (metres, or None for the whole grid) zooms to the non-empty
    cells plus that margin.  Returns a matplotlib Figure.
    """
    import matplotlib
    from matplotlib.patches import Circle, Rectangle
    g = _grid_config(graph, grid)
    cells, cen, counts = grid_cell_counts(graph, node, g)
    nx, ny = g.nx, g.ny
    ix, iz, iy = cells % nx, (cells // nx) % nx, cells // (nx * nx)
    top = np.zeros((nx, nx))
    side = np.zeros((ny, nx))
    np.maximum.at(top, (iz, ix), counts)
    np.maximum.at(side, (iy, ix), counts)
    fig, axes = new_figure(1, 2, size=(11.0, 4.6))
    h = g.half_extent
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="white")
    vmax = max(1, int(counts.max()) if len(counts) else 1)
    views = ((axes[0, 0], top, (-h, h, -h, h), "z (m, forward)", "top view (max over height)"),
             (axes[0, 1], side, (-h, h, 0, ny * g.cell), "height (m)",
              "front view (max over depth)"))
    for ax, arr, ext, ylab, ttl in views:
        im = ax.imshow(np.ma.masked_equal(arr, 0), origin="lower", extent=ext, cmap=cmap,
                       vmin=0, vmax=vmax, interpolation="nearest")
        ax.set_xlabel("x (m)")
        ax.set_ylabel(ylab)
        ax.set_title(ttl, fontsize=9)
    fig.colorbar(im, ax=axes[0, 1], label="candidate dodge paths in the cell")
    out = graph.out_edges_of(int(node))
    if body and len(out) and "sphere_frames" in graph.arrays:
        sph = graph.arrays["sphere_frames"][graph.arrays["frame_offsets"][int(out[0])]]
        for x, y, z, r in sph:
            axes[0, 0].add_patch(Circle((x, z), r, fc="none", ec="0.45", lw=0.7))
            axes[0, 1].add_patch(Circle((x, y), r, fc="none", ec="0.45", lw=0.7))
    n_touched = 0
    if attack_node is not None:
        att = np.asarray(attack_node, np.float64).reshape(-1, 5)
        for x, y, z, r, _ in att:
            axes[0, 0].add_patch(Circle((x, z), r, color=COLOURS["attack"], alpha=0.35, lw=0))
            axes[0, 1].add_patch(Circle((x, y), r, color=COLOURS["attack"], alpha=0.35, lw=0))
        tc, _ = grid_touched_cells(graph, node, att, g)
        n_touched = len(tc)
        for k, c in enumerate(tc):
            cx, cz, cy = c % nx, (c // nx) % nx, c // (nx * nx)
            col = COLOURS["hit"] if k == 0 else "k"
            lw = 1.8 if k == 0 else 0.5
            axes[0, 0].add_patch(Rectangle((cx * g.cell - h, cz * g.cell - h), g.cell, g.cell,
                                           fc="none", ec=col, lw=lw, zorder=3 + (k == 0)))
            axes[0, 1].add_patch(Rectangle((cx * g.cell - h, cy * g.cell), g.cell, g.cell,
                                           fc="none", ec=col, lw=lw, zorder=3 + (k == 0)))
    if crop is not None and len(cells):
        lo = cen.min(axis=0) - g.cell / 2 - crop
        hi = cen.max(axis=0) + g.cell / 2 + crop
        axes[0, 0].set_xlim(lo[0], hi[0])
        axes[0, 0].set_ylim(lo[2], hi[2])
        axes[0, 1].set_xlim(lo[0], hi[0])
        axes[0, 1].set_ylim(0.0, max(hi[1], 0.5))
    for ax in axes[0]:
        ax.set_aspect("equal")
    fig.suptitle(title or (f"node {node}: {len(cells)} non-empty cells of {g.cell:.2f} m, "
                           f"{int(counts.sum())} entries"
                           + (f"; the attack touches {n_touched}" if attack_node is not None
                              else "")), fontsize=10)
    return fig
