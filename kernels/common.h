/* common.h -- helpers shared by every ibao_cl kernel (inlined by the runtime).
 *
 * Conventions (docs/CONVENTIONS.md section 1): OpenGL view space (camera at the origin
 * looking down -z, +x right, +y up); pixel (i, j) = (row, column), row 0 at the
 * top, centre at u = j + 0.5, v = i + 0.5; depth d = -z_view > 0, and a depth
 * that is +inf, NaN or <= 0 marks a pixel with no surface.
 *
 * Lanes.  A work-item shades LANES horizontally adjacent pixels of one row,
 * with explicit OpenCL vector types (vfloat = float, float4, float8 or
 * float16).  GPUs run LANES = 1, one pixel per work-item; CPU devices run as
 * many lanes as their SIMD registers hold, because PoCL's implicit
 * work-item vectoriser gives up on kernels of this size (measured:
 * docs/PERFORMANCE.md).  The same source serves both: the code is
 * branch-free, selects with `cond ? a : b` on lane masks, and reads memory
 * through GATHER_* with indices clamped into the image.
 *
 * Every device image has `pitch` floats per row (the width rounded up to
 * whole work-groups) so that a work-item always stores all of its lanes.
 *
 * Build-time switches (-D, set by ibao_cl.runtime):
 *   LANES               1, 4, 8 or 16 pixels per work-item.
 *   IBAO_POCL_BUILTINS  1 on PoCL: math through clang builtins that inline
 *                       (PoCL's OpenCL builtins are out-of-line calls).
 *   IBAO_ORTHO          1 for an orthographic camera, 0 for a pinhole.
 *   IBAO_TRACE          1 to record every texel fetch (ibao_cl.profiler).
 *   IBAO_RECORD_LOADS   1 (tests) to record every global load as well.
 */

/* Kernels and their NumPy twins (tests/twins.py) must round alike: no fused
 * multiply-add contraction. */
#pragma OPENCL FP_CONTRACT OFF

#ifdef __clang__
/* Wide lane vectors passed to the inline helpers below change no real ABI:
 * the helpers are inlined.  Keep clang from saying so on every build. */
#pragma clang diagnostic ignored "-Wpsabi"
#endif

#ifndef LANES
#define LANES 1
#endif
#ifndef IBAO_ORTHO
#define IBAO_ORTHO 0
#endif
#ifndef IBAO_TRACE
#define IBAO_TRACE 0
#endif
#ifndef IBAO_POCL_BUILTINS
#define IBAO_POCL_BUILTINS 0
#endif

#define PI_F 3.14159265358979323846f

/* ---- lane types ------------------------------------------------------------ */
#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)
#if LANES == 1
typedef float vfloat;
typedef int vint;
typedef uint vuint;
#define LANE_OFFSETS 0
#define v_float(x) ((float)(x))
#define v_int(x) ((int)(x))
#define v_as_int(x) as_int(x)
#define v_as_uint(x) as_uint(x)
#define v_as_float(x) as_float(x)
#define GATHER(T, p, i, f) ((p)[i] f)
#define LANEWISE(fn, x) fn(x)
#else
typedef CAT(float, LANES) vfloat;
typedef CAT(int, LANES) vint;
typedef CAT(uint, LANES) vuint;
#define v_float(x) CAT(convert_float, LANES)(x)
#define v_int(x) CAT(convert_int, LANES)(x)
#define v_as_int(x) CAT(as_int, LANES)(x)
#define v_as_uint(x) CAT(as_uint, LANES)(x)
#define v_as_float(x) CAT(as_float, LANES)(x)
/* GATHER(T, p, i, f): element i of p, and its field f (e.g. .x, or nothing), per lane. */
#if LANES == 4
#define LANE_OFFSETS ((vint)(0, 1, 2, 3))
#define GATHER(T, p, i, f) ((T)((p)[(i).s0] f, (p)[(i).s1] f, (p)[(i).s2] f, (p)[(i).s3] f))
#define LANEWISE(fn, x) ((vfloat)(fn((x).s0), fn((x).s1), fn((x).s2), fn((x).s3)))
#elif LANES == 8
#define LANE_OFFSETS ((vint)(0, 1, 2, 3, 4, 5, 6, 7))
#define GATHER(T, p, i, f) ((T)((p)[(i).s0] f, (p)[(i).s1] f, (p)[(i).s2] f, (p)[(i).s3] f, \
    (p)[(i).s4] f, (p)[(i).s5] f, (p)[(i).s6] f, (p)[(i).s7] f))
#define LANEWISE(fn, x) ((vfloat)(fn((x).s0), fn((x).s1), fn((x).s2), fn((x).s3), fn((x).s4), \
    fn((x).s5), fn((x).s6), fn((x).s7)))
