"""IBAO's estimator pieces: the disk form factor and receiver cosine, the interleaved
patterns and their de-interleaving filter, the final exponent -- against closed forms and twins.

The closed forms are those of the ray-traced reference (docs/CONVENTIONS.md, section 1):

* a floor meeting a wall, a point at distance ``a R`` from the crease line (on either plane):
  ``A(a) = 1 - (acos a - a sqrt(1 - a^2)) / pi``;
* a sphere of radius s resting on a floor, a floor point at distance rho from the contact point:
  ``A(rho)`` integrated here exactly (analytic ray-sphere hits cut at R over a cosine-weighted grid
  of directions); beyond the sphere's reach it is ``1 - (s / D)^3``, D the distance to the centre.

studies/ibao_study.py measures the same profiles on Embree references; docs/TUNING.md ("IBAO
estimator study") has the figures the tolerances below come from.
"""

import numpy as np
import pytest

import analytic
import ibao_cl
import twins
from ibao_cl import Camera
from ibao_cl.errors import InputError
from ibao_cl.frame import upload_frame
from ibao_cl.ibao import (DEINTERLEAVE_TAPS, INTERLEAVED_PATTERNS, RING_EXPONENT, TILE_SLOTS, IBAOParams,
                          disk_pattern, share_weights,
                          enqueue_ibao, interleaved_patterns, interleaved_table)
from twin_scenes import frame_and_normals, run_pass

PAPER = dict(form_factor="bunnell", pattern="fixed", bias=0.05, strength=1.0, power=1.0)


def _ibao(hit, camera, normals="given", **params):
    depth, n = hit.float32()
    return ibao_cl.ibao(depth, camera, normals=n if normals == "given" else None, device="pocl", **params)


# ---- closed forms ------------------------------------------------------------------------------

def crease_closed_form(a):
    a = np.clip(a, 0.0, 1.0)
    return 1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi


def test_crease_closed_form_limits():
    assert crease_closed_form(0.0) == pytest.approx(0.5)  # a wall halves the hemisphere at its foot
    assert crease_closed_form(1.0) == pytest.approx(1.0)
    assert np.all(np.diff(crease_closed_form(np.linspace(0, 1, 50))) > 0)


def sphere_contact_profile(rho, s, radius, grid=256):
    """Exact accessibility of floor points at distance ``rho`` from the contact of a sphere of radius s."""
    k = (np.arange(grid) + 0.5) / grid
    a, b = np.meshgrid(k, k)
    r, phi = np.sqrt(a), 2 * np.pi * b  # cosine-weighted directions (Malley's method)
    dirs = np.stack([r * np.cos(phi), np.sqrt(np.maximum(0.0, 1 - r * r)), r * np.sin(phi)], -1).reshape(-1, 3)
    out = np.empty(len(rho))
    for i, x in enumerate(rho):
        oc = np.array([x, -s, 0.0])  # floor point minus the sphere's centre
        bq = dirs @ oc
        disc = bq * bq - (oc @ oc - s * s)
        t = -bq - np.sqrt(np.maximum(disc, 0.0))
        out[i] = 1.0 - np.mean((disc >= 0) & (t > 0) & (t <= radius))
    return out


def test_sphere_profile_matches_the_unoccluded_form_factor_within_reach():
    s = 0.2
    rho = np.array([0.2, 0.3, 0.5])  # the whole sphere lies within R = 2 of these points
    D = np.hypot(rho, s)
    assert np.allclose(sphere_contact_profile(rho, s, 2.0, grid=400), 1 - (s / D) ** 3, atol=3e-3)


# ---- scenes ------------------------------------------------------------------------------------

R = 1.0
OBLIQUE = Camera.from_fov(160, 120, 50.0)
FLOOR_Y, WALL_POINT, WALL_YAW, TILT = -1.5, np.array([0.0, -1.5, -5.0]), 35.0, 22.0


