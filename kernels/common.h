/* Shared definitions of the region-engine kernels (DESIGN.md §4, §5).
 *
 * Why this file exists: rasterise (raster.cl) and pair_overlap (overlap.cl)
 * must set exactly the bits of the NumPy reference, so the sphere placement,
 * the per-pixel test and the way runs of set pixels are found are written
 * once, here.  All geometry is float32 and evaluated in the reference's
 * order; FP_CONTRACT is OFF so that no a*b+c is fused into an fma (the tests
 * include spheres whose border pixel would flip if it were).
 *
 * Mask layout (see dodge/geometry/masks.py): per slab res*res bits, bit
 * b = iz*res + ix in uint word b/32, bit b%32 (LSB first).
 *
 * Work split: a work-group owns one set or pair and walks the slabs; a slab
 * is rasterised into a local image whose row group gr (grp_rows rows =
 * grp_words whole words; grp_rows is 2 when res is not a multiple of 32)
 * belongs to work-item gr % wg, so bits are OR-ed without atomics.  Only the
 * row groups the slab's spheres can reach are cleared and read.
 *
 * Exact runs: along a row the test (dx*dx + dz*dz) + d*d <= r*r is monotone
 * in |xc[ix] - cx| (each rounding is monotone), so the set pixels are one run
 * around the anchor column nearest cx.  Its ends come from a fast estimate
 * (native_sqrt, truncated) corrected with the exact test; the bits equal
 * testing every pixel, whatever the estimate.
 */
#ifndef DODGE_COMMON_H
#define DODGE_COMMON_H

#pragma OPENCL FP_CONTRACT OFF

/* -DDODGE_WG1 (the host adds it when a work-group is one work-item, as on a
 * CPU device): local barriers are no-ops and local counters plain adds, so
 * the compiler keeps the work-item's state in registers across them. */
#ifdef DODGE_WG1
#define LBARRIER() ((void)0)
#define LOCAL_ADD(p, v) (*(p) += (v))
#define LOCAL_INC(p) ((*(p))++)
#else
#define LBARRIER() barrier(CLK_LOCAL_MEM_FENCE)
#define LOCAL_ADD(p, v) atomic_add((p), (v))
#define LOCAL_INC(p) atomic_inc(p)
#endif

/* Geometry shared by all kernels, passed by value (GEOM_DTYPE in opencl_be.py). */
typedef struct {
    int res;         /* pixels per side */
    int n_slabs;     /* slabs */
    int words;       /* uint words per slab */
    int grp_rows;    /* rows per ownership group (1 or 2) */
    int grp_words;   /* words per ownership group */
    float inv_pixel; /* 1 / pixel */
    float offset;    /* res/2 - 0.5 */
    int pad;
} geom_t;

#define NO_ROW 0x7fffffff

/* Conservative inclusive candidate range along one axis
 * (dodge.geometry.masks.candidate_range); lo > hi when outside the window. */
static inline int2 cand_range(float c, float r, geom_t g)
{
    float marg = 0.5f + 1e-5f * ((fabs(c) + r) * g.inv_pixel + (float)g.res);
    float lo = floor((c - r) * g.inv_pixel + g.offset - marg);
    float hi = ceil((c + r) * g.inv_pixel + g.offset + marg);
    lo = fmax(lo, 0.0f);
    hi = fmin(hi, (float)(g.res - 1));
    return (int2)((int)lo, (int)hi);
}

/* Column whose centre is nearest cx (an argmin of |xc[ix] - cx|). */
static inline int anchor_col(__global const float *xc, float cx, geom_t g)
{
    float v = clamp(floor(cx * g.inv_pixel + g.offset + 0.5f), 0.0f, (float)(g.res - 1));
    int e = (int)v, best = e;
    float bd = fabs(xc[e] - cx);
    if (e > 0 && fabs(xc[e - 1] - cx) < bd) {
        best = e - 1;
        bd = fabs(xc[e - 1] - cx);
    }
    if (e < g.res - 1 && fabs(xc[e + 1] - cx) < bd)
        best = e + 1;
    return best;
}

/* d*d for height cy and slab [ylo, yhi]. */
static inline float slab_dd(float cy, float ylo, float yhi)
{
    float d = (cy < ylo) ? (ylo - cy) : ((cy > yhi) ? (cy - yhi) : 0.0f);
    return d * d;
}

/* Stage a sphere (set frame -> mask frame) when it reaches the window and a slab:
 * appends *sph = (cx, cy, cz, r*r) and *box = (anchor column, zlo, zhi,
 * first slab | last slab << 16) at slot LOCAL_INC(n_st).  The slabs a sphere
 * reaches (slab_dd <= r*r) are consecutive; the order of the staged spheres
 * does not matter (their bits are OR-ed). */
static inline void stage_sphere(float x, float y, float z, float r, float4 pl,
                                __global const float *xc, __global const float *yb, geom_t g,
                                __local float4 *sph, __local int4 *box, __local int *n_st)
{
    float cx = (pl.x * x + pl.y * z) + pl.z;
    float cz = ((-pl.y) * x + pl.x * z) + pl.w;
    int2 xr = cand_range(cx, r, g);
    int2 zr = cand_range(cz, r, g);
    if (xr.x > xr.y || zr.x > zr.y)
        return;
    const float rr = r * r;
    int s0 = -1, s1 = -1;
    for (int s = 0; s < g.n_slabs; ++s) {
        if (slab_dd(y, yb[s], yb[s + 1]) <= rr) {
            s0 = (s0 < 0) ? s : s0;
            s1 = s;
        }
    }
    if (s0 < 0)
        return;
    const int slot = LOCAL_INC(n_st);
    sph[slot] = (float4)(cx, y, cz, rr);
    box[slot] = (int4)(anchor_col(xc, cx, g), zr.x, zr.y, s0 | (s1 << 16));
}