#elif LANES == 16
#define LANE_OFFSETS ((vint)(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15))
#define GATHER(T, p, i, f) ((T)((p)[(i).s0] f, (p)[(i).s1] f, (p)[(i).s2] f, (p)[(i).s3] f, \
    (p)[(i).s4] f, (p)[(i).s5] f, (p)[(i).s6] f, (p)[(i).s7] f, (p)[(i).s8] f, (p)[(i).s9] f, \
    (p)[(i).sa] f, (p)[(i).sb] f, (p)[(i).sc] f, (p)[(i).sd] f, (p)[(i).se] f, (p)[(i).sf] f))
#define LANEWISE(fn, x) ((vfloat)(fn((x).s0), fn((x).s1), fn((x).s2), fn((x).s3), fn((x).s4), \
    fn((x).s5), fn((x).s6), fn((x).s7), fn((x).s8), fn((x).s9), fn((x).sa), fn((x).sb), fn((x).sc), \
    fn((x).sd), fn((x).se), fn((x).sf)))
#else
#error "LANES must be 1, 4, 8 or 16"
#endif
#endif

/* GATHER_F / GATHER_U: a float / uint per lane; GATHER_PAIR: both fields of a float2 per lane.
 *
 * Hardware gathers (16 lanes, AVX-512, PoCL).  Written as per-lane loads, a
 * 16-lane gather compiles to 16 index extracts, loads and inserts (LLVM 14
 * does not form vgather instructions from them); the x86 builtins below are
 * one vgatherdps (a float2 texel: two vgatherdpd and two shuffles) -- the same
 * loads, so the same bits, measured 1.2-1.35x faster on every sampling kernel
 * (docs/PERFORMANCE.md).  All lanes load (mask all ones), as above.  AVX2
 * hosts (8- and 16-lane builds) gather float2 texels with AVX2's vgatherdpd,
 * below; other targets (GPUs, other OpenCL CPU runtimes) keep the per-lane loads.
 * The builtins take a flat address: on a CPU every address space is one. */
#if LANES == 16 && IBAO_POCL_BUILTINS && defined(__AVX512F__)
typedef float __attribute__((vector_size(64))) hw_v16sf;
typedef int __attribute__((vector_size(64))) hw_v16si;
typedef int __attribute__((vector_size(32))) hw_v8si;
typedef double __attribute__((vector_size(64))) hw_v8df;
/* OpenCL vectors and the builtins' vector types share their bits, not their type. */
typedef union { hw_v16sf v; vfloat e; } hw_floats;
typedef union { hw_v16si v; vint e; } hw_ints;
typedef union { hw_v8si v; int8 e; } hw_half_ints;
typedef union { hw_v8df v; float16 e; } hw_pairs;
#define HW_ALL_LANES ((ushort)0xffff)
#define HW_ALL_PAIRS ((uchar)0xff)

inline vfloat hw_gather_f(const ulong base, const vint index) {
    hw_ints i;
    hw_floats zero, out;
    i.e = index;
    zero.e = (vfloat)0.0f;
    out.v = __builtin_ia32_gathersiv16sf(zero.v, (const void *)base, i.v, HW_ALL_LANES, 4);
    return out.e;
}

/* 8 float2 texels (as 8-byte elements) for the lanes of one half of `index`. */
inline float16 hw_gather_pairs(const ulong base, const int8 index) {
    hw_half_ints i;
    hw_pairs zero, out;
    i.e = index;
    zero.e = (float16)0.0f;
    out.v = __builtin_ia32_gathersiv8df(zero.v, (const void *)base, i.v, HW_ALL_PAIRS, 8);
    return out.e;
}

#define GATHER_F(p, i) hw_gather_f((ulong)(p), (i))
#define GATHER_U(p, i) v_as_uint(hw_gather_f((ulong)(p), (i))) /* a load moves bits: any 4-byte texel */
#define GATHER_PAIR(p, i, first, second)                                      \
    do {                                                                      \
        const float16 lo_ = hw_gather_pairs((ulong)(p), (i).lo);              \
        const float16 hi_ = hw_gather_pairs((ulong)(p), (i).hi);              \
        first = (vfloat)(lo_.even, hi_.even);                                 \
        second = (vfloat)(lo_.odd, hi_.odd);                                  \
    } while (0)
#elif (LANES == 8 || LANES == 16) && IBAO_POCL_BUILTINS && defined(__AVX2__)
/* Hardware gathers on AVX2 hosts (8- and 16-lane PoCL builds), for float2 texels only: clang's AVX2
 * builtin gathers 4 of them as doubles per vgatherdpd (ymm), the same loads as the per-lane ones (every
 * lane, mask all ones), so the same bits.  GATHER_F and GATHER_U stay per lane.  Whether either AVX2
 * gather beats per-lane loads is unmeasured: the Zen 3 figures once cited here timed one build against
 * itself (docs/PERFORMANCE.md, "Hardware gathers on AVX2"); studies/gathers.py on an AVX2 host decides. */
