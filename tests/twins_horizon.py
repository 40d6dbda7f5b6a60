"""Slow NumPy twins of the horizon kernels of ``kernels/gtao.cl``: GTAO and VBAO.

Like ``tests/twins.py`` (whose helpers this module uses): every pixel at once,
the same float32 operations in the same order as the kernel, one NumPy
expression per kernel line, so that kernel and twin agree bit for bit on
PoCL.  ``record`` receives ``(buffer, mask, x, y)`` per fetch *slot* of the
kernel (slot 0 the pixel's depth, 1 its normal, 2 + 2 (k steps + t) + side
the samples), in slot order: the traced build writes each fetch to its
instruction's slot, so the trace row of a fetch has ``fetch`` = its slot
(:func:`expected_slot_trace`).
"""

from __future__ import annotations

import numpy as np

from twins import DEPTH, Cam, dot, has_surface, own_texel, sign_not_zero, sub, vmax, vmin

F = np.float32
PI = F(3.14159265358979323846)
HALF_PI = F(1.57079632679489661923)
MIN_OFFSET_PX = F(1.3)
GOLDEN = F(0.61803398874989484820)
SECTORS = 32
MIN_LENGTH = F(1e-20)
MIN_DIST2 = F(1e-30)
MAX_OFFSET_PX = F(131072.0)
ACOS_A = (F(1.5707288), F(-0.2121144), F(0.0742610), F(-0.0187293))
SQRT2, LN2, MIN_NORMAL = F(1.41421356237309504880), F(0.69314718055994530942), F(1.17549435e-38)
LOG2_C = (F(2.8853900817779268), F(0.9617966939259756), F(0.5770780163555854), F(0.41219858311113244))
EXP_C = tuple(F(c) for c in (0.16666666666666666, 0.041666666666666664, 0.008333333333333333,
                             0.001388888888888889, 0.0001984126984126984))


def _note(record, buffer, mask, x, y):
    if record is not None:
        record.append((buffer, np.asarray(mask, bool), np.asarray(x), np.asarray(y)))


def sat(x):
    """v_sat of common.h: v_min(v_max(x, 0), 1) with its comparisons (signed zeros included)."""
    return vmin(vmax(x, F(0)), F(1))


def acos(x):
    """v_acos of gtao.cl: Abramowitz & Stegun 4.4.45."""
    ax = vmin(np.abs(x), F(1))
    r = np.sqrt(F(1) - ax) * (ACOS_A[0] + ax * (ACOS_A[1] + ax * (ACOS_A[2] + ax * ACOS_A[3])))
    return np.where(x < 0, PI - r, r)


def log2_unit(x):
    bits = np.asarray(x, F).view(np.int32)
    e = ((bits >> 23) & 0xFF) - 127
    m = ((bits & 0x007FFFFF) | 0x3F800000).astype(np.int32).view(F)
    big = m > SQRT2
    m = np.where(big, m * F(0.5), m)
    e = np.where(big, e + 1, e)
    t = (m - F(1)) / (m + F(1))
    t2 = t * t
    return e.astype(F) + t * (LOG2_C[0] + t2 * (LOG2_C[1] + t2 * (LOG2_C[2] + t2 * LOG2_C[3])))


def exp2_neg(y):
    k = np.floor(y)
    g = (y - k - F(0.5)) * LN2
    c3, c4, c5, c6, c7 = EXP_C
    e = F(1) + g * (F(1) + g * (F(0.5) + g * (c3 + g * (c4 + g * (c5 + g * (c6 + g * c7))))))
    scale = ((k.astype(np.int32) + 127) << 23).astype(np.int32).view(F)
    return scale * (SQRT2 * e)


def pow_unit(x, p):
    y = vmax(F(p) * log2_unit(vmax(x, MIN_NORMAL)), F(-126))
    return sat(exp2_neg(y))


def measure_to(sin_e, gamma_s, cos_g, sin_gs):
    """slice_direction + slice_measure of gtao.cl."""
    cos_e = np.sqrt(vmax(F(1) - sin_e * sin_e, F(0)))
    alpha = acos(sin_e)
    ct = cos_g * sin_e - sin_gs * cos_e
    st = sin_gs * sin_e + cos_g * cos_e
    past = st < 0
    c = np.where(past, F(1), ct)
    s = np.where(past, F(0), st)
    a = np.where(past, F(0), gamma_s + alpha)
    return F(0.5) * (s * (s * cos_g - c * sin_gs) + a * sin_gs)


def texel_offset(x):
    return np.floor(vmin(vmax(x + F(0.5), -MAX_OFFSET_PX), MAX_OFFSET_PX)).astype(np.int32)


def sectors_below(k):
    ones = np.left_shift(np.uint32(1), np.minimum(k, 31).astype(np.uint32)) - np.uint32(1)
    return np.where(k >= SECTORS, np.uint32(0xFFFFFFFF), ones).astype(np.uint32)


