"""VBAO (kernels/gtao.cl with VBAO = 1, ibao_cl.vbao): its twin, the analytic scenes, thin slabs, its trace.

Scenes, frames and the traced launch are tests/test_gtao.py's.
"""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import analytic
import ibao_cl
import twins
import twins_horizon
from ibao_cl.bilateral import spatial_weights
from ibao_cl.gtao import GTAOParams, gtao
from ibao_cl.vbao import THICKNESS_FRACTION, VBAOParams, enqueue_vbao, vbao
from test_gtao import (ANALYTIC_PERSPECTIVE, CAMERAS, NORMAL_MODES, PLANES, PROPERTY_SETTINGS, TRACE_CAMERA,
                       TRACE_ORTHO, assert_accessibility, assert_refused, check_against_twin, check_crease,
                       check_lane_counts_agree, check_sphere_contact, check_trace, crease_without_its_wall, random_scenes,
                       run_method, traced_run)
from twin_scenes import CASES, ORTHOGRAPHIC, PERSPECTIVE, TRACE_SCENES, frame_and_normals, scene_inputs, trace_inputs

VBAO_PARAMS = {
    "defaults": dict(radius=1.5, samples=16),
    "thin": dict(radius=0.8, samples=12, steps=2, thickness=0.05, power=1.0, falloff=0.3, tile=2),
    "thick": dict(radius=1.2, samples=8, steps=1, thickness=3.0, power=2.2, falloff=1.0, tile=8),
}


@pytest.mark.parametrize("scene,kind,given_normals", CASES)
@pytest.mark.parametrize("setting", VBAO_PARAMS)
def test_vbao_matches_twin_at_every_lane_count(scene, kind, given_normals, setting):
    check_against_twin(scene, kind, given_normals, VBAOParams, VBAO_PARAMS[setting], enqueue_vbao, twins_horizon.vbao)


def test_vbao_lane_counts_give_identical_bits():
    check_lane_counts_agree(enqueue_vbao, VBAOParams.check(radius=1.0, samples=12, steps=3, thickness=0.2))


def test_filtered_vbao_is_the_bilateral_filter_of_the_raw_pass():
    camera = ANALYTIC_PERSPECTIVE
    depth, normals = analytic.sphere_on_plane(camera, tilt=8.0).float32()
    _, packed = frame_and_normals(depth, camera, normals)
    raw = twins_horizon.vbao(depth, camera, packed, VBAOParams.check())
    expected = twins.bilateral(raw, depth, spatial_weights(2, 2.0), radius=2, depth_tolerance=0.1)
    assert np.array_equal(vbao(depth, camera, normals=normals), expected)


def test_sector_masks():
    """Sectors whose centres lie in [lo, hi): rounding, not conservative; full and empty masks."""
    lo = np.array([0.0, 0.0, 0.5, 0.001, 0.98, 0.3, 0.01], np.float32)
    hi = np.array([1.0, 0.0, 0.5, 0.015, 1.0, 0.3 + 1 / 32, 0.02], np.float32)
    masks = twins_horizon.sector_mask(lo, hi)
    assert masks[0] == 0xFFFFFFFF and masks[1] == 0 and masks[2] == 0 and masks[3] == 0
    assert masks[6] == 1  # sector 0's centre, 1/64, lies in [0.01, 0.02)
    assert masks[4] == 0x80000000  # only the last sector's centre (31.5 / 32) is inside
    assert twins_horizon.popcount(masks[5]) == 1
    assert list(twins_horizon.popcount(np.array([0, 1, 0xFFFFFFFF, 0x80000001], np.uint32))) == [0, 1, 32, 2]