def oblique_floor_wall(camera=OBLIQUE):
    """A floor (y = -1.5) meeting a wall turned 35 degrees about y, seen from above at an angle.

    Returns the hit and ``a``: each hit point's distance from the crease line in units of R
    (floor points: to the wall's plane; wall points: height above the floor), and the floor mask.
    """
    yaw = np.radians(WALL_YAW)
    n_wall = np.array([np.sin(yaw), 0.0, np.cos(yaw)])
    floor = analytic.plane(camera, (0, FLOOR_Y, 0), (0, 1, 0), tilt=TILT)
    wall = analytic.plane(camera, WALL_POINT, n_wall, tilt=TILT)
    o, dirs = analytic._rays(camera, TILT)

    def points(hit):
        return o + dirs * np.where(np.isfinite(hit.depth), hit.depth, 0.0)[..., None]

    floor_a = (points(floor) - WALL_POINT) @ n_wall
    wall_a = points(wall)[..., 1] - FLOOR_Y
    floor.depth = np.where(floor_a >= 0, floor.depth, np.inf)
    wall.depth = np.where(wall_a >= 0, wall.depth, np.inf)
    hit = floor.union(wall)
    on_floor = np.isfinite(hit.depth) & (hit.depth == floor.depth)
    a = np.where(on_floor, floor_a, wall_a) / R
    return hit, np.where(np.isfinite(hit.depth), a, np.nan), on_floor


CREASE_BINS = ((0.1, 0.25), (0.25, 0.5), (0.5, 0.75), (0.75, 1.0))


def crease_errors(ao, a, mask):
    """Mean error against the closed form per bin of a, and each bin's pixel count."""
    errors, counts = [], []
    for lo, hi in CREASE_BINS:
        sel = mask & (a >= lo) & (a < hi)
        errors.append(float(np.mean(ao[sel] - crease_closed_form(a[sel]))))
        counts.append(int(sel.sum()))
    return np.array(errors), np.array(counts)


# The defaults' binned errors on this view are -0.02 .. +0.04 (floor) and +0.01 .. +0.04 (wall) from
# 0.1 R to R; on the Embree floor-wall view of studies/ibao_study.py -0.045 .. +0.03 (docs/TUNING.md,
# "IBAO estimator study").  The paper's variant is off by +0.10 here and by up to +0.14 there (its
# half-sized form factor and its 32-pixel cap), so 0.06 passes the one and fails the other, with
# 0.015 to spare for the pattern's rounding against this coarser 160 x 120 view.
CREASE_TOLERANCE = 0.06


@pytest.mark.parametrize("normals", ["given", "reconstructed"])
def test_oblique_crease_profile_follows_the_closed_form(normals):
    hit, a, on_floor = oblique_floor_wall()
    ao = _ibao(hit, OBLIQUE, normals, radius=R, samples=16)
    for side in (on_floor, np.isfinite(hit.depth) & ~on_floor):
        errors, counts = crease_errors(ao, a, side)
        assert np.all(counts >= 40)
        assert np.abs(errors).max() <= CREASE_TOLERANCE, errors
    far = np.isfinite(a) & (a > 1.3)
    assert ao[far].min() >= 0.98  # beyond R both planes are open


def test_paper_variant_misses_the_crease_the_test_would_catch():
    """The same check fails for the paper's estimator (the test discriminates)."""
    hit, a, on_floor = oblique_floor_wall()
    ao = _ibao(hit, OBLIQUE, radius=R, samples=16, **PAPER)
    errors, _ = crease_errors(ao, a, on_floor)
    assert errors.max() > CREASE_TOLERANCE


