"""Why IBAO missed the ray-traced reference, and what fixed it.

Run from the repository root::

    python studies/ibao_study.py [--part estimator|pattern|suite|tune|report|timing|all]
                               [--out bench-out/ibao-study]

A study, not a test: it prints the tables of docs/TUNING.md, section "IBAO
estimator study", and writes PNGs of what it compares under ``--out``.  All of
it takes about 6 minutes on 2 cores once the references are cached.

What it builds
--------------
* ``floor-wall``: a floor (y = 0) meeting a wall (x = 0), seen obliquely from
  eye (4, 2, 0) looking at the crease, 320x240, 50 degree fov, R = 1, the
  G-buffer's normals.  Closed form of the reference at a point of the floor at
  distance a R from the wall (or of the wall at height a R above the floor):
  ``A(a) = 1 - (acos a - a sqrt(1 - a^2)) / pi``.
* ``sphere``: a sphere of radius 0.5 resting on the floor at the origin, seen
  from eye (2.6, 1.0, 1.4), 320x240, 50 degree fov, R = 1.  Its floor profile
  ``A(rho)`` (rho = horizontal distance from the contact point) is integrated
  exactly (analytic ray-sphere hits cut at R over a 512 x 512 cosine-weighted
  grid of directions); where the whole sphere is within R it is the
  unoccluded-sphere form factor ``1 - (s / D)^3``.
* Both with ``ibao_cl.render_gbuffer`` and ``ibao_cl.reference_ao`` (1024 rays,
  ray offset 10 um), cached under ``~/.cache/ibao_cl/study``; the references'
  bins agree with the closed forms to 0.001.

What it measures
----------------
``estimate()`` is IBAO written plainly in NumPy (float64) with every piece
switchable (:class:`Variant`): the region cap and a surfel mip chain for the
region beyond it, the pattern (the paper's fixed spiral, or the 8 interleaved
patterns of ``ibao_cl.ibao.interleaved_patterns`` over the 4x4 tile, with the
de-interleaving filter; rings equally spaced in area or in radius; the
paper's dual narrow + wide regions), the per-sample area (with or without the
tilt term ``1 / |n . view|``), the form factor (Bunnell's
``1 - 1/sqrt(1 + A/(pi v^2))``, the disk's ``A / (pi v^2 + A)``, the point's
``A / (pi v^2)``), the emitter term, the receiver term (Bunnell's saturated
gain ``sat(g (cos - bias))`` or the cosine ``max(cos - bias, 0) / (1 - bias)``),
the cut at R (hard or a fade), sum or product, strength and the final
exponent.  Its first variant reproduces the kernel before the study exactly,
and :data:`FINAL` the library's defaults after it.

Parts:
``estimator``  binned error profiles (floor and wall at a R from the crease,
               floor at rho from the sphere's contact), one piece at a time.
``suite``      the same pieces on the quality suite's *tuning* scenes
               (bench/quality_suite.py: procedural scenes and Sponza, R = 0.5
               and 1, 16 samples): r, RMSE, SSIM, gradient RMSE, noise, bias.
``pattern``    fixed vs interleaved patterns, the filter, the region cap, the
               mip chain, dual regions, on the tuning scenes, and PNG sheets of
               nave and Sponza to look at (ghost copies).
``tune``       the grid of the library kernel's bias, strength, power and cap
               on the tuning scenes that chose the defaults.
``report``     before/after: SSAO raw, SSAO + bilateral, IBAO's paper variant
               and its defaults at 8/16/32 samples, on the tuning scenes and on
               the held-out evaluation scenes (reported, never tuned on).
``timing``     device time at 1280x720, 16 samples, before/after in one process.
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))  # quality_suite, as a script beside the package's copy

import ibao_cl  # noqa: E402
from ibao_cl import metrics  # noqa: E402
from ibao_cl.camera import Camera, look_at  # noqa: E402
from ibao_cl.ibao import PAPER_VARIANT, disk_pattern  # noqa: E402
from ibao_cl.quality import cache_dir  # noqa: E402

SIZE = (320, 240)
FOV = 50.0
R = 1.0
RAYS = 1024
SPHERE_RADIUS = 0.5

# --------------------------------------------------------------------------- scenes


def _box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _concat(parts):
    return trimesh.util.concatenate(parts)


FLOOR = ((-1.0, -1.0, -40.0), (40.0, 0.0, 40.0))


def floor_wall_mesh():
    return _concat([_box(*FLOOR), _box((-1.0, 0.0, -40.0), (0.0, 20.0, 40.0))])


def sphere_mesh():
    ball = trimesh.creation.icosphere(subdivisions=6, radius=SPHERE_RADIUS)
    ball.apply_translation((0.0, SPHERE_RADIUS, 0.0))
    return _concat([_box(*FLOOR), ball])


@dataclass
class StudyScene:
    name: str
    camera: Camera
    depth: np.ndarray
    normals: np.ndarray
    mask: np.ndarray
    world: np.ndarray  # world positions (H, W, 3)
    reference: np.ndarray
    exact: np.ndarray  # closed form where it applies, NaN elsewhere
    coordinate: np.ndarray  # a (distance from the feature in units of R), NaN elsewhere
    groups: dict  # name -> bool mask of the pixels a profile bins


def _render(name, mesh, eye, target):
    camera = Camera.from_fov(*SIZE, FOV)
    pose = look_at(eye, target)
    g = ibao_cl.render_gbuffer(mesh, camera, pose)
    path = cache_dir() / "study" / f"{name}-{SIZE[0]}x{SIZE[1]}-R{R:g}-rays{RAYS}-eps1e-5.npy"
    if path.exists():
        reference = np.load(path)
    else:
        # The default ray offset (1e-4 of the 80 m scene's size, 8 mm) would lift the origins by a third of
        # the floor-sphere gap at rho = 0.15 R and darken the contact by 0.03: offset by 10 um instead.
        reference = ibao_cl.reference_ao(mesh, camera, pose, radius=R, rays=RAYS, gbuffer=g, epsilon=1e-5)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.save(path, reference)
    return camera, g, reference


def crease_closed_form(a):
    a = np.clip(a, 0.0, 1.0)
    return 1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi


def floor_wall() -> StudyScene:
    camera, g, reference = _render("floor-wall", floor_wall_mesh(), (4.0, 2.0, 0.0), (0.0, 0.0, 0.0))
    w = g.world_positions
    floor = g.mask & (np.abs(w[..., 1]) < 1e-6) & (w[..., 0] > 0)
    wall = g.mask & (np.abs(w[..., 0]) < 1e-6) & (w[..., 1] > 0)
    coordinate = np.full(camera.shape, np.nan)
    coordinate[floor] = w[floor][:, 0] / R
    coordinate[wall] = w[wall][:, 1] / R
    exact = np.where(floor | wall, crease_closed_form(np.nan_to_num(coordinate)), np.nan)
    return StudyScene("floor-wall", camera, g.depth, g.normals, g.mask, w, reference, exact, coordinate,
                      {"floor": floor, "wall": wall})


def sphere_profile(rho, s=SPHERE_RADIUS, radius=R, grid=512):
    """Exact A(rho) on the floor beside a sphere of radius s resting on it (analytic hits cut at R)."""
    k = (np.arange(grid) + 0.5) / grid
    a, b = np.meshgrid(k, k)
    # Cosine-weighted directions (Malley): a uniform disk point lifted to the hemisphere.
    r, phi = np.sqrt(a), 2 * np.pi * b
    dirs = np.stack([r * np.cos(phi), np.sqrt(np.maximum(0.0, 1 - r * r)), r * np.sin(phi)], -1).reshape(-1, 3)
    out = np.empty(len(rho))
    c = np.array([0.0, s, 0.0])
    for i, x in enumerate(rho):
        oc = np.array([x, 0.0, 0.0]) - c
        bq = dirs @ oc
        cq = oc @ oc - s * s
        disc = bq * bq - cq
        t = -bq - np.sqrt(np.maximum(disc, 0.0))
        hit = (disc >= 0) & (t > 0) & (t <= radius)
        out[i] = 1.0 - hit.mean()
    return out


def sphere_on_floor() -> StudyScene:
    camera, g, reference = _render("sphere", sphere_mesh(), (2.6, 1.0, 1.4), (0.0, 0.25, 0.0))
    w = g.world_positions
    floor = g.mask & (np.abs(w[..., 1]) < 1e-6)
    rho = np.hypot(w[..., 0], w[..., 2])
    coordinate = np.where(floor, rho / R, np.nan)
    table_rho = np.linspace(0.0, 2.0, 401)
    table = sphere_profile(table_rho)
    exact = np.where(floor, np.interp(np.nan_to_num(rho), table_rho, table), np.nan)
    return StudyScene("sphere", camera, g.depth, g.normals, g.mask, w, reference, exact, coordinate,
                      {"floor": floor})


CREASE_BINS = ((0.02, 0.1), (0.1, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0))
SPHERE_BINS = ((0.1, 0.2), (0.2, 0.35), (0.35, 0.5), (0.5, 0.75), (0.75, 1.0), (1.0, 1.5))


def profile(scene: StudyScene, ao, group, bins):
    """Mean error against the closed form per bin of the distance a (in units of R)."""
    m = scene.groups[group]
    out = []
    for lo, hi in bins:
        sel = m & (scene.coordinate >= lo) & (scene.coordinate < hi)
        out.append(float(np.mean(ao[sel] - scene.exact[sel])) if sel.any() else np.nan)
    return np.array(out)


# --------------------------------------------------------------------------- the estimator in NumPy


@dataclass(frozen=True)
class Variant:
    """One IBAO estimator; the defaults are the kernel's before this study (the paper's, as tuned)."""

    label: str = "kernel before the study"
    samples: int = 16
    max_radius_px: float = 32.0
    pattern: str = "fixed"  # "fixed" (the paper's) or "interleaved" (4x4 tile) -- then filter
    radial: str = "area"  # rings equally spaced in area (the paper's) or in radius ("linear", weighted)
    filter: bool = False  # the de-interleaving depth-aware 5x5 pass
    area: str = "tilt"  # "tilt": footprint / max(|n.view|, min_cos); "flat": footprint
    min_cos: float = 0.2
    form: str = "bunnell"  # "bunnell", "disk", "point"
    emitter: str = "solid"  # "solid" (1), "both" |cos_e|, "front" sat(-cos_e)
    receiver: str = "gain"  # "gain": sat(g (cos - bias)); "cos": max(cos - bias, 0) / (1 - bias)
    gain: float = 2.0
    bias: float = 0.05
    fade: float = 0.05  # fade width in units of R (0: hard cut at R)
    combine: str = "product"
    strength: float = 1.0
    power: float = 1.0
    mip: int = 0  # surfels of the outer region from mip level >= 1 where the region exceeds the cap
    dual: float = 0.0  # fraction of samples in a narrow inner region (the paper's dual regions)


def weighted_patterns(samples, radial="area"):
    """The 8 interleaved patterns with each sample's share of the region, ``(8, N, 3)``: x, y, w.

    ``"area"``: the library's (:func:`ibao_cl.ibao.interleaved_patterns`, w = 1).  ``"linear"``: the
    same spirals with rings equally spaced in radius (denser near the pixel), each sample weighted by
    the area of its ring, ``w = (2k + 1) / (N / 2)`` (mean 1).
    """
    from ibao_cl.ibao import interleaved_patterns

    base = interleaved_patterns(samples).astype(float)
    out = np.concatenate([base, np.ones(base.shape[:2] + (1,))], axis=-1)
    if radial == "linear":
        half = samples // 2
        k = np.arange(half)
        for m in range(len(out)):
            t = (k + (m + 0.5) / len(out)) / half
            scale = t / np.sqrt(t)  # sqrt(t) -> t
            for block in (slice(0, half), slice(half, 2 * half)):
                out[m, block, :2] *= scale[:, None]
                out[m, block, 2] = (2 * k + 1) / half
    return out


def _surfels(depth, normals, camera, v: Variant):
    P = camera.unproject(np.where(np.isfinite(depth), depth, 1.0))
    d = -P[..., 2]
    footprint = (d / camera.fx) * (d / camera.fy)
    view = -P / np.linalg.norm(P, axis=-1, keepdims=True)
    cos_view = np.abs(np.sum(normals * view, -1))
    area = footprint / np.maximum(cos_view, v.min_cos) if v.area == "tilt" else footprint
    return P, area


def _mip(P, area, valid, levels):
    """Surfel mip chain: level l texel = area-weighted mean position and summed area of its 2x2 children."""
    chain = [(P, area, valid)]
    for _ in range(levels):
        P, area, valid = chain[-1]
        h, w = P.shape[0] // 2 * 2, P.shape[1] // 2 * 2
        wgt = np.where(valid, area, 0.0)[:h, :w]
        Pw = (np.nan_to_num(P[:h, :w]) * wgt[..., None])
        s = lambda x: x[0::2, 0::2] + x[1::2, 0::2] + x[0::2, 1::2] + x[1::2, 1::2]  # noqa: E731
        total = s(wgt)
        ok = total > 0
        Pm = s(Pw) / np.where(ok, total, 1.0)[..., None]
        chain.append((Pm, total / 4.0, ok))  # area per level-0 pixel
    return chain


def estimate(scene_depth, normals, camera, variant: Variant, *, radius=R, occlusion_only=False):
    """IBAO of one view as ``variant`` says, float64 (H, W) (or its raw occlusion, before strength)."""
    v = variant
    depth = np.asarray(scene_depth, float)
    valid = np.isfinite(depth) & (depth > 0)
    normals = np.asarray(normals, float)
    P, area = _surfels(depth, normals, camera, v)
    h, w = depth.shape
    jj, ii = np.meshgrid(np.arange(w), np.arange(h))
    u, vv = jj + 0.5, ii + 0.5
    d = -P[..., 2]
    r_full = radius * camera.fy / d
    r_px = np.minimum(r_full, v.max_radius_px)
    n = v.samples
    from ibao_cl.ibao import TILE_SLOTS

    if v.pattern == "fixed" and v.radial == "area":
        base = np.concatenate([disk_pattern(n), np.ones((n, 1), np.float32)], axis=1).astype(float)
        offsets = np.broadcast_to(base[:, None, None, :], (n, h, w, 3))
    elif v.pattern == "fixed":
        offsets = np.broadcast_to(weighted_patterns(n, v.radial)[0][:, None, None, :], (n, h, w, 3))
    else:
        table = weighted_patterns(n, v.radial)  # (patterns, n, 3)
        offsets = np.moveaxis(table[TILE_SLOTS[ii % 4, jj % 4]], 2, 0)  # (n, h, w, 3)
    shares = (r_px * r_px / n)[None] * offsets[..., 2]
    radii = np.broadcast_to(r_px[None], (n, h, w)).copy()
    if v.dual > 0:
        # The paper's dual regions as one quadrature: k_in samples over a narrow disk r / 3, the others
        # over the annulus out to r (the wide spiral mapped onto it, area for area).
        k_in = int(round(v.dual * n))
        r_in = r_px / 3.0
        narrow, wide = disk_pattern(k_in).astype(float), disk_pattern(n - k_in).astype(float)
        rho = np.hypot(wide[:, 0], wide[:, 1])
        stretched = np.sqrt(1.0 / 9.0 + (1.0 - 1.0 / 9.0) * rho * rho) / rho
        offsets = np.empty((n, h, w, 3))
        offsets[:k_in, ..., :2] = narrow[:, None, None, :] / 3.0
        offsets[k_in:, ..., :2] = (wide * stretched[:, None])[:, None, None, :]
        offsets[..., 2] = 1.0
        shares = np.empty((n, h, w))
        shares[:k_in] = (r_in * r_in / k_in)[None]
        shares[k_in:] = ((r_px * r_px - r_in * r_in) / (n - k_in))[None]
    chain = _mip(P, area, valid, 3) if v.mip else None
    level_of = np.zeros((h, w), int)
    if v.mip:
        r_all = np.minimum(r_full, 8 * v.max_radius_px)
        radii = np.broadcast_to(r_all[None], (n, h, w)).copy()
        shares = (r_all * r_all / n)[None] * offsets[..., 2]
    product = v.combine == "product"
    total = np.ones((h, w)) if product else np.zeros((h, w))
    for k in range(n):
        ox, oy = offsets[k, ..., 0], offsets[k, ..., 1]
        rk = radii[k]
        qxf, qyf = np.floor(u + rk * ox), np.floor(vv + rk * oy)
        if v.mip:
            reach = rk * np.hypot(ox, oy)
            level = np.clip(np.ceil(np.log2(np.maximum(reach / v.max_radius_px, 1.0))), 0, 3).astype(int)
            level = np.where(reach <= v.max_radius_px / 2, 0, level)
        else:
            level = level_of
        qx, qy = qxf.astype(int), qyf.astype(int)
        inside = valid & (qx >= 0) & (qx < w) & (qy >= 0) & (qy < h) & ((qx != jj) | (qy != ii))
        cx, cy = np.where(inside, qx, jj), np.where(inside, qy, ii)
        if v.mip:
            Q = np.empty((h, w, 3))
            a_q = np.empty((h, w))
            ok = np.empty((h, w), bool)
            for lev in range(4):
                sel = level == lev
                if not sel.any():
                    continue
                Pl, al, vl = chain[lev]
                lx = np.minimum(cx[sel] >> lev, Pl.shape[1] - 1)
                ly = np.minimum(cy[sel] >> lev, Pl.shape[0] - 1)
                Q[sel], a_q[sel], ok[sel] = Pl[ly, lx], al[ly, lx], vl[ly, lx]
        else:
            Q, a_q, ok = P[cy, cx], area[cy, cx], valid[cy, cx]
        use = inside & ok
        vec = Q - P
        dist = np.linalg.norm(vec, axis=-1)
        dist = np.where(dist > 0, dist, 1e-9)
        A = np.pi * shares[k] * a_q
        if v.form == "bunnell":
            form = 1.0 - dist / np.sqrt(dist * dist + A / np.pi)
        elif v.form == "disk":
            form = A / (np.pi * dist * dist + A)
        else:
            form = np.minimum(A / (np.pi * dist * dist), 1.0)
        cos_r = np.sum(normals * vec, -1) / dist
        if v.receiver == "gain":
            receiver = np.clip(v.gain * (cos_r - v.bias), 0.0, 1.0)
        else:
            receiver = np.maximum(cos_r - v.bias, 0.0) / (1.0 - v.bias)
        if v.emitter == "solid":
            emitter = 1.0
        else:
            cos_e = np.sum(normals[cy, cx] * vec, -1) / dist
            if v.emitter == "split":  # front faces as thin surfaces, hidden sides as solid
                emitter = np.where(cos_e < 0, -cos_e, 1.0)
            else:
                emitter = np.abs(cos_e) if v.emitter == "both" else np.clip(-cos_e, 0.0, 1.0)
        cut = (dist < radius).astype(float) if v.fade == 0 else np.clip((radius - dist) / (v.fade * radius), 0, 1)
        occ = np.where(use, np.clip(form * emitter * receiver * cut, 0.0, 1.0), 0.0)
        total = total * (1.0 - occ) if product else total + occ
    occlusion = 1.0 - total if product else total
    return occlusion if occlusion_only else finish(occlusion, depth, v)


def finish(occlusion, depth, v: Variant):
    """Strength, the final exponent (in the sampling pass, as the kernel does) and the filter."""
    valid = np.isfinite(depth) & (depth > 0)
    ao = np.where(valid, np.clip(1.0 - v.strength * occlusion, 0.0, 1.0) ** v.power, 1.0)
    return deinterleave(ao, depth) if v.filter else ao


def deinterleave_separable(ao, depth, tolerance=0.1):
    """The filter as two 5-tap passes (rows, then columns), each (0.5, 1, 1, 1, 0.5) x Tukey's depth weight."""
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    d = np.where(valid, depth, 1.0)
    taps = (0.5, 1.0, 1.0, 1.0, 0.5)
    out = ao
    for axis in (1, 0):
        num, den = np.zeros((h, w)), np.zeros((h, w))
        n = w if axis == 1 else h
        for t, wt in zip(range(-2, 3), taps):
            idx = np.arange(n) + t
            ok = (idx >= 0) & (idx < n)
            idx = np.clip(idx, 0, n - 1)
            take = (lambda x: x[:, idx]) if axis == 1 else (lambda x: x[idx, :])
            inside = ok[None, :] if axis == 1 else ok[:, None]
            dq, aq, vq = take(d), take(out), take(valid)
            x = np.abs(dq - d) / (d * tolerance)
            weight = np.where(inside & vq & (x < 1), wt * (1 - x * x) ** 2, 0.0)
            num += weight * aq
            den += weight
        out = np.where(valid, num / np.where(den > 0, den, 1.0), 1.0)
    return out


