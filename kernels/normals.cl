/* normals.cl -- the normal buffer every AO kernel reads (docs/CONVENTIONS.md section 1).
 *
 * reconstruct_normals: view-space normals from depth alone.  Per pixel the
 *   horizontal tangent is the shorter of the right and left position
 *   differences and the vertical tangent the shorter of the up and down ones,
 *   so that a depth edge does not bend the normal; n = normalize(dx x dy),
 *   turned toward the camera.  Without a usable neighbour on one axis the
 *   normal faces the camera.
 * pack_normals: normals given by the caller, normalised and turned toward the
 *   camera (zero, non-finite or missing normals face the camera).
 * Both write the octahedral 32-bit texels of common.h.
 *
 * With IBAO_TRACE (common.h, "global loads and fetch tracing"), TRACE_STRIDE = 5
 * for reconstruct_normals (slot 0 the pixel's depth, 1-4 its left, right, upper
 * and lower neighbours) and 4 for pack_normals (slot 0 the depth, 1-3 the
 * given normal's x, y, z, traced as buffer 1).
 */
#include "common.h"

/* Unit vector from view-space point p toward the camera. */
inline vec3 toward_camera(vec3 p) {
#if IBAO_ORTHO
    return make_vec3((vfloat)0.0f, (vfloat)0.0f, (vfloat)1.0f);
#else
    const vfloat inv = 1.0f / v_sqrt(v3_dot(p, p));
    return make_vec3(-p.x * inv, -p.y * inv, -p.z * inv);
#endif
}

/* Whether n faces away from the camera at p: a pinhole sees p from the origin
 * (n . p > 0), an orthographic camera along -z from everywhere (n . z < 0; n . p
 * would flip the normals of steep faces off the axis, whose planes pass on the
 * far side of the origin). */
inline vint faces_away(vec3 n, vec3 p) {
#if IBAO_ORTHO
    return n.z < 0.0f;
#else
    return v3_dot(n, p) > 0.0f;
#endif
}

/* n / |n| turned to face the camera at p; `fallback` where n is unusable. */
inline vec3 facing_unit(vec3 n, vec3 p, vint usable) {
    const vfloat len2 = v3_dot(n, n);
    const vint ok = usable & (len2 > 0.0f) & (len2 < INFINITY);
    const vfloat inv = 1.0f / v_sqrt(v_select(ok, len2, (vfloat)1.0f));
    const vfloat flip = v_select(faces_away(n, p), (vfloat)-inv, (vfloat)inv);
    const vec3 cam = toward_camera(p);
    return make_vec3(v_select(ok, n.x * flip, cam.x), v_select(ok, n.y * flip, cam.y),
                     v_select(ok, n.z * flip, cam.z));
}

/* The shorter of the forward difference (next - centre) and the backward one
 * (centre - previous) among those whose neighbour has a surface. */
inline vec3 shorter_difference(vec3 prev, vint prev_ok, vec3 centre, vec3 next, vint next_ok,
                               vint *found) {
    const vec3 fwd = v3_sub(next, centre), bwd = v3_sub(centre, prev);
    const vint take_fwd = next_ok & (!prev_ok | (v3_dot(fwd, fwd) <= v3_dot(bwd, bwd)));
    *found = next_ok | prev_ok;
    return make_vec3(v_select(take_fwd, fwd.x, bwd.x), v_select(take_fwd, fwd.y, bwd.y),
                     v_select(take_fwd, fwd.z, bwd.z));
}