def test_more_samples_stay_near_the_closed_form():
    """64 samples: within 0.13 at the foot, CREASE_TOLERANCE beyond.  The estimator's surfels occlude
    like balls (emitter "solid"), which over-counts a wall seen edge-on from its foot; at 16 samples
    the coarse sampling of the crease foot offsets that, at 64 the foot gets too dark: 0.08 with
    area-uniform rings, 0.12 with the rings crowded toward the pixel (RING_EXPONENT; the Embree view's
    foot: 0.13 in 0.02-0.1 R, docs/TUNING.md "IBAO at contacts")."""
    hit, a, on_floor = oblique_floor_wall()
    ao = _ibao(hit, OBLIQUE, radius=R, samples=64)
    errors, _ = crease_errors(ao, a, on_floor)
    assert np.abs(errors).max() <= 0.13, errors
    assert np.abs(errors[1:]).max() <= CREASE_TOLERANCE, errors


SPHERE_CAMERA = Camera.from_fov(160, 120, 50.0)
SPHERE_S, SPHERE_Z = 0.5, -3.5


def sphere_scene():
    hit = analytic.sphere_on_plane(SPHERE_CAMERA, floor_y=-1.0, radius=SPHERE_S, z=SPHERE_Z, tilt=18.0)
    o, dirs = analytic._rays(SPHERE_CAMERA, 18.0)
    x = o + dirs * np.where(np.isfinite(hit.depth), hit.depth, 0.0)[..., None]
    floor = np.isfinite(hit.depth) & (np.abs(x[..., 1] + 1.0) < 1e-6)
    rho = np.hypot(x[..., 0], x[..., 2] - SPHERE_Z)
    return hit, floor, rho


SPHERE_BINS = ((0.15, 0.3), (0.3, 0.5), (0.5, 0.75), (0.75, 1.0), (1.0, 1.4))


def sphere_profile_errors(ao, floor, rho):
    table_rho = np.linspace(0.0, 2.0, 201)
    exact = np.interp(rho, table_rho, sphere_contact_profile(table_rho, SPHERE_S, R))
    out = []
    for lo, hi in SPHERE_BINS:
        sel = floor & (rho >= lo) & (rho < hi)
        assert sel.sum() >= 20
        out.append((float(np.mean(ao[sel])), float(np.mean(exact[sel]))))
    return np.array(out)


@pytest.mark.parametrize("mip_levels,far_tolerance", [(0, 0.05), (None, 0.08)], ids=["no-mip", "defaults"])
def test_sphere_contact_darkens_toward_the_contact_and_beats_the_paper(mip_levels, far_tolerance):
    hit, floor, rho = sphere_scene()
    chain = {} if mip_levels is None else {"mip_levels": mip_levels, "max_radius_px": 128.0}
    profile = sphere_profile_errors(_ibao(hit, SPHERE_CAMERA, radius=R, **chain), floor, rho)
    paper = sphere_profile_errors(_ibao(hit, SPHERE_CAMERA, radius=R, **PAPER), floor, rho)
    ao, exact = profile[:, 0], profile[:, 1]
    assert np.all(np.diff(ao) > 0)  # brighter with every bin away from the contact
    # From half a radius out the profile follows the closed form (without the mip chain here within
    # 0.015; on the Embree view of the study -0.001 .. +0.011 beyond 0.5 R).  The defaults' chain reads
    # the sphere's silhouette from coarse texels whose area-weighted mean depth mixes the sphere with
    # the grazing floor behind it (the floor's texels weigh up to 5x by their tilt): +0.066 at 0.5-0.75 R
    # here.  Nearer the contact the occluder is the sphere's underside, which no depth buffer holds:
    # IBAO stays too bright there (here +0.36 / +0.44 and +0.12 / +0.18; the study +0.48 and +0.28),
    # but darker than the paper's variant.
    assert np.abs(ao[2:] - exact[2:]).max() <= far_tolerance, ao - exact
    assert np.all(ao[:2] - exact[:2] <= 0.45), ao - exact
    assert np.all(paper[:2, 0] - ao[:2] >= 0.08) and paper[2, 0] - ao[2] >= 0.02, paper[:, 0] - ao


