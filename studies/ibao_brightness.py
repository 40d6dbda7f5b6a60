"""Why IBAO is too bright at contacts behind and under furniture, and an estimator change that cuts it.

Research, not part of the package.  A NumPy copy of the twin's IBAO (tests/twins.py, ``ibao``: the
surfels, the surfel mip chain, the sampling pass, the de-interleaving filter), with switches for the
pieces of the estimator, scored on the quality suite's cases (bench/quality_suite.py: 320x180, 1024-ray
references, R = 0.5 and 1 m, normals given, 16 samples).  Choices are made on the *tuning* split only;
the evaluation split is scored for diagnosis and for the variants picked on tuning.

Parts (``--part``):

* ``verify``: the copy's adopted variant against ``ibao_cl.ibao`` at its defaults (max |difference| per
  case; the study's other parts measure against the defaults of when it ran, :data:`DEFAULTS`);
* ``diagnose``: where the bias sits (contact vs open pixels, near vs far, behind a silhouette or not),
  and what each estimator piece does to it (ablations);
* ``levels``: the occlusion mass (sum of -log(1 - occ_q)) per mip level, contact and open pixels;
* ``candidates``: the candidate estimator changes on the tuning split (R = 0.5 and 1), with the
  predictions written before they were measured (CANDIDATES; the full log of predictions and outcomes
  is /tmp/ibao_brightness/predictions.md);
* ``maps``: the contrast-map grids behind the map choices of the candidates (tuning split);
* ``evaluate``: the candidates picked on the tuning split (PICKED) against the defaults on both splits,
  means and per view.

The picked change (K1', "root8"): MIN_VIEW_COSINE 0.2 -> 0.0625; the rings of the interleaved spiral at
radius t^0.75 (t = (k + (m + 1/2) / 8) / (N / 2)) with each sample's share weighted by its ring's stratum;
the contrast map applied after the de-interleaving filter, which filters (1 - occlusion)^(1/8) and raises
its result to the 8th power (a power mean of the 16 tile slots' open fractions).

Command line (from the repository root)::

    python studies/ibao_brightness.py --shared /work/shared --part verify|diagnose|levels|candidates|maps|evaluate
                                      [--guard-band 0.15]

The cases are pickled under /tmp/ibao_brightness on the first run (a few seconds with the references
cached).  Every part takes under 2 minutes on the 2-core EPYC, "maps" about 3.
"""

from __future__ import annotations

import argparse
import functools
import pickle
from pathlib import Path

import sys

import numpy as np
from ibao_cl.bench import quality_suite as qs

from ibao_cl import metrics
from ibao_cl.camera import crop_guard
from ibao_cl.ibao import (
    TILE_SLOTS,
    IBAOParams,
)

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from twins import (Cam, dot, final_power, has_surface, oct_decode, pack_normals,  # noqa: E402
                   pack_surfels, sample_texel, sat, sub, unit_footprint, unpack_surfels, vmax, vmin)
from twins import deinterleave_mean as deinterleave  # noqa: E402  (the filter's two passes, without the map)

F = np.float32
U32 = np.uint32
MIN_VIEW_COSINE, FADE_WIDTH = F(0.2), F(0.05)
SURFEL_DEPTH_MASK, SURFEL_DEPTH_ROUND = U32(0xFFFFFF00), U32(0x80)
SCRATCH = Path("/tmp/ibao_brightness")


# ---------------------------------------------------------------- the surfels and the chain, with switches


def ibao_surfels(depth, cam, packed, min_cos=MIN_VIEW_COSINE):
    """(depth, area in units of 1 / (fx fy)) of the packed surfels, as the kernels decode them.

    ``min_cos``: the kernel's MIN_VIEW_COSINE (a surfel stands for at most 1 / min_cos pixel footprints;
    the packed tilt code itself clamps at 15.75, i.e. min_cos 0.0635)."""
    depth = np.asarray(depth, F)
    _, _, u, v = cam.pixel_grid()
    with np.errstate(all="ignore"):
        surf = has_surface(depth)
        d = np.where(surf, depth, F(1))
        n = oct_decode(packed)
        q = cam.unproject(u, v, d)
        tilt = F(1) / vmax(cam.view_cosine(n, q), F(min_cos))
        return unpack_surfels(pack_surfels(surf, d, tilt))


