"""HBAO (kernels/hbao.cl): its NumPy twin, the analytic scenes, its fetch trace and its arguments.

- the kernel against tests/twins_hbao.py on the analytic scenes, perspective
  and orthographic, normals given and reconstructed, 1, 4, 8 and 16 lanes;
- planes open, a convex edge open, a sphere's contact shadow, and the
  floor-wall crease against the reference's closed form
  A(a) = 1 - (acos a - a sqrt(1 - a^2)) / pi for a floor point a R from the wall;
- pixels without a surface: exactly 1, and they never occlude;
- the IBAO_TRACE build: the same AO bit for bit, and exactly the twin's fetches,
  each in its own slot;
- the final exponent ``power``: bit for bit with the twin for every eighth, 1
  the estimate itself, planes still open, its argument errors.
"""

import functools
import math

import numpy as np
import pytest

import analytic
import ibao_cl
import twins
import twins_hbao
from ibao_cl.errors import InputError
from ibao_cl.hbao import HBAOParams, direction_table, enqueue_hbao, hbao_trace_stride, noise_tile
from ibao_cl.profiler.trace import trace_kernel
from twin_scenes import ORTHOGRAPHIC, PERSPECTIVE, SCENES, TRACE_SCENES, bumpy, every_scene, kernel_output, scene_inputs
from twin_scenes import check_power_darkens_monotonically
from twin_scenes import TRACE_ORTHOGRAPHIC as TRACE_ORTHO
from twin_scenes import TRACE_PERSPECTIVE as TRACE_CAMERA

#: Kernel and twin are built of exactly rounded operations in one order: on PoCL they agree bit for
#: bit (observed: 0.0 everywhere); the bound is the contract.
TOLERANCE = 1e-6


#: (samples, directions, radius, bias, falloff, strength): the defaults, uneven steps per
#: direction (13 over 4: 4, 3, 3, 3), and many short directions with the talk's attenuation.
PARAMS = [
    (16, 2, 1.0, 0.05, 0.02, 0.85),  # with the default power
    (13, 4, 1.5, 0.2, 1.0, 1.3),
    (24, 8, 0.7, 0.0, 0.3, 0.8),
]


def _params(samples, directions, radius, bias, falloff, strength):
    return HBAOParams.check(radius=radius, samples=samples, directions=directions, bias=bias, falloff=falloff,
                            strength=strength, seed=5)


def _twin(depth, camera, packed, params, record=None):
    return twins_hbao.hbao(
        depth, camera, packed, direction_table(params.directions),
        noise_tile(params.tile, params.directions, params.seed), radius=params.radius, bias=params.bias,
        falloff=params.falloff, strength=params.strength, samples=params.samples, tile=params.tile,
        power=params.power, record=record,
    )


_kernel = functools.partial(kernel_output, enqueue_hbao, tag="test:hbao")


# ---- the kernel is its twin ----------------------------------------------------------------------


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("setting", PARAMS, ids=["defaults", "uneven", "talk"])
def test_hbao_matches_twin(setting, camera, given, lanes):
    params = _params(*setting)
    worst = 0.0
    for scene, kernel, twin in every_scene(enqueue_hbao, _twin, params, camera, given, lanes, tag="test:hbao"):
        diff = np.abs(kernel.astype(np.float64) - twin)
        assert diff.max() <= TOLERANCE, f"{scene}: max |kernel - twin| = {diff.max():.3g}"
        worst = max(worst, float(diff.max()))
    print(f"max |kernel - twin| = {worst:.3g}")


def test_lane_counts_give_identical_bits():
    camera = ibao_cl.Camera.from_fov(53, 29, 60.0)  # partial work-groups
    depth, _ = bumpy(camera).float32()
    params = _params(*PARAMS[1])
    results = [_kernel(depth, camera, None, params, lanes)[0] for lanes in (1, 4, 8, 16)]
    for other in results[1:]:
        assert np.array_equal(results[0], other)