typedef int __attribute__((vector_size(16))) hw_v4si;
typedef double __attribute__((vector_size(32))) hw_v4df;
/* OpenCL vectors and the builtin's vector types share their bits, not their type. */
typedef union { hw_v4si v; int4 e; } hw_ints4;
typedef union { hw_v4df v; float8 e; } hw_pairs4;

/* 4 float2 texels (as 8-byte elements) at base + 8 index[k] bytes: x0, y0, x1, y1, ... */
inline float8 hw_gather4_pairs(const ulong base, const int4 index) {
    hw_ints4 i;
    hw_pairs4 zero, all, out;
    i.e = index;
    zero.e = (float8)0.0f;
    all.e = as_float8((int8)-1);
    out.v = __builtin_ia32_gatherd_pd256(zero.v, (const double *)base, i.v, all.v, 8);
    return out.e;
}

#define GATHER_F(p, i) GATHER(vfloat, p, i, )
#define GATHER_U(p, i) GATHER(vuint, p, i, )
#if LANES == 8
#define GATHER_PAIR(p, i, first, second)                                      \
    do {                                                                      \
        const float8 lo_ = hw_gather4_pairs((ulong)(p), (i).lo);              \
        const float8 hi_ = hw_gather4_pairs((ulong)(p), (i).hi);              \
        first = (vfloat)(lo_.even, hi_.even);                                 \
        second = (vfloat)(lo_.odd, hi_.odd);                                  \
    } while (0)
#else
#define GATHER_PAIR(p, i, first, second)                                      \
    do {                                                                      \
        const float8 a_ = hw_gather4_pairs((ulong)(p), (i).lo.lo);            \
        const float8 b_ = hw_gather4_pairs((ulong)(p), (i).lo.hi);            \
        const float8 c_ = hw_gather4_pairs((ulong)(p), (i).hi.lo);            \
        const float8 d_ = hw_gather4_pairs((ulong)(p), (i).hi.hi);            \
        first = (vfloat)(a_.even, b_.even, c_.even, d_.even);                 \
        second = (vfloat)(a_.odd, b_.odd, c_.odd, d_.odd);                    \
    } while (0)
#endif
#else
#define GATHER_F(p, i) GATHER(vfloat, p, i, )
#define GATHER_U(p, i) GATHER(vuint, p, i, )
#define GATHER_PAIR(p, i, first, second)                                      \
    do {                                                                      \
        first = GATHER(vfloat, p, i, .x);                                     \
        second = GATHER(vfloat, p, i, .y);                                    \
    } while (0)
#endif

/* ---- math that inlines on every device --------------------------------------
 * Exactly rounded operations only (+ - * /, sqrt, floor), so that the NumPy
 * twins reproduce the kernels bit for bit on PoCL. */
#if IBAO_POCL_BUILTINS
#define v_sqrt(x) LANEWISE(__builtin_sqrtf, x)
#define v_floor(x) __builtin_elementwise_floor(x)
#define v_abs(x) __builtin_elementwise_abs(x)
#else
#define v_sqrt(x) sqrt(x)
#define v_floor(x) floor(x)
#define v_abs(x) fabs(x)
#endif
#define v_min(a, b) ((b) < (a) ? (b) : (a))
#define v_max(a, b) ((b) > (a) ? (b) : (a))
#if LANES == 16 && IBAO_POCL_BUILTINS && defined(__AVX512F__)
/* x86's max(a, b) is (a > b) ? a : b and its min(a, b) (a < b) ? a : b, so max(0, x) and min(1, y) are
 * v_max(x, 0) and v_min(y, 1) exactly, NaN and -0 included: the same bits.  Written as selects, LLVM 15
 * turned the pair into five mask operations after the max instead of one min. */
inline vfloat v_sat(const vfloat x) {
    hw_floats in, zero, one, out;
    in.e = x;
    zero.e = (vfloat)0.0f;
    one.e = (vfloat)1.0f;
    out.v = __builtin_ia32_minps512(one.v, __builtin_ia32_maxps512(zero.v, in.v, 4), 4);
    return out.e;
}
#else
#define v_sat(x) v_min(v_max((x), (vfloat)0.0f), (vfloat)1.0f)
#endif
#define v_select(mask, yes, no) ((mask) ? (yes) : (no))
/* Lane masks are what comparisons return: -1/0 per lane for vectors, 1/0 for
 * scalars; combine them with & | !.  ALL_LANES turns a condition on scalars
 * (the work-item's row, a loop offset) into such a mask. */
#define ALL_LANES(cond) ((vint)(-(int)(cond)))