def sector_mask(lo, hi):
    first = np.floor(lo * F(SECTORS) + F(0.5)).astype(np.int32)
    end = np.floor(hi * F(SECTORS) + F(0.5)).astype(np.int32)
    return sectors_below(end) & ~sectors_below(first)


def popcount(x):
    x = np.asarray(x, np.uint32)
    with np.errstate(over="ignore"):  # uint32 arithmetic wraps, as the kernel's
        x = x - ((x >> np.uint32(1)) & np.uint32(0x55555555))
        x = (x & np.uint32(0x33333333)) + ((x >> np.uint32(2)) & np.uint32(0x33333333))
        x = (x + (x >> np.uint32(4))) & np.uint32(0x0F0F0F0F)
        return (x * np.uint32(0x01010101)) >> np.uint32(24)


def horizon(depth, camera, packed, slice_dirs, noise, *, slices, steps, tile, radius, falloff_mul, falloff_add,
            power, bitmask, thickness=None, record=None):
    """Twin of ``gtao`` (``bitmask=False``) or ``vbao`` (``bitmask=True``, with its ``thickness``): (H, W) float32.

    The float arguments are the kernel's, as ``GTAOParams.scalar_args()`` /
    ``VBAOParams.scalar_args()`` give them.
    """
    cam = Cam(camera)
    depth = np.asarray(depth, F)
    h, w = depth.shape
    j, i, u, v = cam.pixel_grid()
    radius, falloff_mul, falloff_add = F(radius), F(falloff_mul), F(falloff_add)
    if bitmask:
        thickness = F(thickness)
    slice_dirs, noise = np.asarray(slice_dirs, F), np.asarray(noise, F)
    with np.errstate(all="ignore"):
        # Step 1.
        surf = has_surface(depth)
        d, n_raw, p = own_texel(cam, surf, depth, packed, record, (j, i, u, v))
        if cam.ortho:
            rx, ry = np.full((h, w), radius * cam.fx, F), np.full((h, w), radius * cam.fy, F)
            view = None
        else:
            inv_pl = F(1) / np.sqrt(dot(p, p))
            view = (-p[0] * inv_pl, -p[1] * inv_pl, -p[2] * inv_pl)
            r_over_d = radius / d
            rx, ry = r_over_d * cam.fx, r_over_d * cam.fy

        def along_view(a):
            return a[2] if cam.ortho else dot(a, view)

        away = along_view(n_raw) < 0
        n = tuple(np.where(away, -c, c) for c in n_raw)
        n_view = along_view(n)
        nv = vmax(n_view, F(0))
        min_s = MIN_OFFSET_PX / ry
        span = F(1) - min_s
        # Step 2.
        cell = (i % tile) * tile + j % tile
        turn_c, turn_s, jitter0 = noise[cell, 0], noise[cell, 1], noise[cell, 2]
        visible = np.zeros((h, w), F)
        open_ = np.zeros((h, w), F)
        inv_steps = F(1) / F(steps)
        for k in range(slices):
            base_c, base_s = slice_dirs[k]
            dir_x = base_c * turn_c - base_s * turn_s
            dir_y = base_s * turn_c + base_c * turn_s
            n_dir = n[0] * dir_x + n[1] * dir_y
            if cam.ortho:
                n_e2 = n_dir
            else:
                dir_view = view[0] * dir_x + view[1] * dir_y
                ortho_len = np.sqrt(vmax(F(1) - dir_view * dir_view, MIN_LENGTH))
                n_e2 = (n_dir - dir_view * n_view) / ortho_len
            length = np.sqrt(nv * nv + n_e2 * n_e2)
            inv_len = F(1) / vmax(length, MIN_LENGTH)
            cos_g, sin_g = nv * inv_len, n_e2 * inv_len
            gamma = sign_not_zero(sin_g) * acos(cos_g)
            whole = cos_g + gamma * sin_g
            jitter = jitter0 + F(k) * GOLDEN
            jitter = jitter - np.floor(jitter)
            step_x, step_y = rx * dir_x, -(ry * dir_y)
            if bitmask:
                inv_whole = F(1) / whole
                low_half = F(0.5) * (cos_g + (gamma - HALF_PI) * sin_g)
                bits = np.zeros((h, w), np.uint32)
            else:
                horizons = [np.zeros((h, w), F), np.zeros((h, w), F)]
            for t in range(steps):
                # Step 3.
                uu = (F(t) + jitter) * inv_steps
                s = min_s + span * (uu * uu)
                ox, oy = texel_offset(s * step_x), texel_offset(s * step_y)
                moved = (ox != 0) | (oy != 0)
                for side in (0, 1):
                    sign = 1 - 2 * side
                    qx, qy = j + sign * ox, i + sign * oy
                    inside = surf & moved & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
                    d_q = np.where(inside, depth[np.clip(qy, 0, h - 1), np.clip(qx, 0, w - 1)], F(0))
                    _note(record, DEPTH, inside, qx, qy)
                    use = inside & has_surface(d_q)
                    q = cam.unproject(qx.astype(F) + F(0.5), qy.astype(F) + F(0.5), d_q)
                    delta = sub(q, p)
                    dist2 = dot(delta, delta)
                    dist = np.sqrt(dist2)
                    height_n = dot(delta, n)
                    # Step 4.
                    sin_e = np.where(use, height_n * inv_len / dist, F(0))
                    if bitmask:
                        # Step 5'.
                        along = along_view(delta)
                        back2 = vmax(dist2 + thickness * (thickness - F(2) * along), MIN_DIST2)
                        back_e = (height_n - thickness * n_view) * inv_len / np.sqrt(back2)
                        sin_b = np.where(use, vmin(vmax(back_e, F(-1)), F(1)), F(0))
                        wgt = np.where(use, sat(dist * falloff_mul + falloff_add), F(0))
                        gamma_s = -gamma if side else gamma
                        sin_gs = -sin_g if side else sin_g
                        sgn = F(-1) if side else F(1)
                        x_front = (low_half + sgn * measure_to(sat(wgt * sin_e), gamma_s, cos_g, sin_gs)) * inv_whole
                        x_back = (low_half + sgn * measure_to(sat(wgt * sin_b), gamma_s, cos_g, sin_gs)) * inv_whole
                        bits = bits | sector_mask(vmin(x_front, x_back), vmax(x_front, x_back))
                    else:
                        wgt = np.where(use, sat(dist * falloff_mul + falloff_add), F(0))
                        # Step 5.
                        horizons[side] = vmax(horizons[side], wgt * sin_e)
            if bitmask:
                free = (np.uint32(SECTORS) - popcount(bits)).astype(F) * (F(1) / F(SECTORS))
                visible = visible + length * whole * free
            else:
                g_plus = measure_to(vmin(horizons[0], F(1)), gamma, cos_g, sin_g)
                g_minus = measure_to(vmin(horizons[1], F(1)), -gamma, cos_g, -sin_g)
                visible = visible + length * (g_plus + g_minus)
            open_ = open_ + length * whole
        # Steps 6 and 7.
        a = sat(visible / vmax(open_, MIN_LENGTH))
        a_power = np.where((F(power) == F(1)) | (a >= 1), a, pow_unit(a, power))
        return np.where(surf, a_power, F(1)).astype(F)


