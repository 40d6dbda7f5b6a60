/* hbao.cl -- horizon-based ambient occlusion (Bavoil, Sainz & Dimitrov,
 * "Image-Space Horizon-Based Ambient Occlusion", SIGGRAPH 2008 talk; Bavoil &
 * Sainz, ShaderX7 ch. 6.2, 2009), cosine-weighted so that it estimates the
 * quantity of every ibao_cl method and of the ray-traced reference
 * (docs/CONVENTIONS.md section 1):
 *   A(p) = (1/pi) int_Omega V_R(p, w) (n . w) dw.
 *
 * HBAO's parametrisation.  Directions about P are spherical coordinates
 * around the view vector v = -P/|P| (orthographic: +z): an azimuth theta
 * about v and an elevation alpha from the plane orthogonal to v, so that
 *   w(theta, alpha) = cos(alpha) e(theta) + sin(alpha) v,
 *   dw = cos(alpha) dalpha dtheta.
 * The half-plane of azimuth theta projects onto a screen ray from p, so the
 * depth texels along that ray are the surfaces in it.  Above the tangent
 * plane it starts at the tangent angle t(theta) (n . w(t) = 0) and ends at v.
 * The talk's equation for occlusion is
 *   AO = (1/2pi) int_theta int_{t(theta)}^{h(theta)} W(w) cos(alpha) dalpha dtheta
 *      = (1/2pi) int_theta W (sin h(theta) - sin t(theta)) dtheta,
 * with h the horizon angle (the highest occluder in the half-plane) and W the
 * distance attenuation.  That integrand weighs every direction by its solid
 * angle: it is ambient *obscurance*, not the cosine-weighted accessibility
 * of the reference.  This kernel keeps HBAO's integral and its ray march
 * but adds the reference's cosine, n . w = n_e cos(alpha) + n_v sin(alpha)
 * with n_e = n . e(theta) and n_v = n . v, so that
 *   A = 1 - (1/pi) int_theta int_{t}^{h} W (n . w) cos(alpha) dalpha dtheta
 *     = 1 - (1/2pi) int_theta W [G(h) - G(t)] dtheta,
 *   G(alpha) = n_e (alpha + sin(alpha) cos(alpha)) + n_v sin(alpha)^2
 * (G' = 2 cos(alpha) (n . w) >= 0 above the tangent plane).  A fully
 * occluded hemisphere gives A = 0 and an open one A = 1, and for a hard cut
 * W at R and exact horizons it is the reference's A: a floor at a R from a
 * wall gives 1 - (acos a - a sqrt(1 - a^2)) / pi (tests/test_hbao.py).  The
 * extra cosine brings in the angle itself (the n_e alpha term), which
 * atan2_poly below evaluates with + - * / only.
 *
 * In the arc of one half-plane, write alpha = t + psi, psi the elevation above
 * the tangent line: with (n_e, n_v) = m (-sin t, cos t),
 *   4 cos(alpha) (n . w) = 4 sin(psi) (n_e sin(psi) + n_v cos(psi)) = H'(psi),
 *   H(psi) = 2 n_e psi - n_v cos(2 psi) - n_e sin(2 psi)   (= 2 G + const),
 * so the occlusion of the arc between elevations psi_0 < psi_1 is
 * (H(psi_1) - H(psi_0)) / 4, and A = 1 - (1/4pi) int_theta W [H(h) - H(0)] dtheta.
 *
 * Per pixel p:
 *   1. P, its normal n and the view vector v; the AO radius on screen,
 *      r = R fy / d pixels (orthographic: R fy).
 *   2. ND directions theta_k = 2 pi (k + rot) / ND in the image, turned by
 *      this pixel's fraction rot of one sector from a TILE x TILE noise tile
 *      (the talk's per-pixel random rotation; the bilateral pass removes the
 *      noise).  Screen direction (dx, dy) (pixels, +y down) is the image-plane
 *      vector D = (dx / fx, -dy / fy, 0); its part orthogonal to v, made unit,
 *      is e(theta); n_e = n . e, n_v = max(n . v, 0).
 *   3. The horizon starts at the tangent bias, psi = bias (the talk's "angle
 *      bias", t' = t + bias, against self-occlusion by the facets of curved
 *      surfaces and by texel rounding), with H(bias); the arc ends at v,
 *      psi = pi/2 - t, t = atan2(-n_e, n_v).
 *   4. STEPS_K = NS / ND (+1 for the first NS % ND directions) steps, step s
 *      at FIRST_STEP_PX + (s + jitter) r / (STEPS_K + 1) pixels along
 *      (dx, dy) -- the talk's ray march with a per-pixel jittered start (the
 *      tile's jitter) -- each reading the depth texel q under it (nearest
 *      texel, one fetch): samples = depth fetches per pixel.  Q is q's
 *      surface point at its texel centre, w = Q - P.
 *   5. The sample's elevation psi above the tangent line of *its own*
 *      half-plane (the one through v and w): texel rounding moves a sample
 *      off the marched half-plane -- up to 45 degrees in azimuth at the first
 *      steps -- where the tangent plane has another elevation, and taken
 *      against t(theta) the samples of a plane seen off-axis rise above it.
 *      With y = w . v, x = |w - y v| and n_w = n . w,
 *        psi = atan2(n_w x, n_v |w|^2 - n_w y)
 *      (both arguments are m |w|^2 (sin psi, cos psi) of that half-plane),
 *      capped at the arc's end; cos 2 psi and sin 2 psi follow from the same
 *      pair, so H needs no trigonometric call.  Whenever a sample within R
 *      rises above the horizon, the occlusion of the arc between them is
 *      added with the sample's attenuation (the talk's incremental horizon,
 *      ShaderX7's per-step form):
 *        occ += W(|w|) (H(psi) - H(h)),  h = psi,
 *        W(r) = sat((1 - r^2 / R^2) / falloff)
 *      -- falloff = 1 is the talk's W(r) = 1 - r^2/R^2, smaller values
 *      approach the reference's hard cut at R.
 *   6. A = sat(1 - strength * sum_k occ_k / (2 ND)): (1/4pi) int dtheta over
 *      ND equal sectors of 2 pi / ND.  Pixels without a surface give 1;
 *      texels without one never occlude.
 *   7. The final exponent (a contrast map, XeGTAO's final value power):
 *      A' = A^power, power = power_whole + power_eighths / 8, computed with
 *      products and square roots only (x^(1/2), x^(1/4), x^(1/8)) as
 *      kernels/ibao.cl does, so that the twin reproduces it bit for bit;
 *      power = 1 gives A itself.  Applied before the bilateral filter, as
 *      for SSAO (docs/TUNING.md, "Final power for SSAO and HBAO").
 *
 * Build-time constants: NS samples, ND directions, TILE, the switches of
 * common.h.  With IBAO_TRACE, TRACE_STRIDE = 2 + NS: slot 0 is the pixel's
 * depth, slot 1 its normal, slot 2 + k sample k (directions in order, steps
 * within each); a slot stays unused when that fetch is not made (common.h,
 * "global loads and fetch tracing").
 */