@pytest.mark.parametrize("scene", ["crease", "sphere", "bumpy", "inclined"])
@pytest.mark.parametrize("kind", ["perspective", "orthographic"])
def test_infinitely_thick_shells_are_gtao(scene, kind):
    """Thickness -> infinity: every back point lies below the tangent plane, and the bits hold GTAO's
    visible arc between the two horizons, to the 1/64 of a sector edge on each side."""
    camera = PERSPECTIVE if kind == "perspective" else ORTHOGRAPHIC
    depth, normals = scene_inputs(scene, camera, True)
    common = dict(radius=1.5, samples=16, power=1.0, blur=False)
    bits = vbao(depth, camera, normals=normals, thickness=1e4, **common)
    horizons = gtao(depth, camera, normals=normals, **common)
    assert np.abs(bits.astype(np.float64) - horizons).max() <= 1 / 32 + 1e-6
    assert abs(float(np.mean(bits - horizons))) <= 0.005


# ---- analytic scenes -------------------------------------------------------------------

@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
@CAMERAS
@pytest.mark.parametrize("scene", PLANES)
def test_vbao_planes_are_open(scene, camera, normals_mode):
    hit = analytic.named_plane(scene, camera)
    assert run_method(vbao, hit, camera, normals_mode).min() >= 0.98


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_vbao_convex_edge_does_not_darken(normals_mode):
    camera = ANALYTIC_PERSPECTIVE
    assert run_method(vbao, analytic.convex_edge(camera, tilt=8.0), camera, normals_mode).min() >= 0.98


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_vbao_crease_follows_the_floor_wall_closed_form(normals_mode):
    # A wall seen face-on from its floor: the shells of 0.5 R join up into
    # the wall, and VBAO is as close to the closed form as GTAO.
    check_crease(vbao, normals_mode, tolerance=0.05)


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_vbao_sphere_darkens_the_floor_under_its_contact(normals_mode):
    check_sphere_contact(vbao, normals_mode)


def test_vbao_pixels_without_a_surface_never_occlude():
    camera, depth, normals, wall = crease_without_its_wall()
    for given_normals in (normals, None):
        ao = vbao(depth, camera, normals=given_normals)
        assert np.all(ao[wall] == 1.0) and ao[~wall].min() >= 0.98


# ---- a thin slab: light passes behind it -------------------------------------------------

SLAB_CAMERA = ibao_cl.Camera.from_fov(128, 96, 60.0)
SLAB_TILT = 35.0
FLOOR_Y = -1.0
#: A railing: a bar 5 cm square, 0.35 m above the floor, across the view at z = -4.
SLAB = ((-50.0, FLOOR_Y + 0.35, -4.05), (50.0, FLOOR_Y + 0.40, -4.0))


def slab_scene():
    floor = analytic.plane(SLAB_CAMERA, (0, FLOOR_Y, 0), (0, 1, 0), tilt=SLAB_TILT)
    return floor.union(analytic.box(SLAB_CAMERA, *SLAB, tilt=SLAB_TILT))


def slab_truth(points, radius, n=64):
    """A(p) of floor points p under the bar: n x n stratified cosine-weighted rays about +y, the bar's slabs."""
    a, b = np.meshgrid((np.arange(n) + 0.5) / n, (np.arange(n) + 0.5) / n)
    r, phi = np.sqrt(a.ravel()), 2 * np.pi * b.ravel()
    directions = np.stack([r * np.cos(phi), np.sqrt(1 - r * r), r * np.sin(phi)], -1)
    lo, hi = (np.array(x) for x in SLAB)
    truth = []
    with np.errstate(divide="ignore", invalid="ignore"):
        for p in points:
            t1, t2 = (lo - p) / directions, (hi - p) / directions
            enter = np.nanmax(np.minimum(t1, t2), -1)
            leave = np.nanmin(np.maximum(t1, t2), -1)
            truth.append(1.0 - np.mean((leave >= np.maximum(enter, 0.0)) & (enter < radius)))
    return np.array(truth)


