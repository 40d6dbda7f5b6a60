/* ibao.cl -- Image-Based Ambient Occlusion (Sajko & Mihajlovic, section V).
 *
 * The paper's algorithm, per pixel p:
 *   1. "Sample the depth buffer in a 2D region around the current pixel":
 *      NS offsets of a unit-disk pattern (the paper's one fixed pattern, or one
 *      of 8 interleaved over a 4x4 tile: IBAO_INTERLEAVED), scaled to the
 *      region radius
 *        r = min(R fy / d_p, max_radius_px)   pixels (docs/CONVENTIONS.md, section 2),
 *      depth-dependent but with a hard upper bound -- the cache argument.
 *   2. "Reconstruct the 3D positions of the current pixel and gathered
 *      samples": each sample q is a surfel with position Q, normal n_q and
 *      the world area it stands for,
 *        A_q = (pi r^2 / NS) (d_q / fx)(d_q / fy) / max(|n_q . view|, c).
 *   3. "Evaluate the occlusion function for each sample", with v = Q - P,
 *        occ_q = F(A_q, |v|) sat(g (n_p . v^ - bias)),
 *      faded out as |v| reaches R, and A = sat(1 - strength (1 - prod_q (1 - occ_q)))^power
 *      (the product does not count overlapping occluders twice; with the
 *      interleaved pattern the map follows the de-interleaving filter, below).
 *      The form factor F (IBAO_FORM, by name):
 *        IBAO_FORM_BUNNELL: 1 - 1/sqrt(1 + A_q / (pi |v|^2)), Bunnell's (GPU Gems 2,
 *          ch. 14) as the paper uses it, with his saturated receiver gain g = 2;
 *          for a small surfel it is A_q / (2 pi |v|^2): half the form factor;
 *        IBAO_FORM_DISK: A_q / (pi |v|^2 + A_q), the form factor of a disk of area
 *          A_q facing p on its axis (exact there, A_q / (pi |v|^2) when small),
 *          with the receiver cosine g = 1 / (1 - bias): sat((cos - bias) / (1 - bias))
 *          (docs/TUNING.md, "IBAO estimator study").
 *      g comes from the host (`gain`).
 *
 * "Surface elements (surfels) are precomputed" (section V): the kernel
 * ibao_surfels writes, once per texel, its depth and the part of A_q that
 * belongs to the texel, a_q = (d_q / fx)(d_q / fy) / max(|n_q . view|, c)
 * (world area per pixel, tilted); ibao then reads one texel per sample and
 * scales it by its own region share, A_q = (pi r^2 / NS) a_q.
 *
 * The surfel texel (IBAO_SURFEL, by name):
 *   IBAO_SURFEL_FLOAT: float2 (d_q, a_q), 8 bytes;
 *   IBAO_SURFEL_PACKED: one 32-bit word, 4 bytes: the high 24 bits are d_q's
 *     float bits rounded to 15 mantissa bits (relative error <= 2^-16), the
 *     low 8 a code of the tilt t_q = a_q / ((d_q / fx)(d_q / fy)), the area
 *     in pixel footprints at the texel's depth (1 / max(|n_q . view|, c) on
 *     level 0): a float with 3 exponent bits (t in [2^-4, 2^4), clamped) and
 *     5 mantissa bits, rounded (relative error <= 2^-6).  The samples decode
 *     a_q = (d_q / fx)(d_q / fy) t_q; the mip chain's sums need no camera, for
 *     fx fy cancels in them (see "The surfel mip chain").  Word 0: no surface.
 *
 * No emitter term: where Bunnell weighs a surfel by the clamped cosine of its
 * face, sat(-n_q . v^), the depth buffer is taken to bound solid matter and a
 * surfel blocks like a ball of cross-section A_q, whatever its orientation.  A
 * depth buffer holds only faces turned toward the camera, so the cosine misses
 * every occluder whose hidden side faces p (the underside of a sphere resting
 * on a floor, a wall seen edge-on from the floor beside it): measured against
 * the crease and contact closed forms and the ray-traced reference, it lost
 * (docs/TUNING.md, "IBAO estimator study"), and the samples need no normal of q.
 *
 * The surfel mip chain (IBAO_MIP_LEVELS = L > 0): ibao_surfel_mip builds levels
 * 1..L of the surfels, each texel of level m + 1 the area-weighted mean depth and
 * the mean area per pixel of its 2x2 children of level m (empty children weigh 0):
 *   d' = sum(a_c d_c) / sum(a_c),   a' = sum(a_c) / 4.
 * The region radius is then r = min(R fy / d_p, max_radius_px 2^L), and a sample
 * at distance rho = r |offset| from p reads level
 *   m = 0 where rho <= max_radius_px, else the m with
 *   max_radius_px 2^(m-1) < rho <= max_radius_px 2^m   (m = ceil(log4 (rho / max_radius_px)^2)),
 * so that, in the texels of its own level, every sample lies within
 * max_radius_px of p: each level's footprint keeps the paper's bound while the
 * region covers the whole radius R (up to 2^L times the cap).  A coarse sample
 * stands at its texel's centre, (x + 1/2) 2^m, at the texel's mean depth; its
 * area a' is per pixel like a level-0 texel's, so its share is r^2 / NS as ever.
 * All levels live in one buffer: level 0 (the surfels) at texel 0 with the
 * frame's pitch, then from texel coarse_base a stack of levels 1..L, each
 * coarse_pitch texels per row, level m from stack row
 *   coarse_rows - (coarse_rows >> (m - 1))        (0, R1, R1 + R1/2, ...),
 * coarse_rows = 2 R1 with R1 >= level 1's rows a multiple of 2^(L-1), so that
 * level m has R1 / 2^(m-1) rows and a sample finds its level's texel in a few
 * integer operations, without a table (ibao_cl.ibao.chain_layout).  With
 * packed surfels the sums run over u_c = a_c fx fy = unit_footprint(d_c) t_c
 * (d_c^2 t_c; t_c orthographic), which scale d' not at all and a' by fx fy:
 * the parent's tilt is t' = (sum(u_c) / 4) / unit_footprint(d').
 *
 * IBAO_LOCAL_TILE (GPUs): the region of every pixel of a work-group lies
 * within an apron of ceil(max_radius_px) + 1 texels around the group -- the
 * bound the paper's argument is about -- so with IBAO_LOCAL_TILE = that apron
 * the group first copies the block of surfels into local memory (coalesced
 * rows) and the samples read it there.  Same results, bit for bit; one pixel
 * per work-item and a fixed GROUP_W x GROUP_H work-group.  SSAO cannot do
 * this: its region has no bound.
 *
 * The pattern (IBAO_INTERLEAVED):
 *   0 "fixed": the paper's -- every pixel the same NS offsets (x, y), scaled by r;
 *   1 "interleaved": pixel (i, j) takes pattern TILE_SLOTS[i % 4][j % 4] of 8
 *     (ibao_cl.ibao.interleaved_patterns: rings at radius t^RING_EXPONENT,
 *     denser near p than an area-uniform spiral, each sample's share of the
 *     region weighted by its ring's area, share_weights[k] -- what 16 samples
 *     miss of a near occluder otherwise; docs/TUNING.md, "IBAO at contacts");
 *     the table holds, per tile row a =
 *     i % 4 and sample k, one float8: the x offsets of the tile's columns
 *     b = 0..3, then their y offsets -- so that LANES >= 4 adjacent pixels
 *     (j0 a multiple of 4) read their offsets as one vector.  The host then
 *     runs the de-interleaving filter (ibao_deinterleave_rows, then
 *     _columns, below), which weighs the 16 tile slots equally, so each
 *     pixel sees 8 NS offsets where the fixed pattern gives NS: no ghost
 *     copy of every edge per pattern point.  The sampling pass then stores
 *     s = open^(1/8) (open = prod_q (1 - occ_q)), the filter averages s, and
 *     its columns pass applies the contrast map to open' = mean(s)^8: a power
 *     mean of the 16 slots' open fractions, near their geometric mean, which
 *     keeps a contact that some patterns hit and others miss dark where
 *     mapping each slot before averaging (the map is convex) brightened it.
 *
 * The final exponent (the contrast map) is power = power_whole + power_eighths / 8,
 * computed with products and square roots only (x^(1/2), x^(1/4), x^(1/8)),
 * so that the NumPy twin reproduces it bit for bit.
 *
 * Build-time constants, every one from the host (ibao_cl/ibao.py; a missing one
 * is an error): NS samples, IBAO_FORM, IBAO_SURFEL, IBAO_INTERLEAVED, IBAO_MIP_LEVELS (0: off,
 * the paper's hard cap), IBAO_LOCAL_TILE (0: off) with GROUP_W, GROUP_H, the
 * switches of common.h.
 * With IBAO_TRACE (common.h, "global loads and fetch tracing"), slot 0 is the
 * pixel's own surfel (depth, in ibao_surfels), 1 its normal, and then
 *   ibao:                2 + k: sample k's surfel, TRACE_STRIDE = 2 + NS;
 *   ibao with the tile:  2 + n: the work-item's n-th tile texel, TRACE_STRIDE =
 *                        2 + TILE_LOADS; with the mip chain then 2 +
 *                        TILE_LOADS + k: sample k's texel where its level is
 *                        not 0 (the tile holds level 0 only), TRACE_STRIDE
 *                        + NS;
 *   ibao_surfels:        TRACE_STRIDE = 2;
 *   ibao_surfel_mip:     0..3: the children (x, y) = (0, 0), (1, 0), (0, 1), (1, 1),
 *                        TRACE_STRIDE = 4.
 * A sample's texel at mip level m >= 1 is traced as buffer BUF_MIP(m)
 * (common.h), at its own level's column and row; level 0 as BUF_DEPTH.
 *   ibao_deinterleave_*: 1 + 2 t: tap t's depth, 2 + 2 t its AO,
 *                        TRACE_STRIDE = 1 + 2 FILTER_TAPS.
 */