def surfel_mip(surfel_depth, surfel_area, levels, parent="mean", near_tol=1.1):
    """Levels 0..``levels`` of the chain as (depth, area, front, back) arrays.

    ``parent``: "mean" (the library: area-weighted mean depth, summed area); "nearest" (children within
    ``near_tol`` of the nearest child's depth, their area); "front" (the nearest-cluster's depth, every
    child's area).  ``front`` / ``back``: the nearest and farthest child depth of the block (for the
    thickness variants; the library does not store them).
    """
    d0, a0 = np.asarray(surfel_depth, F), np.asarray(surfel_area, F)
    big = F(3e38)
    chain = [(d0, a0, np.where(d0 > 0, d0, big), d0)]
    for m in range(levels):
        d0, a0, f0, b0 = chain[-1]
        h, w = -(-d0.shape[0] // 2), -(-d0.shape[1] // 2)
        i, j = np.meshgrid(np.arange(h), np.arange(w), indexing="ij")
        kids = []
        for c in range(4):
            cx, cy = 2 * j + c % 2, 2 * i + c // 2
            inside = (cx < d0.shape[1]) & (cy < d0.shape[0])
            sx, sy = np.where(inside, cx, 0), np.where(inside, cy, 0)
            kids.append((np.where(inside, a0[sy, sx], F(0)), np.where(inside, d0[sy, sx], F(0)),
                         np.where(inside, f0[sy, sx], big), np.where(inside, b0[sy, sx], F(0))))
        front = functools.reduce(np.minimum, [k[2] for k in kids])
        back = functools.reduce(np.maximum, [k[3] for k in kids])
        area_sum, depth_sum = np.zeros((h, w), F), np.zeros((h, w), F)
        if parent == "mean":
            for a, d, _, _ in kids:
                area_sum = area_sum + a
                depth_sum = depth_sum + a * d
            keep_area = area_sum
        else:
            near = functools.reduce(np.minimum, [np.where(a > 0, d, big) for a, d, _, _ in kids])
            keep_area = np.zeros((h, w), F)
            for a, d, _, _ in kids:
                chosen = (a > 0) & (d <= F(near_tol) * near)
                area_sum = area_sum + np.where(chosen, a, F(0))
                depth_sum = depth_sum + np.where(chosen, a * d, F(0))
                keep_area = keep_area + a
            if parent == "nearest":
                keep_area = area_sum
        surf = area_sum > 0
        with np.errstate(all="ignore"):
            d = depth_sum / np.where(surf, area_sum, F(1))
            stored_d = ((d.view(U32) + SURFEL_DEPTH_ROUND) & SURFEL_DEPTH_MASK).view(F)
            tilt = keep_area * F(0.25) / np.where(surf, unit_footprint(stored_d), F(1))
            dd, aa = unpack_surfels(pack_surfels(surf, d, tilt))
        chain.append((dd, aa, front, back))
    return chain



def deinterleave_values(values, depth):
    """:func:`deinterleave` of any per-pixel values (empty pixels 0 in, 0 out)."""
    surf = has_surface(np.asarray(depth, F))
    return np.where(surf, deinterleave(np.where(surf, values, F(0)), depth), F(0))


# ---------------------------------------------------------------- the estimator, with switches

GOLDEN_ANGLE = np.pi * (3.0 - np.sqrt(5.0))


@functools.cache
def warped_patterns(samples: int, alpha: float = 0.5):
    """The library's 8 interleaved patterns with ring radius ``t^alpha`` instead of ``t^0.5``
    (t = (k + (m + 1/2) / 8) / (N / 2)), and each sample's share of the region relative to pi r^2 / N:
    ``(N / 2) [((k + 1) / (N / 2))^(2 alpha) - (k / (N / 2))^(2 alpha)]`` (the area of ring k's stratum,
    halved between its antipodal pair; 1 for alpha = 1/2).  Returns ((8, N, 2) offsets, (N,) weights).
    alpha = 0.5 gives ``interleaved_patterns(samples)`` bit for bit."""
    half = samples // 2
    k = np.arange(half, dtype=np.float64)
    out = np.empty((8, samples, 2))
    for m in range(8):
        shift = (m + 0.5) / 8
        phase = np.pi * ((3 * m) % 8) / 8
        radius = np.sqrt((k + shift) / max(half, 1)) if alpha == 0.5 else ((k + shift) / max(half, 1)) ** alpha
        angle = k * GOLDEN_ANGLE + phase
        spiral = np.stack([radius * np.cos(angle), radius * np.sin(angle)], axis=-1)
        out[m] = np.concatenate([spiral, -spiral])
    ring = half * (((k + 1) / half) ** (2 * alpha) - (k / half) ** (2 * alpha))
    weights = np.concatenate([ring, ring]).astype(F)
    return out.astype(F), weights

#: The library's defaults when this study ran (commit 8128518): the baseline every candidate is measured
#: against.  The library has since adopted "K1' (root8)" with a re-searched map (docs/TUNING.md, "IBAO at
#: contacts"): ADOPTED below.
DEFAULTS = IBAOParams.check(bias=0.1, strength=0.6, power=1.75, min_view_cosine=0.2)
#: The library's defaults now, as this study's switches: the estimator and the map.
ADOPTED = {"min_cos": 0.0625, "alpha": 0.75, "bias": 0.05}
ADOPTED_MAP = (0.6, 1.5)


def estimate(depth, camera, normals, *, radius, samples=16, max_radius_px=DEFAULTS.max_radius_px,
             mip_levels=DEFAULTS.mip_levels, bias=DEFAULTS.bias, strength=DEFAULTS.strength,
             power=DEFAULTS.power, guard=(0, 0), parent="mean", thickness=0.0,
             combine="product", fade=True, form="disk", occlusion_out=None, level_out=None, filtered=True,
             front_depth=False, split=0, min_cos=MIN_VIEW_COSINE, alpha=0.5):
    """IBAO as the library computes it at the given settings, with the study's switches.

    Library = every switch at its default.  Switches:

    * ``parent``: the coarse texel's rule (:func:`surfel_mip`);
    * ``thickness`` (fraction of R): each surfel stands for the front of a solid ``thickness R`` deep along
      its line of sight: the form factor is evaluated at the point of that segment nearest p (distance
      and direction to it), the area unchanged;
    * ``combine``: "product" (1 - prod(1 - occ)), "sum" (sat(sum occ));
    * ``fade``: the 5 % fade before R (False: hard cut);
    * ``form``: "disk" (A / (pi v^2 + A)) or "point" (min(A / (pi v^2), 1));
    * ``alpha``: ring radius t^alpha (0.5: the library's area-uniform spiral), each sample weighted by its
      stratum's area (:func:`warped_patterns`);
    * ``split``: each sample's surfel as 2^split coincident surfels of 1/2^split its area (the disk form
      factor saturates less; the product over the sub-surfels is ``split`` squarings);
    * ``front_depth``: coarse texels stand at their nearest child's depth (the block's front), area kept;
    * ``occlusion_out`` / ``level_out``: dicts that receive the raw occlusion and the -log(1 - occ) mass
      per mip level (diagnosis).
    """
    cam = Cam(camera)
    packed = pack_normals(depth, normals, camera)
    surfel_depth, surfel_area = ibao_surfels(depth, cam, packed, min_cos)
    h, w = surfel_depth.shape
    j, i, u, v = cam.pixel_grid()
    radius_f, bias, strength = F(radius), F(bias), F(strength)
    with np.errstate(all="ignore"):
        surf = surfel_depth > 0
        d = np.where(surf, surfel_depth, F(1))
        n_p = oct_decode(packed)
        p = cam.unproject(u, v, d)
        chain = surfel_mip(surfel_depth, surfel_area, mip_levels, parent=parent)
        cap = F(max_radius_px) * F(2.0 ** mip_levels)
        r_px = vmin(radius_f * cam.pixels_per_unit(d), cap)
        reach_scale = r_px * r_px * (F(1) / (F(max_radius_px) * F(max_radius_px)))
        share = r_px * r_px / F(samples) * (cam.inv_fx * cam.inv_fy)
        gain = F(1.0 / (1.0 - float(bias))) if float(bias) < 1.0 else F(1)
        n_gain = (gain * n_p[0], gain * n_p[1], gain * n_p[2])
        gain_bias = gain * bias
        inv_fade = F(1) / (FADE_WIDTH * radius_f)
        fade_at = radius_f * inv_fade
        thick = F(thickness) * radius_f
        total = np.ones((h, w), F)
        summed = np.zeros((h, w), F)
        patterns, weights = warped_patterns(samples, alpha)
        offsets = patterns[TILE_SLOTS[i % 4, j % 4]]
        per_level = np.zeros((mip_levels + 1, h, w), np.float64)
        for k in range(samples):
            ox, oy = offsets[..., k, 0], offsets[..., k, 1]
            level, lx, ly, inside = sample_texel(u, v, r_px, ox, oy, reach_scale, mip_levels, surf, i, j)
            d_q, a_q = np.zeros((h, w), F), np.zeros((h, w), F)
            f_q = np.zeros((h, w), F)
            for m, (level_depth, level_area, level_front, _) in enumerate(chain):
                at = inside & (level == m)
                d_q[at], a_q[at] = level_depth[ly[at], lx[at]], level_area[ly[at], lx[at]]
                f_q[at] = level_front[ly[at], lx[at]]
            d_q = np.where(inside, d_q, surfel_depth)
            a_q = np.where(inside, a_q, surfel_area)
            if front_depth:
                d_q = np.where(inside & (d_q > 0), f_q, d_q)
            use = inside & (d_q > 0)
            texel = (np.int32(1) << level).astype(F)
            q = cam.unproject((lx.astype(F) + F(0.5)) * texel, (ly.astype(F) + F(0.5)) * texel, d_q)
            to_q = sub(q, p)
            if thickness > 0:
                # The segment Q + t e, t in [0, thick], e = Q / |Q| (away from the camera): its point
                # nearest p.  t* = clamp(-(Q - P) . e, 0, thick).
                inv_len = F(1) / np.sqrt(dot(q, q))
                e = (q[0] * inv_len, q[1] * inv_len, q[2] * inv_len)
                t = np.clip(-dot(to_q, e), F(0), thick)
                to_q = (to_q[0] + t * e[0], to_q[1] + t * e[1], to_q[2] + t * e[2])
            dist2 = dot(to_q, to_q)
            dist = np.sqrt(dist2)
            area_pi = share * a_q
            if alpha != 0.5:  # the sample's stratum of the region
                area_pi = area_pi * weights[k]
            if split:  # the sample as 2^split coincident sub-samples of 1/2^split its area
                area_pi = area_pi * F(0.5 ** split)
            if form == "disk":
                spread = dist2 + area_pi
                inv = F(1) / (dist * spread)
                inv_dist = spread * inv
                solid = area_pi * dist * inv
            else:
                inv_dist = F(1) / dist
                solid = np.minimum(area_pi / dist2, F(1))
            receiver = sat(dot(n_gain, to_q) * inv_dist - gain_bias)
            fading = sat(fade_at - dist * inv_fade) if fade else (dist < radius_f).astype(F)
            occ = np.where(use, solid * receiver * fading, F(0))
            if split:
                keep = F(1) - occ
                for _ in range(split):
                    keep = keep * keep
                occ = F(1) - keep
            total = total * (F(1) - occ)
            summed = summed + occ
            if level_out is not None:
                mass = -np.log1p(-np.minimum(occ.astype(np.float64), 1 - 1e-7))
                for m in range(mip_levels + 1):
                    per_level[m] += np.where(level == m, mass, 0.0)
        occlusion = F(1) - total if combine == "product" else sat(summed)
        if occlusion_out is not None and "full" in occlusion_out:
            occlusion_out["full"] = np.where(surf, occlusion, F(0))
        if occlusion_out is not None:
            occlusion_out["occlusion"] = crop_guard(np.where(surf, occlusion, F(0)), guard)
        if level_out is not None:
            level_out["mass"] = np.stack([crop_guard(x, guard) for x in per_level])
        x = sat(F(1) - strength * occlusion)
        raw = np.where(surf, final_power(x, power), F(1))
    out = deinterleave(raw, depth) if filtered else raw
    return crop_guard(out, guard)


# ---------------------------------------------------------------- cases and scoring


@functools.cache
def load_cases(guard_band: float = 0.0, shared: str = "/work/shared"):
    """The suite's cases (every split, R = 0.5 and 1) as dicts; pickled under SCRATCH."""
    path = SCRATCH / f"cases_g{int(round(guard_band * 100))}.pkl"
    if path.exists():
        return pickle.loads(path.read_bytes())
    cases = qs.build_cases(qs.scenes(shared=shared), guard_band=guard_band)
    slim = [dict(scene=c.scene, view=c.view, split=c.split, radius=c.radius, camera=c.camera, depth=c.depth,
                 normals=c.normals, mask=c.mask, reference=c.reference, guard=c.guard) for c in cases]
    SCRATCH.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(slim))
    return slim


