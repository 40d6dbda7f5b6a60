"""Slow, obviously-correct NumPy twin of ``kernels/ssrt.cl`` (see tests/twins.py for the conventions).

Every pixel at once, the same float32 operations in the same order as the
kernel (built without FMA contraction), so that on PoCL kernel and twin agree
bit for bit.  Rays and steps are looped over in Python, one NumPy expression
per formula line of the kernel.

``record``, when given, receives ``(slot, buffer, mask, x, y)`` per fetch
instruction (slot 0 the pixel's depth, 1 its normal, 2 + 2 (k STEPS + s) and
the next one the depth and normal of ray k's step s), which
:func:`twins_hbao.expected_trace` turns into the rows of the traced build.
"""

from __future__ import annotations

import numpy as np

from twins import DEPTH, NORMALS, Cam, dot, has_surface, oct_decode, sat, tangent_frame
from twins_hbao import _note

F = np.float32
EDGE_ON_COSINE = F(1e-4)


def ssrt(depth, camera, packed, rays, noise, *, radius, thickness, steps, tile, record=None):
    """Accessibility of every pixel: the fraction of the ``rays`` that meet no occluder within ``radius``."""
    cam = Cam(camera)
    height, width = depth.shape
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        # Step 1: P, n and the tangent frame (Duff et al. 2017).
        d_raw = np.asarray(depth, F)
        j, i, u, v = cam.pixel_grid()
        _note(record, 0, DEPTH, np.ones(depth.shape, bool), j, i)
        surf = has_surface(d_raw)
        d = np.where(surf, d_raw, F(1))
        n = oct_decode(packed)
        _note(record, 1, NORMALS, surf, j, i)
        p = cam.unproject(u, v, d)
        tangent, bitangent = tangent_frame(n)

        cell = ((i % tile) * tile + j % tile) * 3
        flat = np.asarray(noise, F).reshape(-1)
        rot_c, rot_s, jitter = flat[cell], flat[cell + 1], flat[cell + 2]
        step = F(radius) / F(steps)
        open_rays = np.zeros(depth.shape, F)
        for k in range(len(rays)):
            # Step 2: the ray's direction in view space.
            lx, ly, lz = (F(c) for c in rays[k])
            rx, ry = rot_c * lx - rot_s * ly, rot_s * lx + rot_c * ly
            w = tuple(tangent[c] * rx + bitangent[c] * ry + n[c] * lz for c in range(3))
            marching = surf.copy()
            occluded = np.zeros(depth.shape, bool)
            for s in range(steps):
                slot = 2 + 2 * (k * steps + s)
                # Step 3: the point, its texel, and whether the march ends open there.
                t = (F(s) + jitter) * step
                q = tuple(p[c] + w[c] * t for c in range(3))
                d_q = -q[2]
                in_front = np.ones(depth.shape, bool) if cam.ortho else d_q > 0
                qu, qv = cam.project(q)
                qxf, qyf = np.floor(qu), np.floor(qv)
                on_screen = in_front & (qxf >= 0) & (qxf < F(width)) & (qyf >= 0) & (qyf < F(height))
                marching = marching & on_screen
                qx = np.where(marching, qxf, j.astype(F)).astype(np.int64)
                qy = np.where(marching, qyf, i.astype(F)).astype(np.int64)
                d_s = d_raw[qy, qx]
                _note(record, slot, DEPTH, marching, qx, qy)
                patch = marching & has_surface(d_s)
                m = oct_decode(packed[qy, qx])
                _note(record, slot + 1, NORMALS, patch, qx, qy)

                # Step 4: behind q's tangent plane, and within thickness of it.
                sp = cam.unproject(qx.astype(F) + F(0.5), qy.astype(F) + F(0.5), np.where(patch, d_s, d))
                m_s, m_q = dot(m, sp), dot(m, q)
                if cam.ortho:
                    facing = m[2] > EDGE_ON_COSINE
                    d_plane = d_q - (m_s - m_q) / np.where(facing, m[2], F(1))
                else:
                    facing = m_q < F(-EDGE_ON_COSINE) * np.sqrt(dot(q, q))
                    d_plane = d_q * m_s / np.where(facing, m_q, F(-1))
                hit = patch & facing & (m_q < m_s) & (d_q > d_s) & (d_q - d_plane <= F(thickness))
                occluded = occluded | hit
                marching = marching & ~hit
            # Step 5: count the ray if it met no occluder.
            open_rays = open_rays + np.where(surf & ~occluded, F(1), F(0))
        accessible = sat(open_rays * (F(1) / F(len(rays))))
    return np.where(surf, accessible, F(1)).astype(F)