#include "common.h"

/* The form factors IBAO_FORM names. */
#define IBAO_FORM_BUNNELL 0
#define IBAO_FORM_DISK 1
/* The surfel texels IBAO_SURFEL names. */
#define IBAO_SURFEL_FLOAT 0
#define IBAO_SURFEL_PACKED 1
#if !defined(NS) || !defined(IBAO_FORM) || !defined(IBAO_SURFEL) || !defined(IBAO_INTERLEAVED) || \
    !defined(IBAO_MIP_LEVELS) || !defined(IBAO_LOCAL_TILE)
#error "ibao.cl needs NS, IBAO_FORM, IBAO_SURFEL, IBAO_INTERLEAVED, IBAO_MIP_LEVELS and IBAO_LOCAL_TILE from the host (ibao_cl/ibao.py)"
#endif
#if IBAO_FORM != IBAO_FORM_BUNNELL && IBAO_FORM != IBAO_FORM_DISK
#error "IBAO_FORM must be IBAO_FORM_BUNNELL or IBAO_FORM_DISK"
#endif
#if IBAO_SURFEL != IBAO_SURFEL_FLOAT && IBAO_SURFEL != IBAO_SURFEL_PACKED
#error "IBAO_SURFEL must be IBAO_SURFEL_FLOAT or IBAO_SURFEL_PACKED"
#endif
#if IBAO_MIP_LEVELS > MAX_MIP_LEVELS
#error "IBAO_MIP_LEVELS exceeds the levels a trace can name (MAX_MIP_LEVELS, common.h)"
#endif
#if IBAO_LOCAL_TILE
#if LANES != 1
#error "the local-memory tile is a GPU variant: one pixel per work-item (LANES=1)"
#endif
#define TILE_W (GROUP_W + 2 * IBAO_LOCAL_TILE)
#define TILE_H (GROUP_H + 2 * IBAO_LOCAL_TILE)
#define TILE_ATTRIBUTES __attribute__((reqd_work_group_size(GROUP_W, GROUP_H, 1)))
/* Tile texels each work-item copies, at most. */
#define TILE_LOADS ((TILE_W * TILE_H + GROUP_W * GROUP_H - 1) / (GROUP_W * GROUP_H))
#else
#define TILE_ATTRIBUTES
#endif

