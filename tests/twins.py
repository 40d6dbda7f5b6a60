"""Slow, obviously-correct NumPy twins of the OpenCL kernels.

Each twin computes, for every pixel at once, exactly what its kernel computes:
the same float32 operations in the same order (kernels are built without FMA
contraction), so that kernel and twin agree to float32 rounding -- on PoCL
they agree bit for bit.  Samples are looped over in Python, one NumPy
expression per formula line of the kernel, so each line can be read against
the paper and against ``kernels/*.cl``.

Each twin can also ``record`` the fetches its kernel performs, in program
order: a list that receives ``(buffer, mask, x, y)`` per fetch site (buffer 0
depth, 1 normals, 2 AO, 2 + m level m >= 1 of IBAO's surfel mip chain -- per
pixel where one site reads several levels; ``mask`` says which pixels fetch there), from which
the tests rebuild the exact trace the IBAO_TRACE build must write.
"""

from __future__ import annotations

import numpy as np

from ibao_cl.camera import Camera

F = np.float32
PI = F(3.14159265358979323846)
OCT_SCALE = F(32767.0)
OCT_INV_SCALE = F(1) / OCT_SCALE


# ---- helpers mirroring common.h -------------------------------------------------

DEPTH, NORMALS, AO = 0, 1, 2


def _note(record, buffer, mask, x, y):
    if record is not None:
        record.append((buffer, np.broadcast_to(mask, np.shape(mask)), np.asarray(x), np.asarray(y)))


def has_surface(d):
    with np.errstate(invalid="ignore"):
        return (d > 0) & (d < np.inf)


def sat(x):
    return np.minimum(np.maximum(x, F(0)), F(1))


def vmin(a, b):
    return np.where(b < a, b, a)


def vmax(a, b):
    return np.where(b > a, b, a)


def sign_not_zero(x):
    return np.where(x < 0, F(-1), F(1))


def own_texel(cam, surf, depth, packed, record, grid):
    """Step 1 of the sampling kernels: the pixel's fetches noted (its depth, and its normal where ``surf``) and its
    depth ``d`` (1 without a surface), decoded normal ``n`` and view-space point ``p``: ``(d, n, p)``."""
    j, i, u, v = grid
    _note(record, DEPTH, np.ones_like(surf), j, i)
    _note(record, NORMALS, surf, j, i)
    d = np.where(surf, depth, F(1))
    return d, oct_decode(packed), cam.unproject(u, v, d)


def tangent_frame(n):
    """Duff et al. 2017: the tangent and bitangent of unit normal ``n``, ``(t, b)`` (common.h)."""
    sgn = sign_not_zero(n[2])
    a = F(-1) / (sgn + n[2])
    b = n[0] * n[1] * a
    return (F(1) + sgn * n[0] * n[0] * a, sgn * b, -sgn * n[0]), (b, sgn + n[1] * n[1] * a, -n[1])