def deinterleave(ao, depth, tolerance=0.1):
    """The de-interleaving filter: the kernel's two 5-tap passes (SEPARABLE), or one 5x5 window of their
    outer product -- both average the 16 slots of the 4x4 tile with equal weights on a surface."""
    if SEPARABLE:
        return deinterleave_separable(ao, depth, tolerance)
    from ibao_cl.ibao import DEINTERLEAVE_TAPS

    weights = np.outer(DEINTERLEAVE_TAPS, DEINTERLEAVE_TAPS)
    h, w = depth.shape
    valid = np.isfinite(depth) & (depth > 0)
    d = np.where(valid, depth, 1.0)
    num, den = np.zeros((h, w)), np.zeros((h, w))
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            ys, xs = np.clip(np.arange(h) + dy, 0, h - 1), np.clip(np.arange(w) + dx, 0, w - 1)
            inside = ((np.arange(h) + dy >= 0) & (np.arange(h) + dy < h))[:, None] & \
                     ((np.arange(w) + dx >= 0) & (np.arange(w) + dx < w))[None, :]
            dq, aq = d[ys][:, xs], ao[ys][:, xs]
            x = np.abs(dq - d) / (d * tolerance)
            wt = weights[dy + 2, dx + 2] * np.where(x < 1, (1 - x * x) ** 2, 0.0)
            wt = np.where(inside & valid[ys][:, xs], wt, 0.0)
            num += wt * aq
            den += wt
    return np.where(valid, num / np.where(den > 0, den, 1.0), 1.0)