/* The receiver term sat(g (n_p . v^ - bias)) takes its gain g from the host:
 * with Bunnell's form factor 2 (he uses 4; 2 was closer to the ray-traced
 * reference, README "Defaults"), with the disk's 1 / (1 - bias). */
/* c in A_q: a grazing surfel stands for at most 1 / IBAO_MIN_VIEW_COSINE pixel areas (from the host:
 * 0.0625 by default, the paper's variant 0.2). */
#ifndef IBAO_MIN_VIEW_COSINE
#error "ibao.cl needs IBAO_MIN_VIEW_COSINE from the host (ibao_cl/ibao.py)"
#endif
/* Occluders fade out linearly over the last FADE_WIDTH * R before the radius R:
 * nearly the reference's hard cut at R, without popping. */
#define FADE_WIDTH 0.05f

#if IBAO_SURFEL == IBAO_SURFEL_FLOAT
/* A surfel texel: (depth, world area per pixel); depth 0 marks no surface. */
typedef float2 surfel;
#else
/* A packed surfel texel (see IBAO_SURFEL above): depth bits, tilt code. */
typedef uint surfel;
/* The depth keeps the high 24 bits of its float, rounded at bit 8 (a carry into the exponent is the
 * correct rounding); the tilt t in [2^-4, 2^4) keeps its float's exponent and top 5 mantissa bits,
 * rounded at bit 18: (bits >> 18) - TILT_CODE_BIAS is 0..255 over that range. */
#define SURFEL_DEPTH_MASK 0xffffff00u
#define SURFEL_DEPTH_ROUND 0x80u
#define TILT_CODE_MASK 0xffu
#define TILT_SHIFT 18
#define TILT_ROUND (1u << (TILT_SHIFT - 1))
#define TILT_CODE_BIAS ((127 - 4) << 5) /* the code of 2^-4: exponent 127 - 4, mantissa 0 */

/* A pixel footprint over fx fy at depth d, the unit of the tilt: d^2 (pinhole), 1 (orthographic); 0 where
 * d = 0 (no surface: an empty texel's area is 0, as the mip chain's sums need). */
inline vfloat unit_footprint(const vfloat d) {
#if IBAO_ORTHO
    return v_select(d > 0.0f, (vfloat)1.0f, (vfloat)0.0f);
#else
    return d * d;
#endif
}

inline vfloat packed_depth(const vuint w) { return v_as_float(w & SURFEL_DEPTH_MASK); }
inline vfloat packed_tilt(const vuint w) { return v_as_float(((w & TILT_CODE_MASK) + TILT_CODE_BIAS) << TILT_SHIFT); }

/* The high 24 bits of a packed word: depth d (> 0), rounded. */
inline vuint packed_depth_bits(const vfloat d) { return (v_as_uint(d) + SURFEL_DEPTH_ROUND) & SURFEL_DEPTH_MASK; }

/* The word of depth d (> 0) and tilt t (> 0) where `surf`, else 0. */
inline vuint pack_surfel(const vint surf, const vfloat d, const vfloat t) {
    const vuint depth_bits = packed_depth_bits(d);
    const vint code = v_as_int((v_as_uint(t) + TILT_ROUND) >> TILT_SHIFT) - TILT_CODE_BIAS;
    const vuint clamped = v_as_uint(v_min(v_max(code, (vint)0), (vint)TILT_CODE_MASK));
    return v_select(surf, depth_bits | clamped, (vuint)0u);
}
#endif

/* LOAD_SURFEL_IF(mask, buf, p, i, safe, col, row, d, u): surfel i of p (texel (col, row) of buffer
 * buf) where mask holds, else 0 (or surfel `safe`: common.h's LOAD_FIELD_IF): its depth d and its
 * area u in units of SURFEL_AREA_UNIT (float texels:
 * world area per pixel, unit 1; packed: unit_footprint(d) t, unit 1 / (fx fy)).
 * LOAD_OWN_SURFEL_DEPTH: the depth alone of the work-item's own pixels (packed: OWN_TEXELS, common.h). */
