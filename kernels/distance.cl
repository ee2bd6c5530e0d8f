/* pair_min_distance: per pair, the minimum signed distance between the
 * attack's spheres and the body spheres of the pair's time-warped path
 * (DESIGN.md §4 "Evaluation", Vd; specification: dodge/backends/numpy_ref.py,
 * tolerance 1e-5 m).
 *
 * One work-group per pair.  Work-items stride over the (attack sphere, body
 * sphere) products; each finds the segment of its attack sphere's time,
 * interpolates the body sphere between the two nearest edge frames, places
 * it and keeps its private minimum.  A tree reduction in local memory keeps
 * the smallest (distance, attack row, body index) in that order, so ties go
 * to the first minimum as in the reference.
 */
#include "common.h"

#define NONE_IDX 0x7fffffff

static inline int better(float d, int k, int b, float d2, int k2, int b2)
{
    return d < d2 || (d == d2 && (k < k2 || (k == k2 && b < b2)));
}

__kernel void pair_min_distance(__global const float *att,         /* (NA, 5) x y z r t */
                                __global const int *att_offsets,   /* (A+1,) */
                                __global const float4 *es,         /* (TF, B, 4) edge frame */
                                __global const int *e_off,         /* (E+1,) */
                                __global const int *s_off,         /* (P+1,) */
                                __global const int *seg_edge,      /* (NS,) */
                                __global const float *seg_t0,      /* (NS,) s */
                                __global const float *seg_f0,      /* (NS,) frames */
                                __global const float *seg_rate,    /* (NS,) frames / s */
                                __global const float4 *seg_place,  /* (NS, 4) edge -> query */
                                __global const int *pair_attack,   /* (P,) */
                                const int B,
                                __global float *out_d,             /* (P,) */
                                __global float *out_t,             /* (P,) */
                                __global int *out_b,               /* (P,) */
                                __global int *out_k,               /* (P,) */
                                __local float *red_d,              /* (wg,) */
                                __local int *red_k,                /* (wg,) */
                                __local int *red_b)                /* (wg,) */
{
    const int p = get_group_id(0);
    const int lid = get_local_id(0), wg = get_local_size(0);
    const int a = pair_attack[p];
    const int k0 = att_offsets[a], k1 = att_offsets[a + 1];
    const int slo = s_off[p], shi = s_off[p + 1];
    float best = INFINITY;
    int bk = NONE_IDX, bb = NONE_IDX;

    const int n_items = (k1 - k0) * B;
    for (int it = lid; it < n_items; it += wg) {
        const int k = k0 + it / B, b = it % B;
        __global const float *s = att + (size_t)k * 5;
        const float t = s[4];
        int lo = slo + 1, hi = shi;           /* last segment with t0 <= t */
        while (lo < hi) {
            int mid = (lo + hi) / 2;
            if (seg_t0[mid] <= t)
                lo = mid + 1;
            else
                hi = mid;
        }
        const int j = lo - 1;
        const int e = seg_edge[j];
        const int row0 = e_off[e], nf = e_off[e + 1] - row0;
        float f = seg_f0[j] + (t - seg_t0[j]) * seg_rate[j];
        f = clamp(f, 0.0f, (float)(nf - 1));
        const int i0 = (int)floor(f);
        const float w = f - (float)i0;
        const int i1 = min(i0 + 1, nf - 1);
        const float4 s0 = es[(size_t)(row0 + i0) * B + b];
        const float4 s1 = es[(size_t)(row0 + i1) * B + b];
        const float4 q = (1.0f - w) * s0 + w * s1;
        const float4 pl = seg_place[j];
        const float X = (pl.x * q.x + pl.y * q.z) + pl.z;
        const float Z = ((-pl.y) * q.x + pl.x * q.z) + pl.w;
        const float dx = s[0] - X, dy = s[1] - q.y, dz = s[2] - Z;
        const float d = sqrt(dx * dx + dy * dy + dz * dz) - s[3] - q.w;
        if (better(d, k, b, best, bk, bb)) {
            best = d;
            bk = k;
            bb = b;
        }
    }
    red_d[lid] = best;
    red_k[lid] = bk;
    red_b[lid] = bb;
    barrier(CLK_LOCAL_MEM_FENCE);
    for (int step = 1; step < wg; step <<= 1) {
        if ((lid % (2 * step)) == 0 && lid + step < wg) {
            const int o = lid + step;
            if (better(red_d[o], red_k[o], red_b[o], red_d[lid], red_k[lid], red_b[lid])) {
                red_d[lid] = red_d[o];
                red_k[lid] = red_k[o];
                red_b[lid] = red_b[o];
            }
        }
        barrier(CLK_LOCAL_MEM_FENCE);
    }
    if (lid == 0) {
        const int k = red_k[0];
        out_d[p] = red_d[0];
        out_k[p] = (k == NONE_IDX) ? -1 : k;
        out_b[p] = (k == NONE_IDX) ? -1 : red_b[0];
        out_t[p] = (k == NONE_IDX) ? NAN : att[(size_t)k * 5 + 4];
    }
}
