/* gtao.cl -- horizon-based ambient occlusion in view-space slices: GTAO
 * (Jimenez, Wu, Pesce & Jarabo, "Practical Real-Time Strategies for Accurate
 * Indirect Occlusion", SIGGRAPH 2016 course notes / Activision tech. memo
 * ATVI-TR-16-01) with the practical choices of Intel's XeGTAO, and, with
 * VBAO = 1, its visibility-bitmask variant (Therrien, Levesque & Gilet,
 * "Screen Space Indirect Lighting with Visibility Bitmask", 2023).
 *
 * The quantity is the one of every ibao_cl method (docs/CONVENTIONS.md section 1):
 *   A(p) = (1/pi) int_Omega V_R(p, w) (n . w) dw.
 * GTAO writes it in slices (the paper's horizon-based formulation):
 * every plane through the view vector v = -P/|P| (orthographic: +z) is one
 * slice phi in [0, pi); in it a direction is the signed angle theta from v,
 * dw = |sin theta| dtheta dphi, and with the normal's projection onto the
 * slice, of length |n_phi| at angle gamma from v,
 *   A = (1/pi) int_0^pi |n_phi| int V(theta) |sin theta| cos(theta - gamma) dtheta dphi.
 * Per pixel p:
 *   1. P, n (turned toward v if it faces away), v; the AO radius on screen,
 *      R fx / d by R fy / d pixels.
 *   2. NSLICES slice directions D_k = (cos phi_k, sin phi_k, 0), the base
 *      angles k pi / NSLICES turned by this pixel's angle from a TILE x TILE
 *      noise tile (XeGTAO's per-pixel slice rotation; the bilateral pass
 *      removes the noise).  The slice frame: e1 = v, e2 = D_k made orthogonal
 *      to v; n's projection has components (n . v, n . e2): |n_phi| and gamma.
 *      (XeGTAO's projected-normal slice integral.)
 *   3. NSTEPS steps per side: step t at the fraction
 *        s = min_s + (1 - min_s) u^2,  u = (t + jitter_k) / NSTEPS,
 *      of the radius (XeGTAO's sample distribution power 2; min_s keeps the
 *      first step MIN_OFFSET_PX from the pixel), rounded to whole texels and
 *      read at +offset and -offset: one depth fetch each, so samples =
 *      NSLICES x NSTEPS x 2.  Each sample texel q gives a point Q at its
 *      texel centre and delta = Q - P.
 *   4. Elevations.  A direction of slice k at angle theta from v lies at
 *      elevation e above the slice's tangent line: theta = gamma + pi/2 - e
 *      on the +offset side, gamma - pi/2 + e on the other.  A sample's is
 *        sin e = (delta . n) / (|delta| |n_k|),
 *      exact for a sample in the slice plane and 0 for every sample on the
 *      tangent plane, also off the slice, where the rounding to texels puts
 *      most samples.  (XeGTAO compares (delta . v)/|delta| with the low
 *      horizon instead; at grazing views a neighbour on the plane one texel
 *      off the slice then reads as a tall occluder: planes came out 0.91.)
 *      Each sample fades toward the tangent plane with its distance,
 *        sin e' = w sin e,  w = sat((R - |delta|) / (falloff R))
 *      (XeGTAO's falloff toward the low horizon; its thin-occluder
 *      compensation, which stretches delta along v, is left out: every
 *      value above 0 scored worse, docs/TUNING.md "Kernel switches removed").
 *   5. GTAO: the horizon of each side is the highest elevation, clamped to
 *      [0, 1] (the tangent plane; the normal), at
 *        theta+ = max(gamma + acos(sin e+), 0),  theta- = min(gamma - acos(sin e-), 0),
 *      and the visible part of the slice between them integrates in closed
 *      form (GTAO's inner integral of the cosine-weighted slice):
 *        a_hat = G(theta+) + G(theta-),  G(h) = int_0^|h| |sin t| cos(t - gamma) dt
 *              = 1/4 (-cos(2h - gamma) + cos gamma + 2 h sin gamma),
 *      evaluated as 1/2 (s (s cos gamma - c sin gamma') + a sin gamma') with
 *      c = cos h, s = sin|h|, a = |h|, gamma' = +-gamma per side, and c, s from
 *      cos/sin gamma and sin/cos e (no trigonometric call but acos).
 *   5'. VBAO: no horizon.  Each slice's hemisphere is 32 sectors; a sample
 *      occludes the sectors between its front point Q and its back point
 *      Q - thickness v (the depth buffer seen as a shell of constant
 *      thickness, Therrien et al. section 3), both faded like GTAO's samples,
 *      so light passes behind thin objects.  The sectors are not uniform in
 *      angle as in the paper but in the slice's cosine-weighted measure: a
 *      direction's coordinate is
 *        x(theta) = (G(gamma - pi/2) +- G(theta)) / (cos gamma + gamma sin gamma)  in [0, 1]
 *      (0 and 1 the two tangent-plane ends), so that the free fraction of the
 *      bits is the slice's free part of A -- this package's cosine-weighted
 *      quantity -- to 1/64 per sector edge.  A sector is set when its centre
 *      lies between the two points' coordinates.  Infinitely thick, every
 *      back point is below the tangent plane and VBAO is GTAO.
 *   6. The slices combine as a ratio: A = sum_k |n_k| a_hat_k / sum_k |n_k| (cos g_k + g_k sin g_k).
 *      The denominator is the slices' unoccluded integral, whose mean over
 *      phi is exactly 1: the same limit as XeGTAO's division by the slice
 *      count, but exactly 1 on an open plane at any slice count.
 *   7. A' = A^power (XeGTAO's final value power), through log2/exp2
 *      polynomials so that the NumPy twin reproduces the bits.
 * Samples outside the image, on the pixel itself or on a texel without a
 * surface never occlude.  XeGTAO's mip chain, its temporal noise and its
 * bent normals are not used.
 *
 * Loads and the trace.  A sample that falls outside the image or on the pixel
 * itself, any sample or normal of a pixel without a surface, and every load
 * of a work-item outside the image issue no load: with one pixel per
 * work-item (GPUs, the traced build) the load is predicated, and CPU lane
 * vectors read such lanes from the pixel's own texel (a cached line) and
 * discard the value (common.h, LOAD_*).  With IBAO_TRACE each fetch is
 * written to the slot of its instruction: 0 the pixel's depth, 1 its normal, and
 *   2 + 2 (k NSTEPS + t) + side      (side 0: +offset, 1: -offset)
 * for step t of slice k; slots of loads not issued keep the host's
 * 0xffffffff.  TRACE_STRIDE = 2 + NSLICES NSTEPS 2.
 *
 * Build-time constants: NSLICES, NSTEPS, TILE, VBAO (0: kernel `gtao`, 1:
 * kernel `vbao`), plus the switches of common.h.
 */
