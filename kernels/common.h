/* Shared definitions of the region-engine kernels (DESIGN.md §4, §5).
 *
 * Why this file exists: rasterise (raster.cl) and pair_overlap (overlap.cl)
 * must set exactly the bits of the NumPy reference, so the sphere placement,
 * the conservative candidate range and the per-pixel test are written once,
 * here.  All geometry is float32 and evaluated in the reference's order;
 * FP_CONTRACT is OFF so that no a*b+c is fused into an fma.
 *
 * Mask layout (see dodge/engine/masks.py): per slab res*res bits, bit
 * b = iz*res + ix in uint word b/32, bit b%32 (LSB first).  Work split: a
 * work-group owns one (set or pair, slab) and rasterises it into a local
 * slab image; row group g (GRP_ROWS rows = GRP_WORDS whole words; GRP_ROWS is
 * 2 when res is not a multiple of 32) is owned by work-item g % wg, so bits
 * are OR-ed without atomics.
 */
#ifndef DODGE_COMMON_H
#define DODGE_COMMON_H

#pragma OPENCL FP_CONTRACT OFF

/* Geometry shared by all kernels, passed by value. */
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

/* Conservative inclusive candidate range along one axis
 * (dodge.engine.masks.candidate_range); lo > hi when outside the window. */
static inline int2 cand_range(float c, float r, geom_t g)
{
    float marg = 2.0f + 1e-5f * ((fabs(c) + r) * g.inv_pixel + (float)g.res);
    float lo = floor((c - r) * g.inv_pixel + g.offset - marg);
    float hi = ceil((c + r) * g.inv_pixel + g.offset + marg);
    lo = fmax(lo, 0.0f);
    hi = fmin(hi, (float)(g.res - 1));
    return (int2)((int)lo, (int)hi);
}

/* Place a sphere (set frame -> mask frame) and prepare it for slab [ylo, yhi]:
 * *sph = (cx, cz, d*d, r*r); *box = (xlo, xhi, zlo, zhi), empty when the
 * sphere cannot touch the slab or the window. */
static inline void stage_sphere(float x, float y, float z, float r, float4 pl,
                                float ylo, float yhi, geom_t g,
                                __local float4 *sph, __local int4 *box)
{
    float cx = (pl.x * x + pl.y * z) + pl.z;
    float cz = ((-pl.y) * x + pl.x * z) + pl.w;
    float rr = r * r;
    float d = (y < ylo) ? (ylo - y) : ((y > yhi) ? (y - yhi) : 0.0f);
    float dd = d * d;
    int2 xr = cand_range(cx, r, g);
    int2 zr = cand_range(cz, r, g);
    if (dd > rr || xr.x > xr.y || zr.x > zr.y) {
        xr = (int2)(1, 0);
        zr = (int2)(1, 0);
    }
    *sph = (float4)(cx, cz, dd, rr);
    *box = (int4)(xr.x, xr.y, zr.x, zr.y);
}

/* OR n staged spheres into the local slab image, own row groups only. */
static inline void raster_staged(__local uint *mask, __local const float4 *sph,
                                 __local const int4 *box, int n,
                                 __global const float *xc, __global const float *zc,
                                 geom_t g, int lid, int wg)
{
    for (int j = 0; j < n; ++j) {
        int4 bx = box[j];
        if (bx.x > bx.y)
            continue;
        float4 sp = sph[j];
        int g_lo = bx.z / g.grp_rows, g_hi = bx.w / g.grp_rows;
        int first = g_lo + (((lid - g_lo) % wg) + wg) % wg;
        for (int gr = first; gr <= g_hi; gr += wg) {
            int iz0 = max(gr * g.grp_rows, bx.z);
            int iz1 = min(gr * g.grp_rows + g.grp_rows - 1, bx.w);
            for (int iz = iz0; iz <= iz1; ++iz) {
                float dz = zc[iz] - sp.y;
                float dz2 = dz * dz;
                int b = iz * g.res + bx.x;
                int w = b >> 5;
                uint acc = 0u;
                for (int ix = bx.x; ix <= bx.y; ++ix, ++b) {
                    if ((b >> 5) != w) {
                        mask[w] |= acc;
                        acc = 0u;
                        w = b >> 5;
                    }
                    float dx = xc[ix] - sp.x;
                    if ((dx * dx + dz2) + sp.z <= sp.w)
                        acc |= 1u << (b & 31);
                }
                mask[w] |= acc;
            }
        }
    }
}

/* Clear this work-item's row groups of the local slab image. */
static inline void clear_own(__local uint *mask, geom_t g, int lid, int wg)
{
    int ngrp = g.res / g.grp_rows;
    for (int gr = lid; gr < ngrp; gr += wg)
        for (int w = gr * g.grp_words; w < (gr + 1) * g.grp_words; ++w)
            mask[w] = 0u;
}

#endif
