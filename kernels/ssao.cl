/* ssao.cl -- traditional screen-space ambient occlusion (Sajko & Mihajlovic,
 * section IV; Mittring 2007, Fillion & McNaughton 2008).
 *
 * The paper's generic SSAO algorithm, per pixel p:
 *   1. "Reconstruct the 3D position of the current pixel" (P, and its normal n);
 *   2. "Choose a number of samples in 3D space, within the pixel's hemisphere":
 *      NS points s_k of one fixed kernel inside the unit hemisphere (denser
 *      near the centre), rotated about n by a small tiled random rotation
 *      (TILE x TILE) to trade banding for noise, placed at S_k = P + R TBN s_k;
 *   3. "Project the samples back into screen space";
 *   4. "Determine the depth of each sample, by reading the depth buffer"
 *      (nearest texel, d_s);
 *   5. "Evaluate the occlusion function": occluded when the stored surface is
 *      in front of the sample point by more than the bias, d_s < -S_k.z - bias_k
 *      (`bias` plus a slope-scaled term for the nearest-texel read),
 *      weighted by the range check smoothstep(0, 1, R / |d_p - d_s|);
 *      A = sat(1 - intensity * sum / NS)   (equation 2 with equal weights);
 *   6. the final exponent (a contrast map, XeGTAO's final value power):
 *      A' = A^power, power = power_whole + power_eighths / 8, computed with
 *      products and square roots only (x^(1/2), x^(1/4), x^(1/8)) as
 *      kernels/ibao.cl does, so that the NumPy twin reproduces it bit for bit;
 *      power = 1 gives A itself.  It is applied here, before the bilateral
 *      filter (docs/TUNING.md, "Final power for SSAO and HBAO").
 * The projected sampling radius is R fy / d_p pixels: unbounded near the
 * camera, which is the cache behaviour the paper is about.
 *
 * Build-time constants: NS samples, TILE, plus the switches of common.h.
 * With IBAO_TRACE, TRACE_STRIDE = 2 + NS: slot 0 the pixel's depth, 1 its
 * normal, 2 + k sample k (common.h, "global loads and fetch tracing").
 */
#include "common.h"

/* Floor of the plane term |n . P| (or |n_z|) of the slope-scaled bias: a plane
 * seen exactly edge-on gets an unbounded bias, that is, no self-occlusion. */
#define MIN_PLANE_TERM 1e-12f

