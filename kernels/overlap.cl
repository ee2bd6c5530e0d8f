/* pair_overlap: per (attack, candidate) pair and slab, popcounts of
 * attack & body, attack & avoid and attack (DESIGN.md §4 "Pruning" and the
 * Va overlap of "Evaluation"; specification: dodge/backends/numpy_ref.py).
 *
 * One work-group per (pair, slab), all pairs in one launch.  The attack
 * spheres inside the pair's time window are staged into local memory,
 * rasterised into a local slab image (row groups owned by work-items, as in
 * raster.cl), then each work-item ANDs its own non-zero words with the
 * candidate's masks and popcounts them; partial counts meet in three local
 * atomics.  Words of the attack image that are zero are never read from the
 * candidate masks.
 */
#include "common.h"

__kernel void pair_overlap(__global const float *att,          /* (NA, 5) x y z r t */
                           __global const int *att_offsets,    /* (A+1,) */
                           __global const uint *body,          /* (M, n_slabs, words) */
                           __global const uint *avoid,         /* (M, n_slabs, words) */
                           __global const int *pair_attack,    /* (P,) */
                           __global const int *pair_mask,      /* (P,) */
                           __global const float4 *pair_place,  /* (P, 4) attack -> mask frame */
                           __global const float2 *pair_window, /* (P, 2) [t0, t1] */
                           __global const float *xc,
                           __global const float *zc,
                           __global const float *yb,
                           const geom_t g,
                           const int chunk,
                           __global int *out_body,             /* (P, n_slabs) */
                           __global int *out_avoid,
                           __global int *out_attack,
                           __local uint *mask,                 /* (words,) */
                           __local float4 *st_sph,             /* (chunk,) */
                           __local int4 *st_box)               /* (chunk,) */
{
    __local int cnt[3];
    const int grp = get_group_id(0);
    const int pair = grp / g.n_slabs, slab = grp % g.n_slabs;
    const int lid = get_local_id(0), wg = get_local_size(0);
    const float ylo = yb[slab], yhi = yb[slab + 1];
    const float4 pl = pair_place[pair];
    const float2 win = pair_window[pair];
    const int a = pair_attack[pair];
    const int b0 = att_offsets[a], b1 = att_offsets[a + 1];

    if (lid == 0) {
        cnt[0] = 0;
        cnt[1] = 0;
        cnt[2] = 0;
    }
    clear_own(mask, g, lid, wg);
    for (int c0 = b0; c0 < b1; c0 += chunk) {
        const int n = min(chunk, b1 - c0);
        barrier(CLK_LOCAL_MEM_FENCE);
        for (int j = lid; j < n; j += wg) {
            __global const float *s = att + (size_t)(c0 + j) * 5;
            float t = s[4];
            float r = (t >= win.x && t <= win.y) ? s[3] : -1.0f;
            if (r < 0.0f) {
                st_box[j] = (int4)(1, 0, 1, 0);
                st_sph[j] = (float4)(0.0f);
            } else {
                stage_sphere(s[0], s[1], s[2], r, pl, ylo, yhi, g, &st_sph[j], &st_box[j]);
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);
        raster_staged(mask, st_sph, st_box, n, xc, zc, g, lid, wg);
    }

    const size_t moff = ((size_t)pair_mask[pair] * g.n_slabs + slab) * g.words;
    __global const uint *bm = body + moff;
    __global const uint *vm = avoid + moff;
    int nb = 0, nv = 0, na = 0;
    const int ngrp = g.res / g.grp_rows;
    for (int gr = lid; gr < ngrp; gr += wg) {
        for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w) {
            uint m = mask[w];
            if (m) {
                na += popcount(m);
                nb += popcount(m & bm[w]);
                nv += popcount(m & vm[w]);
            }
        }
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (na) {
        atomic_add(&cnt[0], nb);
        atomic_add(&cnt[1], nv);
        atomic_add(&cnt[2], na);
    }
    barrier(CLK_LOCAL_MEM_FENCE);
    if (lid == 0) {
        const int o = pair * g.n_slabs + slab;
        out_body[o] = cnt[0];
        out_avoid[o] = cnt[1];
        out_attack[o] = cnt[2];
    }
}