def finish(occlusion, depth, guard, strength=DEFAULTS.strength, power=DEFAULTS.power, order="ao"):
    """The contrast map and the de-interleaving filter of a full-frame raw occlusion (what ``estimate``
    does after its samples), cropped: the same bits as ``estimate`` with those settings.

    ``order``: "ao" (the library: map each pixel, then filter the AO); "root8" (filter (1 - occlusion)^(1/8),
    raise the result to the 8th power, then map: the power mean of exponent 1/8, within a hair of "log" and
    computed with square roots and products only); "open" (filter the open fraction
    1 - occlusion, then map); "log" (filter L = -log(1 - occlusion), then occlusion = 1 - exp(-L) and map:
    the 16 slots' products combined as one geometric mean)."""
    surf = has_surface(np.asarray(depth, F))
    if order != "ao":
        with np.errstate(all="ignore"):
            if order == "open":
                occlusion = F(1) - deinterleave(F(1) - occlusion, depth)
            elif order == "root8":  # the power mean of exponent 1/8: three square roots, three squarings
                root = np.sqrt(np.sqrt(np.sqrt(F(1) - occlusion)))
                mean_root = deinterleave_values(root, depth)
                m2 = mean_root * mean_root
                m4 = m2 * m2
                occlusion = F(1) - m4 * m4
            else:
                log_open = -np.log(np.maximum(F(1) - occlusion, F(1e-6))).astype(F)
                occlusion = F(1) - np.exp(-deinterleave_values(log_open, depth)).astype(F)
        x = sat(F(1) - F(strength) * occlusion)
        return crop_guard(np.where(surf, final_power(x, power), F(1)), guard)
    x = sat(F(1) - F(strength) * occlusion)
    raw = np.where(surf, final_power(x, power), F(1))
    return crop_guard(deinterleave(raw, depth), guard)


