/* bilateral.cl -- depth-aware blur of the raw SSAO pass (Sajko & Mihajlovic,
 * section IV and Fig. 3: "a bilateral filter, or custom smart blur filters,
 * which do not blur across object edges").
 *
 * Per pixel p, over the (2 RADIUS + 1)^2 window that covers SSAO's rotation
 * tile (Tomasi & Manduchi, "Bilateral Filtering for Gray and Color Images",
 * ICCV 1998):
 *   w_q = G(|q - p|) * T(|d_q - d_p| / (d_p * depth_tolerance)) [* max(0, n_p . n_q)^NORMAL_POWER]
 *   A'_p = sum_q w_q A_q / sum_q w_q
 * with G a Gaussian table from the host and T(x) = (1 - x^2)^2 for x < 1,
 * else 0 (Tukey's biweight): a relative depth step beyond the tolerance gets
 * exactly zero weight, so the filter never blurs across an edge.  Empty
 * pixels neither contribute nor change (A = 1).
 *
 * Reads.  The LANES pixels of a work-item are adjacent in one row, so for a
 * window offset (dx, dy) their neighbours q are LANES consecutive texels of
 * row i + dy: a work-item whose window lies inside the image's columns reads
 * each (row, dx) of depth and AO (and normals) as one contiguous, unaligned
 * vector load -- 2 (2 RADIUS + 1)^2 loads per LANES pixels instead of as many
 * per-lane gathers per pixel.  Work-items at the left and right edges, and
 * every build with LANES = 1 (GPUs, traced builds), read per texel with
 * indices clamped into the image, as GPU code does; with LANES = 1 only the
 * texels a pixel uses are loaded (a neighbour's AO and normal where it has a
 * surface).  Both weigh the same values with the same float32 operations in
 * the same order, so results are identical bit for bit (tests/test_twins.py);
 * the trace (LANES = 1) holds the per-texel fetches a GPU work-item issues.
 *
 * Build-time constants: RADIUS, NORMAL_POWER (0 = depth only), the switches
 * of common.h.  With IBAO_TRACE (common.h, "global loads and fetch tracing"),
 * TRACE_STRIDE = OWN_READS + TAP_READS WINDOW^2: slot 0 the pixel's depth, 1 its
 * normal (NORMAL_POWER > 0), then window texel t = (dy + RADIUS) WINDOW + dx + RADIUS
 * at OWN_READS + TAP_READS t: its depth, its AO, its normal (NORMAL_POWER > 0).
 */
#include "common.h"

#define WINDOW (2 * RADIUS + 1)
/* Trace slots of the pixel's own texels and of each window texel. */
#define OWN_READS (NORMAL_POWER > 0 ? 2 : 1)
#define TAP_READS (NORMAL_POWER > 0 ? 3 : 2)

#if NORMAL_POWER > 0
/* max(0, n_p . n_q)^NORMAL_POWER by repeated multiplication. */
inline vfloat normal_weight(vec3 n_p, vec3 n_q) {
    const vfloat facing = v_max(v3_dot(n_p, n_q), (vfloat)0.0f);
    vfloat power = 1.0f;
    for (int e = 0; e < NORMAL_POWER; ++e) power = power * facing;
    return power;
}
#endif

__kernel void bilateral(__global const float *ao_in,  /* raw accessibility, `pitch` per row */
                        __global const float *depth,  /* linear view depth */
                        __global const uint *normals, /* octahedral normals (read if NORMAL_POWER > 0) */
                        __global float *ao_out,       /* out: filtered accessibility */
                        __constant const float *spatial, /* WINDOW*WINDOW Gaussian weights */
                        IMAGE_PARAMS,
                        const float depth_tolerance /* relative depth step that gets zero weight */
                        TRACE_ARG) {
    BEGIN_PIXEL();

    LOAD_PIXEL_DEPTH(depth);
    const vfloat inv_tolerance = 1.0f / (d * depth_tolerance);
#if NORMAL_POWER > 0
    LOAD_PIXEL_NORMAL(n_p, normals);
#endif

    vfloat weight_sum = 0.0f, value_sum = 0.0f;
#if LANES > 1
    const int j0 = (int)get_global_id(0) * LANES;
    if (j0 >= RADIUS && j0 + LANES - 1 + RADIUS < width) {
        /* Interior: every neighbour column is inside the image; one row load per (dy, dx). */
        for (int dy = -RADIUS; dy <= RADIUS; ++dy) {
            const int qy = l.i + dy;
            const int row_ok = (qy >= 0) & (qy < height);
            const vint inside = surf & ALL_LANES(row_ok);
            const int row = (row_ok ? qy : l.i) * pitch + j0; /* a row outside reads this one, unused */
            for (int dx = -RADIUS; dx <= RADIUS; ++dx) {
                const vfloat d_q = ROW_F(depth, row + dx);
                const vint use = inside & HAS_SURFACE(d_q);
                const vfloat a_q = ROW_F(ao_in, row + dx);
                vfloat w = depth_weight(d_q, d, inv_tolerance, spatial[(dy + RADIUS) * WINDOW + dx + RADIUS]);
#if NORMAL_POWER > 0
                w = w * normal_weight(n_p, oct_decode(ROW_U(normals, row + dx)));
#endif
                w = v_select(use, w, (vfloat)0.0f);
                weight_sum = weight_sum + w;
                value_sum = value_sum + w * a_q;
            }
        }
    } else
#endif
    {
        /* Per-texel reads, indices clamped into the image (edges; LANES = 1). */
        for (int dy = -RADIUS; dy <= RADIUS; ++dy) {
            for (int dx = -RADIUS; dx <= RADIUS; ++dx) {
                const vint qx = l.j + dx;
                const int qy = l.i + dy;
                const vint inside = surf & (qx >= 0) & (qx < width) & ALL_LANES((qy >= 0) & (qy < height));
                const int tap = (dy + RADIUS) * WINDOW + dx + RADIUS;
                const vint q_index = qy * pitch + qx;
                const vfloat d_q = LOAD_F_IF(inside, BUF_DEPTH, depth, q_index, l.index, qx, qy);
                TRACE_FETCH_AT(OWN_READS + TAP_READS * tap, inside, BUF_DEPTH, qx, qy);
                const vint use = inside & HAS_SURFACE(d_q);
                const vfloat a_q = LOAD_F_IF(use, BUF_AO, ao_in, q_index, l.index, qx, qy);
                TRACE_FETCH_AT(OWN_READS + TAP_READS * tap + 1, use, BUF_AO, qx, qy);
                vfloat w = depth_weight(d_q, d, inv_tolerance, spatial[tap]);
#if NORMAL_POWER > 0
                w = w * normal_weight(n_p, oct_decode(LOAD_U_IF(use, BUF_NORMALS, normals, q_index, l.index, qx, qy)));
                TRACE_FETCH_AT(OWN_READS + TAP_READS * tap + 2, use, BUF_NORMALS, qx, qy);
#endif
                w = v_select(use, w, (vfloat)0.0f);
                weight_sum = weight_sum + w;
                value_sum = value_sum + w * a_q;
            }
        }
    }
    /* The centre always weighs spatial[centre] > 0, so weight_sum > 0 on surfaces. */
    const vfloat filtered = value_sum / v_select(surf, weight_sum, (vfloat)1.0f);
    STORE_LANES(ao_out, l, v_select(surf, filtered, (vfloat)1.0f));
}
