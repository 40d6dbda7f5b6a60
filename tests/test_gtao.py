"""GTAO (kernels/gtao.cl, ibao_cl.gtao): its twin bit for bit, the analytic scenes, its trace, its arguments.

The helpers here (scenes, frames, the traced launch, the crease profile) also
serve tests/test_vbao.py.
"""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import analytic
import ibao_cl
import twins
import twins_horizon
from ibao_cl.bilateral import spatial_weights
from ibao_cl.errors import InputError, InputTypeError
from ibao_cl.gtao import GTAOParams, enqueue_gtao, gtao, gtao_trace_stride, split_samples
from ibao_cl.profiler.trace import trace_kernel
from twin_scenes import (CASES, PERSPECTIVE, TRACE_SCENES, bumpy, camera_of, frame_and_normals, run_pass, scene_inputs,
                         holes_and_camera, trace_inputs)
from twin_scenes import TRACE_ORTHOGRAPHIC as TRACE_ORTHO
from twin_scenes import TRACE_PERSPECTIVE as TRACE_CAMERA

TOLERANCE = 1e-6  # kernel against twin; on PoCL they agree bit for bit (0 observed)
LANES = (1, 4, 8, 16)


def assert_matches_twin(kernel, twin):
    assert kernel.dtype == np.float32 and kernel.shape == twin.shape
    assert np.all(np.isfinite(kernel)) and kernel.min() >= 0.0 and kernel.max() <= 1.0
    diff = np.abs(kernel.astype(np.float64) - twin)
    where = np.unravel_index(diff.argmax(), diff.shape)
    assert diff.max() <= TOLERANCE, f"max |kernel - twin| = {diff.max():.3g} at {where}"


def check_against_twin(scene, kind, given_normals, params_class, keywords, enqueue, twin):
    """Kernel at every lane count against the twin (computed once) at ``params_class.check(**keywords)``: max
    difference <= TOLERANCE."""
    params = params_class.check(**keywords)
    camera = camera_of(kind)
    depth, normals = scene_inputs(scene, camera, given_normals)
    expected = None
    for lanes in LANES:
        frame, packed = frame_and_normals(depth, camera, normals, lanes=lanes)
        if expected is None:
            expected = twin(depth, camera, packed, params)
        assert_matches_twin(run_pass(frame, enqueue, params, tag="test:horizon"), expected)


GTAO_PARAMS = {
    "defaults": dict(radius=1.5, samples=16),
    "slices": dict(radius=0.8, samples=12, steps=2, power=1.7, falloff=0.3, tile=2),
    "one-step": dict(radius=1.2, samples=8, steps=1, power=1.0, falloff=1.0, tile=8),
}


@pytest.mark.parametrize("scene,kind,given_normals", CASES)
@pytest.mark.parametrize("setting", GTAO_PARAMS)
def test_gtao_matches_twin_at_every_lane_count(scene, kind, given_normals, setting):
    check_against_twin(scene, kind, given_normals, GTAOParams, GTAO_PARAMS[setting], enqueue_gtao, twins_horizon.gtao)


def check_lane_counts_agree(enqueue, params):
    """Partial work-groups on both axes (a 53 x 29 view of the bumpy scene): every lane count computes the same
    bits."""
    camera = ibao_cl.Camera.from_fov(53, 29, 60.0)
    depth, _ = bumpy(camera).float32()
    results = [run_pass(frame_and_normals(depth, camera, None, lanes=n)[0], enqueue, params, tag="test:horizon")
               for n in LANES]
    for other in results[1:]:
        assert np.array_equal(results[0], other)


def test_gtao_lane_counts_give_identical_bits():
    """Partial work-groups on both axes: every lane count computes the same bits."""
    check_lane_counts_agree(enqueue_gtao, GTAOParams.check(radius=1.0, samples=12, steps=3))


@pytest.mark.parametrize("scene", ["crease", "sphere", "bumpy"])
def test_filtered_gtao_is_the_bilateral_filter_of_the_raw_pass(scene):
    camera = PERSPECTIVE
    depth, normals = scene_inputs(scene, camera, True)
    _, packed = frame_and_normals(depth, camera, normals)
    raw = twins_horizon.gtao(depth, camera, packed, GTAOParams.check())
    expected = twins.bilateral(raw, depth, spatial_weights(2, 2.0), radius=2, depth_tolerance=0.1)
    assert np.array_equal(gtao(depth, camera, normals=normals), expected)
    assert np.array_equal(gtao(depth, camera, normals=normals, blur=False), raw)