#if IBAO_SURFEL == IBAO_SURFEL_FLOAT
#define LOAD_SURFEL_IF(mask, buf, p, i, safe, col, row, d, u) LOAD_PAIR_IF(mask, buf, p, i, safe, col, row, d, u)
#define LOAD_OWN_SURFEL_DEPTH(p) LOAD_FIELD_IF(vfloat, live, BUF_DEPTH, p, l.index, l.index, .x, l.j, l.i)
#define SURFEL_AREA_UNIT(cam) 1.0f
#define SURFEL_FIELDS(s, d, u) ((d) = (s).x, (u) = (s).y)
#else
#define LOAD_SURFEL_IF(mask, buf, p, i, safe, col, row, d, u)           \
    do {                                                                \
        const vuint word_ = LOAD_U_IF(mask, buf, p, i, safe, col, row); \
        d = packed_depth(word_);                                        \
        u = unit_footprint(d) * packed_tilt(word_);                     \
    } while (0)
#define LOAD_OWN_SURFEL_DEPTH(p) \
    packed_depth(OWN_TEXELS(vuint, LOAD_U_IF(live, BUF_DEPTH, p, l.index, l.index, l.j, l.i), p))
#define SURFEL_AREA_UNIT(cam) ((cam).inv_fx * (cam).inv_fy)
#define SURFEL_FIELDS(s, d, u) ((d) = packed_depth(s), (u) = unit_footprint(d) * packed_tilt(s))
#endif

__kernel void ibao_surfels(__global const float *depth,   /* linear view depth, `pitch` per row */
                           __global const uint *normals,  /* octahedral view-space normals */
                           __global surfel *surfels,      /* out: (depth, area per pixel) */
                           CAMERA_PARAMS
                           TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    LOAD_PIXEL_DEPTH(depth);
    LOAD_PIXEL_NORMAL(n, normals);
    const vec3 q = pixel_point(cam, l, d);
#if IBAO_SURFEL == IBAO_SURFEL_FLOAT
    const vfloat area = pixel_footprint(cam, d) / v_max(view_cosine(n, q), (vfloat)IBAO_MIN_VIEW_COSINE);
    STORE_PAIRS(surfels, l, v_select(surf, d, (vfloat)0.0f), v_select(surf, area, (vfloat)0.0f));
#else
    const vfloat tilt = 1.0f / v_max(view_cosine(n, q), (vfloat)IBAO_MIN_VIEW_COSINE);
    STORE_AT(vuint, surfels, l.store, pack_surfel(surf, d, tilt));
#endif
}

/* Child (d_c, a_c) of a parent, `inside` level m, into the area-weighted sums. */
inline void add_child(const vint inside, const vfloat d_c, const vfloat a_c, vfloat *area_sum, vfloat *depth_sum) {
    const vfloat a_used = v_select(inside, a_c, (vfloat)0.0f);
    *area_sum = *area_sum + a_used;
    *depth_sum = *depth_sum + a_used * v_select(inside, d_c, (vfloat)0.0f);
}

/* One level of the surfel mip chain: level m + 1 (width x height texels at dst_base, `pitch` per
 * row) from level m = src_level (src_width x src_height at src_base, src_pitch per row) of `chain`;
 * children outside level m weigh 0 (see "The surfel mip chain" above). */
__kernel void ibao_surfel_mip(__global surfel *chain, const int src_base, const int src_width,
                              const int src_height, const int src_pitch, const int src_level,
                              const int dst_base, IMAGE_PARAMS
                              TRACE_ARG) {
    BEGIN_PIXEL();
    __global const surfel *src = chain + src_base;
    vfloat area_sum = 0.0f, depth_sum = 0.0f;
#if LANES > 1 && IBAO_SURFEL == IBAO_SURFEL_PACKED
    /* Where every child of the work-item's LANES parents lies in level m (all but the level's edges), each
     * child row (2 LANES texels) is two vector loads, the children c = 0, 1 their even and odd lanes: the
     * texels the gathers below read, in the same order, so the same sums. */
    const int j0 = (int)get_global_id(0) * LANES;
    if (l.whole && 2 * (j0 + LANES) <= src_width && 2 * l.i + 1 < src_height) {
        for (int c = 0; c < 4; ++c) {
            const int at = (2 * l.i + (c >> 1)) * src_pitch + 2 * j0;
            const vuint first = ROW_U(src, at), second = ROW_U(src, at + LANES);
            const vuint word = (c & 1) ? (vuint)(first.odd, second.odd) : (vuint)(first.even, second.even);
            const vfloat d_c = packed_depth(word);
            add_child((vint)-1, d_c, unit_footprint(d_c) * packed_tilt(word), &area_sum, &depth_sum);
        }
    } else
#endif
    {
        for (int c = 0; c < 4; ++c) {
            const vint cx = 2 * l.j + (c & 1);
            const int cy = 2 * l.i + (c >> 1);
            const vint inside = (cx < src_width) & ALL_LANES(live && cy < src_height);
            vfloat d_c, a_c;
            LOAD_SURFEL_IF(inside, BUF_MIP(src_level), src, cy * src_pitch + cx, (vint)0, cx, cy, d_c, a_c);
            TRACE_FETCH_AT(c, inside, BUF_MIP(src_level), cx, cy);
            add_child(inside, d_c, a_c, &area_sum, &depth_sum);
        }
    }
    const vint surf = area_sum > 0.0f;
    const vfloat d = depth_sum / v_select(surf, area_sum, (vfloat)1.0f);
    /* Traced builds launch over the frame's grid (the trace's geometry): work-items beyond the level store nothing. */
    if (live) {
#if IBAO_SURFEL == IBAO_SURFEL_FLOAT
        STORE_PAIRS(chain + dst_base, l, v_select(surf, d, (vfloat)0.0f), area_sum * 0.25f);
#else
        /* The tilt relative to the depth as stored: the decoded area is then sum(u_c) / 4. */
        const vfloat stored_d = v_as_float(packed_depth_bits(d));
        const vfloat tilt = area_sum * 0.25f / v_select(surf, unit_footprint(stored_d), (vfloat)1.0f);
        STORE_AT(vuint, chain + dst_base, l.store, pack_surfel(surf, d, tilt));
#endif
    }
}