# --------------------------------------------------------------------------- reports


def save_png(path: Path, image):
    from ibao_cl import io

    path.parent.mkdir(parents=True, exist_ok=True)
    io.write_image(str(path), np.clip(image, 0, 1).astype(np.float32))


def fmt_profile(p):
    return " | ".join("–" if not np.isfinite(x) else f"{x:+.3f}" for x in p)


def estimator_part(out: Path, variants, log=print):
    fw, sp = floor_wall(), sphere_on_floor()
    head_c = " | ".join(f"{lo:g}–{hi:g}" for lo, hi in CREASE_BINS)
    head_s = " | ".join(f"{lo:g}–{hi:g}" for lo, hi in SPHERE_BINS)
    log(f"| variant | floor a: {head_c} | wall a: {head_c} | sphere floor rho: {head_s} |")
    log("|---|" + "---:|" * (2 * len(CREASE_BINS) + len(SPHERE_BINS)))
    rows = [("reference (1024 rays)", fw.reference, sp.reference)]
    for label, params in (("library kernel, paper variant", PAPER), ("library kernel, defaults", {}),
                          ("library kernel, defaults, 64 samples", {"samples": 64})):
        params = {"samples": 16, **params}
        rows.append((label, ibao_cl.ibao(fw.depth, fw.camera, normals=fw.normals, radius=R, **params),
                     ibao_cl.ibao(sp.depth, sp.camera, normals=sp.normals, radius=R, **params)))
    for variant in variants:
        a = estimate(fw.depth, fw.normals, fw.camera, variant)
        b = estimate(sp.depth, sp.normals, sp.camera, variant)
        rows.append((variant.label, a, b))
    results = {}
    for label, a, b in rows:
        pf, pw = profile(fw, a, "floor", CREASE_BINS), profile(fw, a, "wall", CREASE_BINS)
        ps = profile(sp, b, "floor", SPHERE_BINS)
        results[label] = (pf, pw, ps)
        log(f"| {label} | {fmt_profile(pf)} | {fmt_profile(pw)} | {fmt_profile(ps)} |")
        name = label.replace(" ", "_").replace("/", "-").replace(",", "")[:60]
        save_png(out / "floor-wall" / f"{name}.png", a)
        save_png(out / "sphere" / f"{name}.png", b)
    return fw, sp, results