#: Final exponents off 1: each bit of the eighths, whole parts 0 to 8, and the bounds of (0, 8].
POWERS = [0.125, 0.5, 0.875, 1.25, 1.375, 2.0, 2.625, 3.75, 8.0]


@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("power", [0.375, 1.625, 3.0])
def test_hbao_power_matches_twin_bit_for_bit(power, camera, given):
    params = HBAOParams.check(radius=1.2, samples=13, directions=4, bias=0.1, falloff=0.3, strength=1.3, seed=5,
                              power=power)
    for scene in SCENES:
        depth, normals = scene_inputs(scene, camera, given)
        kernel, packed = _kernel(depth, camera, normals, params)
        twin = _twin(depth, camera, packed, params)
        assert np.array_equal(kernel.view(np.uint32), twin.view(np.uint32)), scene


@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("power", POWERS)
def test_hbao_power_lanes_match_twin_bit_for_bit(lanes, power):
    camera = ibao_cl.Camera.from_fov(53, 29, 60.0)  # partial work-groups
    depth, _ = bumpy(camera).float32()
    params = HBAOParams.check(samples=16, strength=1.2, seed=5, power=power)
    kernel, packed = _kernel(depth, camera, None, params, lanes)
    twin = _twin(depth, camera, packed, params)
    assert np.array_equal(kernel.view(np.uint32), twin.view(np.uint32))
    assert params.power_parts == divmod(round(power * 8), 8)


def test_power_one_is_the_estimate_itself():
    """power = 1 multiplies A by nothing but 1.0: the output before the exponent existed, bit for bit."""
    x = np.random.default_rng(4).uniform(0.0, 1.0, 100_000).astype(np.float32)
    assert np.array_equal(twins.final_power(x, 1.0).view(np.uint32), x.view(np.uint32))
    depth, normals = scene_inputs("bumpy", PERSPECTIVE, True)
    params = HBAOParams.check(strength=1.0, power=1)  # the pre-exponent defaults
    kernel, packed = _kernel(depth, PERSPECTIVE, normals, params)
    assert np.array_equal(kernel.view(np.uint32), _twin(depth, PERSPECTIVE, packed, params).view(np.uint32))
    assert np.array_equal(kernel, ibao_cl.hbao(depth, PERSPECTIVE, normals=normals, strength=1.0, power=1.0,
                                               blur=False))


def test_power_darkens_monotonically():
    check_power_darkens_monotonically(ibao_cl.hbao)


def test_polynomial_arctangent():
    """The kernel's atan2: within 1.2e-5 rad of the true one, odd in y, and monotone along y."""
    y = np.linspace(-3.0, 3.0, 20001, dtype=np.float32)
    for x in (-1.0, -0.3, 0.0, 0.3, 1.0):
        xs = np.full_like(y, x)
        approx = twins_hbao.atan2_poly(y, xs)
        assert np.abs(approx - np.arctan2(y.astype(np.float64), x)).max() <= 1.2e-5
        assert np.array_equal(approx[y != 0], -twins_hbao.atan2_poly(-y, xs)[y != 0])
        upper = approx[y > 0].astype(np.float64)  # atan2 grows with y for x > 0, falls for x < 0
        assert np.all(np.diff(upper) * (1.0 if x >= 0 else -1.0) >= -2e-5)


# ---- analytic scenes ------------------------------------------------------------------------------

CAMERAS = [ibao_cl.Camera.from_fov(96, 72, 60.0), ibao_cl.Camera.orthographic(96, 72, 14.0)]


@pytest.mark.parametrize("blur", [True, False], ids=["blurred", "raw"])
@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
@pytest.mark.parametrize("camera", CAMERAS, ids=["perspective", "orthographic"])
@pytest.mark.parametrize("scene", ["facing", "inclined-30", "inclined-50", "inclined-70"])
def test_planes_are_open(scene, camera, given, blur):
    depth, normals = analytic.named_plane(scene, camera).float32()
    ao = ibao_cl.hbao(depth, camera, normals=normals if given else None, blur=blur)
    assert np.isfinite(depth).mean() > 0.5
    assert ao.dtype == np.float32 and ao.shape == depth.shape
    assert ao.min() >= 0.98
    for power in (2.0, 3.0):  # a stronger contrast map than any default
        assert ibao_cl.hbao(depth, camera, normals=normals if given else None, blur=blur, power=power).min() >= 0.98