#include "common.h"

#if !defined(NSLICES) || !defined(NSTEPS) || !defined(TILE) || !defined(VBAO)
#error "gtao.cl needs NSLICES, NSTEPS, TILE and VBAO from the host (ibao_cl/gtao.py, vbao.py)"
#endif

#define HALF_PI_F 1.57079632679489661923f
/* The first step lies at least this far from the pixel (XeGTAO's
 * pixelTooCloseThreshold): a step that rounds to the pixel's own texel
 * carries no information, and one texel away the rounding tilts the
 * direction most. */
#define MIN_OFFSET_PX 1.3f
/* Slice k's step jitter is the tile's jitter plus k times this, modulo 1
 * (golden-ratio steps: consecutive slices sample other radii). */
#define GOLDEN_F 0.61803398874989484820f
#define INV_NSTEPS (1.0f / (float)NSTEPS)
/* Steps of a slice whose texels step 3 finds before it reads any (see the slice loop): the whole slice
 * where the sampling loops go in chunks (lane vectors), else one step at a time (SAMPLE_CHUNK, common.h). */
#define STEP_CHUNK (SAMPLE_CHUNK > 1 ? NSTEPS : 1)

/* Sectors of one slice's hemisphere (VBAO): the bits of one uint. */
#define SECTORS 32
/* Floors that keep divisions finite where a length may be 0: the normal's
 * projection onto a slice it is orthogonal to (weight 0 anyway), the
 * slices' unoccluded integral (at least 1 per slice whose normal projection
 * is not 0), a back point at the pixel itself. */
#define MIN_LENGTH 1e-20f
#define MIN_DIST2 1e-30f
/* Texel offsets are clamped to +-MAX_OFFSET_PX before they become integers
 * (a float beyond the int range has no defined conversion): every offset
 * that large leaves any image (at most 65536 pixels a side) anyway. */
#define MAX_OFFSET_PX 131072.0f

/* The whole texels nearest to an offset of x pixels (round half up). */
inline vint texel_offset(vfloat x) {
    return v_int(v_floor(v_min(v_max(x + 0.5f, (vfloat)-MAX_OFFSET_PX), (vfloat)MAX_OFFSET_PX)));
}