@pytest.fixture(scope="module")
def slab():
    hit = slab_scene()
    points = SLAB_CAMERA.unproject(np.where(np.isfinite(hit.depth), hit.depth, 0.0)) @ analytic._pitch(SLAB_TILT).T
    floor = np.isfinite(hit.depth) & (np.abs(points[..., 1] - FLOOR_Y) < 1e-6)
    near = floor & (np.abs(points[..., 2] + 4.025) < 0.6) & (np.abs(points[..., 0]) < 1.0)
    assert near.sum() > 200
    return hit, near, slab_truth(points[near], 1.0)


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_vbao_lets_light_pass_behind_a_thin_slab(slab, normals_mode):
    """GTAO treats the bar as a wall down to the floor and darkens the floor around it (0.87 against a
    truth of 0.95); VBAO with shells of the bar's size is within 0.02 of the truth."""
    hit, near, truth = slab
    common = dict(power=1.0)
    horizons = run_method(gtao, hit, SLAB_CAMERA, normals_mode, **common)[near]
    shells = run_method(vbao, hit, SLAB_CAMERA, normals_mode, thickness=0.1, **common)[near]
    gtao_error, vbao_error = np.abs(horizons - truth).mean(), np.abs(shells - truth).mean()
    assert shells.mean() > horizons.mean() + 0.05
    assert gtao_error > 0.05 and vbao_error < 0.03 and vbao_error < gtao_error / 2
    # Thicker shells than the bar let less light through, down to GTAO.
    thicker = run_method(vbao, hit, SLAB_CAMERA, normals_mode, thickness=0.5, **common)[near]
    assert horizons.mean() < thicker.mean() < shells.mean()


def test_vbao_defaults_are_brighter_than_gtao_behind_a_thin_slab(slab):
    hit, near, truth = slab
    ao_gtao = run_method(gtao, hit, SLAB_CAMERA, "given")[near]
    ao_vbao = run_method(vbao, hit, SLAB_CAMERA, "given")[near]
    assert THICKNESS_FRACTION == 0.75
    assert ao_vbao.mean() > ao_gtao.mean() and np.abs(ao_vbao - truth).mean() < np.abs(ao_gtao - truth).mean()


# ---- properties, traces, arguments -------------------------------------------------------

@PROPERTY_SETTINGS
@given(scene=random_scenes(), radius=st.floats(0.01, 20.0), samples=st.sampled_from([2, 8, 16]),
       thickness=st.floats(1e-3, 50.0), blur=st.booleans())
def test_vbao_is_accessibility_and_empty_pixels_are_open(scene, radius, samples, thickness, blur):
    depth, camera, normals = scene
    ao = vbao(depth, camera, normals=normals, radius=radius, samples=samples, thickness=thickness, blur=blur)
    assert_accessibility(ao, depth)


@pytest.mark.parametrize("scene", TRACE_SCENES)
@pytest.mark.parametrize("camera", [TRACE_CAMERA, TRACE_ORTHO], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
def test_vbao_trace(scene, camera, local_size):
    check_trace(vbao, VBAOParams, twins_horizon.vbao, scene, camera, local_size, radius=1.2, samples=12, steps=3,
                thickness=0.3)


def test_vbao_fetches_what_gtao_fetches():
    """Same slices and steps: the two kernels issue the same loads in the same slots."""
    depth, normals, _ = trace_inputs("sphere", TRACE_CAMERA)
    a, _, _ = traced_run("vbao-raw", depth, TRACE_CAMERA, normals, VBAOParams.check())
    b, _, _ = traced_run("gtao-raw", depth, TRACE_CAMERA, normals, GTAOParams.check())
    assert np.array_equal(a, b)


@pytest.mark.parametrize("kwargs,message", [
    (dict(thickness=0.0), "thickness"),
    (dict(thickness=-1.0), "thickness"),
    (dict(thickness=np.nan), "thickness"),
    (dict(samples=7), "even"),
    (dict(samples=12, steps=4), "steps must divide"),
    (dict(falloff=2.0), "falloff"),
    (dict(tile=5), "tile"),
])
def test_bad_vbao_parameters(kwargs, message):
    assert_refused(vbao, kwargs, message)


def test_vbao_thickness_defaults_to_a_fraction_of_the_radius():
    assert VBAOParams.check(radius=2.0).thickness == THICKNESS_FRACTION * 2.0
    assert VBAOParams.check(radius=2.0, thickness=0.3).thickness == 0.3