def raw_occlusion(case, samples=16, **variant):
    """The full-frame raw occlusion 1 - prod(1 - occ_q) of ``variant`` on ``case`` (cached per process)."""
    box = {"full": None}
    estimate(case["depth"], case["camera"], case["normals"], radius=case["radius"], samples=samples,
             guard=case["guard"], occlusion_out=box, **variant)
    return box["full"]


def run_case(case, samples=16, **variant):
    return estimate(case["depth"], case["camera"], case["normals"], radius=case["radius"], samples=samples,
                    guard=case["guard"], **variant)


def figures(ao, case):
    errors = ao.astype(np.float64) - case["reference"]
    m = case["mask"] & np.isfinite(case["reference"])
    return {"r": metrics.pearson_r(ao, case["reference"], valid=m), "rmse": float(np.sqrt(np.mean(errors[m] ** 2))),
            "bias": float(np.mean(errors[m]))}


def score_split(split, variant, guard_band=0.0, radii=(0.5, 1.0), samples=16):
    """Rows of ``variant`` on ``split`` ("tune" / "eval")."""
    variant = dict(variant)
    samples = variant.pop("samples", samples)
    rows = []
    for case in load_cases(guard_band):
        if case["split"] == split and case["radius"] in radii:
            rows.append({"scene": case["scene"], "view": case["view"], "radius": case["radius"],
                         **figures(run_case(case, samples, **variant), case)})
    return rows