/* acos(x) to 5e-5 rad: Abramowitz & Stegun, Handbook of Mathematical
 * Functions, 4.4.45, acos|x| = sqrt(1 - |x|) (a0 + a1|x| + a2|x|^2 + a3|x|^3),
 * and acos(-x) = pi - acos(x).  Exactly rounded operations only. */
#define ACOS_A0 1.5707288f
#define ACOS_A1 -0.2121144f
#define ACOS_A2 0.0742610f
#define ACOS_A3 -0.0187293f

inline vfloat v_acos(vfloat x) {
    const vfloat ax = v_min(v_abs(x), (vfloat)1.0f);
    const vfloat r = v_sqrt(1.0f - ax) * (ACOS_A0 + ax * (ACOS_A1 + ax * (ACOS_A2 + ax * ACOS_A3)));
    return v_select(x < 0.0f, PI_F - r, r);
}

/* ---- x^p for x in [0, 1], p >= 0: exp2(p log2 x) ------------------------------
 * Not common.h's v_power_eighths (SSAO, HBAO, IBAO): GTAO's and VBAO's
 * exponents are any real p (their defaults 1.3 and 1.4 are not eighths), and
 * for an exponent both can take the two round differently (by up to tens of
 * ulps), so either one in place of the other would change a method's bits. */
#define SQRT2_F 1.41421356237309504880f
#define LN2_F 0.69314718055994530942f
#define MIN_NORMAL_F 1.17549435e-38f
/* log2 m = (2 / ln 2) atanh t, t = (m - 1)/(m + 1): the odd series
 * 2/(k ln 2) t^k to k = 7; with m in [sqrt(1/2), sqrt(2)), |t| < 0.172 and
 * the first term left out is below 4e-8. */
#define LOG2_C1 2.8853900817779268f
#define LOG2_C3 0.9617966939259756f
#define LOG2_C5 0.5770780163555854f
#define LOG2_C7 0.41219858311113244f

/* log2 x for x in [2^-126, 1]: x = m 2^e. */
inline vfloat v_log2_unit(vfloat x) {
    const vint bits = v_as_int(x);
    vint e = ((bits >> 23) & 0xff) - 127;
    vfloat m = v_as_float((bits & 0x007fffff) | 0x3f800000); /* in [1, 2) */
    const vint big = m > SQRT2_F;
    m = v_select(big, m * 0.5f, m);
    e = v_select(big, e + 1, e);
    const vfloat t = (m - 1.0f) / (m + 1.0f);
    const vfloat t2 = t * t;
    return v_float(e) + t * (LOG2_C1 + t2 * (LOG2_C3 + t2 * (LOG2_C5 + t2 * LOG2_C7)));
}

/* 2^y for y in [-126, 0]: 2^k sqrt(2) e^g, k = floor(y), g = (y - k - 1/2) ln 2
 * in [-0.35, 0.35), e^g by its Taylor polynomial (coefficients 1/n!) to g^7
 * (remainder < 3e-10). */
inline vfloat v_exp2_neg(vfloat y) {
    const vfloat k = v_floor(y);
    const vfloat g = (y - k - 0.5f) * LN2_F;
    const vfloat e = 1.0f + g * (1.0f + g * (0.5f + g * (0.16666666666666666f + g * (0.041666666666666664f +
                     g * (0.008333333333333333f + g * (0.001388888888888889f + g * 0.0001984126984126984f))))));
    const vfloat scale = v_as_float((v_int(k) + 127) << 23);
    return scale * (SQRT2_F * e);
}

inline vfloat v_pow_unit(vfloat x, float p) {
    const vfloat y = v_max(p * v_log2_unit(v_max(x, (vfloat)MIN_NORMAL_F)), (vfloat)-126.0f);
    return v_sat(v_exp2_neg(y));
}

/* ---- the slice integral -------------------------------------------------------
 * Both sides are written as the +offset side: on the -offset side the slice is
 * mirrored, gamma' = -gamma and sin gamma' = -sin gamma. */

/* The direction at elevation e above the tangent line (sin_e in [0, 1]) on the
 * side where the normal reads gamma' (sin_gs = sin gamma'): its angle from v,
 * theta' = gamma' + acos(sin e), as c = cos theta', s = sin theta', a = theta';
 * a direction past v (theta' < 0, only for samples off the slice) is v. */