# ---- analytic scenes -------------------------------------------------------------------

ANALYTIC_PERSPECTIVE = ibao_cl.Camera.from_fov(96, 72, 60.0)
ANALYTIC_ORTHOGRAPHIC = ibao_cl.Camera.orthographic(96, 72, 14.0)


def run_method(method, hit, camera, normals_mode, **kwargs):
    depth, normals = hit.float32()
    ao = method(depth, camera, normals=normals if normals_mode == "given" else None, **kwargs)
    assert ao.dtype == np.float32 and ao.shape == depth.shape
    return ao


PLANES = ["facing", "inclined-30", "inclined-50", "inclined-70"]
NORMAL_MODES = ["given", "reconstructed"]
CAMERAS = pytest.mark.parametrize("camera", [ANALYTIC_PERSPECTIVE, ANALYTIC_ORTHOGRAPHIC],
                                  ids=["perspective", "orthographic"])


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
@CAMERAS
@pytest.mark.parametrize("scene", PLANES)
def test_gtao_planes_are_open(scene, camera, normals_mode):
    hit = analytic.named_plane(scene, camera)
    ao = run_method(gtao, hit, camera, normals_mode)
    assert np.isfinite(hit.depth).mean() > 0.5
    assert ao.min() >= 0.98


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_gtao_convex_edge_does_not_darken(normals_mode):
    camera = ANALYTIC_PERSPECTIVE
    hit = analytic.convex_edge(camera, tilt=8.0)
    assert ((hit.normals[..., 1] > 0.9).sum() > 500) and ((hit.normals[..., 2] > 0.9).sum() > 500)
    assert run_method(gtao, hit, camera, normals_mode).min() >= 0.98


CREASE_CAMERA = ibao_cl.Camera.from_fov(128, 96, 60.0)
BIN_EDGES = np.arange(0.0, 1.61, 0.2)  # distance from the crease line, in units of R = 1


def floor_wall_closed_form(a):
    """Ray-traced truth for a floor point a R from a wall at 90 degrees: 1 - (acos a - a sqrt(1 - a^2)) / pi."""
    a = np.minimum(a, 1.0)
    return 1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi


def crease_profiles(method, normals_mode, **kwargs):
    """Mean AO of the floor and the wall of the bisected crease per distance bin, and the closed form's."""
    hit = analytic.bisected_crease(CREASE_CAMERA)
    ao = run_method(method, hit, CREASE_CAMERA, normals_mode, **kwargs)
    distance = analytic.crease_distance(CREASE_CAMERA, hit)
    lower = np.arange(CREASE_CAMERA.height)[:, None] >= CREASE_CAMERA.height // 2

    def profile(values, side):
        return np.array([values[side & (distance >= lo) & (distance < hi)].mean()
                         for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:])])

    return profile(ao, lower), profile(ao, ~lower), profile(floor_wall_closed_form(distance), lower)


def check_crease(method, normals_mode, tolerance):
    floor, wall, closed = crease_profiles(method, normals_mode)
    for profile in (floor, wall):
        assert np.all(np.diff(profile) >= -0.01)  # brightening with the distance from the line
        assert profile[-3:].min() >= 0.98  # beyond R the planes are open
        # The closed form A = 1 - (acos a - a sqrt(1 - a^2)) / pi, bin by bin (0.563 at the line).
        assert np.abs(profile - closed).max() <= tolerance, np.round(profile - closed, 3)
    assert np.abs(floor - wall).max() <= 0.02  # the view mirrors the crease


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_gtao_crease_follows_the_floor_wall_closed_form(normals_mode):
    # At the defaults (tuned on the quality suite, not here) the bins are
    # within 0.03 of the closed form, given or reconstructed normals.
    check_crease(gtao, normals_mode, tolerance=0.05)