@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
def test_convex_edge_stays_open(given):
    camera = CAMERAS[0]
    hit = analytic.convex_edge(camera, tilt=8.0)
    depth, normals = hit.float32()
    ao = ibao_cl.hbao(depth, camera, normals=normals if given else None)
    top, front = hit.normals[..., 1] > 0.9, hit.normals[..., 2] > 0.9
    assert top.sum() > 500 and front.sum() > 500
    assert ao.min() >= 0.98


@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
def test_sphere_darkens_the_floor_under_its_contact(given):
    camera = CAMERAS[0]
    hit = analytic.sphere_on_plane(camera)
    depth, normals = hit.float32()
    ao = ibao_cl.hbao(depth, camera, normals=normals if given else None)
    floor, contact = analytic.floor_and_contact(camera, hit)
    assert (floor & contact).sum() >= 4
    assert np.median(ao[floor]) >= 0.98
    assert ao[floor & contact].mean() < np.median(ao[floor]) - 0.2


CREASE_CAMERA = ibao_cl.Camera.from_fov(128, 96, 60.0)
BIN_EDGES = np.arange(0.0, 1.61, 0.2)  # distance from the crease line (= from the other plane), units of R = 1


def _closed_form(a):
    """The reference's accessibility of a floor point a R from an infinite wall (a >= 1: open)."""
    a = np.clip(a, 0.0, 1.0)
    return 1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi


def _crease_profiles(given, **params):
    hit = analytic.bisected_crease(CREASE_CAMERA)
    depth, normals = hit.float32()
    ao = ibao_cl.hbao(depth, CREASE_CAMERA, normals=normals if given else None, **params)
    distance = analytic.crease_distance(CREASE_CAMERA, hit)
    lower = np.arange(CREASE_CAMERA.height)[:, None] >= CREASE_CAMERA.height // 2

    def binned(values, side):
        return np.array([values[side & (distance >= lo) & (distance < hi)].mean()
                         for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:])])

    expected = binned(_closed_form(distance), lower)
    return binned(ao, lower), binned(ao, ~lower), expected


#: The estimator itself, without the tuned gain and contrast map of the defaults.
ESTIMATOR = {"strength": 1.0, "power": 1.0}


@pytest.mark.parametrize("setting,tolerance", [
    ({}, 0.025),  # the defaults: 16 samples, 8 steps per direction, strength 0.85, power 1.375 (observed 0.014)
    (ESTIMATOR, 0.035),  # 16 samples (observed 0.026)
    ({"samples": 64, "directions": 4, **ESTIMATOR}, 0.02),  # observed 0.013
    ({"samples": 256, "directions": 8, "bias": 0.0, "falloff": 0.01, **ESTIMATOR}, 0.006),  # it converges: 0.003
], ids=["defaults", "estimator", "64-samples", "256-hard-cut"])
def test_crease_follows_the_closed_form(setting, tolerance):
    floor, wall, expected = _crease_profiles(True, **setting)
    assert np.abs(floor - expected).max() <= tolerance, (floor, expected)
    assert np.abs(wall - expected).max() <= tolerance, (wall, expected)
    assert np.abs(floor - wall).max() <= 0.01  # the view is mirror-symmetric about the crease


def test_crease_with_reconstructed_normals():
    """Reconstructed normals are exact off the crease line; on its two rows they are not (normals.cl)."""
    floor, wall, expected = _crease_profiles(False)
    for profile in (floor, wall):
        assert np.abs(profile[1:] - expected[1:]).max() <= 0.035
        assert profile[0] < profile[-1] - 0.25  # still dark at the crease
        assert np.abs(profile[0] - expected[0]) <= 0.1