def dot(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def sub(a, b):
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


class Cam:
    """The camera as the kernels see it: float32 intrinsics."""

    def __init__(self, camera: Camera):
        self.fx, self.fy, self.cx, self.cy = (F(getattr(camera, k)) for k in ("fx", "fy", "cx", "cy"))
        self.inv_fx, self.inv_fy = F(1) / self.fx, F(1) / self.fy
        self.ortho = camera.is_orthographic
        self.width, self.height = camera.width, camera.height

    def unproject(self, u, v, d):
        if self.ortho:
            return ((u - self.cx) * self.inv_fx, (self.cy - v) * self.inv_fy, -d)
        return ((u - self.cx) * d * self.inv_fx, (self.cy - v) * d * self.inv_fy, -d)

    def project(self, p):
        if self.ortho:
            return self.cx + self.fx * p[0], self.cy - self.fy * p[1]
        inv_depth = F(1) / -p[2]
        return self.cx + self.fx * p[0] * inv_depth, self.cy - self.fy * p[1] * inv_depth

    def pixels_per_unit(self, d):
        return np.full_like(d, self.fy) if self.ortho else self.fy / d

    def pixel_footprint(self, d):
        if self.ortho:
            return np.full_like(d, self.inv_fx * self.inv_fy)
        return (d * self.inv_fx) * (d * self.inv_fy)

    def view_cosine(self, n, p):
        if self.ortho:
            return np.abs(n[2])
        return np.abs(dot(n, p)) / np.sqrt(dot(p, p))

    def toward_camera(self, p):
        if self.ortho:
            zero = np.zeros_like(p[0])
            return (zero, zero, zero + F(1))
        inv = F(1) / np.sqrt(dot(p, p))
        return (-p[0] * inv, -p[1] * inv, -p[2] * inv)

    def pixel_grid(self):
        j, i = np.meshgrid(np.arange(self.width), np.arange(self.height))
        return j, i, j.astype(F) + F(0.5), i.astype(F) + F(0.5)


def oct_decode(packed):
    packed = np.asarray(packed, dtype=np.uint32)
    px = ((packed << np.uint32(16)).view(np.int32) >> 16).astype(F) * OCT_INV_SCALE
    py = (packed.view(np.int32) >> 16).astype(F) * OCT_INV_SCALE
    pz = F(1) - np.abs(px) - np.abs(py)
    lower = pz < 0
    fx = (F(1) - np.abs(py)) * sign_not_zero(px)
    fy = (F(1) - np.abs(px)) * sign_not_zero(py)
    px, py = np.where(lower, fx, px), np.where(lower, fy, py)
    inv = F(1) / np.sqrt(px * px + py * py + pz * pz)
    return (px * inv, py * inv, pz * inv)


def oct_encode(n):
    l1 = np.abs(n[0]) + np.abs(n[1]) + np.abs(n[2])
    px, py = n[0] / l1, n[1] / l1
    lower = n[2] < 0
    fx = (F(1) - np.abs(py)) * sign_not_zero(px)
    fy = (F(1) - np.abs(px)) * sign_not_zero(py)
    px = vmin(vmax(np.where(lower, fx, px), F(-1)), F(1))
    py = vmin(vmax(np.where(lower, fy, py), F(-1)), F(1))
    qx = np.floor(px * OCT_SCALE + F(0.5)).astype(np.int32)
    qy = np.floor(py * OCT_SCALE + F(0.5)).astype(np.int32)
    return (qx.view(np.uint32) & np.uint32(0xFFFF)) | (qy.view(np.uint32) << np.uint32(16))


# ---- normals.cl ---------------------------------------------------------------------

def facing_unit(cam: Cam, n, p, usable):
    len2 = dot(n, n)
    ok = usable & (len2 > 0) & (len2 < np.inf)
    inv = F(1) / np.sqrt(np.where(ok, len2, F(1)))
    away = (n[2] < 0) if cam.ortho else (dot(n, p) > 0)  # orthographic: the camera looks along -z
    flip = np.where(away, -inv, inv)
    toward = cam.toward_camera(p)
    return tuple(np.where(ok, n[k] * flip, toward[k]) for k in range(3))


def shorter_difference(prev, prev_ok, centre, nxt, next_ok):
    fwd, bwd = sub(nxt, centre), sub(centre, prev)
    take_fwd = next_ok & (~prev_ok | (dot(fwd, fwd) <= dot(bwd, bwd)))
    return tuple(np.where(take_fwd, fwd[k], bwd[k]) for k in range(3)), next_ok | prev_ok


def reconstruct_normals(depth, camera: Camera, record=None):
    """Twin of ``reconstruct_normals``: packed octahedral normals (H, W) uint32."""
    cam = Cam(camera)
    depth = np.asarray(depth, F)
    h, w = depth.shape
    j, i, u, v = cam.pixel_grid()
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        _note(record, DEPTH, np.ones_like(surf), j, i)
        d = np.where(surf, depth, F(1))
        p = cam.unproject(u, v, d)

        def neighbour(di, dj, exists):
            exists = surf & exists
            _note(record, DEPTH, exists, j + dj, i + di)
            dn = depth[np.clip(i + di, 0, h - 1), np.clip(j + dj, 0, w - 1)]
            ok = exists & has_surface(dn)
            return ok, np.where(ok, dn, d)

        ok_l, d_l = neighbour(0, -1, j > 0)
        ok_r, d_r = neighbour(0, 1, j < w - 1)
        ok_u, d_u = neighbour(-1, 0, i > 0)
        ok_d, d_d = neighbour(1, 0, i < h - 1)
        left, right = cam.unproject(u - F(1), v, d_l), cam.unproject(u + F(1), v, d_r)
        up, down = cam.unproject(u, v - F(1), d_u), cam.unproject(u, v + F(1), d_d)
        dx, found_x = shorter_difference(left, ok_l, p, right, ok_r)
        dy, found_y = shorter_difference(down, ok_d, p, up, ok_u)
        n = (dx[1] * dy[2] - dx[2] * dy[1], dx[2] * dy[0] - dx[0] * dy[2], dx[0] * dy[1] - dx[1] * dy[0])
        return oct_encode(facing_unit(cam, n, p, surf & found_x & found_y))


def pack_normals(depth, normals, camera: Camera):
    """Twin of ``pack_normals``: the given normals, unit and facing the camera, packed."""
    cam = Cam(camera)
    depth = np.asarray(depth, F)
    normals = np.asarray(normals, F)
    _, _, u, v = cam.pixel_grid()
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        p = cam.unproject(u, v, np.where(surf, depth, F(1)))
        n = (normals[..., 0], normals[..., 1], normals[..., 2])
        return oct_encode(facing_unit(cam, n, p, surf))


def packed_normals(depth, camera: Camera, normals=None):
    return reconstruct_normals(depth, camera) if normals is None else pack_normals(depth, normals, camera)


# ---- ssao.cl ----------------------------------------------------------------------

def final_power(x, power):
    """Twin of the final exponent of ssao.cl and hbao.cl: ``x ** power``, power a whole number of eighths.

    ``x`` to the whole part by products, times ``sqrt(x)``, ``sqrt(sqrt(x))``
    and ``sqrt(sqrt(sqrt(x)))`` as the eighths' bits say (starting from 1, so
    that power 1 is ``x`` itself).
    """
    whole, eighths = divmod(int(round(power * 8)), 8)
    accessible = np.ones(np.shape(x), F)
    for _ in range(whole):
        accessible = accessible * x
    if eighths:
        root2 = np.sqrt(x)
        root4 = np.sqrt(root2)
        root8 = np.sqrt(root4)
        for bit, root in ((4, root2), (2, root4), (1, root8)):
            if eighths & bit:
                accessible = accessible * root
    return accessible


def ssao(depth, camera: Camera, packed, kernel3, rotation, *, radius, bias, intensity, tile, power=None,
         record=None):
    """Twin of the raw SSAO kernel (section IV): (H, W) float32.

    ``power`` defaults to the library's default.
    """
    from ibao_cl.ssao import SSAOParams

    power = SSAOParams.check().power if power is None else power
    cam = Cam(camera)
    depth = np.asarray(depth, F)
    h, w = depth.shape
    j, i, u, v = cam.pixel_grid()
    radius, bias, intensity = F(radius), F(bias), F(intensity)
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        d, n, p = own_texel(cam, surf, depth, packed, record, (j, i, u, v))
        # Duff et al. 2017 tangent frame, turned by the tile angle.
        t0, b0 = tangent_frame(n)
        slot = (i % tile) * tile + j % tile
        c, s = rotation[slot, 0], rotation[slot, 1]
        t = tuple(c * t0[k] + s * b0[k] for k in range(3))
        bt = tuple(c * b0[k] - s * t0[k] for k in range(3))
        # Slope-scaled bias of the nearest-texel read.
        tilt_term = F(0.5) * (np.abs(n[0]) / cam.fx + np.abs(n[1]) / cam.fy)
        plane_term = np.abs(n[2]) if cam.ortho else np.abs(dot(n, p))
        slope = tilt_term / vmax(plane_term, F(1e-12))
        occlusion = np.zeros((h, w), F)
        for kx, ky, kz in np.asarray(kernel3, F):
            kx, ky, kz = radius * kx, radius * ky, radius * kz
            sample = tuple(p[m] + (kx * t[m] + ky * bt[m] + kz * n[m]) for m in range(3))
            sample_depth = -sample[2]
            su, sv = cam.project(sample)
            inside = surf & (sample_depth > 0) & (su >= 0) & (su < F(w)) & (sv >= 0) & (sv < F(h))
            sx = np.floor(np.where(inside, su, F(0))).astype(np.int32)
            sy = np.floor(np.where(inside, sv, F(0))).astype(np.int32)
            _note(record, DEPTH, inside, sx, sy)
            d_s = np.where(inside, depth[np.clip(sy, 0, h - 1), np.clip(sx, 0, w - 1)], depth)
            sample_bias = bias + slope if cam.ortho else bias + slope * sample_depth * sample_depth
            occluder = inside & has_surface(d_s) & (d_s < sample_depth - sample_bias)
            gap = np.abs(d - d_s)
            x = sat(radius / gap)
            smooth = x * x * (F(3) - F(2) * x)
            occlusion = occlusion + np.where(occluder, np.where(gap <= radius, F(1), smooth), F(0))
        x = sat(F(1) - intensity * occlusion / F(len(kernel3)))
        return np.where(surf, final_power(x, power), F(1))


# ---- bilateral.cl -------------------------------------------------------------------

def depth_weight(d_q, d, inv_tolerance, spatial):
    """Twin of common.h's ``depth_weight``: spatial times Tukey's biweight of the relative depth step."""
    x = np.abs(d_q - d) * inv_tolerance
    tukey = np.where(x < 1, (F(1) - x * x) * (F(1) - x * x), F(0))
    return spatial * tukey


def bilateral(ao, depth, spatial, *, radius, depth_tolerance, packed=None, normal_power=0, record=None):
    """Twin of the bilateral kernel (Fig. 3): (H, W) float32."""
    depth = np.asarray(depth, F)
    ao = np.asarray(ao, F)
    h, w = depth.shape
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        _note(record, DEPTH, np.ones_like(surf), j, i)
        if normal_power > 0:
            _note(record, NORMALS, surf, j, i)
        d = np.where(surf, depth, F(1))
        inv_tolerance = F(1) / (d * F(depth_tolerance))
        n_p = oct_decode(packed) if normal_power > 0 else None
        weight_sum = np.zeros((h, w), F)
        value_sum = np.zeros((h, w), F)
        for dy in range(-radius, radius + 1):
            for dx in range(-radius, radius + 1):
                qx, qy = j + dx, i + dy
                inside = surf & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
                cy, cx = np.where(inside, qy, i), np.where(inside, qx, j)
                d_q, a_q = depth[cy, cx], ao[cy, cx]
                use = inside & has_surface(d_q)
                _note(record, DEPTH, inside, qx, qy)
                _note(record, AO, use, qx, qy)
                if normal_power > 0:
                    _note(record, NORMALS, use, qx, qy)
                weight = depth_weight(d_q, d, inv_tolerance, spatial[dy + radius, dx + radius])
                if normal_power > 0:
                    n_q = oct_decode(packed[cy, cx])
                    facing = vmax(dot(n_p, n_q), F(0))
                    power = np.ones((h, w), F)
                    for _ in range(normal_power):
                        power = power * facing
                    weight = weight * power
                weight = np.where(use, weight, F(0))
                weight_sum = weight_sum + weight
                value_sum = value_sum + weight * a_q
        filtered = value_sum / np.where(surf, weight_sum, F(1))
        return np.where(surf, filtered, F(1))


# ---- ibao.cl --------------------------------------------------------------------------

FADE_WIDTH = F(0.05)
U32 = np.uint32
#: The packed surfel word (IBAO_SURFEL_PACKED): depth bits rounded at bit 8, then the tilt's code.
SURFEL_DEPTH_MASK, SURFEL_DEPTH_ROUND, TILT_SHIFT, TILT_CODE_BIAS = U32(0xFFFFFF00), U32(0x80), 18, (127 - 4) << 5


def unit_footprint(d, ortho=False):
    """A pixel's footprint over fx fy at depth d: d^2 (pinhole), 1 (orthographic); 0 where d = 0."""
    return np.where(d > 0, F(1), F(0)) if ortho else d * d


def pack_surfels(surf, d, t):
    """Packed surfel words of depth ``d`` and tilt ``t`` where ``surf`` (else 0): ``pack_surfel``."""
    with np.errstate(all="ignore"):
        depth_bits = (np.asarray(d, F).view(U32) + SURFEL_DEPTH_ROUND) & SURFEL_DEPTH_MASK
        code = ((np.asarray(t, F).view(U32) + U32(1 << (TILT_SHIFT - 1))) >> U32(TILT_SHIFT)).astype(np.int64)
        code = np.clip(code - TILT_CODE_BIAS, 0, 255).astype(U32)
    return np.where(surf, depth_bits | code, U32(0)).astype(U32)


def unpack_surfels(words, ortho=False):
    """(depth, area in units of 1 / (fx fy)) of packed surfel words, as the kernels decode them."""
    words = np.asarray(words, U32)
    d = (words & SURFEL_DEPTH_MASK).view(F)
    tilt = (((words & U32(0xFF)) + U32(TILT_CODE_BIAS)) << U32(TILT_SHIFT)).view(F)
    return d, unit_footprint(d, ortho) * tilt


def ibao_surfels(depth, camera: Camera, packed, record=None, surfel_format="float", min_view_cosine=None):
    """Twin of ``ibao_surfels``: per texel (depth or 0, world area per pixel or 0); with packed surfels the
    decoded word's (depth, area in units of 1 / (fx fy)) -- :func:`unpack_surfels` of the words stored.
    ``min_view_cosine``: the kernel's IBAO_MIN_VIEW_COSINE (default the library's)."""
    from ibao_cl.ibao import MIN_VIEW_COSINE

    min_cos = F(MIN_VIEW_COSINE if min_view_cosine is None else min_view_cosine)
    cam = Cam(camera)
    depth = np.asarray(depth, F)
    j, i, u, v = cam.pixel_grid()
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        d, n, q = own_texel(cam, surf, depth, packed, record, (j, i, u, v))
        if surfel_format == "packed":
            tilt = F(1) / vmax(cam.view_cosine(n, q), min_cos)
            return unpack_surfels(pack_surfels(surf, d, tilt), cam.ortho)
        area = cam.pixel_footprint(d) / vmax(cam.view_cosine(n, q), min_cos)
        return np.where(surf, d, F(0)), np.where(surf, area, F(0))


def ibao_surfel_mip(surfel_depth, surfel_area, levels, record=None, surfel_format="float", ortho=False):
    """Twin of the ``ibao_surfel_mip`` passes: levels 0..``levels`` as (depth, area) pairs of arrays.

    Texel (j, i) of level m + 1: its children (2j + c % 2, 2i + c // 2), c = 0..3 in that order, weigh
    their areas (0 outside level m); depth = sum(a d) / sum(a) (0 where the sum is 0), area = sum(a) / 4.
    ``record`` receives each pass's fetches (buffer 3 + m - 1 for level m >= 1; level 0 as depth).
    Packed surfels (``surfel_area`` in units of 1 / (fx fy)): the parent's word holds d and the tilt
    ``(sum(a) / 4) / unit_footprint(stored d)``, and the level is its decoded (depth, area).
    """
    chain = [(np.asarray(surfel_depth, F), np.asarray(surfel_area, F))]
    for m in range(levels):
        d0, a0 = chain[-1]
        h, w = -(-d0.shape[0] // 2), -(-d0.shape[1] // 2)
        i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        area_sum, depth_sum = np.zeros((h, w), F), np.zeros((h, w), F)
        for c in range(4):
            cx, cy = 2 * j + c % 2, 2 * i + c // 2
            inside = (cx < d0.shape[1]) & (cy < d0.shape[0])
            _note(record, DEPTH if m == 0 else 2 + m, inside, cx, cy)
            sx, sy = np.where(inside, cx, 0), np.where(inside, cy, 0)
            a_used = np.where(inside, a0[sy, sx], F(0))
            area_sum = area_sum + a_used
            depth_sum = depth_sum + a_used * np.where(inside, d0[sy, sx], F(0))
        surf = area_sum > 0
        with np.errstate(all="ignore"):
            d = depth_sum / np.where(surf, area_sum, F(1))
            if surfel_format == "packed":
                stored_d = ((d.view(U32) + SURFEL_DEPTH_ROUND) & SURFEL_DEPTH_MASK).view(F)
                tilt = area_sum * F(0.25) / np.where(surf, unit_footprint(stored_d, ortho), F(1))
                chain.append(unpack_surfels(pack_surfels(surf, d, tilt), ortho))
                continue
        chain.append((np.where(surf, d, F(0)), area_sum * F(0.25)))
    return chain


def sample_texel(u, v, r_px, ox, oy, reach_scale, mip_levels, surf, i, j):
    """The texel a sample at unit-disk offset (ox, oy) reads, as the ``ibao`` kernel picks it, per pixel
    (centres u, v; rows i, columns j; ``surf`` where it has a surface): its mip level m = ceil(log4 x),
    x = (rho / max_radius_px)^2 = reach_scale (ox^2 + oy^2), from x's exponent bits, in [0, mip_levels]
    (0 without the chain), the level's texel (lx, ly) and whether it is used (inside the image, not the
    pixel's own texel on that level)."""
    h, w = surf.shape
    qxf, qyf = np.floor(u + r_px * ox), np.floor(v + r_px * oy)
    qx, qy = qxf.astype(np.int32), qyf.astype(np.int32)
    level = np.zeros((h, w), np.int32)
    if mip_levels:
        x_reach = reach_scale * (ox * ox + oy * oy)
        log2_ceil = ((x_reach.view(np.int32) - np.int32(1)) >> 23) - np.int32(126)
        level = np.clip((log2_ceil + 1) >> 1, 0, mip_levels).astype(np.int32)
    lx, ly = qx >> level, qy >> level
    inside = (surf & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
              & ((lx != (j >> level)) | (ly != (i >> level))))
    return level, lx, ly, inside


def ibao(depth, camera: Camera, packed, pattern, *, radius, max_radius_px, bias, strength,
         form_factor=None, interleaved=None, power=None, record=None,
         filtered=True, mip_levels=None, surfel_format=None, min_view_cosine=None):
    """Twin of the IBAO pass (section V): surfels, the kernel, the filter; (H, W) float32.

    ``pattern`` is the fixed pattern (``disk_pattern(N)``); with
    ``interleaved`` pixel (i, j) takes ``interleaved_patterns(N)[TILE_SLOTS[i % 4, j % 4]]``
    instead and the de-interleaving filter (:func:`ibao_deinterleave`)
    follows.  ``record`` receives the ``ibao`` kernel's fetches (not the
    filter's).  ``form_factor``, ``interleaved``, ``power`` and ``mip_levels`` default to the
    library's defaults; ``filtered=False`` stops before the filter (the ``ibao``
    kernel's own output).  ``mip_levels``: samples beyond ``max_radius_px`` read the
    surfel mip chain (:func:`ibao_surfel_mip`) at the level that keeps them within
    ``max_radius_px`` texels, and the region reaches ``max_radius_px 2^mip_levels``.
    ``surfel_format``: the texel of the surfels and their chain (default: the library's).
    With ``interleaved`` each sample's share is weighted by ``share_weights(N)`` and the kernel's own
    output (``filtered=False``) is ``prod(1 - occ_q) ** (1/8)``; the filter's columns pass maps it.
    """
    from ibao_cl.ibao import BUNNELL_RECEIVER_GAIN, TILE_SLOTS, IBAOParams, interleaved_patterns, share_weights

    defaults = IBAOParams.check()
    form_factor = defaults.form_factor if form_factor is None else form_factor
    interleaved = defaults.pattern == "interleaved" if interleaved is None else interleaved
    power = defaults.power if power is None else power
    mip_levels = defaults.mip_levels if mip_levels is None else mip_levels
    surfel_format = defaults.surfel_format if surfel_format is None else surfel_format

    cam = Cam(camera)
    surfel_depth, surfel_area = ibao_surfels(depth, camera, packed, surfel_format=surfel_format,
                                             min_view_cosine=min_view_cosine)
    h, w = surfel_depth.shape
    j, i, u, v = cam.pixel_grid()
    radius, bias, strength = F(radius), F(bias), F(strength)
    with np.errstate(all="ignore"):
        surf = surfel_depth > 0
        d, n_p, p = own_texel(cam, surf, surfel_depth, packed, record, (j, i, u, v))
        chain = ibao_surfel_mip(surfel_depth, surfel_area, mip_levels, surfel_format=surfel_format, ortho=cam.ortho)
        cap = F(max_radius_px) * F(2.0 ** mip_levels)
        r_px = vmin(radius * cam.pixels_per_unit(d), cap)
        reach_scale = r_px * r_px * (F(1) / (F(max_radius_px) * F(max_radius_px)))
        share = r_px * r_px / F(len(pattern))
        if surfel_format == "packed":  # the surfels' area unit, 1 / (fx fy)
            share = share * (cam.inv_fx * cam.inv_fy)
        if form_factor == "bunnell":
            gain = F(BUNNELL_RECEIVER_GAIN)
        else:
            gain = F(1.0 / (1.0 - float(bias))) if float(bias) < 1.0 else F(1)
        n_gain = (gain * n_p[0], gain * n_p[1], gain * n_p[2])
        gain_bias = gain * bias
        inv_fade = F(1) / (FADE_WIDTH * radius)
        fade_at = radius * inv_fade
        total = np.ones((h, w), F)  # prod_q (1 - occ_q)
        if interleaved:
            offsets = interleaved_patterns(len(pattern))[TILE_SLOTS[i % 4, j % 4]]  # (H, W, N, 2)
            offsets = [(offsets[..., k, 0], offsets[..., k, 1]) for k in range(len(pattern))]
            weights = share_weights(len(pattern))
        else:
            offsets = list(np.asarray(pattern, F))
            weights = None
        for k, (ox, oy) in enumerate(offsets):
            level, lx, ly, inside = sample_texel(u, v, r_px, ox, oy, reach_scale, mip_levels, surf, i, j)
            d_q, a_q = np.zeros((h, w), F), np.zeros((h, w), F)
            for m, (level_depth, level_area) in enumerate(chain):
                at = inside & (level == m)
                d_q[at], a_q[at] = level_depth[ly[at], lx[at]], level_area[ly[at], lx[at]]
            _note(record, np.where(level == 0, DEPTH, 2 + level), inside, lx, ly)
            d_q = np.where(inside, d_q, surfel_depth)
            a_q = np.where(inside, a_q, surfel_area)
            use = inside & (d_q > 0)
            texel = (np.int32(1) << level).astype(F)
            q = cam.unproject((lx.astype(F) + F(0.5)) * texel, (ly.astype(F) + F(0.5)) * texel, d_q)
            to_q = sub(q, p)
            dist2 = dot(to_q, to_q)
            dist = np.sqrt(dist2)
            share_k = share * weights[k] if interleaved else share
            if form_factor == "bunnell":
                reach = np.sqrt(dist2 + share_k * a_q)
                inv = F(1) / (dist * reach)
                inv_dist = reach * inv
                solid = F(1) - dist2 * inv
            else:
                area_pi = share_k * a_q
                spread = dist2 + area_pi
                inv = F(1) / (dist * spread)
                inv_dist = spread * inv
                solid = area_pi * dist * inv
            receiver = sat(dot(n_gain, to_q) * inv_dist - gain_bias)
            fade = sat(fade_at - dist * inv_fade)
            occ = np.where(use, solid * receiver * fade, F(0))
            total = total * (F(1) - occ)
        if interleaved:  # open^(1/8) for the filter, which maps it
            raw = np.where(surf, np.sqrt(np.sqrt(np.sqrt(total))), F(1))
            return ibao_deinterleave(raw, depth, strength=strength, power=power) if filtered else raw
        x = sat(F(1) - strength * (F(1) - total))
        return np.where(surf, final_power(x, power), F(1))


def ibao_deinterleave(ao, depth, *, strength=None, power=None):
    """Twin of ``ibao_deinterleave_rows`` then ``ibao_deinterleave_columns``: (H, W) float32.

    The columns pass maps the filtered mean m of the sampling pass's ``open^(1/8)``:
    ``sat(1 - strength (1 - m^8)) ** power`` (``strength`` and ``power`` default to the library's).
    """
    from ibao_cl.ibao import IBAOParams

    depth = np.asarray(depth, F)
    out = deinterleave_mean(ao, depth)
    with np.errstate(all="ignore"):
        defaults = IBAOParams.check()
        strength = F(defaults.strength if strength is None else strength)
        squared = out * out
        fourth = squared * squared
        x = sat(F(1) - strength * (F(1) - fourth * fourth))
        return np.where(has_surface(depth), final_power(x, defaults.power if power is None else power), F(1))


def deinterleave_mean(values, depth):
    """The de-interleaving filter's two passes without the map: the tap-weighted means of ``values``."""
    from ibao_cl.ibao import DEINTERLEAVE_TAPS, FILTER_DEPTH_TOLERANCE

    depth = np.asarray(depth, F)
    h, w = depth.shape
    j, i = np.meshgrid(np.arange(w), np.arange(h))
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        d = np.where(surf, depth, F(1))
        inv_tolerance = F(1) / (d * F(FILTER_DEPTH_TOLERANCE))
        out = np.asarray(values, F)
        for axis in ("rows", "columns"):
            weight_sum = np.zeros((h, w), F)
            value_sum = np.zeros((h, w), F)
            for t, tap in enumerate(DEINTERLEAVE_TAPS):
                offset = t - len(DEINTERLEAVE_TAPS) // 2
                qx, qy = (j + offset, i) if axis == "rows" else (j, i + offset)
                inside = surf & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h)
                cy, cx = np.where(inside, qy, i), np.where(inside, qx, j)
                d_q, a_q = depth[cy, cx], out[cy, cx]
                use = inside & has_surface(d_q)
                weight = np.where(use, depth_weight(d_q, d, inv_tolerance, F(tap)), F(0))
                weight_sum = weight_sum + weight
                value_sum = value_sum + weight * np.where(use, a_q, F(0))
            out = np.where(surf, value_sum / np.where(surf, weight_sum, F(1)), F(1))
        return out


def assert_trace(trace, expected, camera: Camera):
    """A traced launch's rows (TRACE_DTYPE) lie inside the image and are ``expected``'s, field for field."""
    assert np.all((trace["x"] >= 0) & (trace["x"] < camera.width))
    assert np.all((trace["y"] >= 0) & (trace["y"] < camera.height))
    assert trace.size == expected.size
    for field in trace.dtype.names:
        assert np.array_equal(trace[field], expected[field]), field


def expected_trace(record, global_size):
    """The trace rows (item, fetch, x, y, buffer) that ``record`` describes, sorted by (item, fetch)."""
    masks = np.stack([np.broadcast_to(m, record[0][1].shape) for _, m, _, _ in record])  # (fetch sites, H, W)
    h, w = masks.shape[1:]
    order = np.cumsum(masks, axis=0) - 1  # fetch index of each site, per pixel
    site, i, j = np.nonzero(masks)
    rows = np.empty(site.size, dtype=[("item", "<i4"), ("fetch", "<i4"), ("x", "<i4"), ("y", "<i4"), ("buffer", "u1")])
    rows["item"] = i * global_size[0] + j
    rows["fetch"] = order[site, i, j]
    xs = np.stack([np.broadcast_to(x, (h, w)) for _, _, x, _ in record])
    ys = np.stack([np.broadcast_to(y, (h, w)) for _, _, _, y in record])
    rows["x"], rows["y"] = xs[site, i, j], ys[site, i, j]
    rows["buffer"] = np.array([b for b, _, _, _ in record], dtype=np.uint8)[site]
    return np.sort(rows, order=["item", "fetch"])
