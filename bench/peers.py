"""IBAO's peers on the host: the same algorithm in vectorised NumPy and in numba, timed beside the OpenCL kernels.

IBAO should be at least 8x faster than a numba IBAO and 50x than a NumPy
one, measured in one run.  Both peers here compute what ``kernels/ibao.cl``
computes, for the IBAO that ``ibao_cl.ibao``'s keywords choose (they take
the same keywords, with the same defaults, and refuse what they do not
implement: the surfel mip chain, an orthographic camera):

- the interleaved estimator of the library's defaults without the surfel mip
  chain and with 8-byte surfels (:data:`INTERLEAVED_PARAMS`, a 128-pixel cap): the surfel prepass, 8
  interleaved patterns over a 4x4 tile (``interleaved_patterns``, ``TILE_SLOTS``), each sample weighted
  by its ring's area (``share_weights``), the disk form factor with the receiver gain 1 / (1 - bias),
  then the separable depth-aware de-interleaving filter (5 taps along rows, then columns, Tukey's
  weight of the relative depth step) of ``prod(1 - occ) ** (1/8)`` and the contrast map after it;
- the paper's variant (:data:`PEER_PARAMS`, the library's defaults until
  da09283): one fixed Vogel spiral, Bunnell's form factor, a 32 px cap, no
  power, no filter pass.

Each is written for its tool:

- :func:`ibao_numpy`: float32 arrays, one expression per formula over a
  block of rows at a time (blocks small enough for the CPU's caches), every
  sample a pass over the block, then the filter's rows pass on the same
  block; the blocks shared among a thread pool of one thread per core (NumPy
  releases the GIL in its loops), then the columns pass, block by block;
- :func:`ibao_numba`: plain loops compiled by numba with ``parallel=True``
  (rows spread over the cores with ``prange``) and ``fastmath=True``, one
  compiled loop per form factor; each row's filter pass along the row right
  after its samples, then the columns pass, both on images with a border of
  empty pixels so that their loops have no branches and vectorise.

They take unit view-space normals as floats where the kernels read 16-bit
octahedral ones (a decode the peers are spared), and a pinhole camera.
``tests/test_peers.py`` checks both peers against ``ibao_cl.ibao`` with the
defaults and with :data:`PEER_PARAMS`, on small views: the NumPy peer gives
the kernel's bits (the same float32 operations in the same order), the
numba peer agrees to a few float32 ulps (fastmath reorders).

``python bench/peers.py [--size 1280x720] [--samples 16] [--repeats 7] [--json out.json]``
renders the nave's G-buffer (Embree) and times, in interleaved rounds after
warm-up, for each of :data:`VARIANTS` (the interleaved estimator and the paper's): the
device time of IBAO (surfels, kernel and, for the defaults, the two filter
passes; OpenCL events), the wall time of the ``ibao_cl.ibao`` call, and the
wall time of each peer (NumPy in the first ``--numpy-repeats`` rounds only);
and, as the baseline, the device time of ``ssao`` (SSAO + bilateral),
``ssao-raw`` and the bilateral pass alone.  It prints medians and the ratios
of the peers to IBAO for each variant.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ibao_cl.ibao import (DEINTERLEAVE_TAPS, FILTER_DEPTH_TOLERANCE, TILE_SLOTS, IBAOParams, disk_pattern,
                         interleaved_table, share_weights)

F = np.float32
#: The kernel's constants (kernels/ibao.cl): smallest view cosine of a surfel, fade width.
FADE_WIDTH = 0.05
#: The paper's variant of IBAO as ibao_cl.ibao's keywords (radius and samples free): the library's defaults until
#: da09283.
PEER_PARAMS = {"max_radius_px": 32.0, "bias": 0.05, "strength": 1.0,
               "form_factor": "bunnell", "pattern": "fixed", "power": 1.0, "mip_levels": 0, "surfel_format": "float"}
#: The interleaved IBAO without the surfel mip chain: the library's defaults before the chain (a 128-pixel cap,
#: 8-byte surfels).
INTERLEAVED_PARAMS = {"max_radius_px": 128.0, "mip_levels": 0, "surfel_format": "float"}
#: The variants that ``python bench/peers.py`` measures: the interleaved estimator of the defaults, and the paper's.
VARIANTS = {"interleaved": INTERLEAVED_PARAMS, "paper": PEER_PARAMS}
#: Rows per block of the NumPy peer: 1280 x 16 float32 = 80 KiB per array, a few dozen arrays in the L2 cache;
#: a multiple of the interleaved tile's 4 rows, so that every block starts on a tile row 0.
BLOCK_ROWS = 16
#: The side of the interleaved patterns' tile: pixel (i, j) takes pattern TILE_SLOTS[i % TILE, j % TILE].
TILE = TILE_SLOTS.shape[0]
#: The border of empty pixels around the numba peer's images: its filter reads every tap unchecked.
PAD = len(DEINTERLEAVE_TAPS) // 2


def peer_params(**keywords):
    """ibao_cl.ibao's keywords (its defaults where absent), checked by the library: the IBAO a peer computes.

    The peers implement no surfel mip chain, 8-byte surfels and the pinhole camera only.
    """
    params = IBAOParams.check(**keywords)
    if params.mip_levels or params.surfel_format != "float":
        raise ValueError("the peers implement mip_levels=0 and surfel_format='float' only")
    return params


def _offset_table(params) -> np.ndarray:
    """Sample offsets, ``(4, N, 8)`` float32 in the kernel's interleaved layout (``interleaved_table``).

    Row ``[i % 4, k]`` holds sample k's x offsets of the tile's columns ``j % 4``, then their y offsets;
    the fixed pattern is the same table with every column's offsets the pattern's.
    """
    if params.filtered:
        return np.asarray(interleaved_table(params.samples), F)
    fixed = np.repeat(np.asarray(disk_pattern(params.samples), F), TILE, axis=1)  # (N, 8): x x x x y y y y
    return np.ascontiguousarray(np.broadcast_to(fixed, (TILE, *fixed.shape)))


def _check_camera(camera) -> None:
    if camera.is_orthographic:
        raise ValueError("the peers implement the pinhole camera only")


def _power_eighths(x, whole, eighths):
    """``x ** (whole + eighths / 8)`` as ``v_power_eighths`` (kernels/common.h) computes it: x to the whole part by
    products from 1, times x^(1/2), x^(1/4), x^(1/8) (each the square root of the one before) as the eighths' bits
    say; the roots no bit asks for are skipped.  On NumPy arrays, or numba's float32 scalars."""
    result = F(1)
    for _ in range(whole):
        result = result * x
    root = x
    for bit in (4, 2, 1):
        if not eighths & (2 * bit - 1):  # no root left to multiply by
            break
        root = np.sqrt(root)
        if eighths & bit:
            result = result * root
    return result