def test_the_talks_attenuation_brightens_the_crease():
    """falloff = 1 is W = 1 - r^2/R^2: less occlusion than the hard cut of the reference, never more."""
    hard, _, expected = _crease_profiles(True)
    soft, _, _ = _crease_profiles(True, falloff=1.0)
    assert np.all(soft >= hard - 1e-3) and soft[0] > expected[0] + 0.05


# ---- pixels without a surface ------------------------------------------------------------------------


@pytest.mark.parametrize("camera", CAMERAS, ids=["perspective", "orthographic"])
def test_pixels_without_a_surface_are_one_and_never_occlude(camera):
    hit = analytic.crease(camera, tilt=20.0)
    depth, normals = hit.float32()
    holes = depth.copy()
    rng = np.random.default_rng(1)
    marks = rng.random(depth.shape)
    holes[marks < 0.1] = np.inf
    holes[(marks >= 0.1) & (marks < 0.2)] = np.nan
    holes[(marks >= 0.2) & (marks < 0.25)] = -2.0
    holes[(marks >= 0.25) & (marks < 0.3)] = 0.0
    empty = ~((holes > 0) & (holes < np.inf))
    for blur in (True, False):
        ao = ibao_cl.hbao(holes, camera, normals=normals, blur=blur)
        assert np.all(ao[empty] == 1.0)
        assert np.all(np.isfinite(ao)) and ao.min() >= 0.0 and ao.max() <= 1.0
    # The wall removed (no surface): the floor in front of it is open.
    floor_only = np.where(hit.normals[..., 1] > 0.9, depth, np.inf).astype(np.float32)
    ao = ibao_cl.hbao(floor_only, camera, normals=normals)
    assert ao.min() >= 0.98
    assert np.all(ao[~np.isfinite(floor_only)] == 1.0)


def test_random_depth_stays_finite_and_in_range():
    camera = ibao_cl.Camera.from_fov(40, 30, 75.0)
    rng = np.random.default_rng(7)
    for scale in (1e-3, 1.0, 1e3):
        depth = (rng.uniform(0.5, 4.0, camera.shape) * scale).astype(np.float32)
        depth[rng.random(camera.shape) < 0.1] = np.nan
        for radius in (0.05 * scale, scale, 20 * scale):
            ao = ibao_cl.hbao(depth, camera, radius=radius, blur=False)
            assert np.all(np.isfinite(ao)) and ao.min() >= 0.0 and ao.max() <= 1.0
            assert np.all(ao[np.isnan(depth)] == 1.0)


def test_deterministic():
    depth, normals = scene_inputs("sphere", PERSPECTIVE, True)
    first = ibao_cl.hbao(depth, PERSPECTIVE, normals=normals)
    assert np.array_equal(first, ibao_cl.hbao(depth, PERSPECTIVE, normals=normals))
    assert not np.array_equal(first, ibao_cl.hbao(depth, PERSPECTIVE, normals=normals, seed=9))


# ---- the traced kernel -----------------------------------------------------------------------------

def trace_hbao(depth, camera, normals, params, local_size=(8, 8)):
    """One traced launch through the registry (one pixel per work-item): ``(trace rows, AO, global size)``."""
    run = trace_kernel("hbao-raw", depth, camera, normals=normals, local_size=local_size, params=params)
    return run.trace, run.output, run.global_size