/* The depth-aware filters' weight of neighbour q (bilateral.cl, IBAO's de-interleaving):
 * `spatial` times Tukey's biweight T(x) = (1 - x^2)^2 for x < 1, else 0, of the relative
 * depth step x = |d_q - d| / (d tolerance) (inv_tolerance = 1 / (d tolerance)). */
inline vfloat depth_weight(vfloat d_q, vfloat d, vfloat inv_tolerance, float spatial) {
    const vfloat x = v_abs(d_q - d) * inv_tolerance;
    const vfloat tukey = v_select(x < 1.0f, (1.0f - x * x) * (1.0f - x * x), (vfloat)0.0f);
    return spatial * tukey;
}

/* Hermite smoothstep(0, 1, x) = x^2 (3 - 2x) on the clamped x. */
inline vfloat v_smoothstep01(vfloat x) {
    const vfloat t = v_sat(x);
    return t * t * (3.0f - 2.0f * t);
}

/* x^(whole + eighths / 8) for x in [0, 1], the final contrast of SSAO, HBAO and IBAO: x^whole
 * times x^(1/2), x^(1/4), x^(1/8) as the eighths' bits say -- products and square roots only, so
 * that the NumPy twins (twins.final_power) reproduce it bit for bit.  GTAO and VBAO take any
 * real exponent and keep their own exp2(p log2 x) (gtao.cl, v_pow_unit: why there). */
inline vfloat v_power_eighths(vfloat x, int whole, int eighths) {
    vfloat result = 1.0f;
    for (int e = 0; e < whole; ++e) result = result * x;
    if (eighths) {
        const vfloat root2 = v_sqrt(x), root4 = v_sqrt(root2), root8 = v_sqrt(root4);
        if (eighths & 4) result = result * root2;
        if (eighths & 2) result = result * root4;
        if (eighths & 1) result = result * root8;
    }
    return result;
}

/* ---- pixels ------------------------------------------------------------------ */

/* The lanes of this work-item: columns j (clamped into the image for reads),
 * row i, and the linear index of each lane's own texel. */
typedef struct {
    vint j;     /* column of each lane, clamped to width - 1 */
    int i;      /* row, clamped to height - 1 */
    vint index; /* i * pitch + j */
    int store;  /* where the work-item stores its LANES results (unclamped) */
    int whole;  /* all LANES pixels lie in the image: index is store + LANE_OFFSETS (OWN_TEXELS) */
} Lanes;

inline Lanes lanes_of_work_item(int width, int height, int pitch) {
    Lanes l;
    const int j0 = (int)get_global_id(0) * LANES, i = (int)get_global_id(1);
    const vint j = j0 + LANE_OFFSETS;
    l.j = v_select(j < width, j, (vint)(width - 1));
    l.i = i < height ? i : height - 1;
    l.index = l.i * pitch + l.j;
    l.store = i * pitch + j0;
    l.whole = i < height && j0 + LANES <= width;
    return l;
}

/* LANES consecutive elements of type T's lanes at p + at: one load or store of
 * a lane vector (the row pitch leaves room for all lanes of a work-item). */
#if LANES == 1
#define LOAD_AT(T, p, at) ((p)[at])
#define STORE_AT(T, p, at, value) ((p)[at] = (value))
#else
#define LOAD_AT(T, p, at) (*(__global const T *)((p) + (at)))
#define STORE_AT(T, p, at, value) (*(__global T *)((p) + (at)) = (value))
#endif
/* Store one result per lane of this work-item. */
#define STORE_LANES(p, l, value) STORE_AT(vfloat, p, (l).store, value)

#if LANES > 1
/* LANES consecutive texels from any float / uint index (PoCL's vloadn are out-of-line calls; a lane
 * vector type of element alignment loads them inline, as unaligned vector loads). */
typedef vfloat vfloat_unaligned __attribute__((aligned(4)));
typedef vuint vuint_unaligned __attribute__((aligned(4)));
#define ROW_F(p, at) (*(__global const vfloat_unaligned *)((p) + (at)))
#define ROW_U(p, at) (*(__global const vuint_unaligned *)((p) + (at)))
#endif

/* Store (a, b) per lane as float2 texels: p[store + k] = (a.sk, b.sk). */
#if LANES == 1
/* One float2 store, written as vstore2 of its two fields: Oclgrind (21.10) reads the float2 literal's
 * construction as a store of undefined lanes and reports it under --uninitialized. */
#define STORE_PAIRS(p, l, a, b)                                                  \
    do {                                                                         \
        const float pair_[2] = {(a), (b)};                                       \
        vstore2(vload2(0, pair_), (l).store, (__global float *)(p));             \
    } while (0)