#include "common.h"

#if !defined(NS) || !defined(ND) || !defined(TILE)
#error "hbao.cl needs NS, ND and TILE from the host (ibao_cl/hbao.py)"
#endif

/* The first step lies this many pixels from the pixel centre (HBAO+'s
 * "RayPixels = jitter * step + 1"): nearer texels are the pixel's own. */
#define FIRST_STEP_PX 1.0f
#define HALF_PI_F 1.57079632679489661923f

/* atan(a) on [0, 1] as a * P(a^2), P of degree 4: coefficients of a
 * weighted least-squares (Lawson) minimax fit, |error| <= 1.2e-5 rad in
 * float32 -- well below what an AO value resolves, and built of + and * only
 * so that the NumPy twin reproduces it bit for bit (tests/twins_hbao.py). */
#define ATAN_C1 0.9998663067817688f
#define ATAN_C3 -0.3303047716617584f
#define ATAN_C5 0.18015924096107483f
#define ATAN_C7 -0.08515626937150955f
#define ATAN_C9 0.020845074206590652f

/* atan2(y, x) in [-pi, pi]: the octant by comparisons, the ratio of the
 * smaller to the larger magnitude, then the polynomial. */
inline vfloat atan2_poly(vfloat y, vfloat x) {
    const vfloat ay = v_abs(y), ax = v_abs(x);
    const vint steep = ay > ax;
    const vfloat hi = v_select(steep, ay, ax), lo = v_select(steep, ax, ay);
    const vfloat a = v_select(hi > 0.0f, lo / hi, (vfloat)0.0f);
    const vfloat a2 = a * a;
    const vfloat p = a * (ATAN_C1 + a2 * (ATAN_C3 + a2 * (ATAN_C5 + a2 * (ATAN_C7 + a2 * ATAN_C9))));
    const vfloat r1 = v_select(steep, HALF_PI_F - p, p);
    const vfloat r2 = v_select(x < 0.0f, PI_F - r1, r1);
    return v_select(y < 0.0f, -r2, r2);
}