STRENGTHS = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
POWERS = (1.0, 1.25, 1.5, 1.75, 2.0, 2.25, 2.5)


def contrast_grid(split, variant, guard_band=0.0, strengths=STRENGTHS, powers=POWERS, samples=16, order="ao"):
    """Per (strength, power): the rows of ``variant`` on ``split`` (the samples run once per case)."""
    variant = dict(variant)
    order = variant.pop("order", order)
    samples = variant.pop("samples", samples)
    raws = [(case, raw_occlusion(case, samples, **variant)) for case in load_cases(guard_band)
            if case["split"] == split]
    out = {}
    for s in strengths:
        for p in powers:
            out[(s, p)] = [{"scene": c["scene"], "view": c["view"], "radius": c["radius"],
                            **figures(finish(o, c["depth"], c["guard"], s, p, order), c)} for c, o in raws]
    return out


def best_map(grid):
    """The (strength, power) of the least mean tuning RMSE over both radii, and its rows."""
    key = min(grid, key=lambda k: mean(grid[k])["rmse"])
    return key, grid[key]


def mean(rows, radius=None):
    """Means over views within each scene, then over scenes (the suite's)."""
    by = {}
    for r in rows:
        if radius is None or r["radius"] == radius:
            by.setdefault(r["scene"], []).append(r)
    return {k: float(np.mean([np.mean([x[k] for x in g]) for g in by.values()])) for k in ("r", "rmse", "bias")}


def fmt(f):
    return f"{f['r']:.3f} / {f['rmse']:.4f} / {f['bias']:+.3f}"


# ---------------------------------------------------------------- parts


def verify_part(log=print):
    """The copy's adopted variant against ``ibao_cl.ibao`` at its defaults on a few cases (no band and 15 %): the
    same to float32 rounding (the copy's root8 takes 1 - (1 - open), the kernel open itself)."""
    import ibao_cl

    worst = 0.0
    for band in (0.0, 0.15):
        for case in load_cases(band):
            if (case["scene"], case["view"]) not in (("study", "low"), ("living-room", "close"), ("nave", "default"),
                                                       ("bunny-room", "near"), ("sponza", "mid")):
                continue
            lib = ibao_cl.ibao(case["depth"], case["camera"], normals=case["normals"], radius=case["radius"],
                               samples=16, device="pocl", guard=case["guard"])
            occlusion = raw_occlusion(case, **ADOPTED)
            ours = finish(occlusion, case["depth"], case["guard"], *ADOPTED_MAP, order="root8")
            diff = float(np.max(np.abs(lib.astype(np.float64) - ours)))
            worst = max(worst, diff)
            log(f"  band {band:g} {case['scene']}/{case['view']} R={case['radius']:g}: max |lib - copy| = {diff:.2e}")
    log(f"verify: worst max |difference| {worst:.2e}")
    return worst