# ---- planes, edges and symmetry ----------------------------------------------------------------

PERSPECTIVE = Camera.from_fov(96, 72, 60.0)
ORTHOGRAPHIC = Camera.orthographic(96, 72, 14.0)
VARIANTS = {
    "defaults": {},
    "fixed pattern": dict(pattern="fixed"),
    "bunnell, interleaved": dict(form_factor="bunnell", bias=0.05),
    "power 2.5": dict(power=2.5),
    "64 samples": dict(samples=64),
}


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("scene", ["facing", "inclined-50", "inclined-70", "convex-edge"])
def test_planes_and_convex_edges_stay_open(variant, camera, scene):
    if scene == "facing":
        hit = analytic.facing_plane(camera)
    elif scene == "convex-edge":
        hit = analytic.convex_edge(camera, tilt=8.0)
    else:
        hit = analytic.inclined_plane(camera, angle_deg=float(scene.split("-")[1]), tilt=10.0)
    for normals in ("given", "reconstructed"):
        assert _ibao(hit, camera, normals, **VARIANTS[variant]).min() >= 0.98


CREASE_CAMERA = Camera.from_fov(128, 96, 60.0)  # H - 1 and W - 1 are 3 mod 4: the tile maps onto itself


#: How far from point-symmetric the AO may be: float rounding of mirrored depths; packed surfels also round
#: mirrored depths that differ by an ulp to neighbouring 15-bit depths and tilt codes (2^-16, 2^-6 apart).
SYMMETRY_TOLERANCE = {"float": 1e-4, "packed": 5e-4}


@pytest.mark.parametrize("variant", VARIANTS)
@pytest.mark.parametrize("surfel_format", SYMMETRY_TOLERANCE)
def test_bisected_crease_is_point_symmetric(variant, surfel_format):
    """The view and every pattern are symmetric under p -> -p, the tile under (a, b) -> (3 - a, 3 - b)."""
    hit = analytic.bisected_crease(CREASE_CAMERA)
    ao = _ibao(hit, CREASE_CAMERA, surfel_format=surfel_format, **VARIANTS[variant])
    assert np.abs(ao - ao[::-1, ::-1]).max() <= SYMMETRY_TOLERANCE[surfel_format]


def test_tile_and_patterns():
    assert np.array_equal(TILE_SLOTS, TILE_SLOTS[::-1, ::-1])  # (a, b) and (3 - a, 3 - b) share a pattern
    assert sorted(TILE_SLOTS.ravel()) == sorted(list(range(INTERLEAVED_PATTERNS)) * 2)
    tiled = np.tile(TILE_SLOTS, (2, 2))
    assert np.all(tiled[1:, :] != tiled[:-1, :]) and np.all(tiled[:, 1:] != tiled[:, :-1])  # no 4-neighbour alike
    assert sum(DEINTERLEAVE_TAPS[i] for i in (0, 4)) == DEINTERLEAVE_TAPS[1] == 1.0  # columns weigh the same
    for n in (1, 2, 7, 16, 33):
        patterns = interleaved_patterns(n)
        assert patterns.shape == (INTERLEAVED_PATTERNS, n, 2)
        assert np.hypot(patterns[..., 0], patterns[..., 1]).max() < 1.0  # inside the unit disk: the tile bound
        half = n // 2
        assert np.array_equal(patterns[:, :half], -patterns[:, half:2 * half])  # antipodal pairs
    # Together the 8 patterns stratify the radius: 8 N distinct rings at radius t^RING_EXPONENT, t evenly
    # spaced; each sample weighs its ring's area, the pairs' weights summing to N.
    t = np.sort(np.hypot(*interleaved_patterns(16)[:, :8].reshape(-1, 2).T)) ** (1 / RING_EXPONENT)
    assert np.allclose(np.diff(t), 1 / 64, atol=1e-5)
    for n in (1, 2, 7, 16, 33):
        w = share_weights(n)
        assert w.shape == (n,) and np.isclose(w.sum(), n, rtol=1e-5) and np.all(w > 0)
        half = n // 2
        assert np.array_equal(w[:half], w[half:2 * half])
        edges = (np.arange(half + 1) / max(half, 1)) ** (2 * RING_EXPONENT)  # annuli's areas over pi r^2
        assert np.allclose(w[:half], half * np.diff(edges), rtol=1e-6)
    table = interleaved_table(16)
    assert table.shape == (4, 16, 8)
    assert np.array_equal(table[2, 5, [1, 5]], interleaved_patterns(16)[TILE_SLOTS[2, 1], 5])