__kernel void ssao(__global const float *depth,      /* linear view depth, `pitch` per row */
                   __global const uint *normals,     /* octahedral view-space normals */
                   __global float *ao,               /* out: raw (noisy) accessibility */
                   __constant const float *kernel3,  /* NS (x, y, z) points in the unit hemisphere */
                   __constant const float *rotation, /* TILE*TILE (cos, sin) pairs */
                   CAMERA_PARAMS,
                   const float radius,   /* R, world units */
                   const float bias,     /* depth difference below which nothing occludes, world units */
                   const float intensity, /* multiplier of the occluded fraction */
                   const int power_whole,   /* final exponent: power_whole + power_eighths / 8 */
                   const int power_eighths
                   TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    /* Step 1: position and normal of p. */
    LOAD_PIXEL_DEPTH(depth);
    LOAD_PIXEL_NORMAL(n, normals);
    const vec3 p = pixel_point(cam, l, d);

    /* Step 2: tangent frame about n (Duff et al., "Building an Orthonormal
     * Basis, Revisited", JCGT 6(1), 2017), turned by this pixel's tile angle. */
    const vfloat sgn = sign_not_zero(n.z);
    const vfloat a = -1.0f / (sgn + n.z);
    const vfloat b = n.x * n.y * a;
    const vec3 t0 = make_vec3(1.0f + sgn * n.x * n.x * a, sgn * b, -sgn * n.x);
    const vec3 b0 = make_vec3(b, sgn + n.y * n.y * a, -n.y);
    const vint tile = ((l.i % TILE) * TILE + l.j % TILE) * 2;
    const vfloat c = GATHER_F(rotation, tile), s = GATHER_F(rotation, tile + 1);
    const vec3 t = make_vec3(c * t0.x + s * b0.x, c * t0.y + s * b0.y, c * t0.z + s * b0.z);
    const vec3 bt = make_vec3(c * b0.x - s * t0.x, c * b0.y - s * t0.y, c * b0.z - s * t0.z);

    /* Slope-scaled bias, as for shadow maps: reading the nearest texel
     * instead of the sample's own ray misplaces the stored surface by up to
     * half a texel, across which the depth of p's tangent plane changes by
     *   0.5 (|n_x| / fx + |n_y| / fy) d^2 / |n . P|      (pinhole)
     *   0.5 (|n_x| / fx + |n_y| / fy) / |n_z|            (orthographic)
     * at depth d.  Without it grazing surfaces occlude themselves. */
#if IBAO_ORTHO
    const vfloat slope = 0.5f * (v_abs(n.x) / fx + v_abs(n.y) / fy) / v_max(v_abs(n.z), (vfloat)MIN_PLANE_TERM);
#else
    const vfloat slope = 0.5f * (v_abs(n.x) / fx + v_abs(n.y) / fy) / v_max(v_abs(v3_dot(n, p)), (vfloat)MIN_PLANE_TERM);
#endif

    vfloat occlusion = 0.0f;
    /* The samples go in chunks of SAMPLE_CHUNK (common.h): steps 2-3 place and project every sample of a
     * chunk before step 4 reads any texel, so that a chunk's reads overlap instead of each sample waiting
     * on its own projection (docs/PERFORMANCE.md, "Addresses first"; IBAO's loop does the same). Each
     * sample's operations are the same, in the same order: the same bits. */
    for (int k0 = 0; k0 < NS; k0 += SAMPLE_CHUNK) {
        vfloat sample_depths[SAMPLE_CHUNK];
        vint insides[SAMPLE_CHUNK], indices[SAMPLE_CHUNK];
#if LANES == 1
        vint columns[SAMPLE_CHUNK], rows[SAMPLE_CHUNK]; /* for the traces */
#endif
        for (int c = 0; c < SAMPLE_CHUNK && k0 + c < NS; ++c) {
            const int k = k0 + c;
            const float kx = radius * kernel3[3 * k], ky = radius * kernel3[3 * k + 1],
                        kz = radius * kernel3[3 * k + 2];
            const vec3 sample = make_vec3(p.x + (kx * t.x + ky * bt.x + kz * n.x),
                                          p.y + (kx * t.y + ky * bt.y + kz * n.y),
                                          p.z + (kx * t.z + ky * bt.z + kz * n.z));
            /* Step 3: project; the nearest texel (p's own where the sample is not inside). */
            const vfloat sample_depth = -sample.z;
            vfloat su, sv;
            project(cam, sample, &su, &sv);
            const vint inside = surf & (sample_depth > 0.0f) & (su >= 0.0f) & (su < (float)width) &
                                (sv >= 0.0f) & (sv < (float)height);
            const vint sx = v_int(v_floor(v_select(inside, su, (vfloat)0.0f)));
            const vint sy = v_int(v_floor(v_select(inside, sv, (vfloat)0.0f)));
            sample_depths[c] = sample_depth;
            insides[c] = inside;
            indices[c] = v_select(inside, sy * pitch + sx, l.index);
#if LANES == 1
            columns[c] = sx;
            rows[c] = sy;
#endif
        }
        for (int c = 0; c < SAMPLE_CHUNK && k0 + c < NS; ++c) {
            const int k = k0 + c;
            const vfloat sample_depth = sample_depths[c];
            const vint inside = insides[c];
#if LANES == 1
            const vint sx = columns[c], sy = rows[c];
#endif
            /* Step 4: read it. */
            const vfloat d_s = LOAD_F_IF(PRESELECTED(inside), BUF_DEPTH, depth, indices[c], l.index, sx, sy);
            TRACE_FETCH_AT(2 + k, inside, BUF_DEPTH, sx, sy);
            /* Step 5: the 1-D occlusion function of the depth difference. */
#if IBAO_ORTHO
            const vfloat sample_bias = bias + slope;
#else
            const vfloat sample_bias = bias + slope * sample_depth * sample_depth;
#endif
            const vint occluder = inside & HAS_SURFACE(d_s) & (d_s < sample_depth - sample_bias);
            const vfloat gap = v_abs(d - d_s);
            const vfloat range = v_select(gap <= radius, (vfloat)1.0f, v_smoothstep01(radius / gap));
            occlusion = occlusion + v_select(occluder, range, (vfloat)0.0f);
        }
    }
    /* Step 6: A^power (v_power_eighths, common.h). */
    const vfloat x = v_sat(1.0f - intensity * occlusion / (float)NS);
    const vfloat accessible = v_power_eighths(x, power_whole, power_eighths);
    STORE_LANES(ao, l, v_select(surf, accessible, (vfloat)1.0f));
}