def region_masks(case, ao):
    """Pixel classes of one case (the view's own pixels): contact (reference < 0.7), mid, open (> 0.9);
    near (the nearest third of depths) / far; 'behind' (some pixel within R's projected radius is nearer
    the camera than d - R/2: p lies behind a silhouette)."""
    ref = case["reference"]
    m = case["mask"] & np.isfinite(ref)
    depth = crop_guard(case["depth"], case["guard"])
    d = np.where(m, depth, np.nan)
    out = {"all": m, "contact (ref < 0.7)": m & (ref < 0.7), "mid (0.7-0.9)": m & (ref >= 0.7) & (ref <= 0.9),
           "open (ref > 0.9)": m & (ref > 0.9)}
    lo, hi = np.nanpercentile(d, [33.3, 66.7])
    out["near third"] = m & (d <= lo)
    out["far third"] = m & (d > hi)
    # behind a silhouette: the minimum depth in a window of the projected radius (capped at 24 px)
    from scipy import ndimage

    cam = case["camera"]
    r_px = np.clip(case["radius"] * cam.fy / np.nanmedian(d), 2, 24)
    size = int(2 * r_px + 1)
    full = np.where(has_surface(case["depth"]), case["depth"], np.inf)
    nearest = crop_guard(ndimage.minimum_filter(full, size=size), case["guard"])
    behind = m & (nearest < depth - 0.5 * case["radius"])
    out["behind a silhouette"] = behind
    out["not behind"] = m & ~behind
    return out


ABLATIONS = [
    ("library defaults", {}),
    ("no chain (cap 512 px, level 0 everywhere)", {"max_radius_px": 512.0, "mip_levels": 0}),
    ("chain, parent = nearest children", {"parent": "nearest"}),
    ("chain, coarse texel at its front depth, area kept", {"front_depth": True}),
    ("64 samples", {"samples": 64}),
    ("receiver bias 0", {"bias": 0.0}),
    ("hard cut at R (no fade)", {"fade": False}),
    ("sum instead of product", {"combine": "sum"}),
    ("contrast map off (strength 1, power 1)", {"strength": 1.0, "power": 1.0}),
    ("surfel = solid 0.5 R deep (nearest point of its segment)", {"thickness": 0.5}),
]


def diagnose_part(guard_band=0.0, log=print, ablations=None):
    """The bias split by pixel class, library defaults and each ablation, on both splits at R = 1 (and SSRT)."""
    import ibao_cl

    cases = [c for c in load_cases(guard_band) if c["radius"] == 1.0]
    classes = None
    log(f"### Bias by pixel class, R = 1, 16 samples, guard band {guard_band:g} (mean over views of each split; "
        "pixels of the class; share of pixels in brackets)\n")
    results = {}
    ssrt_cache = SCRATCH / f"ssrt_g{int(round(guard_band * 100))}.pkl"
    ssrt = pickle.loads(ssrt_cache.read_bytes()) if ssrt_cache.exists() else {}
    for case in cases:
        key = (case["scene"], case["view"], case["radius"])
        if key not in ssrt:
            ssrt[key] = ibao_cl.ssrt(case["depth"], case["camera"], normals=case["normals"], radius=case["radius"],
                                     device="pocl", guard=case["guard"])
    ssrt_cache.write_bytes(pickle.dumps(ssrt))
    variants = [("SSRT (the ray-march limit)", None), *(ABLATIONS if ablations is None else ablations)]
    for label, variant in variants:
        for case in cases:
            key = (case["scene"], case["view"])
            ao = ssrt[(*key, case["radius"])] if variant is None else run_case(case, **{"samples": 16, **variant})
            masks = region_masks(case, ao)
            classes = list(masks)
            err = ao.astype(np.float64) - case["reference"]
            for cls, mk in masks.items():
                results.setdefault((label, case["split"], cls), []).append(
                    (float(err[mk].mean()) if mk.any() else np.nan, float(mk.sum() / masks["all"].sum()),
                     float(err[mk].sum() / masks["all"].sum()) if mk.any() else 0.0))
    for split in ("tune", "eval"):
        log(f"\n#### {split} split (bias within the class; contribution to the view's mean bias)\n")
        log("| variant | " + " | ".join(classes) + " |")
        log("|---|" + "---:|" * len(classes))
        shares = {cls: np.mean([x[1] for x in results[(variants[1][0], split, cls)]]) for cls in classes}
        log("| share of pixels | " + " | ".join(f"{shares[c]:.2f}" for c in classes) + " |")
        for label, _ in variants:
            cells = []
            for cls in classes:
                vals = results[(label, split, cls)]
                b = np.nanmean([x[0] for x in vals])
                contrib = np.mean([x[2] for x in vals])
                cells.append(f"{b:+.3f} ({contrib:+.3f})")
            log(f"| {label} | " + " | ".join(cells) + " |")
    return results