# ---- NumPy -------------------------------------------------------------------------------------------------------


def _surfels_numpy(depth, normals, camera, min_view_cosine):
    """(surfel depth or 0, world area per pixel or 0), float32, as ``ibao_surfels`` computes them."""
    fx, fy, cx, cy = (F(getattr(camera, k)) for k in ("fx", "fy", "cx", "cy"))
    inv_fx, inv_fy = F(1) / fx, F(1) / fy
    h, w = depth.shape
    u = np.arange(w, dtype=F) + F(0.5)
    v = (np.arange(h, dtype=F) + F(0.5))[:, None]
    with np.errstate(all="ignore"):
        surf = (depth > 0) & (depth < np.inf)
        d = np.where(surf, depth, F(1))
        qx, qy = (u - cx) * d * inv_fx, (cy - v) * d * inv_fy
        n = normals
        cosine = np.abs(n[..., 0] * qx + n[..., 1] * qy - n[..., 2] * d) / np.sqrt(qx * qx + qy * qy + d * d)
        area = (d * inv_fx) * (d * inv_fy) / np.maximum(cosine, F(min_view_cosine))
    return np.where(surf, d, F(0)), np.where(surf, area, F(0))


def _block_offsets(params, w):
    """Per sample, the (x, y) offsets of the pixels of a block: ``(1, 1)`` arrays for the fixed pattern (one
    offset for all), ``(BLOCK_ROWS, w)`` for the interleaved one (blocks start on a tile row 0)."""
    table = _offset_table(params)
    if not params.filtered:
        return [(table[0, k, :1].reshape(1, 1), table[0, k, TILE:TILE + 1].reshape(1, 1))
                for k in range(params.samples)]
    a = (np.arange(BLOCK_ROWS) % TILE)[:, None]
    b = (np.arange(w) % TILE)[None, :]
    return [(np.ascontiguousarray(table[a, k, b]), np.ascontiguousarray(table[a, k, TILE + b]))
            for k in range(params.samples)]


