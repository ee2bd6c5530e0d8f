/* rasterise: sets of spheres -> slab bitsets (DESIGN.md §4 "Regions and slab
 * masks"; specification: dodge/backends/numpy_ref.py).
 *
 * One work-group per (set, slab); spheres are staged chunk by chunk into
 * local memory (placed, slab-tested, candidate box), then every work-item
 * ORs them into the row groups it owns of a local slab image, which it
 * finally copies to out[set, slab, :].
 */
#include "common.h"

__kernel void rasterise(__global const float4 *spheres,   /* (N, 4) x y z r, set frame */
                        __global const int *set_offsets,  /* (S+1,) CSR */
                        __global const float4 *placements,/* (S, 4) set -> mask frame */
                        __global const float *xc,         /* (res,) */
                        __global const float *zc,         /* (res,) */
                        __global const float *yb,         /* (n_slabs+1,) */
                        const geom_t g,
                        const int chunk,
                        __global uint *out,               /* (S, n_slabs, words) */
                        __local uint *mask,               /* (words,) */
                        __local float4 *st_sph,           /* (chunk,) */
                        __local int4 *st_box)             /* (chunk,) */
{
    const int grp = get_group_id(0);
    const int set = grp / g.n_slabs, slab = grp % g.n_slabs;
    const int lid = get_local_id(0), wg = get_local_size(0);
    const float ylo = yb[slab], yhi = yb[slab + 1];
    const float4 pl = placements[set];
    const int b0 = set_offsets[set], b1 = set_offsets[set + 1];

    clear_own(mask, g, lid, wg);
    for (int c0 = b0; c0 < b1; c0 += chunk) {
        const int n = min(chunk, b1 - c0);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = lid; j < n; j += wg) {
            float4 s = spheres[c0 + j];
            stage_sphere(s.x, s.y, s.z, s.w, pl, ylo, yhi, g, &st_sph[j], &st_box[j]);
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        raster_staged(mask, st_sph, st_box, n, xc, zc, g, lid, wg);
    }
    __global uint *o = out + ((size_t)set * g.n_slabs + slab) * g.words;
    const int ngrp = g.res / g.grp_rows;
    for (int gr = lid; gr < ngrp; gr += wg)
        for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w)
            o[w] = mask[w];
}