__kernel TILE_ATTRIBUTES void ibao(__global const surfel *surfels, /* (depth, area per pixel), `pitch` per row */
                   __global const uint *normals,   /* octahedral view-space normals */
                   __global float *ao,             /* out: ambient accessibility (interleaved: open^(1/8)) */
                   __constant const float *pattern, /* offsets in the unit disk (see IBAO_INTERLEAVED) */
#if IBAO_INTERLEAVED
                   __constant const float *share_weights, /* per sample k: its share of the region, times NS */
#endif
#if IBAO_MIP_LEVELS
                   const int coarse_base,  /* the chain's level 1: first texel, */
                   const int coarse_pitch, /* row pitch of levels 1..L, texels, */
                   const int coarse_rows,  /* and 2 R1 (level m from row coarse_rows - (coarse_rows >> (m - 1))) */
#endif
                   CAMERA_PARAMS,
                   const float radius,        /* R, world units */
                   const float max_radius_px, /* upper bound of the region radius, pixels */
                   const float bias,          /* receiver cosine below which nothing occludes */
                   const float gain           /* receiver gain g */
#if !IBAO_INTERLEAVED /* the fixed pattern maps here, the interleaved one in ibao_deinterleave_columns */
                   , const float strength,    /* multiplier of the summed occlusion */
                   const int power_whole,     /* final exponent: power_whole + power_eighths / 8 */
                   const int power_eighths
#endif
                   TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    const vfloat d_raw = LOAD_OWN_SURFEL_DEPTH(surfels);
    TRACE_FETCH_AT(0, live, BUF_DEPTH, l.j, l.i);
    const vint surf = d_raw > 0.0f;
    const vfloat d = v_select(surf, d_raw, (vfloat)1.0f); /* finite arithmetic on empty lanes */
    LOAD_PIXEL_NORMAL(n_p, normals);
    /* The pixel's centre in pixels (the paper's v is Q - P: to_q below). */
    const vfloat centre_x = v_float(l.j) + 0.5f, centre_y = (float)l.i + 0.5f;
    const vec3 p = unproject(cam, centre_x, centre_y, d);

#if IBAO_LOCAL_TILE
    /* The group's block of surfels, apron included, in local memory. */
    __local surfel tile[TILE_W * TILE_H];
    const int tile_x0 = (int)get_group_id(0) * GROUP_W - IBAO_LOCAL_TILE;
    const int tile_y0 = (int)get_group_id(1) * GROUP_H - IBAO_LOCAL_TILE;
    /* Every work-item of the group, padding included, loads its share (the n-th texel it copies is at
     * trace slot 2 + n); texels outside the image are not loaded and read as 0. */
    int n = 0;
    for (int t = (int)(get_local_id(1) * GROUP_W + get_local_id(0)); t < TILE_W * TILE_H; t += GROUP_W * GROUP_H) {
        const int tx = tile_x0 + t % TILE_W, ty = tile_y0 + t / TILE_W;
        const int in_image = tx >= 0 && ty >= 0 && tx < width && ty < height;
        const int at = ty * pitch + tx;
        tile[t] = LOAD_FIELD_IF(surfel, in_image, BUF_DEPTH, surfels, at, at, , tx, ty);
        TRACE_FETCH_AT(2 + n, in_image, BUF_DEPTH, tx, ty);
        ++n;
    }
    barrier(CLK_LOCAL_MEM_FENCE);
#endif

    /* Step 1: the bounded 2-D region; each sample's share of it is
     * pi r^2 / NS pixels, and A_q / pi = (r^2 / NS) a_q. */
#if IBAO_MIP_LEVELS
    /* The mip chain keeps every level's footprint within max_radius_px texels; (r / max_radius_px)^2
     * scales a sample's squared offset into its level's test. */
    const vfloat r_px = v_min(radius * pixels_per_unit(cam, d), (vfloat)(max_radius_px * (float)(1 << IBAO_MIP_LEVELS)));
    const vfloat reach_scale = r_px * r_px * (1.0f / (max_radius_px * max_radius_px));
#else
    const vfloat r_px = v_min(radius * pixels_per_unit(cam, d), (vfloat)max_radius_px);
#endif
    /* The region's share per sample, in the surfels' area unit (1 for float texels: the same bits). */
    const vfloat share = r_px * r_px / (float)NS * SURFEL_AREA_UNIT(cam);
    /* Receiver and fade terms with their constants folded in:
     *   sat(g (n_p . v^ - bias)) = sat((g n_p) . v / |v| - g bias),
     *   sat((R - |v|) / w)       = sat(R / w - |v| / w),   w = FADE_WIDTH R. */
    const vec3 n_gain = make_vec3(gain * n_p.x, gain * n_p.y, gain * n_p.z);
    const float gain_bias = gain * bias;
    const float inv_fade = 1.0f / (FADE_WIDTH * radius);
    const float fade_at = radius * inv_fade;

    vfloat open = 1.0f; /* prod_q (1 - occ_q) */
#if IBAO_INTERLEAVED && LANES > 1
    /* This row of the tile: its columns' offsets are float8 (x0..x3, y0..y3) per sample. */
    __constant const float8 *tile_row = (__constant const float8 *)pattern + (l.i % 4) * NS;
#endif
    /* The samples go in chunks of SAMPLE_CHUNK: step 1 finds every texel of a chunk before step 2 reads
     * any, so that a chunk's reads and form factors overlap instead of each sample waiting on its own
     * address arithmetic (docs/PERFORMANCE.md, "Addresses first"). Each sample's operations are the
     * same, in the same order: the same bits. */
    for (int k0 = 0; k0 < NS; k0 += SAMPLE_CHUNK) {
        /* Per sample of the chunk: whether it counts (a surface pixel, q in the image, not p's own texel),
         * its texel in `surfels` (with the chain: on q's level; p's own where it does not count) and the
         * texel's centre in pixels; with one lane also q's pixel, its texel on its level and the level
         * (for the local tile and the traces). */
        vint insides[SAMPLE_CHUNK], indices[SAMPLE_CHUNK];
        vfloat centres_x[SAMPLE_CHUNK], centres_y[SAMPLE_CHUNK];
#if LANES == 1
        vint columns[SAMPLE_CHUNK], rows[SAMPLE_CHUNK], level_columns[SAMPLE_CHUNK], level_rows[SAMPLE_CHUNK],
            levels[SAMPLE_CHUNK];
#endif
        for (int c = 0; c < SAMPLE_CHUNK && k0 + c < NS; ++c) {
            const int k = k0 + c;
#if IBAO_INTERLEAVED && LANES == 1
            const int b = l.j % 4;
            const float off_x = pattern[(l.i % 4 * NS + k) * 8 + b], off_y = pattern[(l.i % 4 * NS + k) * 8 + 4 + b];
#elif IBAO_INTERLEAVED
            const float8 both = tile_row[k];
#if LANES == 4
            const vfloat off_x = both.lo, off_y = both.hi;
#elif LANES == 8
            const vfloat off_x = (vfloat)(both.lo, both.lo), off_y = (vfloat)(both.hi, both.hi);
#else
            const vfloat off_x = (vfloat)(both.lo, both.lo, both.lo, both.lo);
            const vfloat off_y = (vfloat)(both.hi, both.hi, both.hi, both.hi);
#endif
#else
            const float off_x = pattern[2 * k], off_y = pattern[2 * k + 1];
#endif
            const vfloat qxf = v_floor(centre_x + r_px * off_x); /* texel column and row of q */
            const vfloat qyf = v_floor(centre_y + r_px * off_y);
            const vint qx = v_int(qxf), qy = v_int(qyf);
#if IBAO_MIP_LEVELS
            /* q's level m = ceil(log4 x), x = (rho / max_radius_px)^2, clamped to [0, L]: ceil(log2 x) is
             * the exponent of x's bits less one ulp (an exact power of two falls below), and
             * ceil(log4 x) = ceil(ceil(log2 x) / 2).  Then its texel (lx, ly) on level m and the
             * texel's index in the chain (level 0: the frame's rows; level m >= 1: its rows of the stack;
             * a shift by -1 is one by 31 in OpenCL, and level 0 selects it away). */
            const vfloat x_reach = reach_scale * (off_x * off_x + off_y * off_y);
            const vint log2_ceil = ((v_as_int(x_reach) - 1) >> 23) - 126;
            const vint level = v_min(v_max((log2_ceil + 1) >> 1, (vint)0), (vint)IBAO_MIP_LEVELS);
            const vint lx = qx >> level, ly = qy >> level;
            const vint coarse = level > 0;
            const vint chain_row = v_select(coarse, (vint)coarse_rows - ((vint)coarse_rows >> (level - 1)) + ly, ly);
            const vint level_index = v_select(coarse, (vint)coarse_base, (vint)0) +
                                     chain_row * v_select(coarse, (vint)coarse_pitch, (vint)pitch) + lx;
            const vint own_x = l.j >> level, own_y = (vint)l.i >> level;
            const vfloat texel = v_float((vint)1 << level); /* the level's texel, in pixels */
#else
            const vint lx = qx, ly = qy, own_x = l.j, own_y = l.i;
            const int level = 0;
#endif
            const vint inside = surf & (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height) &
                                ((lx != own_x) | (ly != own_y));
            /* Sample k's texel for step 2 (its centre as step 2 reads it: the same operations, the same bits). */
            insides[c] = inside;
#if IBAO_MIP_LEVELS
            indices[c] = v_select(inside, level_index, l.index);
            centres_x[c] = (v_float(lx) + 0.5f) * texel;
            centres_y[c] = (v_float(ly) + 0.5f) * texel;
#else
            indices[c] = v_select(inside, qy * pitch + qx, l.index);
            centres_x[c] = qxf + 0.5f;
            centres_y[c] = qyf + 0.5f;
#endif
#if LANES == 1
            columns[c] = qx;
            rows[c] = qy;
            level_columns[c] = lx;
            level_rows[c] = ly;
            levels[c] = level;
#endif
        }
        for (int c = 0; c < SAMPLE_CHUNK && k0 + c < NS; ++c) {
            const int k = k0 + c;
            const vint inside = insides[c];
#if LANES == 1
            const vint qx = columns[c], qy = rows[c], lx = level_columns[c], ly = level_rows[c], level = levels[c];
#endif
#if IBAO_LOCAL_TILE && IBAO_MIP_LEVELS
            /* Level 0 lies within max_radius_px + 1 < apron of p, in the tile; coarser levels are global. */
            vfloat d_q, a_q;
            if (level == 0) {
                const surfel s_q = tile[inside ? (qy - tile_y0) * TILE_W + (qx - tile_x0) : 0];
                SURFEL_FIELDS(s_q, d_q, a_q);
            } else {
                LOAD_SURFEL_IF(PRESELECTED(inside), BUF_MIP(level), surfels, indices[c], l.index, lx, ly, d_q, a_q);
                TRACE_FETCH_AT(2 + TILE_LOADS + k, inside, BUF_MIP(level), lx, ly);
            }
#elif IBAO_LOCAL_TILE
            /* |q - p| <= max_radius_px + 1 < apron: inside lanes read inside the tile. */
            const int q_tile = inside ? (qy - tile_y0) * TILE_W + (qx - tile_x0) : 0;
            const surfel s_q = tile[q_tile];
            vfloat d_q, a_q;
            SURFEL_FIELDS(s_q, d_q, a_q);
#else
            vfloat d_q, a_q;
            LOAD_SURFEL_IF(PRESELECTED(inside), BUF_MIP(level), surfels, indices[c], l.index, lx, ly, d_q, a_q);
            TRACE_FETCH_AT(2 + k, inside, BUF_MIP(level), lx, ly);
#endif
            const vint use = inside & (d_q > 0.0f);
#if IBAO_INTERLEAVED
            const vfloat share_k = share * share_weights[k]; /* sample k's ring's share of the region */
#else
            const vfloat share_k = share;
#endif

            /* Step 2: the surfel of sample q at its texel's centre (lanes that do not use q compute
             * values that the final select discards, NaN included). */
            const vec3 q = unproject(cam, centres_x[c], centres_y[c], d_q);

            /* Step 3: the form factor of the surfel as seen from p, with one
             * division for it and for 1/|v| (A/pi = share_k * a_q):
             *   Bunnell's 1 - 1/sqrt(1 + A/(pi |v|^2)) = 1 - |v| / sqrt(|v|^2 + A/pi),
             *   the disk's A / (pi |v|^2 + A) = (A/pi) / (|v|^2 + A/pi). */
            const vec3 to_q = v3_sub(q, p);
            const vfloat dist2 = v3_dot(to_q, to_q);
            const vfloat dist = v_sqrt(dist2);
#if IBAO_FORM == IBAO_FORM_BUNNELL
            const vfloat reach = v_sqrt(dist2 + share_k * a_q);
            const vfloat inv = 1.0f / (dist * reach);
            const vfloat inv_dist = reach * inv;
            const vfloat form = 1.0f - dist2 * inv;
#else
            const vfloat area_pi = share_k * a_q;
            const vfloat spread = dist2 + area_pi;
            const vfloat inv = 1.0f / (dist * spread);
            const vfloat inv_dist = spread * inv;
            const vfloat form = area_pi * dist * inv;
#endif
            const vfloat receiver = v_sat(v3_dot(n_gain, to_q) * inv_dist - gain_bias);
            const vfloat fade = v_sat(fade_at - dist * inv_fade);
            const vfloat occ = v_select(use, form * receiver * fade, (vfloat)0.0f);
            open = open * (1.0f - occ);
        }
    }
#if IBAO_INTERLEAVED
    /* open^(1/8) for the filter, whose columns pass maps it (ibao_deinterleave_columns). */
    STORE_LANES(ao, l, v_select(surf, v_sqrt(v_sqrt(v_sqrt(open))), (vfloat)1.0f));
#else
    const vfloat occlusion = 1.0f - open;
    /* The final exponent (v_power_eighths, common.h). */
    const vfloat x = v_sat(1.0f - strength * occlusion);
    const vfloat accessible = v_power_eighths(x, power_whole, power_eighths);
    STORE_LANES(ao, l, v_select(surf, accessible, (vfloat)1.0f));
#endif
}