__kernel void hbao(__global const float *depth,        /* linear view depth, `pitch` per row */
                   __global const uint *normals,       /* octahedral view-space normals */
                   __global float *ao,                 /* out: raw (noisy) accessibility */
                   __constant const float *directions, /* ND (cos, sin) of 2 pi k / ND */
                   __constant const float *noise,      /* TILE*TILE (cos, sin, jitter) */
                   CAMERA_PARAMS,
                   const float radius,   /* R, world units */
                   const float bias,      /* tangent angle bias, radians */
                   const float cos_2bias, /* cos(2 bias), sin(2 bias) from the host */
                   const float sin_2bias,
                   const float falloff,  /* W(r) = sat((1 - r^2/R^2) / falloff) */
                   const float strength, /* multiplier of the occlusion */
                   const int power_whole, /* final exponent: power_whole + power_eighths / 8 */
                   const int power_eighths
                   TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    /* Step 1: P, n, v and the radius on screen. */
    LOAD_PIXEL_DEPTH(depth);
    LOAD_PIXEL_NORMAL(n, normals);
    const vfloat u = v_float(l.j) + 0.5f, v = (float)l.i + 0.5f;
    const vec3 p = unproject(cam, u, v, d);
#if IBAO_ORTHO
    const vec3 view = make_vec3((vfloat)0.0f, (vfloat)0.0f, (vfloat)1.0f);
#else
    const vfloat inv_len = 1.0f / v_sqrt(v3_dot(p, p));
    const vec3 view = make_vec3(-p.x * inv_len, -p.y * inv_len, -p.z * inv_len);
#endif
    const vfloat n_v = v_max(v3_dot(n, view), (vfloat)0.0f);
    const vfloat r_px = radius * pixels_per_unit(cam, d);
    /* W(r) = sat(fade_at - r^2 inv_falloff): fade_at = 1 / falloff, inv_falloff = 1 / (falloff R^2). */
    const float r2 = radius * radius;
    const float inv_falloff = 1.0f / (falloff * r2);
    const float fade_at = r2 * inv_falloff;

    /* Step 2: this pixel's rotation and jitter. */
    const vint tile = ((l.i % TILE) * TILE + l.j % TILE) * 3;
    const vfloat rot_c = GATHER_F(noise, tile), rot_s = GATHER_F(noise, tile + 1);
    const vfloat jitter = GATHER_F(noise, tile + 2);

    /* Unrolled loops (the steps by up to 8: clang declines full unrolls of long marches), so that
     * bounds and slots are compile-time constants: measured 1.13x faster on PoCL than without. */
    vfloat occlusion = 0.0f;
#pragma unroll
    for (int k = 0; k < ND; ++k) {
        const int steps = NS / ND + (k < NS % ND);
        const int first_slot = 2 + k * (NS / ND) + (k < NS % ND ? k : NS % ND);
        const float base_c = directions[2 * k], base_s = directions[2 * k + 1];
        const vfloat dx = rot_c * base_c - rot_s * base_s;
        const vfloat dy = rot_s * base_c + rot_c * base_s;
        const vec3 plane_dir = make_vec3(dx * cam.inv_fx, -dy * cam.inv_fy, (vfloat)0.0f);
#if IBAO_ORTHO
        const vec3 side = plane_dir;
#else
        const vfloat along = v3_dot(plane_dir, view);
        const vec3 side = make_vec3(plane_dir.x - along * view.x, plane_dir.y - along * view.y,
                                    plane_dir.z - along * view.z);
#endif
        const vfloat n_e = v3_dot(n, side) / v_sqrt(v3_dot(side, side));
        const vfloat n_e2 = n_e + n_e;

        /* Step 3: the horizon starts at the tangent bias, H(bias); the
         * slice's arc above the tangent plane ends at v, psi = pi/2 - t. */
        const vfloat top = HALF_PI_F - atan2_poly(-n_e, n_v);
        vfloat horizon = bias;
        vfloat h_horizon = n_e2 * bias - (n_v * cos_2bias + n_e * sin_2bias);

        /* Step 4: the ray march. */
        const vfloat step_px = r_px / (float)(steps + 1);
#pragma unroll 8
        for (int s = 0; s < steps; ++s) {
            const vfloat t_px = FIRST_STEP_PX + ((float)s + jitter) * step_px;
            const vfloat qxf = v_floor(u + dx * t_px), qyf = v_floor(v + dy * t_px);
            vint inside = surf & (qxf >= 0.0f) & (qxf < (float)width) & (qyf >= 0.0f) & (qyf < (float)height);
            const vint qx = v_int(v_select(inside, qxf, (vfloat)0.0f));
            const vint qy = v_int(v_select(inside, qyf, (vfloat)0.0f));
            inside = inside & ((qx != l.j) | (qy != l.i));
            const vfloat d_q = LOAD_F_IF(inside, BUF_DEPTH, depth, qy * pitch + qx, l.index, qx, qy);
            TRACE_FETCH_AT(first_slot + s, inside, BUF_DEPTH, qx, qy);
            const vint use = inside & HAS_SURFACE(d_q);

            /* Step 5: the sample's elevation above the tangent line of its
             * own slice, H, and the attenuated rise of the horizon (lanes
             * that do not use q compute values the selects discard). */
            const vec3 q = unproject(cam, qxf + 0.5f, qyf + 0.5f, d_q);
            const vec3 w = v3_sub(q, p);
            const vfloat dist2 = v3_dot(w, w);
            const vfloat y = v3_dot(w, view);
            const vfloat x = v_sqrt(v_max(dist2 - y * y, (vfloat)0.0f));
            const vfloat n_w = v3_dot(n, w);
            const vfloat sin_psi = n_w * x, cos_psi = n_v * dist2 - n_w * y; /* both times m |w| */
            const vfloat psi = v_min(atan2_poly(sin_psi, cos_psi), top);
            const vfloat len2 = sin_psi * sin_psi + cos_psi * cos_psi;
            const vfloat inv_len2 = v_select(len2 > 0.0f, 1.0f / len2, (vfloat)0.0f);
            const vfloat h = n_e2 * psi -
                (n_v * (cos_psi * cos_psi - sin_psi * sin_psi) + n_e * (2.0f * sin_psi * cos_psi)) * inv_len2;
            /* sat() as selects: with x86's min and max (v_sat on AVX-512) this loop ran 4-6 % slower. */
            const vfloat weight = v_min(v_max(fade_at - dist2 * inv_falloff, (vfloat)0.0f), (vfloat)1.0f);
            const vint rises = use & (weight > 0.0f) & (psi > horizon);
            occlusion = occlusion + v_select(rises, weight * (h - h_horizon), (vfloat)0.0f);
            h_horizon = v_select(rises, h, h_horizon);
            horizon = v_select(rises, psi, horizon);
        }
    }
    /* Step 6, then step 7: A^power (v_power_eighths, common.h). */
    const vfloat x = v_sat(1.0f - strength * occlusion / (float)(2 * ND));
    const vfloat accessible = v_power_eighths(x, power_whole, power_eighths);
    STORE_LANES(ao, l, v_select(surf, accessible, (vfloat)1.0f));
}