def _ibao_block(i0, i1, sd, sa, normals, camera, params, offsets, raw):
    """The sampling pass of rows [i0, i1) into ``raw``: every sample one pass of float32 array expressions over the
    block, in the kernel's order of operations (lanes that do not use their sample compute what is discarded)."""
    fx, fy, cx, cy = (F(getattr(camera, k)) for k in ("fx", "fy", "cx", "cy"))
    inv_fx, inv_fy = F(1) / fx, F(1) / fy
    h, w = sd.shape
    radius, bias, gain = F(params.radius), F(params.bias), F(params.gain)
    disk = params.form_factor == "disk"
    j = np.arange(w, dtype=np.int32)[None, :]
    i = np.arange(i0, i1, dtype=np.int32)[:, None]
    u, v = j.astype(F) + F(0.5), i.astype(F) + F(0.5)
    flat_d, flat_a = sd.ravel(), sa.ravel()
    own = i * w + j
    d_raw = sd[i0:i1]
    surf = d_raw > 0
    d = np.where(surf, d_raw, F(1))
    px, py = (u - cx) * d * inv_fx, (cy - v) * d * inv_fy
    r_px = np.minimum(radius * (fy / d), F(params.max_radius_px))
    share = r_px * r_px / F(params.samples)
    gx, gy, gz = (gain * normals[i0:i1, :, k] for k in range(3))
    gain_bias = gain * bias
    inv_fade = F(1) / (F(FADE_WIDTH) * radius)
    fade_at = radius * inv_fade
    open_ = np.ones(d.shape, F)
    shape = d.shape
    qxf, qyf, tx, ty, tz, dist2, dist, spread, t = (np.empty(shape, F) for _ in range(9))
    rows = i1 - i0
    weights = share_weights(params.samples) if params.filtered else None
    for k, (ox, oy) in enumerate(offsets):
        np.floor(u + r_px * ox[:rows], out=qxf)
        np.floor(v + r_px * oy[:rows], out=qyf)
        qx, qy = qxf.astype(np.int32), qyf.astype(np.int32)
        inside = surf & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h) & ((qx != j) | (qy != i))
        index = np.where(inside, qy * w + qx, own)
        d_q, a_q = flat_d.take(index), flat_a.take(index)
        use = inside & (d_q > 0)
        # v = Q - P with Q = unproject(qx + 0.5, qy + 0.5, d_q)
        np.subtract((qxf + F(0.5) - cx) * d_q * inv_fx, px, out=tx)
        np.subtract((cy - (qyf + F(0.5))) * d_q * inv_fy, py, out=ty)
        np.subtract(d, d_q, out=tz)
        np.multiply(tx, tx, out=dist2)
        dist2 += ty * ty
        dist2 += tz * tz
        np.sqrt(dist2, out=dist)
        area_pi = (share * weights[k] if params.filtered else share) * a_q  # sample k's ring's share
        if disk:  # A / (pi |v|^2 + A) = (A/pi) / (|v|^2 + A/pi)
            np.add(dist2, area_pi, out=spread)
            inv = F(1) / (dist * spread)
            occ = area_pi * dist * inv
        else:  # Bunnell's 1 - |v| / sqrt(|v|^2 + A/pi)
            np.sqrt(dist2 + area_pi, out=spread)
            inv = F(1) / (dist * spread)
            occ = F(1) - dist2 * inv
        inv_dist = spread * inv
        np.multiply(gx, tx, out=t)
        t += gy * ty
        t += gz * tz
        t *= inv_dist
        t -= gain_bias
        occ *= np.clip(t, F(0), F(1), out=t)  # receiver
        np.multiply(dist, inv_fade, out=t)
        np.subtract(fade_at, t, out=t)
        occ *= np.clip(t, F(0), F(1), out=t)  # fade
        occ[~use] = F(0)
        open_ *= F(1) - occ
    if params.filtered:  # open^(1/8) for the filter, whose columns pass maps it
        raw[i0:i1] = np.where(surf, np.sqrt(np.sqrt(np.sqrt(open_))), F(1))
        return
    raw[i0:i1] = np.where(surf, _contrast(open_, params), F(1))