/* ---- the de-interleaving filter of IBAO_INTERLEAVED ---------------------------
 *
 * Two 5-tap passes, rows (ibao_deinterleave_rows) then columns
 * (ibao_deinterleave_columns), each
 *   A'_p = sum_t w_t T(|d_q - d_p| / (d_p tolerance)) A_q / sum_t (same weights),
 * with w = (0.5, 1, 1, 1, 0.5) -- every column (row) of the 4x4 tile weighs
 * the same -- and Tukey's biweight T(x) = (1 - x^2)^2 for x < 1, else 0, so
 * that nothing blurs across a depth edge.  Together they average the 16 slots
 * of the tile (the 8 patterns, twice each) on a surface; separable, 10 taps
 * instead of the 25 of a 5x5 window (docs/TUNING.md, "IBAO estimator study").
 * Lane-vector work-items whose whole window lies in the row read each tap as
 * one vector (the columns pass always does); the others gather with clamped
 * indices, and with LANES = 1 (GPUs, traced builds) a pixel loads only the
 * taps it uses (READ_TAP): same values where used, masked alike.
 * Empty pixels neither contribute nor change (A = 1).  The filter averages
 * the sampling pass's s = open^(1/8); the columns pass then maps the mean:
 *   open' = mean(s)^8,  A = sat(1 - strength (1 - open'))^power.
 */