inline void slice_direction(vfloat sin_e, vfloat gamma_s, vfloat cos_g, vfloat sin_gs, vfloat *c, vfloat *s,
                            vfloat *a) {
    const vfloat cos_e = v_sqrt(v_max(1.0f - sin_e * sin_e, (vfloat)0.0f));
    const vfloat alpha = v_acos(sin_e); /* pi/2 - e: cos alpha = sin e, sin alpha = cos e */
    const vfloat ct = cos_g * sin_e - sin_gs * cos_e;
    const vfloat st = sin_gs * sin_e + cos_g * cos_e;
    const vint past = st < 0.0f;
    *c = v_select(past, (vfloat)1.0f, ct);
    *s = v_select(past, (vfloat)0.0f, st);
    *a = v_select(past, (vfloat)0.0f, gamma_s + alpha);
}

/* G: the cosine-weighted measure between v and that direction,
 *   int_0^a sin t cos(t - gamma') dt = 1/2 (s (s cos gamma - c sin gamma') + a sin gamma'). */
inline vfloat slice_measure(vfloat c, vfloat s, vfloat a, vfloat cos_g, vfloat sin_gs) {
    return 0.5f * (s * (s * cos_g - c * sin_gs) + a * sin_gs);
}

inline vfloat measure_to(vfloat sin_e, vfloat gamma_s, vfloat cos_g, vfloat sin_gs) {
    vfloat c, s, a;
    slice_direction(sin_e, gamma_s, cos_g, sin_gs, &c, &s, &a);
    return slice_measure(c, s, a, cos_g, sin_gs);
}

#if VBAO
/* x: the coordinate in [0, 1] of that direction along the slice's measure,
 * from the -offset side's tangent plane (low_half = G of that whole half,
 * inv_whole = 1 / the slice's whole measure; sign = -1 on the -offset side). */
inline vfloat slice_coordinate(vfloat sin_e, float sign, vfloat gamma_s, vfloat cos_g, vfloat sin_gs, vfloat low_half,
                               vfloat inv_whole) {
    return (low_half + sign * measure_to(sin_e, gamma_s, cos_g, sin_gs)) * inv_whole;
}

/* Bits 0 .. k-1 of a uint, k in [0, SECTORS] (a shift by 32 is masked in OpenCL). */
inline vuint sectors_below(vint k) {
    return v_select(k >= SECTORS, (vuint)0xffffffffu, ((vuint)1u << v_as_uint(k)) - 1u);
}

/* The sectors whose centres (i + 1/2) / SECTORS lie in [lo, hi). */
inline vuint sector_mask(vfloat lo, vfloat hi) {
    const vint first = v_int(v_floor(lo * (float)SECTORS + 0.5f));
    const vint end = v_int(v_floor(hi * (float)SECTORS + 0.5f));
    return sectors_below(end) & ~sectors_below(first);
}

/* Set bits of a uint (the SWAR count: integer operations that vectorise). */
inline vuint v_popcount(vuint x) {
    x = x - ((x >> 1) & 0x55555555u);
    x = (x & 0x33333333u) + ((x >> 2) & 0x33333333u);
    x = (x + (x >> 4)) & 0x0f0f0f0fu;
    return (x * 0x01010101u) >> 24;
}
#endif

/* Component of a view-space vector along v (orthographic: v = +z). */
#if IBAO_ORTHO
#define ALONG_VIEW(a) ((a).z)
#else
#define ALONG_VIEW(a) v3_dot((a), view)
#endif

#if VBAO
#define AO_KERNEL vbao
#else
#define AO_KERNEL gtao
#endif

