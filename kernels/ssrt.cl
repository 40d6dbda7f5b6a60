/* ssrt.cl -- screen-space ray-traced ambient occlusion: a brute-force ray
 * march of the depth buffer, the limit of what one depth layer allows.
 *
 * It estimates the quantity of every ibao_cl method and of the ray-traced
 * reference (docs/CONVENTIONS.md section 1),
 *   A(p) = (1/pi) int_Omega V_R(p, w) (n . w) dw,
 * by Monte Carlo with cosine-weighted directions (pdf (n . w) / pi), so that
 * A is the fraction of the RAYS rays that meet no occluder within R.  It is
 * not a fast method: it is the reference that the screen-space methods are
 * measured against when the mesh is unknown, and it is exact about what it
 * assumes of the scene --
 *   (a) the only surfaces are those the depth buffer shows, one layer;
 *   (b) each texel is a planar patch, its tangent plane through its
 *       view-space point at the texel centre with its normal, occluding only
 *       what lies behind that point;
 *   (c) each surface is a slab THICKNESS deep (world units, along the line
 *       of sight) behind what the buffer shows;
 *   (d) what lies outside the image is open.
 *
 * Per pixel p:
 *   1. P and its normal n; a tangent frame (t, b, n) of n by Duff et al.,
 *      "Building an Orthonormal Basis, Revisited", JCGT 6(1), 2017 (listing 3).
 *   2. Ray k of RAYS: the host's cosine-weighted direction about +z
 *      (a Fibonacci spiral: z^2 = 1 - (k + 1/2) / RAYS, azimuth 2 pi k / golden
 *      ratio^2, stratified in both), turned about n by this pixel's angle
 *      from a TILE x TILE noise tile, in the frame of step 1:
 *        w = t (c x - s y) + b (s x + c y) + n z.
 *   3. STEPS points along it, Q_s = P + w (s + jitter) R / STEPS, s = 0 ..
 *      STEPS - 1, with the tile's jitter in [0, 1): every distance in (0, R)
 *      is marched with equal weight over the tile.  Each Q_s is projected
 *      to its texel q (nearest, two fetches: depth and normal).  A point
 *      behind the camera or outside the image ends the march open (d).
 *   4. Q_s is occluded by q's patch when it lies behind q's tangent plane
 *      and at most THICKNESS behind it along Q_s's own line of sight (b, c).
 *      With S q's point and m its normal (facing the camera, m . S < 0):
 *        behind:  m . Q_s < m . S,
 *        depth of the plane on Q_s's line of sight
 *          pinhole:      d_plane = d_Q (m . S) / (m . Q_s)   (X = Q_s d / d_Q),
 *          orthographic: d_plane = d_Q - (m . S - m . Q_s) / m_z,
 *        occluded: d_Q - d_plane <= THICKNESS, and d_Q > d_q (behind q's own point too:
 *        a patch does not reach past the surface point it was sampled at, so the
 *        plane of the last texel before a convex edge does not cover the points
 *        in front of the face beyond the edge).
 *      The pixel's own patch never occludes (Q_s is above it: m . Q_s - m . P
 *      = (s + jitter) R/STEPS (n . w) > 0), nor does a texel without a
 *      surface, or one whose normal does not face Q_s's line of sight.
 *      The first occluder ends the march.
 *   5. A = (rays that ended open) / RAYS.  A pixel without a surface gives 1.
 *
 * Build-time constants: RAYS, STEPS, TILE, the switches of common.h.  With
 * IBAO_TRACE, TRACE_STRIDE = 2 + 2 RAYS STEPS: slot 0 is the pixel's depth,
 * slot 1 its normal, slots 2 + 2 (k STEPS + s) and the next one the depth and
 * normal of ray k's step s (unused once the ray has ended).
 */
#include "common.h"

#if !defined(RAYS) || !defined(STEPS) || !defined(TILE)
#error "ssrt.cl needs RAYS, STEPS and TILE from the host (ibao_cl/ssrt.py)"
#endif

/* A texel's normal facing a line of sight within this cosine counts as
 * edge-on: its plane is not intersected (a patch seen edge-on covers no
 * pixel area; its plane would give any depth). */
#define EDGE_ON_COSINE 1e-4f