def _contrast(open_, params):
    """The contrast map ``sat(1 - strength (1 - open)) ** power`` (a NumPy array, or numba's float32 scalar)."""
    whole, eighths = params.power_parts
    x = np.clip(F(1) - F(params.strength) * (F(1) - open_), F(0), F(1))
    return _power_eighths(x, whole, eighths)


def _deinterleave_block(i0, i1, axis, sd, src, out, params=None):
    """One pass of the de-interleaving filter over rows [i0, i1) of ``src`` into ``out``: taps along the row
    (``axis`` 1, ``ibao_deinterleave_rows``) or the column (0, ``_columns``, which maps the mean's 8th power
    with the contrast map of ``params``).

    Taps outside the image are left out (the kernel adds zeros: the same sums).  The depth is the surfels'
    (0 where there is no surface), where the kernel reads the depth map and masks such taps: at depth 0 the
    relative step is 1 / FILTER_DEPTH_TOLERANCE = 10 and Tukey's weight 0, the same zero weight.
    """
    h, w = sd.shape
    d_raw = sd[i0:i1]
    surf = d_raw > 0
    d = np.where(surf, d_raw, F(1))
    inv_tolerance = F(1) / (d * F(FILTER_DEPTH_TOLERANCE))
    weight_sum = np.zeros(d.shape, F)
    value_sum = np.zeros(d.shape, F)
    half = len(DEINTERLEAVE_TAPS) // 2
    for t, tap in enumerate(DEINTERLEAVE_TAPS):
        dq = t - half
        if axis == 1:
            lo, hi = max(0, -dq), min(w, w - dq)
            at, there = np.s_[:, lo:hi], np.s_[i0:i1, lo + dq:hi + dq]
        else:
            lo, hi = max(i0, -dq), min(i1, h - dq)
            at, there = np.s_[lo - i0:hi - i0], np.s_[lo + dq:hi + dq]
        x = np.abs(sd[there] - d[at])
        x *= inv_tolerance[at]
        np.minimum(x, F(1), out=x)  # Tukey's weight: (1 - x^2)^2 for x < 1, and at x = 1 exactly 0
        weight = F(1) - x * x
        weight *= weight
        if tap != 1:  # (w * 1 = w)
            weight *= F(tap)
        weight_sum[at] += weight
        weight *= src[there]
        value_sum[at] += weight
    mean = value_sum / np.where(surf, weight_sum, F(1))
    if axis == 0:
        squared = mean * mean
        fourth = squared * squared
        mean = _contrast(fourth * fourth, params)
    out[i0:i1] = np.where(surf, mean, F(1))


def _numpy_blocks(pool, h, work):
    """Run ``work(i0, i1)`` on every block of rows, on the pool; returns when all are done."""
    def run(i0):
        with np.errstate(all="ignore"):  # per thread
            work(i0, min(i0 + BLOCK_ROWS, h))

    list(pool.map(run, range(0, h, BLOCK_ROWS)))