__kernel void AO_KERNEL(__global const float *depth,        /* linear view depth, `pitch` per row */
                        __global const uint *normals,       /* octahedral view-space normals */
                        __global float *ao,                 /* out: raw (noisy) accessibility */
                        __constant const float *slice_dirs, /* NSLICES (cos, sin) of k pi / NSLICES */
                        __constant const float *noise,      /* TILE*TILE (cos, sin) of a turn, jitter */
                        CAMERA_PARAMS,
                        const float radius,      /* R, world units */
                        const float falloff_mul, /* -1 / (falloff R) */
                        const float falloff_add, /* 1 / falloff */
#if VBAO
                        const float thickness,   /* the shell's thickness along v, world units */
#endif
                        const float power        /* final exponent */
                        TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    /* Step 1: P, n, v, the radius on screen. */
    LOAD_PIXEL_DEPTH(depth);
    LOAD_PIXEL_NORMAL(n_raw, normals);
    const vec3 p = pixel_point(cam, l, d);
#if IBAO_ORTHO
    const vfloat rx = radius * fx, ry = radius * fy;
#else
    const vfloat inv_pl = 1.0f / v_sqrt(v3_dot(p, p));
    const vec3 view = make_vec3(-p.x * inv_pl, -p.y * inv_pl, -p.z * inv_pl);
    const vfloat r_over_d = radius / d;
    const vfloat rx = r_over_d * fx, ry = r_over_d * fy;
#endif
    /* A normal turned away from v (against the package's convention) is turned toward it. */
    const vint away = ALONG_VIEW(n_raw) < 0.0f;
    const vec3 n = make_vec3(v_select(away, -n_raw.x, n_raw.x), v_select(away, -n_raw.y, n_raw.y),
                             v_select(away, -n_raw.z, n_raw.z));
    const vfloat n_view = ALONG_VIEW(n);
    const vfloat nv = v_max(n_view, (vfloat)0.0f);
    const vfloat min_s = MIN_OFFSET_PX / ry;
    const vfloat span = 1.0f - min_s;

    /* Step 2: this pixel's turn of the slices and its step jitter. */
    const vint cell = ((l.i % TILE) * TILE + l.j % TILE) * 3;
    const vfloat turn_c = GATHER_F(noise, cell), turn_s = GATHER_F(noise, cell + 1);
    const vfloat jitter0 = GATHER_F(noise, cell + 2);

    vfloat visible = 0.0f, open = 0.0f;
    for (int k = 0; k < NSLICES; ++k) {
        const float base_c = slice_dirs[2 * k], base_s = slice_dirs[2 * k + 1];
        const vfloat dir_x = base_c * turn_c - base_s * turn_s;
        const vfloat dir_y = base_s * turn_c + base_c * turn_s;
        /* The slice frame (e1 = v, e2 = D orthogonalised) and n's projection. */
        const vfloat n_dir = n.x * dir_x + n.y * dir_y;
#if IBAO_ORTHO
        const vfloat n_e2 = n_dir;
#else
        const vfloat dir_view = view.x * dir_x + view.y * dir_y;
        const vfloat ortho_len = v_sqrt(v_max(1.0f - dir_view * dir_view, (vfloat)MIN_LENGTH)); /* |D - (D.v) v| */
        const vfloat n_e2 = (n_dir - dir_view * n_view) / ortho_len;
#endif
        const vfloat len = v_sqrt(nv * nv + n_e2 * n_e2);
        const vfloat inv_len = 1.0f / v_max(len, (vfloat)MIN_LENGTH);
        const vfloat cos_g = nv * inv_len, sin_g = n_e2 * inv_len;
        const vfloat gamma = sign_not_zero(sin_g) * v_acos(cos_g);
        const vfloat whole = cos_g + gamma * sin_g; /* the unoccluded slice integral, in [1, pi/2] */
        vfloat jitter = jitter0 + (float)k * GOLDEN_F;
        jitter = jitter - v_floor(jitter);
        const vfloat step_x = rx * dir_x, step_y = -(ry * dir_y); /* pixels per radius along D */
#if VBAO
        const vfloat inv_whole = 1.0f / whole;
        const vfloat low_half = 0.5f * (cos_g + (gamma - HALF_PI_F) * sin_g); /* G of the whole -offset half */
        vuint bits = 0;
#else
        vfloat horizon_plus = 0.0f, horizon_minus = 0.0f; /* sin e of the highest sample per side */
#endif
        /* Step 3 in chunks of STEP_CHUNK steps (lane vectors: the whole slice): every texel of a chunk,
         * both sides, is found before any is read, so that the reads overlap (docs/PERFORMANCE.md,
         * "Addresses first"; one lane takes a step at a time, as SAMPLE_CHUNK does, common.h); the same
         * operations per sample, in the same order: the same bits. */
        for (int t0 = 0; t0 < NSTEPS; t0 += STEP_CHUNK) {
            vint columns[2 * STEP_CHUNK], rows[2 * STEP_CHUNK], insides[2 * STEP_CHUNK], indices[2 * STEP_CHUNK];
            for (int t = t0; t < t0 + STEP_CHUNK; ++t) {
                /* The texel offset of step t, read on both sides. */
                const vfloat u = ((float)t + jitter) * INV_NSTEPS;
                const vfloat s = min_s + span * (u * u);
                const vint ox = texel_offset(s * step_x), oy = texel_offset(s * step_y);
                const vint moved = (ox != 0) | (oy != 0);
                for (int side = 0; side < 2; ++side) {
                    const int sign = 1 - 2 * side;
                    const vint qx = l.j + sign * ox, qy = l.i + sign * oy;
                    const vint inside = surf & moved & (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height);
                    columns[2 * (t - t0) + side] = qx;
                    rows[2 * (t - t0) + side] = qy;
                    insides[2 * (t - t0) + side] = inside;
                    indices[2 * (t - t0) + side] = v_select(inside, qy * pitch + qx, l.index);
                }
            }
            for (int t = t0; t < t0 + STEP_CHUNK; ++t) {
                for (int side = 0; side < 2; ++side) {
                    const int slot = 2 * (t - t0) + side;
                    const vint qx = columns[slot], qy = rows[slot], inside = insides[slot];
                    const vfloat d_q = LOAD_F_IF(PRESELECTED(inside), BUF_DEPTH, depth, indices[slot], l.index, qx, qy);
                    TRACE_FETCH_AT(2 + 2 * (k * NSTEPS + t) + side, inside, BUF_DEPTH, qx, qy);
                    const vint use = inside & HAS_SURFACE(d_q);
                    const vec3 q = unproject(cam, v_float(qx) + 0.5f, v_float(qy) + 0.5f, d_q);
                    const vec3 delta = v3_sub(q, p);
                    const vfloat dist2 = v3_dot(delta, delta);
                    const vfloat dist = v_sqrt(dist2);
                    const vfloat height_n = v3_dot(delta, n);
                    /* Step 4 (lanes that do not use the sample: elevation 0, NaN included). */
                    const vfloat sin_e = v_select(use, height_n * inv_len / dist, (vfloat)0.0f);
#if VBAO
                    /* Step 5': the sectors between the front and the back point. */
                    const vfloat along = ALONG_VIEW(delta);
                    const vfloat back2 = v_max(dist2 + thickness * (thickness - 2.0f * along), (vfloat)MIN_DIST2);
                    /* Clamped before the fade: a back point at the pixel may overflow it. */
                    const vfloat back_e = (height_n - thickness * n_view) * inv_len / v_sqrt(back2);
                    const vfloat sin_b = v_select(use, v_min(v_max(back_e, (vfloat)-1.0f), (vfloat)1.0f), (vfloat)0.0f);
                    const vfloat w = v_select(use, v_sat(dist * falloff_mul + falloff_add), (vfloat)0.0f);
                    const vfloat gamma_s = side ? -gamma : gamma;
                    const vfloat sin_gs = side ? -sin_g : sin_g;
                    const float sgn = side ? -1.0f : 1.0f;
                    const vfloat x_front = slice_coordinate(v_sat(w * sin_e), sgn, gamma_s, cos_g, sin_gs, low_half,
                                                            inv_whole);
                    const vfloat x_back = slice_coordinate(v_sat(w * sin_b), sgn, gamma_s, cos_g, sin_gs, low_half,
                                                           inv_whole);
                    bits = bits | sector_mask(v_min(x_front, x_back), v_max(x_front, x_back));
#else
                    const vfloat w = v_select(use, v_sat(dist * falloff_mul + falloff_add), (vfloat)0.0f);
                    /* Step 5: the horizon, each sample faded toward the tangent plane. */
                    if (side)
                        horizon_minus = v_max(horizon_minus, w * sin_e);
                    else
                        horizon_plus = v_max(horizon_plus, w * sin_e);
#endif
                }
            }
        }
#if VBAO
        const vfloat free_fraction = v_float((vuint)SECTORS - v_popcount(bits)) * (1.0f / (float)SECTORS);
        visible = visible + len * whole * free_fraction;
#else
        /* The closed-form integral between the horizons (GTAO's inner integral). */
        const vfloat g_plus = measure_to(v_min(horizon_plus, (vfloat)1.0f), gamma, cos_g, sin_g);
        const vfloat g_minus = measure_to(v_min(horizon_minus, (vfloat)1.0f), -gamma, cos_g, -sin_g);
        visible = visible + len * (g_plus + g_minus);
#endif
        open = open + len * whole;
    }
    /* Steps 6 and 7. */
    const vfloat a = v_sat(visible / v_max(open, (vfloat)MIN_LENGTH));
    const vfloat a_power = v_select(ALL_LANES(power == 1.0f) | (a >= 1.0f), a, v_pow_unit(a, power));
    STORE_LANES(ao, l, v_select(surf, a_power, (vfloat)1.0f));
}