__kernel void ssrt(__global const float *depth,       /* linear view depth, `pitch` per row */
                   __global const uint *normals,      /* octahedral view-space normals */
                   __global float *ao,                /* out: accessibility */
                   __constant const float *rays,      /* RAYS (x, y, z): cosine-weighted about +z */
                   __constant const float *noise,     /* TILE*TILE (cos, sin, jitter) */
                   CAMERA_PARAMS,
                   const float radius,    /* R, world units */
                   const float thickness  /* occluder depth behind each surface, world units */
                   TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    /* Step 1: P, n and the tangent frame (Duff et al. 2017). */
    LOAD_PIXEL_DEPTH(depth);
    LOAD_PIXEL_NORMAL(n, normals);
    const vfloat u = v_float(l.j) + 0.5f, v = (float)l.i + 0.5f;
    const vec3 p = unproject(cam, u, v, d);
    const vfloat sgn = sign_not_zero(n.z);
    const vfloat a = -1.0f / (sgn + n.z);
    const vfloat b = n.x * n.y * a;
    const vec3 tangent = make_vec3(1.0f + sgn * n.x * n.x * a, sgn * b, -sgn * n.x);
    const vec3 bitangent = make_vec3(b, sgn + n.y * n.y * a, -n.y);

    /* This pixel's turn about n and the jitter of its steps. */
    const vint tile = ((l.i % TILE) * TILE + l.j % TILE) * 3;
    const vfloat rot_c = GATHER_F(noise, tile), rot_s = GATHER_F(noise, tile + 1);
    const vfloat jitter = GATHER_F(noise, tile + 2);
    const float step = radius / (float)STEPS;

    vfloat open_rays = 0.0f;
    for (int k = 0; k < RAYS; ++k) {
        /* Step 2: the ray's direction in view space. */
        const float lx = rays[3 * k], ly = rays[3 * k + 1], lz = rays[3 * k + 2];
        const vfloat rx = rot_c * lx - rot_s * ly, ry = rot_s * lx + rot_c * ly;
        const vec3 w = make_vec3(tangent.x * rx + bitangent.x * ry + n.x * lz,
                                 tangent.y * rx + bitangent.y * ry + n.y * lz,
                                 tangent.z * rx + bitangent.z * ry + n.z * lz);
        vint marching = surf; /* neither occluded nor ended open yet */
        vint occluded = (vint)0;
        for (int s = 0; s < STEPS; ++s) {
            const int slot = 2 + 2 * (k * STEPS + s);
            /* Step 3: the point, its texel, and whether the march ends open there. */
            const vfloat t = ((float)s + jitter) * step;
            const vec3 q = make_vec3(p.x + w.x * t, p.y + w.y * t, p.z + w.z * t);
            const vfloat d_q = -q.z;
#if IBAO_ORTHO
            const vint in_front = (vint)(-1);
#else
            const vint in_front = d_q > 0.0f;
#endif
            vfloat qu, qv;
            project(cam, q, &qu, &qv); /* NaN or off-screen behind the camera: masked below */
            const vfloat qxf = v_floor(qu), qyf = v_floor(qv);
            const vint on_screen = in_front & (qxf >= 0.0f) & (qxf < (float)width) & (qyf >= 0.0f) &
                                   (qyf < (float)height);
            marching = marching & on_screen;
            const vint qx = v_int(v_select(marching, qxf, v_float(l.j)));
            const vint qy = v_int(v_select(marching, qyf, (vfloat)l.i));
            const vint q_index = qy * pitch + qx;
            const vfloat d_s = LOAD_F_IF(marching, BUF_DEPTH, depth, q_index, l.index, qx, qy);
            TRACE_FETCH_AT(slot, marching, BUF_DEPTH, qx, qy);
            const vint patch = marching & HAS_SURFACE(d_s);
            const vec3 m = oct_decode(LOAD_U_IF(patch, BUF_NORMALS, normals, q_index, l.index, qx, qy));
            TRACE_FETCH_AT(slot + 1, patch, BUF_NORMALS, qx, qy);

            /* Step 4: behind q's tangent plane, and within THICKNESS of it. */
            const vec3 sp = unproject(cam, v_float(qx) + 0.5f, v_float(qy) + 0.5f, v_select(patch, d_s, d));
            const vfloat m_s = v3_dot(m, sp), m_q = v3_dot(m, q);
#if IBAO_ORTHO
            const vint facing = m.z > EDGE_ON_COSINE;
            const vfloat d_plane = d_q - (m_s - m_q) / v_select(facing, m.z, (vfloat)1.0f);
#else
            /* m . Q = |Q| (m . unit line of sight): edge-on when it nears 0 */
            const vint facing = m_q < -EDGE_ON_COSINE * v_sqrt(v3_dot(q, q));
            const vfloat d_plane = d_q * m_s / v_select(facing, m_q, (vfloat)-1.0f);
#endif
            const vint hit = patch & facing & (m_q < m_s) & (d_q > d_s) & (d_q - d_plane <= thickness);
            occluded = occluded | hit;
            marching = marching & ~hit;
        }
        /* Step 5: count the ray if it met no occluder. */
        open_rays = open_rays + v_select(surf & ~occluded, (vfloat)1.0f, (vfloat)0.0f);
    }
    const vfloat accessible = v_sat(open_rays * (1.0f / (float)RAYS));
    STORE_LANES(ao, l, v_select(surf, accessible, (vfloat)1.0f));
}