def ibao_numpy(depth, camera, normals, *, threads=None, **keywords) -> np.ndarray:
    """IBAO of a depth map in vectorised NumPy (the kernel's algorithm), blocks of rows over a thread pool.

    ``keywords`` are ibao_cl.ibao's (its defaults where absent; :func:`peer_params`): the sampling pass and
    the de-interleaving filter's rows pass block by block, then its columns pass.
    """
    _check_camera(camera)
    params = peer_params(**keywords)
    depth = np.asarray(depth, F)
    normals = np.asarray(normals, F)
    sd, sa = _surfels_numpy(depth, normals, camera, params.min_view_cosine)
    offsets = _block_offsets(params, depth.shape[1])
    raw = np.empty(depth.shape, F)
    rows, out = (np.empty(depth.shape, F), np.empty(depth.shape, F)) if params.filtered else (None, raw)

    def sample(i0, i1):
        _ibao_block(i0, i1, sd, sa, normals, camera, params, offsets, raw)
        if params.filtered:  # the rows pass needs only the block's rows
            _deinterleave_block(i0, i1, 1, sd, raw, rows)

    h = depth.shape[0]
    with ThreadPoolExecutor(threads or os.cpu_count() or 1) as pool:
        _numpy_blocks(pool, h, sample)
        if params.filtered:  # the columns pass, once every block's rows pass is done
            _numpy_blocks(pool, h, lambda i0, i1: _deinterleave_block(i0, i1, 0, sd, rows, out, params))
    return out


# ---- numba -------------------------------------------------------------------------------------------------------

try:  # the bench extra
    import numba
except ImportError:  # pragma: no cover - the NumPy peer still runs
    numba = None


def _numba_kernels():
    """The numba peer's loops (numba compiles them on first use and caches them)."""
    if numba is None:
        raise ImportError('the numba peer needs numba: pip install "ibao_cl[bench]"')
    return _surfels_numba, _ibao_numba, _columns_numba