def level_part(guard_band=0.0, log=print):
    """Where the occlusion mass comes from: -log(1 - occ) summed per mip level, at the library defaults,
    split into contact and open pixels, against the reference's -log(ref) (both before the contrast map)."""
    cases = [c for c in load_cases(guard_band) if c["radius"] == 1.0]
    log("\n### Occlusion mass per mip level (sum of -log(1 - occ_q) over the pixel's samples), R = 1\n")
    log("| split | class | " + " | ".join(f"level {m}" for m in range(8)) + " | total |\n|---|---|" + "---:|" * 9)
    for split in ("tune", "eval"):
        acc = {}
        for case in cases:
            if case["split"] != split:
                continue
            lv = {}
            run_case(case, level_out=lv)
            masks = region_masks(case, None)
            for cls in ("contact (ref < 0.7)", "open (ref > 0.9)", "behind a silhouette"):
                mk = masks[cls]
                if mk.any():
                    acc.setdefault(cls, []).append(lv["mass"][:, mk].mean(axis=1))
        for cls, vals in acc.items():
            m = np.mean(vals, axis=0)
            log(f"| {split} | {cls} | " + " | ".join(f"{x:.3f}" for x in m) + f" | {m.sum():.3f} |")


E = {"min_cos": 0.0625, "alpha": 0.75}
#: The candidates on the tuning split: (label, prediction written before the run, variant).  "map" is
#: (strength, power); "order" "log" filters -log(1 - occlusion) and maps after the filter.
CANDIDATES = [
    ("library defaults", "-", {}),
    ("16 -> 64 samples (cost 4x; the finite-N limit)", "bias down, RMSE down (the contrast map tuned at 16)",
     {"samples": 64}),
    ("64 samples, its best map (0.5, 1.75)", "RMSE ~0.064, r +0.01", {"samples": 64, "map": (0.5, 1.75)}),
    ("256 samples, its best map (0.5, 1.75)", "RMSE ~0.064, r +0.01", {"samples": 256, "map": (0.5, 1.75)}),
    ("A min view cosine 0.2 -> 0.0625", "darker under grazing table tops: bias a little down, r a little up",
     {"min_cos": 0.0625}),
    ("B split each surfel into 4 coincident quarter-area surfels", "bias -0.009, RMSE +0.0004", {"split": 2}),
    ("B, its best map (0.5, 2.0)", "bias back to +0.018, RMSE ~0.0725", {"split": 2, "map": (0.5, 2.0)}),
    ("C rings at t^0.75 (denser near p), stratum-weighted", "bias -0.010, r +0.005, RMSE -0.001", {"alpha": 0.75}),
    ("D rings at t^1 (equally spaced radii), stratum-weighted", "r +0.003, bias -0.015, RMSE ~equal; foot too dark",
     {"alpha": 1.0}),
    ("E = A + C", "additive: r +0.010, RMSE -0.003", E),
    ("E, rings at t^0.625", "within 0.001 RMSE of E", {**E, "alpha": 0.625}),
    ("E, rings at t^0.875", "within 0.001 RMSE of E, bias -0.002", {**E, "alpha": 0.875}),
    ("E, receiver bias 0.05", "bias -0.004, RMSE +0.0005", {**E, "bias": 0.05}),
    ("E, receiver bias 0.15", "RMSE within 0.001", {**E, "bias": 0.15}),
    ("G1 E, filter the open fraction, map after", "bias -0.005, r +0.003, RMSE -0.001", {**E, "order": "open"}),
    ("G2 E, filter -log(open), map after (K1)", "bias -0.008, r +0.004, RMSE -0.0015", {**E, "order": "log"}),
    ("G2 alone on the defaults", "-", {"order": "log"}),
    ("G3 E, filter open^(1/8), 8th power, map after (K1')", "within 0.0003 RMSE and 0.002 bias of G2",
     {**E, "order": "root8"}),
    ("K1, map (0.4, 2.5)", "RMSE within 0.0005 of the ridge's best", {**E, "order": "log", "map": (0.4, 2.5)}),
    ("K1, map (0.35, 3.0)", "as above", {**E, "order": "log", "map": (0.35, 3.0)}),
    ("K1, map (0.3, 3.5)", "as above", {**E, "order": "log", "map": (0.3, 3.5)}),
    ("K2 = K1, receiver bias 0.05, map (0.4, 2.5)", "bias +0.007..0.012, RMSE +0.0005",
     {**E, "order": "log", "bias": 0.05, "map": (0.4, 2.5)}),
]
#: The two picked on the tuning split (docstring): K1 (no map change), K2 (the RMSE ridge's least bias).
PICKED = {"library defaults": {}, "K1": {**E, "order": "log"}, "K1' (root8)": {**E, "order": "root8"},
          "K2": {**E, "order": "log", "bias": 0.05, "map": (0.4, 2.5)}}