SEPARABLE = True  # the kernel's filter; False: the 5x5 window (measured the same, 2.5x the taps)
#: The paper's variant as the library had it before this study (its old defaults).
PAPER = PAPER_VARIANT
BIG = 1000.0  # a cap no view here reaches: the whole region R fy / d
NEW = dict(form="disk", receiver="cos", bias=0.0)
IL = dict(pattern="interleaved", filter=True)
#: The library's defaults after this study, in NumPy (studies/ibao_study.py --part tune chose them).
FINAL = Variant(label="final: disk, cos receiver (bias 0.15), interleaved + filter, cap 128, s 0.7, power 1.5",
                max_radius_px=128.0, form="disk", receiver="cos", bias=0.15, strength=0.7, power=1.5, **IL)
ESTIMATOR_STEPS = [
    Variant(label="paper (replica of the kernel before)"),
    Variant(label="cap off", max_radius_px=BIG),
    Variant(label="cap off, no tilt term", max_radius_px=BIG, area="flat"),
    Variant(label="cap off, disk form factor", max_radius_px=BIG, form="disk"),
    Variant(label="cap off, point form factor", max_radius_px=BIG, form="point"),
    Variant(label="cap off, disk, receiver cos", max_radius_px=BIG, **NEW),
    Variant(label="cap off, disk, receiver cos, no tilt", max_radius_px=BIG, area="flat", **NEW),
    Variant(label="cap off, disk, receiver cos, emitter abs(cos_e)", max_radius_px=BIG, emitter="both", **NEW),
    Variant(label="cap off, disk, receiver cos, emitter abs(cos_e), 256 samples", max_radius_px=BIG, emitter="both",
            samples=256, **NEW),
    Variant(label="cap off, disk, receiver cos, 256 samples", max_radius_px=BIG, samples=256, **NEW),
    Variant(label="cap off, disk, receiver cos, sum", max_radius_px=BIG, combine="sum", **NEW),
    Variant(label="cap off, disk, receiver cos, hard cut", max_radius_px=BIG, fade=0.0, **NEW),
    Variant(label="cap off, disk, receiver cos, linear rings", max_radius_px=BIG, radial="linear", **NEW),
    Variant(label="cap off, disk, receiver cos, dual 3/8 in r/3", max_radius_px=BIG, dual=0.375, **NEW),
    Variant(label="cap 32, disk, receiver cos", **NEW),
    Variant(label="cap 32 + mip, disk, receiver cos", mip=1, **NEW),
    Variant(label="cap off, disk, receiver cos, interleaved + filter", max_radius_px=BIG, **IL, **NEW),
    FINAL,
    replace(FINAL, label="final, 64 samples", samples=64),
]
#: The same pieces on the quality suite's tuning scenes.
SUITE_CANDIDATES = [
    Variant(label="paper (replica of the kernel before)"),
    Variant(label="paper, cap off", max_radius_px=BIG),
    Variant(label="cap off, disk, receiver cos", max_radius_px=BIG, **NEW),
    Variant(label="paper, interleaved + filter", **IL),
    Variant(label="paper, cap off, interleaved + filter", max_radius_px=BIG, **IL),
    Variant(label="cap off, disk, receiver cos, interleaved + filter", max_radius_px=BIG, **IL, **NEW),
    Variant(label="  ... bunnell form factor", max_radius_px=BIG, **IL, receiver="cos", bias=0.0),
    Variant(label="  ... point form factor", max_radius_px=BIG, **IL, form="point", receiver="cos", bias=0.0),
    Variant(label="  ... no tilt term", max_radius_px=BIG, area="flat", **IL, **NEW),
    Variant(label="  ... emitter abs(cos_e)", max_radius_px=BIG, emitter="both", **IL, **NEW),
    Variant(label="  ... emitter split (abs(cos_e) front, 1 back)", max_radius_px=BIG, emitter="split", **IL, **NEW),
    Variant(label="  ... sum", max_radius_px=BIG, combine="sum", **IL, **NEW),
    Variant(label="  ... hard cut", max_radius_px=BIG, fade=0.0, **IL, **NEW),
    Variant(label="  ... receiver bias 0.15", max_radius_px=BIG, **IL, form="disk", receiver="cos", bias=0.15),
    FINAL,
]
#: Patterns, filter, region cap, mip and dual regions, each with the final estimator.
PATTERN_CANDIDATES = [
    replace(FINAL, label="fixed pattern, no filter", pattern="fixed", filter=False),
    replace(FINAL, label="interleaved, no filter", filter=False),
    replace(FINAL, label="fixed pattern + filter", pattern="fixed"),
    FINAL,
    replace(FINAL, label="interleaved + filter, linear rings", radial="linear"),
    replace(FINAL, label="dual regions (3/8 of the samples in r / 3), fixed + filter", pattern="fixed", dual=0.375),
    replace(FINAL, label="interleaved + filter, cap 32", max_radius_px=32.0),
    replace(FINAL, label="interleaved + filter, cap 32 + mip (outer samples from levels 1-3)", max_radius_px=32.0,
            mip=1),
    replace(FINAL, label="interleaved + filter, cap off", max_radius_px=BIG),
]