if numba is not None:
    _power_numba = numba.njit(inline="always", fastmath=True)(_power_eighths)

    @numba.njit(parallel=True, fastmath=True, cache=True)
    def _surfels_numba(depth, normals, fx, fy, cx, cy, min_cos, sd, sa):
        h, w = depth.shape
        inv_fx, inv_fy = np.float32(1) / fx, np.float32(1) / fy
        for i in numba.prange(h):
            v = np.float32(i) + np.float32(0.5)
            for j in range(w):
                d = depth[i, j]
                if d > 0:  # the caller wrote 0 where there is no surface (fastmath assumes no inf or NaN)
                    qx = (np.float32(j) + np.float32(0.5) - cx) * d * inv_fx
                    qy = (cy - v) * d * inv_fy
                    cosine = abs(normals[i, j, 0] * qx + normals[i, j, 1] * qy - normals[i, j, 2] * d) / np.sqrt(
                        qx * qx + qy * qy + d * d)
                    sd[i, j] = d
                    sa[i, j] = (d * inv_fx) * (d * inv_fy) / max(cosine, min_cos)
                else:
                    sd[i, j] = 0
                    sa[i, j] = 0

    @numba.njit(inline="always", fastmath=True)
    def _filter_pixel(src, sd, i, j, di, dj):
        """The de-interleaving filter of padded ``src`` at padded (i, j), its taps along (di, dj).

        No branches (the loop over a row vectorises): a tap on the border, or on no surface, has depth 0, a
        relative step 1 / FILTER_DEPTH_TOLERANCE and Tukey's weight 0.
        """
        d = sd[i, j]
        surf = d > 0
        d = d if surf else np.float32(1)
        inv_tolerance = np.float32(1) / (d * np.float32(FILTER_DEPTH_TOLERANCE))
        weight_sum, value_sum = np.float32(0), np.float32(0)
        for t in range(2 * PAD + 1):
            qi, qj = i + (t - PAD) * di, j + (t - PAD) * dj
            x = abs(sd[qi, qj] - d) * inv_tolerance
            tukey = np.float32(1) - x * x
            weight = np.float32(DEINTERLEAVE_TAPS[t]) * (tukey * tukey) if x < 1 else np.float32(0)
            weight_sum += weight
            value_sum += weight * src[qi, qj]
        return value_sum / weight_sum if surf else np.float32(1)  # on a surface the centre weighs 1

    def _numba_sampler(disk: bool):
        """The sampling loop with its form factor fixed at compile time (numba folds the constant ``disk``)."""

        @numba.njit(parallel=True, fastmath=True, cache=True)
        def sample(sd, sa, normals, table, weights, fx, fy, cx, cy, radius, max_radius_px, bias, strength, gain,
                   whole, eighths, filtered, raw_padded, rows_padded):
            """The sampling pass into ``raw_padded``; ``filtered``: each row's filter pass too, into ``rows_padded``
            (``sd`` and those two padded by PAD)."""
            h, w = sa.shape
            ns = table.shape[1]
            inv_fx, inv_fy = np.float32(1) / fx, np.float32(1) / fy
            gain_bias = gain * bias
            inv_fade = np.float32(1) / (np.float32(FADE_WIDTH) * radius)
            fade_at = radius * inv_fade
            one, zero = np.float32(1), np.float32(0)
            for i in numba.prange(h):
                v = np.float32(i) + np.float32(0.5)
                offsets = table[i % TILE]
                for j in range(w):
                    d = sd[PAD + i, PAD + j]
                    if not d > 0:
                        raw_padded[PAD + i, PAD + j] = one
                        continue
                    b = j % TILE
                    u = np.float32(j) + np.float32(0.5)
                    px, py = (u - cx) * d * inv_fx, (cy - v) * d * inv_fy
                    r_px = min(radius * (fy / d), max_radius_px)
                    share = r_px * r_px / np.float32(ns)
                    gx, gy, gz = gain * normals[i, j, 0], gain * normals[i, j, 1], gain * normals[i, j, 2]
                    open_ = one
                    for k in range(ns):
                        qxf = np.floor(u + r_px * offsets[k, b])
                        qyf = np.floor(v + r_px * offsets[k, TILE + b])
                        qx, qy = int(qxf), int(qyf)
                        if qx < 0 or qx >= w or qy < 0 or qy >= h or (qx == j and qy == i):
                            continue
                        d_q = sd[PAD + qy, PAD + qx]
                        if not d_q > 0:
                            continue
                        tx = (qxf + np.float32(0.5) - cx) * d_q * inv_fx - px
                        ty = (cy - (qyf + np.float32(0.5))) * d_q * inv_fy - py
                        tz = d - d_q
                        dist2 = tx * tx + ty * ty + tz * tz
                        dist = np.sqrt(dist2)
                        area_pi = (share * weights[k]) * sa[qy, qx]  # (weights 1: the fixed pattern)
                        if disk:  # A / (pi |v|^2 + A)
                            spread = dist2 + area_pi
                            inv = one / (dist * spread)
                            solid = area_pi * dist * inv
                        else:  # Bunnell's 1 - 1 / sqrt(1 + A / (pi |v|^2))
                            spread = np.sqrt(dist2 + area_pi)
                            inv = one / (dist * spread)
                            solid = one - dist2 * inv
                        receiver = min(max((gx * tx + gy * ty + gz * tz) * (spread * inv) - gain_bias, zero), one)
                        fade = min(max(fade_at - dist * inv_fade, zero), one)
                        open_ *= one - solid * receiver * fade
                    if filtered:  # open^(1/8) for the filter, whose columns pass maps it
                        raw_padded[PAD + i, PAD + j] = np.sqrt(np.sqrt(np.sqrt(open_)))
                    else:
                        x = min(max(one - strength * (one - open_), zero), one)
                        raw_padded[PAD + i, PAD + j] = _power_numba(x, whole, eighths)
                if filtered:  # the filter's rows pass reads this row only
                    for j in range(PAD, PAD + w):
                        rows_padded[PAD + i, j] = _filter_pixel(raw_padded, sd, PAD + i, j, 0, 1)

        return sample

    #: The sampling loop per form factor (each compiled on first use).
    _ibao_numba = {form: _numba_sampler(form == "disk") for form in ("bunnell", "disk")}

    @numba.njit(parallel=True, fastmath=True, cache=True)
    def _columns_numba(src_padded, sd_padded, strength, whole, eighths, out):
        h, w = out.shape
        one, zero = np.float32(1), np.float32(0)
        for i in numba.prange(h):
            for j in range(w):
                mean = _filter_pixel(src_padded, sd_padded, PAD + i, PAD + j, 1, 0)
                squared = mean * mean
                fourth = squared * squared
                x = min(max(one - strength * (one - fourth * fourth), zero), one)
                out[i, j] = _power_numba(x, whole, eighths) if sd_padded[PAD + i, PAD + j] > 0 else one