@pytest.mark.parametrize("bad", [dict(pattern="random"), dict(form_factor="point"), dict(power=1.1),
                                 dict(power=0.0), dict(power=9.0)])
def test_new_parameters_are_checked(bad):
    with pytest.raises(InputError):
        IBAOParams.check(**bad)


def test_receiver_gain():
    assert IBAOParams.check(bias=0.05, form_factor="bunnell").gain == 2.0
    assert IBAOParams.check(bias=0.2).gain == pytest.approx(1.25)
    assert IBAOParams.check(bias=-1.0).gain == pytest.approx(0.5)  # sat((cos + 1) / 2)
    # bias >= 1: no direction is within the receiver's cone; the crease is open.
    hit = analytic.bisected_crease(CREASE_CAMERA)
    assert _ibao(hit, CREASE_CAMERA, bias=1.0).min() >= 1.0 - 1e-6
    assert _ibao(hit, CREASE_CAMERA, bias=3.0).min() == 1.0


def test_interleaved_pattern_has_no_ghost_edges():
    """A ball 10 cm in front of a wall: with the fixed pattern the wall's AO steps wherever one of the
    16 pattern points crosses the ball's silhouette -- a ghost copy of the silhouette per point; the
    interleaved patterns and their filter leave a smooth shadow (second differences 0.035 against
    0.0028 along rows)."""
    camera = Camera.from_fov(128, 96, 60.0)
    hit = analytic.sphere(camera, (0.0, 0.0, -2.8), 0.4).union(analytic.facing_plane(camera, distance=3.3))
    depth, _ = hit.float32()
    wall = np.isfinite(depth) & (depth > 3.29)
    energy = {}
    for pattern in ("fixed", "interleaved"):
        ao = _ibao(hit, camera, pattern=pattern, radius=1.0)
        assert ao[wall].min() < 0.9  # the ball shades the wall
        d2 = ao[:, 2:] - 2 * ao[:, 1:-1] + ao[:, :-2]
        ok = wall[:, 2:] & wall[:, 1:-1] & wall[:, :-2]
        energy[pattern] = np.sqrt(np.mean(d2[ok] ** 2))
    assert energy["interleaved"] < 0.2 * energy["fixed"], energy


# ---- the kernel against its twin, bit for bit ---------------------------------------------------

TWIN_CAMERA = Camera.from_fov(53, 29, 60.0)  # partial work-groups; rows and columns not multiples of 4


def _bumpy(camera):
    hit = analytic.crease(camera, tilt=8.0).union(analytic.sphere(camera, (0.6, -0.5, -3.0), 0.5, tilt=8.0))
    depth = hit.depth.copy()
    j, i = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    depth *= 1.0 + 0.03 * np.sin(0.9 * j) * np.cos(0.7 * i)
    depth[(i * 7 + j * 3) % 23 == 0] = np.inf
    depth[(i * 5 + j) % 31 == 0] = np.nan
    return depth.astype(np.float32), hit.normals.astype(np.float32)