#else
#if LANES == 4
#define STORE_PAIRS(p, l, a, b)                                        \
    do {                                                               \
        __global float *o_ = (__global float *)((p) + (l).store);      \
        ((__global float8 *)(o_))[0] = (float8)((a).s0, (b).s0, (a).s1, (b).s1, (a).s2, (b).s2, (a).s3, (b).s3); \
    } while (0)
#elif LANES == 8
#define STORE_PAIRS(p, l, a, b)                                        \
    do {                                                               \
        __global float *o_ = (__global float *)((p) + (l).store);      \
        ((__global float8 *)(o_))[0] = (float8)((a).s0, (b).s0, (a).s1, (b).s1, (a).s2, (b).s2, (a).s3, (b).s3); \
        ((__global float8 *)(o_))[1] = (float8)((a).s4, (b).s4, (a).s5, (b).s5, (a).s6, (b).s6, (a).s7, (b).s7); \
    } while (0)
#elif LANES == 16
#define STORE_PAIRS(p, l, a, b)                                        \
    do {                                                               \
        __global float *o_ = (__global float *)((p) + (l).store);      \
        ((__global float8 *)(o_))[0] = (float8)((a).s0, (b).s0, (a).s1, (b).s1, (a).s2, (b).s2, (a).s3, (b).s3); \
        ((__global float8 *)(o_))[1] = (float8)((a).s4, (b).s4, (a).s5, (b).s5, (a).s6, (b).s6, (a).s7, (b).s7); \
        ((__global float8 *)(o_))[2] = (float8)((a).s8, (b).s8, (a).s9, (b).s9, (a).sa, (b).sa, (a).sb, (b).sb); \
        ((__global float8 *)(o_))[3] = (float8)((a).sc, (b).sc, (a).sd, (b).sd, (a).se, (b).se, (a).sf, (b).sf); \
    } while (0)
#endif
#endif

/* A surface exists where 0 < d < inf (NaN fails both tests). */
#define HAS_SURFACE(d) (((d) > 0.0f) & ((d) < INFINITY))

/* ---- camera ------------------------------------------------------------------ */

/* Camera intrinsics in pixels (orthographic: fx, fy in pixels per unit), with
 * the reciprocals that turn the per-sample divisions into products. */
typedef struct {
    float fx, fy, cx, cy, inv_fx, inv_fy;
} Intrinsics;

inline Intrinsics make_intrinsics(float fx, float fy, float cx, float cy) {
    Intrinsics cam = {fx, fy, cx, cy, 1.0f / fx, 1.0f / fy};
    return cam;
}

typedef struct {
    vfloat x, y, z;
} vec3;

inline vec3 make_vec3(vfloat x, vfloat y, vfloat z) {
    vec3 r = {x, y, z};
    return r;
}
inline vec3 v3_sub(vec3 a, vec3 b) { return make_vec3(a.x - b.x, a.y - b.y, a.z - b.z); }
inline vfloat v3_dot(vec3 a, vec3 b) { return a.x * b.x + a.y * b.y + a.z * b.z; }

/* View-space position at image point (u, v) with linear depth d:
 *   X = (u - cx) d / fx,  Y = (cy - v) d / fy,  Z = -d   (docs/CONVENTIONS.md section 1);
 * orthographic: X = (u - cx) / fx, Y = (cy - v) / fy. */
inline vec3 unproject(Intrinsics cam, vfloat u, vfloat v, vfloat d) {
#if IBAO_ORTHO
    return make_vec3((u - cam.cx) * cam.inv_fx, (cam.cy - v) * cam.inv_fy, -d);
#else
    return make_vec3((u - cam.cx) * d * cam.inv_fx, (cam.cy - v) * d * cam.inv_fy, -d);
#endif
}

/* The point on the pixel's own lanes at depth d: their centres (j + 1/2, i + 1/2), docs/CONVENTIONS.md. */
inline vec3 pixel_point(Intrinsics cam, Lanes l, vfloat d) { return unproject(cam, v_float(l.j) + 0.5f, (float)l.i + 0.5f, d); }

/* Image coordinates (u, v) of a view-space point (the inverse of unproject);
 * the caller checks that the point lies in front of the camera (z < 0). */
inline void project(Intrinsics cam, vec3 p, vfloat *u, vfloat *v) {
#if IBAO_ORTHO
    *u = cam.cx + cam.fx * p.x;
    *v = cam.cy - cam.fy * p.y;
#else
    const vfloat inv_depth = 1.0f / -p.z;
    *u = cam.cx + cam.fx * p.x * inv_depth;
    *v = cam.cy - cam.fy * p.y * inv_depth;
#endif
}

/* Pixels per world unit at depth d (the projected scale of the AO radius). */
inline vfloat pixels_per_unit(Intrinsics cam, vfloat d) {
#if IBAO_ORTHO
    return (vfloat)cam.fy;
#else
    return cam.fy / d;
#endif
}