def ibao_numba(depth, camera, normals, **keywords) -> np.ndarray:
    """IBAO of a depth map in numba (``parallel=True, fastmath=True``), the kernel's algorithm.

    ``keywords`` are ibao_cl.ibao's (its defaults where absent; :func:`peer_params`).
    """
    _check_camera(camera)
    params = peer_params(**keywords)
    surfels, kernel, columns = _numba_kernels()
    depth = np.asarray(depth, F)
    with np.errstate(invalid="ignore"):
        depth = np.where((depth > 0) & (depth < np.inf), depth, F(0))
    normals = np.ascontiguousarray(normals, F)
    cam = tuple(F(getattr(camera, k)) for k in ("fx", "fy", "cx", "cy"))
    h, w = depth.shape
    sd_padded, raw_padded, rows_padded = (np.zeros((h + 2 * PAD, w + 2 * PAD), F) for _ in range(3))
    inner = np.s_[PAD:PAD + h, PAD:PAD + w]
    sa = np.empty(depth.shape, F)
    surfels(depth, normals, *cam, F(params.min_view_cosine), sd_padded[inner], sa)
    weights = share_weights(params.samples) if params.filtered else np.ones(params.samples, F)
    kernel[params.form_factor](sd_padded, sa, normals, _offset_table(params), weights, *cam, F(params.radius),
                               F(params.max_radius_px), F(params.bias), F(params.strength), F(params.gain),
                               *params.power_parts, params.filtered, raw_padded, rows_padded)
    if not params.filtered:
        return np.ascontiguousarray(raw_padded[inner])
    out = np.empty(depth.shape, F)
    columns(rows_padded, sd_padded, F(params.strength), *params.power_parts, out)
    return out


# ---- the measurement ---------------------------------------------------------------------------------------------


def _timed_ms(run) -> float:
    start = time.perf_counter()
    run()
    return (time.perf_counter() - start) * 1e3