static inline int reaches(int4 bx, int s)
{
    return s >= (bx.w & 0xffff) && s <= (bx.w >> 16);
}

/* Row range [lo, hi] reachable in slab s by n staged spheres (lo > hi: none). */
static inline int2 staged_rows(__local const int4 *box, int n, int s)
{
    int lo = NO_ROW, hi = -1;
    for (int j = 0; j < n; ++j) {
        int4 bx = box[j];
        if (reaches(bx, s)) {
            lo = min(lo, bx.y);
            hi = max(hi, bx.z);
        }
    }
    return (int2)(lo, hi);
}

static inline int hit_px(__global const float *xc, int ix, float cx, float dz2, float dd,
                         float rr)
{
    float dx = xc[ix] - cx;
    return (dx * dx + dz2) + dd <= rr;
}

static inline void fill_bits(__local uint *mask, int b0, int b1)
{
    int w0 = b0 >> 5, w1 = b1 >> 5;
    uint lo = 0xffffffffu << (b0 & 31), hi = 0xffffffffu >> (31 - (b1 & 31));
    if (w0 == w1) {
        mask[w0] |= lo & hi;
    } else {
        mask[w0] |= lo;
        for (int w = w0 + 1; w < w1; ++w)
            mask[w] = 0xffffffffu;
        mask[w1] |= hi;
    }
}

/* OR n staged spheres into slab s = [ylo, yhi] of the local image, own row groups only. */
static inline void raster_staged(__local uint *mask, __local const float4 *sph,
                                 __local const int4 *box, int n,
                                 __global const float *xc, __global const float *zc,
                                 int s, float ylo, float yhi, geom_t g, int lid, int wg)
{
    const int res = g.res;
    const float inv_pixel = g.inv_pixel, offset = g.offset;
    for (int j = 0; j < n; ++j) {
        int4 bx = box[j];
        if (!reaches(bx, s))
            continue;
        float4 sp = sph[j];
        float dd = slab_dd(sp.y, ylo, yhi);
        const int m = bx.x;
        const float dm = xc[m] - sp.x, dm2 = dm * dm;
#ifdef DODGE_WG1
        {
            const int iz0 = bx.y, iz1 = bx.z;   /* one work-item owns every row */
#else
        int g_lo = bx.y / g.grp_rows, g_hi = bx.z / g.grp_rows;
        int first = g_lo + (((lid - g_lo) % wg) + wg) % wg;
        for (int gr = first; gr <= g_hi; gr += wg) {
            int iz0 = max(gr * g.grp_rows, bx.y);
            int iz1 = min(gr * g.grp_rows + g.grp_rows - 1, bx.z);
#endif
            for (int iz = iz0; iz <= iz1; ++iz) {
                float dz = zc[iz] - sp.z;
                float dz2 = dz * dz;
                if (!((dm2 + dz2) + dd <= sp.w))  /* the anchor pixel: the row's best chance */
                    continue;
                /* the run's ends, estimated (native_sqrt, truncation: any start in
                 * [0, m] / [m, res-1] is corrected by the exact test below) */
                float hw = native_sqrt(fmax(sp.w - dd - dz2, 0.0f));
                int L = (int)fmin(fmax((sp.x - hw) * inv_pixel + offset, 0.0f), (float)m);
                if (hit_px(xc, L, sp.x, dz2, dd, sp.w)) {
                    while (L > 0 && hit_px(xc, L - 1, sp.x, dz2, dd, sp.w))
                        --L;
                } else {
                    while (!hit_px(xc, L, sp.x, dz2, dd, sp.w))
                        ++L;
                }
                int R = (int)fmin(fmax((sp.x + hw) * inv_pixel + offset, (float)m),
                                  (float)(res - 1));
                if (hit_px(xc, R, sp.x, dz2, dd, sp.w)) {
                    while (R < res - 1 && hit_px(xc, R + 1, sp.x, dz2, dd, sp.w))
                        ++R;
                } else {
                    while (!hit_px(xc, R, sp.x, dz2, dd, sp.w))
                        --R;
                }
                fill_bits(mask, iz * res + L, iz * res + R);
            }
        }
    }
}

/* Grow the live row-group range [*r0, *r1] to cover rows [rows.x, rows.y],
 * clearing this work-item's groups that enter it. */
static inline void grow_range(__local uint *mask, int2 rows, int *r0, int *r1, geom_t g,
                              int lid, int wg)
{
    if (rows.x > rows.y)
        return;
    int n0 = min(*r0, rows.x / g.grp_rows), n1 = max(*r1, rows.y / g.grp_rows);
    int first = n0 + (((lid - n0) % wg) + wg) % wg;
    for (int gr = first; gr <= n1; gr += wg) {
        if (gr >= *r0 && gr <= *r1)
            continue;
        for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w)
            mask[w] = 0u;
    }
    *r0 = n0;
    *r1 = n1;
}

#endif