/* FILTER_TAPS taps, the two at the ends weighing FILTER_END_WEIGHT and the others 1: the host's
 * DEINTERLEAVE_TAPS (ibao_cl/ibao.py), the one place they are written. */
#if !defined(FILTER_TAPS) || !defined(FILTER_END_WEIGHT)
#error "ibao.cl needs FILTER_TAPS and FILTER_END_WEIGHT from the host (ibao_cl/ibao.py, DEINTERLEAVE_TAPS)"
#endif

inline float tap_weight(const int t) { return (t == 0 || t == FILTER_TAPS - 1) ? FILTER_END_WEIGHT : 1.0f; }

/* Tap t (q's depth d_q and AO a_q, `inside` the image) into the sums: its weight is
 * tap_weight(t) times the depth term (common.h, depth_weight), 0 where q has no surface. */
inline void add_tap(const int t, const vint inside, const vfloat d_q, const vfloat a_q, const vfloat d,
                    const vfloat inv_tolerance, vfloat *weight_sum, vfloat *value_sum) {
    const vint use = inside & HAS_SURFACE(d_q);
    const vfloat w = v_select(use, depth_weight(d_q, d, inv_tolerance, tap_weight(t)), (vfloat)0.0f);
    *weight_sum = *weight_sum + w;
    *value_sum = *value_sum + w * v_select(use, a_q, (vfloat)0.0f);
}