def measure(size=(1280, 720), samples=16, repeats=7, numpy_repeats=3, device=None) -> dict:
    """Median times (ms) of the device kernels, the library calls and the peers on the nave, for each of
    :data:`VARIANTS`; and their ratios."""
    import ibao_cl
    from ibao_cl import methods as registry
    from ibao_cl.bilateral import BilateralParams, enqueue_bilateral
    from ibao_cl.frame import upload_frame
    from ibao_cl.gbuffer import render_gbuffer
    from ibao_cl.runtime import get_runtime
    from ibao_cl.scenes import builtin
    from ibao_cl.timing import span_ms

    from ibao_cl.bench.runner import machine

    scene = builtin("nave")
    camera = scene.camera(*size)
    gb = render_gbuffer(scene.mesh, camera, scene.pose)
    radius = scene.radius
    rt = get_runtime(device)
    frame = upload_frame(gb.depth, camera, gb.normals, device=rt, tag="peers")
    keywords = {"radius": radius, "samples": samples}
    variants = {name: {**keywords, **given} for name, given in VARIANTS.items()}
    device_runs = {}
    for name, method, given in ([(f"ibao {v}", "ibao", kw) for v, kw in variants.items()]
                                + [("ssao", "ssao", keywords), ("ssao-raw", "ssao-raw", keywords)]):
        out = rt.buffer(f"peers:{name}", frame.shape.padded_pixels * 4)
        device_runs[name] = registry.method(method).pipeline(frame, given, out)
    raw = rt.buffer("peers:ssao-raw", frame.shape.padded_pixels * 4)
    blurred = rt.buffer("peers:blurred", frame.shape.padded_pixels * 4)
    device_runs["bilateral"] = lambda: [enqueue_bilateral(frame, BilateralParams.check(), raw, blurred)]
    device_runs["ssao-raw"]()  # the bilateral's input
    host_runs, numpy_runs = {}, {}
    for v, kw in variants.items():
        host_runs[f"ibao_cl.ibao call {v}"] = functools.partial(ibao_cl.ibao, gb.depth, camera, normals=gb.normals,
                                                                device=rt, **kw)
        host_runs[f"numba {v}"] = functools.partial(ibao_numba, gb.depth, camera, gb.normals, **kw)
        numpy_runs[f"numpy {v}"] = functools.partial(ibao_numpy, gb.depth, camera, gb.normals, **kw)
    for run in device_runs.values():
        span_ms(run())
    for run in host_runs.values():
        run()  # warm-up: builds, numba's compilation
    device_ms = {k: [] for k in device_runs}
    host_ms = {k: [] for k in (*host_runs, *numpy_runs)}
    for r in range(repeats):
        for name, run in device_runs.items():
            device_ms[name].append(span_ms(run()))
        for name, run in (host_runs | numpy_runs if r < numpy_repeats else host_runs).items():
            host_ms[name].append(_timed_ms(run))
    med = {k: float(np.median(v)) for k, v in {**device_ms, **host_ms}.items()}
    ratios = {}
    for v in variants:
        ibao_ms, call_ms = med[f"ibao {v}"], med[f"ibao_cl.ibao call {v}"]
        ratios[v] = {f"{peer} / ibao {against}": med[f"{peer} {v}"] / ms for against, ms in
                     (("device", ibao_ms), ("call", call_ms)) for peer in ("numba", "numpy")}
        ratios[v].update({f"{name} / ibao device": med[name] / ibao_ms for name in ("ssao", "ssao-raw")})
    return {
        "machine": machine(rt), "size": list(size), "samples": samples, "radius": radius, "repeats": repeats,
        "numpy_repeats": numpy_repeats, "variants": variants,
        "device_ms": {k: med[k] for k in device_runs}, "host_ms": {k: med[k] for k in host_ms},
        "all_ms": {**device_ms, **host_ms}, "ratios": ratios,
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", default="1280x720", help="WxH (default 1280x720)")
    parser.add_argument("--samples", type=int, default=16)
    parser.add_argument("--repeats", type=int, default=7, help="interleaved rounds (default 7)")
    parser.add_argument("--numpy-repeats", type=int, default=3, help="rounds that also time the NumPy peers")
    parser.add_argument("--device", default=None)
    parser.add_argument("--json", default=None, help="write the figures to this file")
    args = parser.parse_args(argv)
    width, height = (int(v) for v in args.size.lower().split("x"))
    result = measure((width, height), args.samples, args.repeats, min(args.numpy_repeats, args.repeats), args.device)
    m = result["machine"]
    print(f"{m['device']} ({m['platform_version']}); host {m['host_cpu']}; commit {m['git_commit']}"
          f"{' (with uncommitted changes)' if m.get('git_dirty') else ''}")
    print(f"nave {width}x{height}, {args.samples} samples, radius {result['radius']:g}, medians of {args.repeats} "
          f"interleaved rounds (NumPy: {result['numpy_repeats']})")
    for v, kw in result["variants"].items():
        print(f"  {v}: ibao_cl.ibao({', '.join(f'{k}={val!r}' for k, val in kw.items())})")
    names = list(result["variants"])
    print(f"  {'ms':26s}" + "".join(f"{v:>12s}" for v in names))
    rows = [("device  ibao", "ibao {}", result["device_ms"]), ("host    ibao_cl.ibao call", "ibao_cl.ibao call {}",
            result["host_ms"]), ("host    numba peer", "numba {}", result["host_ms"]),
            ("host    numpy peer", "numpy {}", result["host_ms"])]
    for label, key, figures in rows:
        print(f"  {label:26s}" + "".join(f"{figures[key.format(v)]:12.2f}" for v in names))
    for ratio in result["ratios"][names[0]]:
        print(f"  {ratio:26s}" + "".join(f"{result['ratios'][v][ratio]:11.2f}x" for v in names))
    for name in ("ssao", "ssao-raw", "bilateral"):
        print(f"  device  {name:18s}{result['device_ms'][name]:12.2f}")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(result, handle, indent=1)


if __name__ == "__main__":
    main()