def test_gtao_estimate_converges_to_the_closed_form_with_steps():
    """Without the final power the estimate is bright (sparse steps miss the wall's highest point
    within R) and comes closer as the steps get denser."""
    errors = []
    for samples in (8, 32, 64):
        floor, _, closed = crease_profiles(gtao, "given", power=1.0, samples=samples, steps=samples // 2)
        errors.append(np.abs(floor - closed)[:4].mean())
        assert np.all(floor >= closed - 0.02)
    assert errors[0] > errors[1] > errors[2]
    assert errors[2] <= 0.04


def check_sphere_contact(method, normals_mode):
    """``method``'s AO of the sphere resting on the floor: the open floor is open and the floor under the contact
    darker by 0.1; returns the masks ``(floor, contact)``."""
    camera = ANALYTIC_PERSPECTIVE
    hit = analytic.sphere_on_plane(camera)  # radius 0.6 on the floor y = -1 at z = -4
    ao = run_method(method, hit, camera, normals_mode)
    floor, contact = analytic.floor_and_contact(camera, hit)
    assert np.median(ao[floor]) >= 0.98
    assert ao[floor & contact].mean() < np.median(ao[floor]) - 0.1
    return floor, contact


@pytest.mark.parametrize("normals_mode", NORMAL_MODES)
def test_gtao_sphere_darkens_the_floor_under_its_contact(normals_mode):
    floor, contact = check_sphere_contact(gtao, normals_mode)
    assert (floor & contact).sum() >= 4


def crease_without_its_wall():
    """``(camera, depth, normals, wall)``: the crease with its wall's pixels made every kind of no-surface pixel
    (inf, NaN, 0, negative) in turn."""
    camera = ANALYTIC_PERSPECTIVE
    hit = analytic.crease(camera, tilt=10.0)
    depth, normals = hit.float32()
    wall = np.abs(hit.normals[..., 2]) > np.abs(hit.normals[..., 1])
    kinds = np.array([np.inf, np.nan, 0.0, -2.0], np.float32)
    depth[wall] = kinds[np.arange(wall.sum()) % 4]
    return camera, depth, normals, wall


def test_gtao_pixels_without_a_surface_never_occlude():
    """The crease with its wall replaced by every kind of no-surface pixel: the floor is open, the wall 1."""
    camera, depth, normals, wall = crease_without_its_wall()
    for given_normals in (normals, None):
        for blur in (False, True):
            ao = gtao(depth, camera, normals=given_normals, blur=blur)
            assert np.all(ao[wall] == 1.0)
            assert ao[~wall].min() >= 0.98


# ---- properties -----------------------------------------------------------------------


@st.composite
def random_scenes(draw):
    height, width = draw(st.integers(4, 24)), draw(st.integers(4, 24))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    near, far = draw(st.floats(0.05, 5.0)), draw(st.floats(6.0, 200.0))
    depth = rng.uniform(near, far, (height, width))
    camera = holes_and_camera(draw, rng, depth)
    normals = rng.normal(size=(height, width, 3)) if draw(st.booleans()) else None
    return depth.astype(np.float32), camera, normals


def assert_accessibility(ao, depth):
    """``ao`` is an accessibility image of ``depth``'s shape, exactly 1 where ``depth`` has no surface."""
    assert ao.dtype == np.float32 and ao.shape == depth.shape
    assert np.all(np.isfinite(ao)) and ao.min() >= 0.0 and ao.max() <= 1.0
    assert np.all(ao[~((depth > 0) & np.isfinite(depth))] == 1.0)


PROPERTY_SETTINGS = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@PROPERTY_SETTINGS
@given(scene=random_scenes(), radius=st.floats(0.01, 20.0), samples=st.sampled_from([2, 8, 16]),
       power=st.sampled_from([1.0, 2.2]), blur=st.booleans())
def test_gtao_is_accessibility_and_empty_pixels_are_open(scene, radius, samples, power, blur):
    depth, camera, normals = scene
    ao = gtao(depth, camera, normals=normals, radius=radius, samples=samples, power=power, blur=blur)
    assert_accessibility(ao, depth)
    assert np.array_equal(ao, gtao(depth, camera, normals=normals, radius=radius, samples=samples, power=power,
                                   blur=blur))


# ---- traces ---------------------------------------------------------------------------

def traced_run(kernel, depth, camera, normals, params, local_size=(8, 8)):
    """One traced launch as the profiler makes it (one pixel per work-item): (trace rows, output, global size)."""
    run = trace_kernel(kernel, depth, camera, normals=normals, local_size=local_size, params=params)
    return run.trace, run.output, run.global_size


def check_trace(method, params_class, twin, scene, camera, local_size, **keywords):
    """The traced raw pass of ``method`` at ``keywords`` on a trace scene: its fetches are the twin's, slot for
    slot, and its output is the twin's and the untraced raw pass's."""
    depth, normals, packed = trace_inputs(scene, camera)
    params = params_class.check(**keywords)
    trace, output, global_size = traced_run(f"{method.__name__}-raw", depth, camera, normals, params,
                                            local_size)
    record = []
    expected = twin(depth, camera, packed, params, record=record)
    twins.assert_trace(trace, twins_horizon.expected_slot_trace(record, global_size), camera)
    assert np.array_equal(output, expected)
    untraced = method(depth, camera, normals=normals, **keywords, blur=False)
    assert np.array_equal(output, untraced)


@pytest.mark.parametrize("scene", TRACE_SCENES)
@pytest.mark.parametrize("camera", [TRACE_CAMERA, TRACE_ORTHO], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
def test_gtao_trace(scene, camera, local_size):
    check_trace(gtao, GTAOParams, twins_horizon.gtao, scene, camera, local_size, radius=1.2, samples=12, steps=3)


def test_gtao_fetch_slots_are_the_promised_ones():
    """Slot 0 the depth (every pixel), 1 the normal (pixels with a surface), 2 + 2 (k steps + t) + side the samples."""
    depth, normals, _ = trace_inputs("random-1", TRACE_CAMERA)
    params = GTAOParams.check(samples=16)
    trace, _, (gx, gy) = traced_run("gtao-raw", depth, TRACE_CAMERA, normals, params)
    assert gtao_trace_stride(None, params) == 2 + 16
    y, x = np.divmod(trace["item"], gx)
    own_texel = (x == trace["x"]) & (y == trace["y"])
    assert np.array_equal(own_texel, trace["fetch"] < 2)  # no sample reads the pixel itself
    empty = ~np.isfinite(depth)
    counts = np.bincount(trace["item"], minlength=gx * gy).reshape(gy, gx)[: TRACE_CAMERA.height, : TRACE_CAMERA.width]
    assert np.all(counts[empty] == 1) and np.all((counts[~empty] >= 2) & (counts[~empty] <= 2 + 16))
    assert np.all(trace["buffer"][trace["fetch"] != 1] == twins.DEPTH)


# ---- arguments -------------------------------------------------------------------------

def assert_refused(method, kwargs, message):
    """``method`` on an 8 x 8 view refuses ``kwargs`` with an InputError matching ``message``."""
    depth = np.full((8, 8), 2.0, np.float32)
    with pytest.raises(InputError, match=message):
        method(depth, ibao_cl.Camera.from_fov(8, 8, 60.0), **kwargs)


def test_samples_split_into_slices_and_steps():
    assert split_samples(16) == (1, 8)
    assert split_samples(8) == (1, 4)
    assert split_samples(64) == (2, 16)
    assert split_samples(256) == (8, 16)
    assert split_samples(16, steps=2) == (4, 2)
    params = GTAOParams.check(samples=24, steps=3)
    assert (params.slices, params.steps, params.samples) == (4, 3, 24)


@pytest.mark.parametrize("kwargs,message", [
    (dict(samples=15), "even"),
    (dict(samples=0), "samples"),
    (dict(samples=258), "samples"),
    (dict(samples=16, steps=3), "steps must divide"),
    (dict(samples=16, steps=0), "steps"),
    (dict(radius=0.0), "radius"),
    (dict(radius=np.inf), "radius"),
    (dict(falloff=0.0), "falloff"),
    (dict(falloff=1.5), "falloff"),
    (dict(power=-1.0), "power"),
    (dict(tile=3), "tile"),
    (dict(tile=16), "tile"),
])
def test_bad_gtao_parameters(kwargs, message):
    assert_refused(gtao, kwargs, message)


@pytest.mark.parametrize("kwargs", [dict(samples=16.0), dict(steps="2"), dict(radius="1"), dict(tile=True)])
def test_gtao_parameters_of_the_wrong_type(kwargs):
    with pytest.raises(InputTypeError):
        GTAOParams.check(**kwargs)