/* Tap t read texel by texel (edges; every tap with LANES = 1): q's depth where
 * inside, its AO where it has a surface as well; index q_index (lanes that skip: safe). */
#define READ_TAP(t, inside, q_index, safe, qx, qy, d_q, a_q)                          \
    do {                                                                              \
        d_q = LOAD_F_IF(inside, BUF_DEPTH, depth, q_index, safe, qx, qy);             \
        TRACE_FETCH_AT(1 + 2 * (t), inside, BUF_DEPTH, qx, qy);                       \
        const vint has_ = (inside) & HAS_SURFACE(d_q);                                \
        a_q = LOAD_F_IF(has_, BUF_AO, ao_in, q_index, safe, qx, qy);                  \
        TRACE_FETCH_AT(2 + 2 * (t), has_, BUF_AO, qx, qy);                            \
    } while (0)

__kernel void ibao_deinterleave_rows(__global const float *ao_in, __global const float *depth,
                                     __global float *ao_out, IMAGE_PARAMS,
                                     const float tolerance TRACE_ARG) {
    BEGIN_PIXEL();
    LOAD_PIXEL_DEPTH(depth);
    const vfloat inv_tolerance = 1.0f / (d * tolerance);
#if LANES > 1
    const int row = l.i * pitch, j0 = (int)get_global_id(0) * LANES;
    const int whole = j0 >= FILTER_TAPS / 2 && j0 + LANES + FILTER_TAPS / 2 <= pitch;
#endif
    vfloat weight_sum = 0.0f, value_sum = 0.0f;
    for (int t = 0; t < FILTER_TAPS; ++t) {
        const int dx = t - FILTER_TAPS / 2;
        const vint qx = l.j + dx;
        const vint inside = surf & (qx >= 0) & (qx < width);
        vfloat d_q, a_q;
#if LANES > 1
        if (whole) {
            d_q = ROW_F(depth, row + j0 + dx);
            a_q = ROW_F(ao_in, row + j0 + dx);
        } else
#endif
        {
            READ_TAP(t, inside, l.index + dx, l.index, qx, l.i, d_q, a_q);
        }
        add_tap(t, inside, d_q, a_q, d, inv_tolerance, &weight_sum, &value_sum);
    }
    /* The centre weighs 1 on surfaces, so weight_sum > 0 there. */
    const vfloat filtered = value_sum / v_select(surf, weight_sum, (vfloat)1.0f);
    STORE_LANES(ao_out, l, v_select(surf, filtered, (vfloat)1.0f));
}

__kernel void ibao_deinterleave_columns(__global const float *ao_in, __global const float *depth,
                                        __global float *ao_out, IMAGE_PARAMS,
                                        const float tolerance,
                                        const float strength,  /* the contrast map (as ibao's fixed pattern) */
                                        const int power_whole,
                                        const int power_eighths TRACE_ARG) {
    BEGIN_PIXEL();
    LOAD_PIXEL_DEPTH(depth);
    const vfloat inv_tolerance = 1.0f / (d * tolerance);
    vfloat weight_sum = 0.0f, value_sum = 0.0f;
    for (int t = 0; t < FILTER_TAPS; ++t) {
        const int qy = l.i + t - FILTER_TAPS / 2;
        const int in_rows = qy >= 0 && qy < height;
        const int at = (in_rows ? qy : l.i) * pitch; /* the row stays inside the image */
        const vint inside = surf & ALL_LANES(in_rows);
        vfloat d_q, a_q;
#if LANES > 1
        d_q = ROW_F(depth, at + (int)get_global_id(0) * LANES);
        a_q = ROW_F(ao_in, at + (int)get_global_id(0) * LANES);
#else
        READ_TAP(t, inside, at + l.j, at + l.j, l.j, qy, d_q, a_q);
#endif
        add_tap(t, inside, d_q, a_q, d, inv_tolerance, &weight_sum, &value_sum);
    }
    const vfloat mean_root = value_sum / v_select(surf, weight_sum, (vfloat)1.0f);
    /* The contrast map of open' = mean_root^8 (three squarings) -- v_power_eighths, common.h. */
    const vfloat squared = mean_root * mean_root;
    const vfloat fourth = squared * squared;
    const vfloat x = v_sat(1.0f - strength * (1.0f - fourth * fourth));
    const vfloat accessible = v_power_eighths(x, power_whole, power_eighths);
    STORE_LANES(ao_out, l, v_select(surf, accessible, (vfloat)1.0f));
}
