/* pair_min_distance: per pair, the minimum signed distance between the
 * attack's spheres and the body spheres of the pair's time-warped path
 * (DESIGN.md §4 "Evaluation", Vd; specification: dodge/backends/numpy_ref.py,
 * tolerance 1e-5 m), with exact culling and the stop_below early stop.
 *
 * One work-group per pair, in three phases that the whole group goes
 * through together (every decision that ends a phase is read from local
 * memory after a barrier, so the items of a group share their fate):
 *
 *   1. lower bounds: items stride over the attack spheres; each sphere's
 *      distance to the interpolated bounding sphere of the body (fb) is a
 *      lower bound of its distance to every body sphere.  The sphere with
 *      the smallest bound (first on ties) is the most promising one.
 *   2. that sphere exactly, items striding over the body spheres: its
 *      minimum U is an upper bound of the pair's minimum.  When U is below
 *      `stop` the pair is finished (the host reports it as below).
 *   3. the other attack spheres whose bound does not exceed the best so
 *      far (+ SLACK), each against the blocks of `blk` consecutive body
 *      spheres whose own interpolated bound (bb) does not exceed it; an
 *      item stops at its first distance below `stop`.
 *
 * caps (P,): a pair's cap bounds every skip threshold too (a pair whose
 * smallest lower bound exceeds it is done after phase 1, reported +inf); the
 * host then reports every pair beyond its cap as +inf (mark_capped).
 *
 * Exact: a skipped sphere or block cannot reach the minimum (its bound is
 * larger by more than SLACK, far above float32 rounding), and the tree
 * reduction keeps the smallest (distance, attack row, body index), so ties
 * go to the first minimum as in the reference.  The interpolated bound is
 * valid: the interpolated body sphere stays inside the interpolation of the
 * bounding spheres of its two frames (host side: opencl_be.sphere_bounds).
 */
#include "common.h"

#define NONE_IDX 0x7fffffff
/* metres added to every skip threshold: covers the float32 rounding of the bounds */
#define SLACK 1e-4f

static inline int better(float d, int k, int b, float d2, int k2, int b2)
{
    return d < d2 || (d == d2 && (k < k2 || (k == k2 && b < b2)));
}

/* Where attack time t falls on the pair's path: segment j, global frame rows g0 and g1
 * of the edge's two nearest frames, and the weight w of g1. */
typedef struct {
    int j, g0, g1;
    float w;
} loc_t;

static inline loc_t locate(float t, int slo, int shi, __global const float *seg_t0,
                           __global const int *seg_edge, __global const int *e_off,
                           __global const float *seg_f0, __global const float *seg_rate)
{
    int lo = slo + 1, hi = shi;               /* last segment with t0 <= t */
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (seg_t0[mid] <= t)
            lo = mid + 1;
        else
            hi = mid;
    }
    loc_t L;
    L.j = lo - 1;
    const int e = seg_edge[L.j];
    const int row0 = e_off[e], nf = e_off[e + 1] - row0;
    float f = seg_f0[L.j] + (t - seg_t0[L.j]) * seg_rate[L.j];
    f = clamp(f, 0.0f, (float)(nf - 1));
    const int i0 = (int)floor(f);
    L.w = f - (float)i0;
    L.g0 = row0 + i0;
    L.g1 = row0 + min(i0 + 1, nf - 1);
    return L;
}

/* Signed distance from attack sphere s (x y z r) to sphere q (edge frame) placed by pl. */
static inline float sdist(__global const float *s, float4 q, float4 pl)
{
    const float X = (pl.x * q.x + pl.y * q.z) + pl.z;
    const float Z = ((-pl.y) * q.x + pl.x * q.z) + pl.w;
    const float dx = s[0] - X, dy = s[1] - q.y, dz = s[2] - Z;
    return sqrt(dx * dx + dy * dy + dz * dz) - s[3] - q.w;
}

/* Best (d, b) of attack sphere k against the blocks whose bound is <= thr + SLACK. */
static inline void body_min(__global const float *s, int k, loc_t L, int B, int nblk, int blk,
                            __global const float4 *es, __global const float4 *bb,
                            __global const float4 *seg_place, float thr, float *best,
                            int *bk, int *bbest)
{
    const float4 pl = seg_place[L.j];
    const float w = L.w;
    for (int i = 0; i < nblk; ++i) {
        const float4 c = (1.0f - w) * bb[(size_t)L.g0 * nblk + i] + w * bb[(size_t)L.g1 * nblk + i];
        if (sdist(s, c, pl) > fmin(thr, *best) + SLACK)
            continue;
        const int b1 = min(B, (i + 1) * blk);
        for (int b = i * blk; b < b1; ++b) {
            const float4 s0 = es[(size_t)L.g0 * B + b];
            const float4 s1 = es[(size_t)L.g1 * B + b];
            const float d = sdist(s, (1.0f - w) * s0 + w * s1, pl);
            if (better(d, k, b, *best, *bk, *bbest)) {
                *best = d;
                *bk = k;
                *bbest = b;
            }
        }
    }
}

