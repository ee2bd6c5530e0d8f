/* pair_overlap: per (attack, candidate) pair and slab, popcounts of
 * attack & body, attack & avoid and attack (DESIGN.md §4 "Pruning" and the
 * Va overlap of "Evaluation"; specification: dodge/backends/numpy_ref.py).
 *
 * One work-group per pair, all pairs in one launch, walking the slabs.  The
 * attack spheres inside the pair's time window are staged into local memory
 * (once, when the attack fits one chunk), rasterised into a local slab image
 * (common.h), then each work-item ANDs its own non-zero words with the
 * candidate's masks and popcounts them; partial counts meet in local atomics.
 * Only the rows the attack reaches are cleared and scanned, and candidate
 * mask words are read only where the attack image is non-zero.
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
                           const int n_pairs,                  /* P */
                           const int ppg,                      /* pairs per work-group */
                           __global int *out_body,             /* (P, n_slabs) */
                           __global int *out_avoid,
                           __global int *out_attack,
                           __local uint *mask,                 /* (words,) */
                           __local float4 *st_sph,             /* (chunk,) */
                           __local int4 *st_box,               /* (chunk,) */
                           __local int *cnt)                   /* (3 * n_slabs,) */
{
    const int lid = get_local_id(0), wg = get_local_size(0);
    const int first_pair = get_group_id(0) * ppg;
    const int last_pair = min(n_pairs, first_pair + ppg);
    __local int n_st;                   /* spheres staged (in the window, reaching it) */
    for (int pair = first_pair; pair < last_pair; ++pair) {
        LBARRIER();   /* the previous pair's counts have been read */
        const float4 pl = pair_place[pair];
        const float2 win = pair_window[pair];
        const int a = pair_attack[pair];
        const int b0 = att_offsets[a], b1 = att_offsets[a + 1];
        const int nch = (b1 - b0 + chunk - 1) / chunk;
        const size_t mbase = (size_t)pair_mask[pair] * g.n_slabs * g.words;

        for (int i = lid; i < 3 * g.n_slabs; i += wg)
            cnt[i] = 0;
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
                        __global const float *q = att + (size_t)(c0 + j) * 5;
                        if (q[4] >= win.x && q[4] <= win.y)
                            stage_sphere(q[0], q[1], q[2], q[3], pl, xc, yb, g, st_sph, st_box,
                                         &n_st);
                    }
                    LBARRIER();
                }
                grow_range(mask, staged_rows(st_box, n_st, s), &r0, &r1, g, lid, wg);
                raster_staged(mask, st_sph, st_box, n_st, xc, zc, s, ylo, yhi, g, lid, wg);
            }
            if (r0 > r1)
                continue;
            __global const uint *bm = body + mbase + (size_t)s * g.words;
            __global const uint *vm = avoid + mbase + (size_t)s * g.words;
            int nb = 0, nv = 0, na = 0;
            int first = r0 + (((lid - r0) % wg) + wg) % wg;
            for (int gr = first; gr <= r1; gr += wg) {
                for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w) {
                    uint m = mask[w];
                    if (m) {
                        na += popcount(m);
                        nb += popcount(m & bm[w]);
                        nv += popcount(m & vm[w]);
                    }
                }
            }
            if (na) {
                LOCAL_ADD(&cnt[3 * s], nb);
                LOCAL_ADD(&cnt[3 * s + 1], nv);
                LOCAL_ADD(&cnt[3 * s + 2], na);
            }
        }
        LBARRIER();
        for (int s = lid; s < g.n_slabs; s += wg) {
            const int o = pair * g.n_slabs + s;
            out_body[o] = cnt[3 * s];
            out_avoid[o] = cnt[3 * s + 1];
            out_attack[o] = cnt[3 * s + 2];
        }
    }
}