@pytest.mark.parametrize("camera", [TWIN_CAMERA, Camera.orthographic(53, 29, 9.0)], ids=["perspective", "ortho"])
@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("params", [
    dict(form_factor="disk", pattern="interleaved", power=1.0),
    dict(form_factor="disk", pattern="interleaved", power=2.375, bias=0.3, strength=0.9, samples=9),
    dict(form_factor="disk", pattern="fixed", power=1.5, mip_levels=0),
    dict(form_factor="bunnell", pattern="fixed", power=1.0, bias=0.05),
    dict(form_factor="bunnell", pattern="interleaved", power=0.625, mip_levels=0),
    dict(form_factor="disk", pattern="interleaved", max_radius_px=2.0, mip_levels=3),
    dict(form_factor="bunnell", pattern="fixed", max_radius_px=1.5, mip_levels=7),
    dict(mip_levels=0),
], ids=["defaults", "odd-samples-power", "fixed-disk", "paper", "bunnell-interleaved", "mip-3", "mip-7-fixed",
        "no-mip"])
def test_kernel_matches_twin_bit_for_bit(camera, lanes, params):
    depth, normals = _bumpy(camera)
    params = {"radius": 1.1, "samples": 12, "max_radius_px": 14.0, "bias": 0.2, "strength": 1.0,
              **params}
    checked = IBAOParams.check(**params)
    frame, packed = frame_and_normals(depth, camera, normals, lanes=lanes, device="pocl")
    kernel = run_pass(frame, enqueue_ibao, checked, tag="test:ibao-estimator")
    twin = twins.ibao(depth, camera, packed, disk_pattern(checked.samples), radius=checked.radius,
                      max_radius_px=checked.max_radius_px, bias=checked.bias, strength=checked.strength,
                      form_factor=checked.form_factor,
                      interleaved=checked.pattern == "interleaved", power=checked.power,
                      mip_levels=checked.mip_levels)
    assert np.array_equal(kernel, twin)


def test_deinterleave_filter_matches_twin_and_keeps_edges():
    depth, _ = _bumpy(TWIN_CAMERA)
    rng = np.random.default_rng(5)
    noisy = rng.uniform(0.0, 1.0, depth.shape).astype(np.float32)
    from ibao_cl.ibao import enqueue_deinterleave

    for lanes in (1, 4, 8, 16):
        frame = upload_frame(depth, TWIN_CAMERA, None, device="pocl", lanes=lanes)
        rt = frame.runtime
        raw, copied = rt.upload_image("test:deinterleave-in", noisy, frame.shape)
        out = rt.buffer("test:deinterleave-out", frame.shape.padded_pixels * 4)
        done = enqueue_deinterleave(frame, IBAOParams.check(), raw, out, wait_for=[copied])
        kernel = rt.download_image(out, frame.shape, wait_for=[done])
        assert np.array_equal(kernel, twins.ibao_deinterleave(noisy, depth))
    # A depth step beyond the tolerance gets no weight: each constant half's mean is its own value, so with
    # the identity map (strength 1, power 1: open' = mean^8) each half is its value to the 8th.
    step = np.where(np.arange(40)[None, :] < 20, 2.0, 3.0) * np.ones((24, 1))
    halves = np.where(step < 2.5, 0.5, 1.0).astype(np.float32)
    eighth = ((halves * halves) ** 2) ** 2
    assert np.array_equal(twins.ibao_deinterleave(halves, step.astype(np.float32), strength=1.0, power=1.0), eighth)


@pytest.mark.parametrize("power", [0.125, 1.625, 3.5])
def test_power_is_the_final_exponent(power):
    """Without the filter, the kernel's square-root chain is ``A ** power`` to float32 rounding."""
    hit, _, _ = oblique_floor_wall()
    plain = _ibao(hit, OBLIQUE, pattern="fixed", power=1.0).astype(np.float64)
    powered = _ibao(hit, OBLIQUE, pattern="fixed", power=power).astype(np.float64)
    assert plain.min() < 0.7  # the crease is in view
    assert np.allclose(powered, plain ** power, rtol=1e-5, atol=1e-6)