# --------------------------------------------------------------------------- the quality suite


def tuning_cases(log=print):
    """The quality suite's tuning cases (procedural scenes and Sponza; 1024-ray references, cached)."""
    import quality_suite as qs

    return qs.build_cases(qs.scenes(qs.SPLIT["tune"], log=log), log=log)


def evaluation_cases(log=print):
    import quality_suite as qs

    return qs.build_cases(qs.scenes(qs.SPLIT["eval"], log=log), log=log)


SUITE_FIGURES = ("r", "rmse", "ssim", "gradient_rmse", "noise", "bias")


def suite_rows(cases, run, label, samples=16):
    rows = []
    for case in cases:
        ao = run(case, samples)
        f = metrics.compare(ao, case.reference, valid=case.mask)
        rows.append({"method": label, "scene": case.scene, "view": case.view, "radius": case.radius,
                     **{k: f[k] for k in SUITE_FIGURES}})
    return rows


def suite_mean(rows, radius=None):
    """Mean over views within each scene, then over scenes (each scene counts once)."""
    by_scene = {}
    for r in rows:
        if radius is None or r["radius"] == radius:
            by_scene.setdefault(r["scene"], []).append(r)
    means = [{k: np.nanmean([r[k] for r in g]) for k in SUITE_FIGURES} for g in by_scene.values()]
    return {k: float(np.nanmean([m[k] for m in means])) for k in SUITE_FIGURES}


