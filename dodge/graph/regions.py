"""Region data saved with a graph: body spheres per frame and dodge masks.

DESIGN.md §4 "Body spheres" and "Regions and slab masks": at build time
every edge frame gets its body spheres in the edge's local frame
(``sphere_frames (TF, B, 4)`` float32, metres), and every dodge edge its
two slab masks in the same frame (``(M, n_slabs, W)`` uint32, layout of
:mod:`dodge.geometry.masks`):

* *body-always* — pixels covered at every frame of the dodge range;
* *avoid* — pixels covered at the dodge start but not in body-always.

``edge_mask (E,)`` int32 gives each dodge edge its mask row (-1 elsewhere).

Why it lives in :mod:`dodge.graph` (it was ``dodge.engine.regions``): it
reads and writes a graph's arrays and rasterises through a back end, so it
needs both the geometry (:mod:`dodge.geometry`) and :mod:`dodge.backends`;
the graph layer sits above both, and the geometry no longer imports the back
ends (issue 13, layers that only point down).
"""
from __future__ import annotations

from dataclasses import asdict

import numpy as np

from ..backends import get_backend
from ..geometry.body import BodyModel, body_spheres, sphere_layout
from ..geometry.masks import MaskConfig, identity_placement


def dodge_frame_range(graph, e: int) -> tuple:
    """Frames ``(first, last)`` of edge ``e`` (edge-relative, inclusive) covering its dodge."""
    n = int(graph.arrays["frame_offsets"][e + 1] - graph.arrays["frame_offsets"][e])
    t0, t1 = graph.arrays["edge_dodge_t"][e]
    f0 = int(np.clip(np.floor(t0 * graph.fps + 1e-6), 0, n - 1))
    f1 = int(np.clip(np.ceil(t1 * graph.fps - 1e-6), f0, n - 1))
    return f0, f1


def attach_regions(graph, body_model: BodyModel | None = None,
                   mask_config: MaskConfig | None = None, backend: str = "auto") -> None:
    """Compute ``sphere_frames``, ``mask_body``, ``mask_avoid``, ``edge_mask`` into ``graph``."""

    model = body_model or BodyModel()
    mcfg = mask_config or MaskConfig()
    a = graph.arrays
    layout = sphere_layout(graph.skeleton, model, a.get("frame_trans"))
    spheres = body_spheres(graph.skeleton, a["frame_root"], a["frame_rot"], layout, model,
                           translations=a.get("frame_trans"))
    a["sphere_frames"] = spheres
    a["sphere_joint"] = layout.joint
    dodges = np.nonzero(a["edge_dodge"] >= 0)[0]
    be = get_backend(backend)
    B = spheres.shape[1]
    body, avoid = [], []
    edge_mask = np.full(graph.n_edges, -1, np.int32)
    for m, e in enumerate(dodges):
        f0, f1 = dodge_frame_range(graph, int(e))
        base = int(a["frame_offsets"][e])
        sph = spheres[base + f0: base + f1 + 1].reshape(-1, 4)
        n = f1 - f0 + 1
        offs = (np.arange(n + 1) * B).astype(np.int32)
        masks = be.rasterise(sph, offs, identity_placement(n), mcfg)   # (n, S, W)
        always = np.bitwise_and.reduce(masks, axis=0)
        body.append(always)
        avoid.append(masks[0] & ~always)
        edge_mask[e] = m
    shape = (0,) + mcfg.mask_shape
    a["mask_body"] = np.stack(body) if body else np.zeros(shape, np.uint32)
    a["mask_avoid"] = np.stack(avoid) if avoid else np.zeros(shape, np.uint32)
    a["edge_mask"] = edge_mask
    mc = {k: v for k, v in asdict(mcfg).items() if not k.startswith("_")}
    graph.meta["regions"] = dict(body_model=dict(radii=model.radii, head_lift=model.head_lift,
                                                 spacing=model.spacing, min_bone=model.min_bone),
                                 mask_config=mc, n_spheres=int(B), parts=list(layout.part),
                                 backend=be.name)
