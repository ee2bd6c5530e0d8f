/* rasterise: sets of spheres -> slab bitsets (DESIGN.md §4 "Regions and slab
 * masks"; specification: dodge/backends/numpy_ref.py).
 *
 * One work-group per set, walking the slabs.  Spheres are staged chunk by
 * chunk into local memory (placed, candidate rows, anchor column), OR-ed into
 * the row groups each work-item owns of a local slab image (common.h), and
 * each work-item then writes its row groups of out[set, slab, :] (zeros
 * outside the rows the spheres reach, unless `zeroed` says that out is all
 * zeros already: the host's zeroed array used in place on a CPU device).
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
                        const int zeroed,                 /* out is all zeros already */
                        __global uint *out,               /* (S, n_slabs, words) */
                        __local uint *mask,               /* (words,) */
                        __local float4 *st_sph,           /* (chunk,) */
                        __local int4 *st_box)             /* (chunk,) */
{
    const int set = get_group_id(0);
    const int lid = get_local_id(0), wg = get_local_size(0);
    const float4 pl = placements[set];
    const int b0 = set_offsets[set], b1 = set_offsets[set + 1];
    const int nch = (b1 - b0 + chunk - 1) / chunk;
    const int ngrp = g.res / g.grp_rows;
    __local int n_st;                   /* spheres staged (those that reach the window) */

    for (int s = 0; s < g.n_slabs; ++s) {
        const float ylo = yb[s], yhi = yb[s + 1];
        int r0 = NO_ROW, r1 = -1;
        for (int c = 0; c < nch; ++c) {
            const int c0 = b0 + c * chunk, n = min(chunk, b1 - c0);
            if (s == 0 || nch > 1) {
                LBARRIER();
                if (lid == 0)
                    n_st = 0;
                LBARRIER();
                for (int j = lid; j < n; j += wg) {
                    float4 q = spheres[c0 + j];
                    stage_sphere(q.x, q.y, q.z, q.w, pl, xc, yb, g, st_sph, st_box, &n_st);
                }
                LBARRIER();
            }
            grow_range(mask, staged_rows(st_box, n_st, s), &r0, &r1, g, lid, wg);
            raster_staged(mask, st_sph, st_box, n_st, xc, zc, s, ylo, yhi, g, lid, wg);
        }
        __global uint *o = out + ((size_t)set * g.n_slabs + s) * g.words;
        if (zeroed) {                   /* only the rows the spheres reach */
            if (r0 <= r1) {
                const int first = r0 + (((lid - r0) % wg) + wg) % wg;
                for (int gr = first; gr <= r1; gr += wg)
                    for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w)
                        o[w] = mask[w];
            }
        } else {
            for (int gr = lid; gr < ngrp; gr += wg) {
                const int live = gr >= r0 && gr <= r1;
                for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w)
                    o[w] = live ? mask[w] : 0u;
            }
        }
    }
}