def fmt_suite(label, f):
    return (f"| {label} | {f['r']:.3f} | {f['rmse']:.3f} | {f['ssim']:.3f} | {f['gradient_rmse']:.4f} | "
            f"{f['noise']:.4f} | {f['bias']:+.3f} |")


SUITE_HEAD = ("| variant | r | RMSE | SSIM | gradient RMSE | noise | bias |\n"
              "|---|---:|---:|---:|---:|---:|---:|")


def numpy_runner(variant):
    return lambda case, n: estimate(case.depth, case.normals, case.camera, replace(variant, samples=n),
                                    radius=case.radius)


def library_runner(**params):
    return lambda case, n: ibao_cl.ibao(case.depth, case.camera, normals=case.normals, radius=case.radius,
                                        samples=n, device="pocl", **params)


def ssao_runner(**params):
    return lambda case, n: ibao_cl.ssao(case.depth, case.camera, normals=case.normals, radius=case.radius,
                                        samples=n, device="pocl", **params)


def suite_part(variants, cases=None, log=print, baselines=True):
    cases = tuning_cases() if cases is None else cases
    log(SUITE_HEAD)
    results = {}
    runs = []
    if baselines:
        runs += [("SSAO raw", ssao_runner(blur=False)), ("SSAO + bilateral", ssao_runner()),
                 ("library IBAO, defaults", library_runner())]
    runs += [(v.label, numpy_runner(v)) for v in variants]
    for label, run in runs:
        rows = suite_rows(cases, run, label)
        results[label] = rows
        log(fmt_suite(label, suite_mean(rows)))
    return results