@pytest.mark.parametrize("scene", TRACE_SCENES)
@pytest.mark.parametrize("camera", [TRACE_CAMERA, TRACE_ORTHO], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("local_size", [(8, 8), (16, 4)])
@pytest.mark.parametrize("setting", [PARAMS[0], PARAMS[1]], ids=["defaults", "uneven"])
def test_hbao_trace(scene, camera, local_size, setting):
    depth, normals = TRACE_SCENES[scene](camera).float32()
    params = _params(*setting)
    trace, output, global_size = trace_hbao(depth, camera, normals, params, local_size)
    record = []
    twin = _twin(depth, camera, twins.pack_normals(depth, normals, camera), params, record=record)
    twins.assert_trace(trace, twins_hbao.expected_trace(record, global_size), camera)
    assert np.array_equal(output, twin)
    untraced = ibao_cl.hbao(depth, camera, normals=normals, blur=False, radius=params.radius,
                            samples=params.samples, directions=params.directions, bias=params.bias,
                            falloff=params.falloff, strength=params.strength, seed=params.seed)
    assert np.array_equal(output, untraced)


def test_fetch_slots():
    """Empty pixels fetch their depth only; surfaces at most 2 + N, sample k always in slot 2 + k."""
    depth, normals = TRACE_SCENES["random-1"](TRACE_CAMERA).float32()
    params = HBAOParams.check(samples=12, directions=3)
    trace, _, (gx, gy) = trace_hbao(depth, TRACE_CAMERA, normals, params)
    assert hbao_trace_stride(None, params) == 14
    counts = np.bincount(trace["item"], minlength=gx * gy).reshape(gy, gx)[: TRACE_CAMERA.height, : TRACE_CAMERA.width]
    empty = ~np.isfinite(depth)
    assert np.all(counts[empty] == 1) and np.all((counts[~empty] >= 2) & (counts[~empty] <= 14))
    assert np.all(trace["buffer"][trace["fetch"] == 0] == 0) and np.all(trace["buffer"][trace["fetch"] == 1] == 1)
    assert np.all(trace["buffer"][trace["fetch"] >= 2] == 0)


# ---- arguments -------------------------------------------------------------------------------------


@pytest.mark.parametrize("kwargs", [
    {"radius": 0.0}, {"radius": -1.0}, {"radius": math.inf}, {"samples": 0}, {"samples": 257},
    {"radius": 1e9}, {"directions": 0}, {"directions": 65}, {"bias": -0.1}, {"bias": 1.6}, {"bias": math.nan},
    {"falloff": 0.0}, {"falloff": 1e-4}, {"falloff": 1.5}, {"strength": -1.0}, {"tile": 0}, {"seed": -1},
    {"blur_radius": 0}, {"depth_tolerance": 0.0},
    {"power": 0.0}, {"power": -1.0}, {"power": 8.125}, {"power": 1.1}, {"power": 1.0625}, {"power": math.nan},
    {"power": math.inf},
])
def test_bad_arguments_raise_input_errors(kwargs):
    depth, _ = scene_inputs("facing", PERSPECTIVE, False)
    with pytest.raises(InputError):
        ibao_cl.hbao(depth, PERSPECTIVE, **kwargs)


@pytest.mark.parametrize("kwargs", [{"samples": 16.0}, {"directions": "2"}, {"radius": "1"}, {"bias": True},
                                    {"power": "1"}, {"power": True}, {"power": None}])
def test_bad_argument_types(kwargs):
    depth, _ = scene_inputs("facing", PERSPECTIVE, False)
    with pytest.raises(TypeError):
        ibao_cl.hbao(depth, PERSPECTIVE, **kwargs)


def test_parameters():
    params = HBAOParams.check(samples=13, directions=4)
    assert params.steps == (4, 3, 3, 3) and sum(params.steps) == 13
    assert params.defines() == {"NS": 13, "ND": 4, "TILE": 4}
    assert HBAOParams.check(samples=1).directions == 1  # at most one direction per sample
    tile = noise_tile(4, 2)
    assert tile.shape == (16, 3) and tile.dtype == np.float32
    # Rotations and jitters each fill the 16 strata of [0, 1) once.
    rot = np.mod(np.arctan2(tile[:, 1], tile[:, 0]), 2 * np.pi) / np.pi  # sector of 2 directions: pi
    assert sorted(np.floor(rot * 16).astype(int)) == list(range(16))
    assert sorted(np.floor(tile[:, 2] * 16).astype(int)) == list(range(16))