def rows_of(split, variant, guard_band=0.0):
    """Rows of a candidate (with its "map" and "order") on ``split``, R = 0.5 and 1, 16 samples unless said."""
    variant = dict(variant)
    strength, power = variant.pop("map", (DEFAULTS.strength, DEFAULTS.power))
    grid = contrast_grid(split, variant, guard_band, strengths=(strength,), powers=(power,))
    return grid[(strength, power)]


def candidates_part(guard_band=0.0, log=print):
    log("| candidate | prediction | tune R = 0.5 r / RMSE / bias | R = 1 | both radii |")
    log("|---|---|---|---|---|")
    for label, prediction, variant in CANDIDATES:
        rows = rows_of("tune", variant, guard_band)
        log(f"| {label} | {prediction} | {fmt(mean(rows, 0.5))} | {fmt(mean(rows, 1.0))} | {fmt(mean(rows))} |",
            flush=True)


def maps_part(guard_band=0.0, log=print):
    """The contrast-map grids behind the map choices (tuning split, both radii)."""
    for label, variant, strengths, powers in (
            ("defaults", {}, STRENGTHS, POWERS),
            ("K1 estimator", {**E, "order": "log"}, (0.3, 0.35, 0.4, 0.45, 0.5, 0.6, 0.7), (1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5)),
            ("K1 estimator, receiver bias 0.05", {**E, "order": "log", "bias": 0.05}, (0.35, 0.4, 0.45, 0.6), (1.75, 2.25, 2.5, 2.75, 3.0))):
        grid = contrast_grid("tune", variant, guard_band, strengths=strengths, powers=powers)
        log(f"\n{label}: the 8 least tuning RMSEs (strength, power: r / RMSE / bias, both radii)")
        for key in sorted(grid, key=lambda k: mean(grid[k])["rmse"])[:8]:
            log(f"  {key}: {fmt(mean(grid[key]))}")


def evaluate_part(guard_band=0.0, log=print):
    """The picked candidates on both splits: means and per view, R = 0.5 and 1, 16 samples."""
    for split in ("tune", "eval"):
        rows = {name: rows_of(split, v, guard_band) for name, v in PICKED.items()}
        log(f"\n### {split} split, guard band {guard_band:g}: means over views then scenes (r / RMSE / bias)\n")
        log("| variant | R = 0.5 | R = 1 | both |\n|---|---|---|---|")
        for name, r in rows.items():
            log(f"| {name} | {fmt(mean(r, 0.5))} | {fmt(mean(r, 1.0))} | {fmt(mean(r))} |")
        for radius in (0.5, 1.0):
            log(f"\n{split}, per view, R = {radius:g} (r / RMSE / bias)\n")
            log("| view | " + " | ".join(rows) + " |\n|---|" + "---|" * len(rows))
            base = [x for x in rows["library defaults"] if x["radius"] == radius]
            for k, x in enumerate(base):
                cells = [fmt([y for y in r if y["radius"] == radius][k]) for r in rows.values()]
                log(f"| {x['scene']}, {x['view']} | " + " | ".join(cells) + " |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", default="/work/shared")
    parser.add_argument("--part", default="verify",
                        choices=("verify", "diagnose", "levels", "candidates", "maps", "evaluate"))
    parser.add_argument("--guard-band", type=float, default=0.0)
    args = parser.parse_args(argv)
    load_cases(args.guard_band, args.shared)
    if args.part == "verify":
        verify_part()
    elif args.part == "diagnose":
        diagnose_part(args.guard_band)
    elif args.part == "levels":
        level_part(args.guard_band)
    elif args.part == "candidates":
        candidates_part(args.guard_band)
    elif args.part == "maps":
        maps_part(args.guard_band)
    else:
        evaluate_part(args.guard_band)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