# --------------------------------------------------------------------------- device time

#: The last commit of kernels/ibao.cl before this study: the paper's kernel as the library had it.
BEFORE_COMMIT = "6a8a9b3b93d155a667510783cc551f190e333c47"


def timing_part(size=(1280, 720), samples=16, rounds=15, log=print):
    """IBAO's device time before/after on nave at ``size``: same process, interleaved rounds, medians.

    "before" is kernels/ibao.cl of :data:`BEFORE_COMMIT` (read with ``git show``, built under another
    name), enqueued with its own arguments after the same surfel prepass; "after" is
    :func:`ibao_cl.ibao.enqueue_ibao` at the defaults (sampling and filter).  Also the new kernel's
    paper variant and its sampling pass alone.
    """
    import subprocess

    import ibao_cl.runtime as runtime
    from ibao_cl import scenes
    from ibao_cl.frame import upload_frame
    from ibao_cl.ibao import MAX_MIP_LEVELS, IBAOParams, chain_texels, enqueue_ibao, enqueue_surfels
    from ibao_cl.timing import span_ms

    old_source = subprocess.run(["git", "show", f"{BEFORE_COMMIT}:kernels/ibao.cl"], cwd=ROOT, check=True,
                                capture_output=True, text=True).stdout
    current = runtime.kernel_source

    def kernel_source(name):
        return _inline_header(old_source) if name == "ibao_before.cl" else current(name)

    runtime.kernel_source = kernel_source
    scene = scenes.builtin("nave")
    camera = scene.camera(*size)
    g = ibao_cl.render_gbuffer(scene.mesh, camera, scene.pose)
    frame = upload_frame(g.depth, camera, None, device="pocl", tag="timing")
    rt = frame.runtime
    pixels = frame.shape.padded_pixels
    surfels = rt.buffer("timing:surfels", chain_texels(frame.shape, MAX_MIP_LEVELS) * 8)
    out = rt.buffer("timing:out", pixels * 4)
    new = IBAOParams.check(radius=scene.radius, samples=samples)
    paper = IBAOParams.check(radius=scene.radius, samples=samples, form_factor="bunnell", pattern="fixed",
                             bias=0.05, strength=1.0, power=1.0)
    unfiltered = IBAOParams.check(radius=scene.radius, samples=samples, pattern="fixed")
    old = IBAOParams.check(radius=scene.radius, samples=samples, bias=0.05, strength=1.0)  # its old defaults
    old_kernel = rt.kernel("ibao_before.cl", "ibao", frame.defines("ibao", NS=samples, IBAO_EMITTER=2,
                                                                   IBAO_PRODUCT=1))
    old_pattern = rt.constant("timing:old-pattern", disk_pattern(samples))

    def before():
        first = enqueue_surfels(frame, new, surfels)
        second = rt.run(old_kernel, frame.ndrange("ibao"), surfels, frame.normals, out, old_pattern,
                        *frame.camera_args(), np.float32(old.radius), np.float32(old.max_radius_px),
                        np.float32(old.bias), np.float32(old.strength), wait_for=[first])
        return [first, second]

    def after(params):
        def run():
            first = enqueue_surfels(frame, params, surfels)
            return [first, enqueue_ibao(frame, params, out, surfels=surfels, wait_for=[first])]
        return run

    from ibao_cl.bilateral import BilateralParams, enqueue_bilateral
    from ibao_cl.ssao import SSAOParams, enqueue_ssao

    ssao_params, blur = SSAOParams.check(radius=scene.radius, samples=samples), BilateralParams.check()
    raw = rt.buffer("timing:ssao-raw", pixels * 4)

    def ssao_bilateral():
        first = enqueue_ssao(frame, ssao_params, raw)
        return [first, enqueue_bilateral(frame, blur, raw, out, wait_for=[first])]

    runs = {"before (paper kernel, old defaults)": before, "after (defaults)": after(new),
            "after, paper variant (fixed, bunnell)": after(paper), "after, sampling pass only (fixed, disk)":
            after(unfiltered), "for scale: SSAO + bilateral (defaults)": ssao_bilateral}
    times = {k: [] for k in runs}
    for run in runs.values():  # warm-up: builds and first touches
        span_ms(run())
    for _ in range(rounds):
        for name, run in runs.items():
            times[name].append(span_ms(run()))
    runtime.kernel_source = current
    log(f"| IBAO, nave {size[0]}x{size[1]}, {samples} samples, PoCL | median ms | min ms |")
    log("|---|---:|---:|")
    for name, t in times.items():
        log(f"| {name} | {np.median(t):.1f} | {np.min(t):.1f} |")
    return times