__kernel void reconstruct_normals(__global const float *depth, /* linear view depth, `pitch` per row */
                                  __global uint *normals,      /* out: octahedral normals */
                                  CAMERA_PARAMS
                                  TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    LOAD_PIXEL_DEPTH(depth);
    const vfloat u = v_float(l.j) + 0.5f, v = (float)l.i + 0.5f;
    const vec3 p = unproject(cam, u, v, d);

    /* Neighbours left, right, up (row i - 1) and down (row i + 1). */
    const vint has_left = surf & (l.j > 0), has_right = surf & (l.j < width - 1);
    const vint has_up = surf & ALL_LANES(l.i > 0), has_down = surf & ALL_LANES(l.i < height - 1);
    const vfloat d_left = LOAD_F_IF(has_left, BUF_DEPTH, depth, l.index - 1, l.index, l.j - 1, l.i);
    TRACE_FETCH_AT(1, has_left, BUF_DEPTH, l.j - 1, l.i);
    const vfloat d_right = LOAD_F_IF(has_right, BUF_DEPTH, depth, l.index + 1, l.index, l.j + 1, l.i);
    TRACE_FETCH_AT(2, has_right, BUF_DEPTH, l.j + 1, l.i);
    const vfloat d_up = LOAD_F_IF(has_up, BUF_DEPTH, depth, l.index - pitch, l.index, l.j, l.i - 1);
    TRACE_FETCH_AT(3, has_up, BUF_DEPTH, l.j, l.i - 1);
    const vfloat d_down = LOAD_F_IF(has_down, BUF_DEPTH, depth, l.index + pitch, l.index, l.j, l.i + 1);
    TRACE_FETCH_AT(4, has_down, BUF_DEPTH, l.j, l.i + 1);
    const vint ok_left = has_left & HAS_SURFACE(d_left), ok_right = has_right & HAS_SURFACE(d_right);
    const vint ok_up = has_up & HAS_SURFACE(d_up), ok_down = has_down & HAS_SURFACE(d_down);

    const vec3 left = unproject(cam, u - 1.0f, v, v_select(ok_left, d_left, d));
    const vec3 right = unproject(cam, u + 1.0f, v, v_select(ok_right, d_right, d));
    const vec3 up = unproject(cam, u, v - 1.0f, v_select(ok_up, d_up, d));
    const vec3 down = unproject(cam, u, v + 1.0f, v_select(ok_down, d_down, d));

    vint found_x, found_y;
    /* dx runs toward +u (right), dy toward -v (up): dx x dy faces the camera. */
    const vec3 dx = shorter_difference(left, ok_left, p, right, ok_right, &found_x);
    const vec3 dy = shorter_difference(down, ok_down, p, up, ok_up, &found_y);
    const vec3 n = make_vec3(dx.y * dy.z - dx.z * dy.y, dx.z * dy.x - dx.x * dy.z, dx.x * dy.y - dx.y * dy.x);
    const vec3 unit = facing_unit(n, p, surf & found_x & found_y);
    const vuint packed = oct_encode(unit);
    STORE_AT(vuint, normals, l.store, packed);
}

__kernel void pack_normals(__global const float *depth,     /* linear view depth, `pitch` per row */
                           __global const float *given,     /* (x, y, z) per pixel, 3 `pitch` per row */
                           __global uint *normals,          /* out: octahedral normals */
                           CAMERA_PARAMS
                           TRACE_ARG) {
    BEGIN_CAMERA_PIXEL();

    LOAD_PIXEL_DEPTH(depth);
    const vec3 p = pixel_point(cam, l, d);
    const vint at = l.i * 3 * pitch + 3 * l.j;
    const vfloat nx = LOAD_F_IF(surf, BUF_NORMALS, given, at, at, l.j, l.i);
    TRACE_FETCH_AT(1, surf, BUF_NORMALS, l.j, l.i);
    const vfloat ny = LOAD_F_IF(surf, BUF_NORMALS, given, at + 1, at + 1, l.j, l.i);
    TRACE_FETCH_AT(2, surf, BUF_NORMALS, l.j, l.i);
    const vfloat nz = LOAD_F_IF(surf, BUF_NORMALS, given, at + 2, at + 2, l.j, l.i);
    TRACE_FETCH_AT(3, surf, BUF_NORMALS, l.j, l.i);
    const vec3 n = make_vec3(nx, ny, nz);
    const vuint packed = oct_encode(facing_unit(n, p, surf));
    STORE_AT(vuint, normals, l.store, packed);
}