/* World area of one pixel's footprint at depth d, facing the camera:
 * (d / fx)(d / fy) for a pinhole, 1 / (fx fy) orthographic. */
inline vfloat pixel_footprint(Intrinsics cam, vfloat d) {
#if IBAO_ORTHO
    return (vfloat)(cam.inv_fx * cam.inv_fy);
#else
    return (d * cam.inv_fx) * (d * cam.inv_fy);
#endif
}

/* |n . view| for a unit normal n at view-space point p: the cosine between
 * the surface normal and the line of sight. */
inline vfloat view_cosine(vec3 n, vec3 p) {
#if IBAO_ORTHO
    return v_abs(n.z);
#else
    return v_abs(v3_dot(n, p)) / v_sqrt(v3_dot(p, p));
#endif
}

/* ---- normals: octahedral 2 x 16-bit snorm in one uint -------------------------
 * Cigolle et al., "A Survey of Efficient Representations for Independent Unit
 * Vectors", JCGT 3(2), 2014, section 3.1.  One 4-byte texel per normal keeps
 * IBAO at two narrow reads per sample. */
#define OCT_SCALE 32767.0f
#define OCT_INV_SCALE (1.0f / 32767.0f)

inline vfloat sign_not_zero(vfloat x) { return v_select(x < 0.0f, (vfloat)-1.0f, (vfloat)1.0f); }

/* Unit vector of an octahedral texel: the low half holds x, the high half y. */
inline vec3 oct_decode(vuint packed) {
    vfloat px = v_float(v_as_int(packed << 16) >> 16) * OCT_INV_SCALE;
    vfloat py = v_float(v_as_int(packed) >> 16) * OCT_INV_SCALE;
    const vfloat pz = 1.0f - v_abs(px) - v_abs(py);
    const vint lower = pz < 0.0f; /* lower hemisphere: unfold the corners */
    const vfloat fx = (1.0f - v_abs(py)) * sign_not_zero(px);
    const vfloat fy = (1.0f - v_abs(px)) * sign_not_zero(py);
    px = v_select(lower, fx, px);
    py = v_select(lower, fy, py);
    const vfloat inv_len = 1.0f / v_sqrt(px * px + py * py + pz * pz);
    return make_vec3(px * inv_len, py * inv_len, pz * inv_len);
}

/* Octahedral texel of a unit vector (the inverse of oct_decode up to 16-bit
 * rounding: round half up, floor(x * 32767 + 0.5)). */
inline vuint oct_encode(vec3 n) {
    const vfloat l1 = v_abs(n.x) + v_abs(n.y) + v_abs(n.z);
    vfloat px = n.x / l1, py = n.y / l1;
    const vint lower = n.z < 0.0f;
    const vfloat fx = (1.0f - v_abs(py)) * sign_not_zero(px);
    const vfloat fy = (1.0f - v_abs(px)) * sign_not_zero(py);
    px = v_min(v_max(v_select(lower, fx, px), (vfloat)-1.0f), (vfloat)1.0f);
    py = v_min(v_max(v_select(lower, fy, py), (vfloat)-1.0f), (vfloat)1.0f);
    const vint qx = v_int(v_floor(px * OCT_SCALE + 0.5f));
    const vint qy = v_int(v_floor(py * OCT_SCALE + 0.5f));
    return (v_as_uint(qx) & 0xffffu) | (v_as_uint(qy) << 16);
}

/* ---- global loads and fetch tracing (ibao_cl.profiler) -------------------------
 * Every read of a __global buffer goes through the LOAD_* macros below, which
 * name the texel read (buffer BUF_*, column x, row y).  A load that a lane
 * does not use is not made: with one pixel per work-item (GPUs, traced
 * builds) it sits behind its condition -- a skipped sample, the samples and
 * normal of a pixel without a surface, every load of a work-item outside the
 * image (the padding rows and columns of a work-group, whose outputs nothing
 * reads) -- and reads as 0.  Lane vectors (CPUs, never traced) gather every
 * lane, branch-free: a lane that skips reads the caller's `safe` index instead
 * (its own texel: a cached line inside the image), and the caller discards
 * the value. */
#define BUF_DEPTH 0u
#define BUF_NORMALS 1u
#define BUF_AO 2u
/* Level m >= 1 of IBAO's surfel mip chain (kernels/ibao.cl): buffers 3 .. 2 + MAX_MIP_LEVELS, each
 * its own texture of ceil(W / 2^m) x ceil(H / 2^m) texels; level 0 is BUF_DEPTH. */
#define MAX_MIP_LEVELS 7
#define BUF_MIP(m) ((m) == 0 ? BUF_DEPTH : (uint)(2 + (m)))
/* A texel as the trace and the load record store it: (buffer << 28) | (y << 15) | x, with
 * x < 2^15 and y < 2^13 (traced images are at most 32767 x 8191 pixels). */