/* Tree reduction of (d, k, b) over the group; the winner ends in slot 0. */
static inline void reduce(__local float *red_d, __local int *red_k, __local int *red_b,
                          float d, int k, int b, int lid, int wg)
{
    red_d[lid] = d;
    red_k[lid] = k;
    red_b[lid] = b;
    LBARRIER();
    for (int step = 1; step < wg; step <<= 1) {
        if ((lid % (2 * step)) == 0 && lid + step < wg) {
            const int o = lid + step;
            if (better(red_d[o], red_k[o], red_b[o], red_d[lid], red_k[lid], red_b[lid])) {
                red_d[lid] = red_d[o];
                red_k[lid] = red_k[o];
                red_b[lid] = red_b[o];
            }
        }
        LBARRIER();
    }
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
                                __global const float4 *fb,         /* (TF, 4) body bound */
                                __global const float4 *bb,         /* (TF, nblk, 4) block bounds */
                                const int nblk,
                                const int blk,
                                const float stop,                  /* -INFINITY: never stop */
                                __global const float *caps,        /* (P,) m, INFINITY: none */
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

    /* phase 1: the attack sphere with the smallest lower bound */
    float lbest = INFINITY;
    int lk = NONE_IDX;
    for (int k = k0 + lid; k < k1; k += wg) {
        __global const float *s = att + (size_t)k * 5;
        const loc_t L = locate(s[4], slo, shi, seg_t0, seg_edge, e_off, seg_f0, seg_rate);
        const float lb = sdist(s, (1.0f - L.w) * fb[L.g0] + L.w * fb[L.g1], seg_place[L.j]);
        if (lb < lbest || (lb == lbest && k < lk)) {
            lbest = lb;
            lk = k;
        }
    }
    reduce(red_d, red_k, red_b, lbest, lk, 0, lid, wg);
    const int kstar = red_k[0];
    const float lb0 = red_d[0];
    const float cap = caps[p];
    LBARRIER();
    if (kstar == NONE_IDX || B == 0 || lb0 > cap + SLACK) {   /* empty, no body, beyond cap */
        if (lid == 0) {
            out_d[p] = INFINITY;
            out_t[p] = NAN;
            out_b[p] = -1;
            out_k[p] = -1;
        }
        return;
    }

    /* phase 2: that sphere exactly, the items striding over the body spheres */
    __global const float *ss = att + (size_t)kstar * 5;
    const loc_t Ls = locate(ss[4], slo, shi, seg_t0, seg_edge, e_off, seg_f0, seg_rate);
    float best = INFINITY;
    int bk = NONE_IDX, bbest = NONE_IDX;
    {
        const float4 pl = seg_place[Ls.j];
        for (int b = lid; b < B; b += wg) {
            const float4 s0 = es[(size_t)Ls.g0 * B + b];
            const float4 s1 = es[(size_t)Ls.g1 * B + b];
            const float d = sdist(ss, (1.0f - Ls.w) * s0 + Ls.w * s1, pl);
            if (better(d, kstar, b, best, bk, bbest)) {
                best = d;
                bk = kstar;
                bbest = b;
            }
        }
    }
    reduce(red_d, red_k, red_b, best, bk, bbest, lid, wg);
    best = red_d[0];
    bk = red_k[0];
    bbest = red_b[0];
    LBARRIER();

    /* phase 3: the other spheres that can still reach the best (unless stopped) */
    if (!(best < stop)) {
        for (int k = k0 + lid; k < k1; k += wg) {
            if (best < stop)
                break;
            if (k == kstar)
                continue;
            __global const float *s = att + (size_t)k * 5;
            const loc_t L = locate(s[4], slo, shi, seg_t0, seg_edge, e_off, seg_f0, seg_rate);
            const float lb = sdist(s, (1.0f - L.w) * fb[L.g0] + L.w * fb[L.g1], seg_place[L.j]);
            if (lb > fmin(best, cap) + SLACK)
                continue;
            body_min(s, k, L, B, nblk, blk, es, bb, seg_place, fmin(best, cap), &best, &bk,
                     &bbest);
        }
    }
    reduce(red_d, red_k, red_b, best, bk, bbest, lid, wg);
    if (lid == 0) {
        const int k = red_k[0];
        out_d[p] = red_d[0];
        out_k[p] = k;
        out_b[p] = red_b[0];
        out_t[p] = att[(size_t)k * 5 + 4];
    }
}
