/* Kovar frame distance matrix (DESIGN.md §4 "Motion graph", §5; Kovar 2002 §3.1).
 *
 * Why this file exists: the ``"opencl"`` back end of
 * dodge.graph.distance.frame_distance (the host code is ``_opencl_backend``
 * there, which documents the arrays).  Same expanded form as the NumPy
 * reference, in float64 because it cancels:
 *
 *   framedist_cross : per frame pair (a, b) the cross sums
 *       Sxx = sum_j wj (xa xb + za zb), Sxz = sum_j wj (xa zb - za xb),
 *       Syy = sum_j wj ya yb                       (the matrix products)
 *   framedist_window: per window pair (i, j) the sums along the diagonal
 *       W = sum_k wk[k] S[i+k, j+k], then Kovar's closed form and the RMS.
 *
 * Layout: la (MA, 3J) rows [wj x | wj z | wj y] of the A frames, rb (MB, 3J)
 * rows [x | z | y] of the B frames (x, z relative to each clip's mean),
 * S (MA, MB) row-major.  2D NDRange: dimension 0 = column (b or j), 1 = row;
 * the global size is padded to whole work-groups, extra items return.
 */
#pragma OPENCL EXTENSION cl_khr_fp64 : enable
#pragma OPENCL FP_CONTRACT OFF

__kernel void framedist_cross(const int MA, const int MB, const int J,
                              __global const double *la, __global const double *rb,
                              __global double *sxx, __global double *sxz,
                              __global double *syy)
{
    const int b = get_global_id(0);
    const int a = get_global_id(1);
    if (a >= MA || b >= MB) return;
    __global const double *pa = la + (size_t)a * 3 * J;
    __global const double *pb = rb + (size_t)b * 3 * J;
    double xx = 0.0, xz = 0.0, yy = 0.0;
    for (int j = 0; j < J; j++) {
        const double ax = pa[j], az = pa[J + j], ay = pa[2 * J + j];
        const double bx = pb[j], bz = pb[J + j], by = pb[2 * J + j];
        xx += ax * bx + az * bz;
        xz += ax * bz - az * bx;
        yy += ay * by;
    }
    const size_t o = (size_t)a * MB + b;
    sxx[o] = xx;
    sxz[o] = xz;
    syy[o] = yy;
}

/* out (NA, NB) float32 metres; mxa, mza, ca (NA,) and mxb, mzb, cb (NB,) are the
 * windowed first moments and centred squared norms, inv_w = 1 / sum of weights. */
__kernel void framedist_window(const int NA, const int NB, const int K, const int MB,
                               __global const double *sxx, __global const double *sxz,
                               __global const double *syy, __global const double *wk,
                               __global const double *mxa, __global const double *mza,
                               __global const double *ca, __global const double *mxb,
                               __global const double *mzb, __global const double *cb,
                               const double inv_w, __global float *out)
{
    const int j = get_global_id(0);
    const int i = get_global_id(1);
    if (i >= NA || j >= NB) return;
    double wxx = 0.0, wxz = 0.0, wyy = 0.0;
    for (int k = 0; k < K; k++) {
        const size_t o = (size_t)(i + k) * MB + (j + k);
        const double w = wk[k];
        wxx += w * sxx[o];
        wxz += w * sxz[o];
        wyy += w * syy[o];
    }
    const double xa = mxa[i], za = mza[i], xb = mxb[j], zb = mzb[j];
    const double p = wxx - (xa * xb + za * zb) * inv_w;
    const double q = wxz - (xa * zb - za * xb) * inv_w;
    const double d = ca[i] + cb[j] - 2.0 * wyy - 2.0 * sqrt(p * p + q * q);
    out[(size_t)i * NB + j] = (float)sqrt(fmax(d, 0.0) * inv_w);
}

/* The same window sums in O(1) per window pair (issue 14), for uniform window
 * weights w: one work-item walks L consecutive window pairs of one diagonal,
 * summing the K frame pairs of the first directly and then rolling,
 *     U(i, j) = U(i-1, j-1) + S[i+K-1, j+K-1] - S[i-1, j-1]   (float64),
 * so it reads two frame pairs per window pair instead of K.  Dimension 0 is
 * the diagonal x (j - i = x - (NA - 1)), adjacent work-items read adjacent
 * columns; dimension 1 the segment of L rows along it.  out as above. */
__kernel void framedist_window_roll(const int NA, const int NB, const int K, const int MB,
                                    const int L,
                                    __global const double *sxx, __global const double *sxz,
                                    __global const double *syy, const double w,
                                    __global const double *mxa, __global const double *mza,
                                    __global const double *ca, __global const double *mxb,
                                    __global const double *mzb, __global const double *cb,
                                    const double inv_w, __global float *out)
{
    const int x = get_global_id(0);
    const int y = get_global_id(1);
    if (x >= NA + NB - 1) return;
    const int d = x - (NA - 1);
    const int i0 = max(0, -d) + y * L;
    const int i1 = min(min(i0 + L, NA), NB - d);
    if (i0 >= i1) return;
    double uxx = 0.0, uxz = 0.0, uyy = 0.0;
    for (int k = 0; k < K; k++) {
        const size_t o = (size_t)(i0 + k) * MB + (i0 + d + k);
        uxx += sxx[o];
        uxz += sxz[o];
        uyy += syy[o];
    }
    for (int i = i0; i < i1; i++) {
        const int j = i + d;
        if (i > i0) {
            const size_t a = (size_t)(i + K - 1) * MB + (j + K - 1);
            const size_t b = (size_t)(i - 1) * MB + (j - 1);
            uxx += sxx[a] - sxx[b];
            uxz += sxz[a] - sxz[b];
            uyy += syy[a] - syy[b];
        }
        const double xa = mxa[i], za = mza[i], xb = mxb[j], zb = mzb[j];
        const double p = w * uxx - (xa * xb + za * zb) * inv_w;
        const double q = w * uxz - (xa * zb - za * xb) * inv_w;
        const double dd = ca[i] + cb[j] - 2.0 * w * uyy - 2.0 * sqrt(p * p + q * q);
        out[(size_t)i * NB + j] = (float)sqrt(fmax(dd, 0.0) * inv_w);
    }
}