#define TEXEL_WORD(buf, x, y) (((uint)(buf) << 28) | ((uint)(y) << 15) | (uint)(x))

/* Whether this work-item's pixel lies in the image (LANES = 1; lane vectors: always). */
#if LANES == 1
#define PIXEL_IN_IMAGE(width, height) ((int)get_global_id(0) < (width) && (int)get_global_id(1) < (height))
#else
#define PIXEL_IN_IMAGE(width, height) 1
#endif

/* LOAD_FIELD_IF(T, mask, buf, p, i, safe, f, col, row): field f (.x, or nothing) of element i of p,
 * the texel (col, row) of buffer buf, where mask holds, else 0 (lane vectors: element `safe`, an
 * index inside the buffer, whose value the caller discards); LOAD_F_IF / LOAD_U_IF for float / uint
 * images; LOAD_PAIR_IF reads both fields of a float2 texel (one load) into first and second. */
#if LANES == 1
#define LOAD_FIELD_IF(T, mask, buf, p, i, safe, f, col, row) \
    ((mask) ? (RECORD_LOAD(buf, col, row), (p)[i] f) : (T)(0))
#define LOAD_PAIR_IF(mask, buf, p, i, safe, col, row, first, second)                      \
    do {                                                                                  \
        const float2 pair_ = LOAD_FIELD_IF(float2, mask, buf, p, i, safe, , col, row);    \
        first = pair_.x;                                                                  \
        second = pair_.y;                                                                 \
    } while (0)
#define LOAD_F_IF(mask, buf, p, i, safe, x, y) LOAD_FIELD_IF(vfloat, mask, buf, p, i, safe, , x, y)
#define LOAD_U_IF(mask, buf, p, i, safe, x, y) LOAD_FIELD_IF(vuint, mask, buf, p, i, safe, , x, y)
#else
#define LOAD_FIELD_IF(T, mask, buf, p, i, safe, f, col, row) GATHER(T, p, v_select(mask, i, safe), f)
#define LOAD_PAIR_IF(mask, buf, p, i, safe, col, row, first, second) \
    GATHER_PAIR(p, v_select(mask, i, safe), first, second)
#define LOAD_F_IF(mask, buf, p, i, safe, x, y) GATHER_F(p, v_select(mask, i, safe))
#define LOAD_U_IF(mask, buf, p, i, safe, x, y) GATHER_U(p, v_select(mask, i, safe))
#endif

/* SAMPLE_CHUNK: samples whose texels the sampling loops of ssao.cl and ibao.cl find before they read any
 * (gtao.cl's STEP_CHUNK follows it), so that on a CPU the chunk's reads overlap in the out-of-order window (docs/PERFORMANCE.md, "Addresses
 * first").  One lane (GPUs, the traces) takes them one at a time, as before: a GPU hides the latency
 * with other wavefronts, and a chunk's arrays would cost it registers. */
#if LANES == 1
#define SAMPLE_CHUNK 1
#else
#define SAMPLE_CHUNK 8
#endif

/* PRESELECTED(inside): the mask of a LOAD_*_IF whose index is already the safe one wherever `inside`
 * fails (the chunked sampling loops of ssao.cl, ibao.cl and gtao.cl select it while they find the
 * texels).  One lane reads only where inside, as the traces record; lane vectors read every lane, so
 * that the load's own select folds away: kept, it made SSAO's chunked loop no faster than the plain
 * one on a Zen 5 CPU, where without it the loop ran 1.4x faster (docs/PERFORMANCE.md, "Addresses
 * first"). */
#if LANES == 1
#define PRESELECTED(inside) (inside)
#else
#define PRESELECTED(inside) ((vint)-1)
#endif

/* With IBAO_TRACE each work-item writes the texel of every fetch it makes to the slot of
 * the fetch's instruction: slot k of work-item `item` is word item * TRACE_STRIDE + k of
 * `trace`, the same instruction in every work-item -- what a GPU issues as one request
 * across a wavefront -- and slots in program order, so that the replay issues them in
 * order.  Slots of fetches not made keep the host's 0xffffffff.  Each kernel lists its
 * slots and its TRACE_STRIDE.  Traced builds run one pixel per work-item, the shape of a
 * GPU dispatch.  Without IBAO_TRACE the macros are empty and the kernels are exactly the
 * untraced code.
 *
 * IBAO_RECORD_LOADS (tests only, with IBAO_TRACE): the LOAD_* macros themselves append every
 * load a work-item executes, in execution order, to its TRACE_STRIDE + 1 words after the
 * trace's (the record starts at word global size * TRACE_STRIDE); a last word used means
 * more loads than slots.  The tests compare this record with the trace. */