def _inline_header(source):
    """``source`` with common.h inlined as the runtime does."""
    import importlib.resources
    import re

    from ibao_cl.runtime import HEADER

    header = (importlib.resources.files("ibao_cl.kernels") / HEADER).read_text(encoding="utf-8")
    return re.sub(rf'^#include "{re.escape(HEADER)}"\s*$', lambda _: header, source, flags=re.M)


def tune_part(cases=None, log=print, *, biases=(0.1, 0.15, 0.2, 0.25), strengths=(0.6, 0.7, 0.8, 0.9, 1.0),
              powers=(1.0, 1.25, 1.5, 1.75), caps=(32.0, 64.0, 128.0, 1e4)):
    """Grid over (bias, strength, power, max_radius_px) of the library kernel at its other defaults, on the
    suite's tuning scenes (both radii, 16 samples); returns {setting: mean figures}, printed sorted by RMSE."""
    cases = tuning_cases() if cases is None else cases
    results = {}
    for cap in caps:
        for b in biases:
            for st in strengths:
                for pw in powers:
                    run = library_runner(bias=b, strength=st, power=pw, max_radius_px=cap)
                    results[(b, st, pw, cap)] = suite_mean(suite_rows(cases, run, "tune"))
    log(SUITE_HEAD.replace("variant", "bias, strength, power, max_radius_px"))
    for key, f in sorted(results.items(), key=lambda kv: kv[1]["rmse"])[:12]:
        log(fmt_suite(", ".join(f"{x:g}" for x in key), f).replace(f"{f['rmse']:.3f}", f"{f['rmse']:.4f}", 1))
    best = min(results, key=lambda k: results[k]["rmse"])
    log(f"\nalong each parameter through the optimum {best} (mean RMSE):")
    for axis, name in enumerate(("bias", "strength", "power", "max_radius_px")):
        line = [f"{key[axis]:g}: {f['rmse']:.4f}" for key, f in results.items()
                if all(key[i] == best[i] for i in range(4) if i != axis)]
        log(f"- {name}: " + ", ".join(line))
    return results


def report_part(log=print, samples=(8, 16, 32)):
    """The before/after figures: SSAO raw, SSAO + bilateral, IBAO's paper variant (the old defaults) and
    the new defaults, on the tuning scenes (both radii) and on the held-out evaluation scenes (R = 1)."""
    methods = [("SSAO raw", ssao_runner(blur=False)), ("SSAO + bilateral", ssao_runner()),
               ("IBAO, paper variant (before)", library_runner(**PAPER)), ("IBAO, defaults (after)", library_runner())]
    for title, cases, radius in (("tuning scenes, R = 0.5 and 1", tuning_cases(log=lambda m: None), None),
                                 ("evaluation scenes (held out), R = 1", evaluation_cases(log=lambda m: None), 1.0)):
        chosen = [c for c in cases if radius is None or c.radius == radius]
        log(f"\n{title}\n")
        log(SUITE_HEAD.replace("| variant |", "| method | samples |").replace("|---|", "|---|---:|", 1))
        for label, run in methods:
            for n in samples:
                f = suite_mean(suite_rows(chosen, run, label, samples=n))
                log(fmt_suite(label, f).replace(f"| {label} |", f"| {label} | {n} |", 1))


def pattern_part(out: Path, variants, log=print):
    """Fixed vs interleaved patterns, the filter, the region cap, the mip level and dual regions on the
    tuning scenes (both radii, 16 samples), and PNG sheets of nave and Sponza to look at: per row the
    reference, then each variant (``out/pattern-<scene>-<view>.png``)."""
    cases = tuning_cases(log=lambda m: None)
    suite_part(variants, cases=cases, log=log, baselines=False)
    for case in cases:
        if case.radius != 1.0 or case.scene not in ("nave", "sponza"):
            continue
        images = [case.reference] + [estimate(case.depth, case.normals, case.camera, v, radius=case.radius)
                                     for v in variants]
        while len(images) % 3:
            images.append(np.ones_like(case.reference))
        rows = [np.concatenate(images[k:k + 3], axis=1) for k in range(0, len(images), 3)]
        save_png(out / f"pattern-{case.scene}-{case.view}.png", np.concatenate(rows, axis=0))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--part", default="all",
                        choices=("estimator", "pattern", "suite", "tune", "report", "timing", "all"))
    parser.add_argument("--out", type=Path, default=ROOT / "bench-out" / "ibao-study")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    if args.part in ("estimator", "all"):
        estimator_part(args.out, ESTIMATOR_STEPS)
    if args.part in ("pattern", "all"):
        pattern_part(args.out, PATTERN_CANDIDATES)
    if args.part in ("suite", "all"):
        suite_part(SUITE_CANDIDATES)
    if args.part in ("tune", "all"):
        tune_part()
    if args.part in ("report", "all"):
        report_part()
    if args.part in ("timing", "all"):
        timing_part()
    print(f"{time.perf_counter() - start:.0f} s")


if __name__ == "__main__":
    main()