def gtao(depth, camera, packed, params, record=None):
    """Twin of the raw ``gtao`` kernel for ``ibao_cl.gtao.GTAOParams``."""
    from ibao_cl.gtao import noise_tile, slice_directions

    radius, fmul, fadd, power = params.scalar_args()
    return horizon(depth, camera, packed, slice_directions(params.slices), noise_tile(params.tile, params.slices),
                   slices=params.slices, steps=params.steps, tile=params.tile, radius=radius, falloff_mul=fmul,
                   falloff_add=fadd, power=power, bitmask=False, record=record)


def vbao(depth, camera, packed, params, record=None):
    """Twin of the raw ``vbao`` kernel for ``ibao_cl.vbao.VBAOParams``."""
    from ibao_cl.gtao import noise_tile, slice_directions

    radius, fmul, fadd, thickness, power = params.scalar_args()
    return horizon(depth, camera, packed, slice_directions(params.slices), noise_tile(params.tile, params.slices),
                   slices=params.slices, steps=params.steps, tile=params.tile, radius=radius, falloff_mul=fmul,
                   falloff_add=fadd, power=power, bitmask=True, thickness=thickness, record=record)


def expected_slot_trace(record, global_size):
    """The trace rows (item, fetch, x, y, buffer) of a fixed-slot kernel: ``fetch`` is the slot (record index)."""
    masks = np.stack([np.broadcast_to(m, record[0][1].shape) for _, m, _, _ in record])  # (slots, H, W)
    h, w = masks.shape[1:]
    slot, i, j = np.nonzero(masks)
    rows = np.empty(slot.size, dtype=[("item", "<i4"), ("fetch", "<i4"), ("x", "<i4"), ("y", "<i4"), ("buffer", "u1")])
    rows["item"] = i * global_size[0] + j
    rows["fetch"] = slot
    xs = np.stack([np.broadcast_to(x, (h, w)) for _, _, x, _ in record])
    ys = np.stack([np.broadcast_to(y, (h, w)) for _, _, _, y in record])
    rows["x"], rows["y"] = xs[slot, i, j], ys[slot, i, j]
    buffers = np.stack([np.broadcast_to(np.asarray(b, np.uint8), (h, w)) for b, _, _, _ in record])
    rows["buffer"] = buffers[slot, i, j]  # a site's buffer: one for all pixels, or per pixel (mip levels)
    return np.sort(rows, order=["item", "fetch"])