#if IBAO_TRACE
#if LANES != 1
#error "traced builds run one pixel per work-item (LANES=1)"
#endif
#define TRACE_ARG , __global uint *trace
#define TRACE_BEGIN()                                                                                  \
    const int trace_item = (int)get_global_id(1) * (int)get_global_size(0) + (int)get_global_id(0);  \
    __global uint *const trace_slots = trace + trace_item * TRACE_STRIDE;                            \
    RECORD_BEGIN
#define TRACE_FETCH_AT(slot, mask, buf, x, y)                  \
    do {                                                       \
        if (mask)                                              \
            trace_slots[slot] = TEXEL_WORD(buf, x, y);         \
    } while (0)
#else
#define TRACE_ARG
#define TRACE_BEGIN()
#define TRACE_FETCH_AT(slot, mask, buf, x, y)
#endif

#ifndef IBAO_RECORD_LOADS
#define IBAO_RECORD_LOADS 0
#endif
#if IBAO_RECORD_LOADS
#if !IBAO_TRACE
#error "IBAO_RECORD_LOADS writes after the trace: build with IBAO_TRACE"
#endif
#define RECORD_BEGIN                                                                              \
    __global uint *const record_words =                                                           \
        trace + ((int)(get_global_size(0) * get_global_size(1)) * TRACE_STRIDE + trace_item * (TRACE_STRIDE + 1)); \
    int record_count = 0
#define RECORD_LOAD(buf, x, y) \
    (record_words[record_count < TRACE_STRIDE ? record_count++ : TRACE_STRIDE] = TEXEL_WORD(buf, x, y))
#else
#define RECORD_BEGIN
#define RECORD_LOAD(buf, x, y) ((void)0)
#endif

/* OWN_TEXELS(T, load, p): the work-item's own LANES texels of p.  Lane vectors whose pixels all lie in
 * the image (every work-item but a row's last, l.whole) read them as one vector load at l.store; the
 * others take `load`, the per-lane gather of the clamped columns -- the same values where both apply.
 * One pixel per work-item (LANES = 1: GPUs, traced builds): `load`. */
#if LANES > 1
#define OWN_TEXELS(T, load, p) (l.whole ? LOAD_AT(T, p, l.store) : (load))
#else
#define OWN_TEXELS(T, load, p) (load)
#endif

/* ---- the start of every per-pixel kernel --------------------------------------
 * The frame's geometry is the kernel parameters IMAGE_PARAMS -- width and height
 * in pixels, the row pitch in texels -- and, for kernels that unproject, the
 * camera's CAMERA_PARAMS -- then focal lengths and principal point in pixels
 * (the host's DeviceFrame.image_args and camera_args, in this order).  With
 * them a kernel begins
 *   BEGIN_PIXEL():          this work-item's lanes l (lanes_of_work_item),
 *                           whether its pixel lies in the image (live) and its
 *                           trace slots (TRACE_BEGIN);
 *   BEGIN_CAMERA_PIXEL():   the same and the camera's Intrinsics cam;
 *   LOAD_PIXEL_DEPTH(p):    the pixel's depth d_raw from buffer p (trace slot 0),
 *                           whether it is a surface (surf), and d: d_raw, or 1
 *                           where there is none (finite arithmetic on empty
 *                           lanes, whose results are discarded);
 *   LOAD_PIXEL_NORMAL(n, p): where surf, the pixel's octahedral normal from
 *                           buffer p (trace slot 1), decoded into vec3 n. */
#define IMAGE_PARAMS const int width, const int height, const int pitch
#define CAMERA_PARAMS IMAGE_PARAMS, const float fx, const float fy, const float cx, const float cy
#define BEGIN_PIXEL()                                           \
    const Lanes l = lanes_of_work_item(width, height, pitch);   \
    const int live = PIXEL_IN_IMAGE(width, height);             \
    TRACE_BEGIN()
#define BEGIN_CAMERA_PIXEL() \
    BEGIN_PIXEL();           \
    const Intrinsics cam = make_intrinsics(fx, fy, cx, cy)
#define LOAD_PIXEL_DEPTH(p)                                                    \
    const vfloat d_raw = OWN_TEXELS(vfloat, LOAD_F_IF(live, BUF_DEPTH, p, l.index, l.index, l.j, l.i), p); \
    TRACE_FETCH_AT(0, live, BUF_DEPTH, l.j, l.i);                              \
    const vint surf = HAS_SURFACE(d_raw);                                      \
    const vfloat d = v_select(surf, d_raw, (vfloat)1.0f)
#define LOAD_PIXEL_NORMAL(n, p)                                                        \
    const vec3 n = oct_decode(OWN_TEXELS(vuint, LOAD_U_IF(surf, BUF_NORMALS, p, l.index, l.index, l.j, l.i), p)); \
    TRACE_FETCH_AT(1, surf, BUF_NORMALS, l.j, l.i)
