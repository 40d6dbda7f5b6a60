"""SSRT, the ray-march limit (kernels/ssrt.cl): its NumPy twin, closed forms, its trace and its arguments.

- the kernel against tests/twins_ssrt.py on the analytic scenes, perspective
  and orthographic, normals given and reconstructed, 1, 4, 8 and 16 lanes;
- planes are open (a texel's tangent plane never occludes the points above
  it); the floor-wall crease converges to the reference's closed form
  A(a) = 1 - (acos a - a sqrt(1 - a^2)) / pi for a floor point a R from the wall;
- thinner occluders let rays through (monotone in ``thickness``); pixels
  without a surface are 1 and never occlude;
- the traced build: the same AO, exactly the twin's fetches, each in its slot;
- the registry: a reference method that ignores ``samples``.
"""

import math

import numpy as np
import pytest

import analytic
import ibao_cl
import twins
import twins_hbao
import twins_ssrt
from ibao_cl import methods
from ibao_cl.errors import InputError, InputTypeError
from ibao_cl.hbao import noise_tile
from ibao_cl.profiler.trace import trace_kernel
from ibao_cl.ssrt import SSRTParams, enqueue_ssrt, ray_table, ssrt_trace_stride
from twin_scenes import ORTHOGRAPHIC, PERSPECTIVE, TRACE_SCENES, every_scene, scene_inputs
from twin_scenes import TRACE_ORTHOGRAPHIC as TRACE_ORTHO
from twin_scenes import TRACE_PERSPECTIVE as TRACE_CAMERA

#: (rays, steps, radius, thickness): few rays and steps (the twin loops over both), a long thin march.
PARAMS = [(8, 6, 1.0, 0.5), (5, 11, 0.7, 0.05)]


def _params(rays, steps, radius, thickness):
    return SSRTParams.check(radius=radius, rays=rays, steps=steps, thickness=thickness, seed=3)


def _twin(depth, camera, packed, params, record=None):
    return twins_ssrt.ssrt(depth, camera, packed, ray_table(params.rays), noise_tile(params.tile, 1, params.seed),
                           radius=params.radius, thickness=params.thickness, steps=params.steps, tile=params.tile,
                           record=record)




@pytest.mark.parametrize("lanes", [1, 4, 8, 16])
@pytest.mark.parametrize("given", [True, False], ids=["given", "reconstructed"])
@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("setting", PARAMS, ids=["short", "thin"])
def test_ssrt_matches_twin_bit_for_bit(setting, camera, given, lanes):
    params = _params(*setting)
    for scene, kernel, twin in every_scene(enqueue_ssrt, _twin, params, camera, given, lanes, tag="test:ssrt"):
        mismatch = kernel != twin
        assert not mismatch.any(), f"{scene}: {mismatch.sum()} pixels differ, first at {np.argwhere(mismatch)[0]}"


def test_ray_table_is_cosine_weighted_and_stratified():
    table = ray_table(256).astype(np.float64)
    np.testing.assert_allclose(np.linalg.norm(table, axis=1), 1.0, atol=1e-6)
    sin2 = 1.0 - table[:, 2] ** 2
    np.testing.assert_allclose(np.sort(sin2), (np.arange(256) + 0.5) / 256, atol=1e-6)  # equal cosine-weighted strata
    # E[cos theta] under the cosine-weighted pdf is 2/3; the mean of the directions points along +z.
    assert abs(table[:, 2].mean() - 2.0 / 3.0) < 2e-3
    assert np.abs(table[:, :2].mean(axis=0)).max() < 0.01


@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("scene", ["facing", "inclined"])
def test_planes_are_open(scene, camera):
    depth, normals = scene_inputs(scene, camera, True)
    ao = ibao_cl.ssrt(depth, camera, normals=normals, radius=1.0)
    assert ao.min() == 1.0


CREASE_CAMERA = ibao_cl.Camera.from_fov(128, 96, 60.0)
BIN_EDGES = np.arange(0.0, 1.01, 0.2)  # distance from the crease line, in units of R = 1


def _closed_form(a):
    a = np.clip(a, 0.0, 1.0)
    return 1.0 - (np.arccos(a) - a * np.sqrt(1.0 - a * a)) / np.pi


def test_crease_converges_to_the_closed_form():
    """With walls thicker than the march and many rays, the ray march is the reference's integral."""
    hit = analytic.bisected_crease(CREASE_CAMERA)
    depth, normals = hit.float32()
    ao = ibao_cl.ssrt(depth, CREASE_CAMERA, normals=normals, radius=1.0, rays=256, steps=64, thickness=10.0)
    distance = analytic.crease_distance(CREASE_CAMERA, hit)
    for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:]):
        band = np.isfinite(depth) & (distance >= lo) & (distance < hi)
        expected = _closed_form(distance[band]).mean()
        assert abs(ao[band].mean() - expected) <= 0.02, (lo, ao[band].mean(), expected)


def test_thinner_occluders_let_rays_through():
    depth, normals = analytic.sphere_on_plane(PERSPECTIVE).float32()
    previous = None
    for thickness in (2.0, 0.5, 0.1, 0.01):
        ao = ibao_cl.ssrt(depth, PERSPECTIVE, normals=normals, radius=1.0, thickness=thickness)
        if previous is not None:
            assert np.all(ao >= previous)
        previous = ao
    thick = ibao_cl.ssrt(depth, PERSPECTIVE, normals=normals, radius=1.0, thickness=2.0)
    assert previous.mean() > thick.mean() + 0.01


@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
def test_pixels_without_a_surface_are_one_and_never_occlude(camera):
    hit = analytic.crease(camera, tilt=20.0)
    depth, normals = hit.float32()
    holes = depth.copy()
    marks = np.random.default_rng(1).random(depth.shape)
    holes[marks < 0.1] = np.inf
    holes[(marks >= 0.1) & (marks < 0.2)] = np.nan
    holes[(marks >= 0.2) & (marks < 0.25)] = -2.0
    holes[(marks >= 0.25) & (marks < 0.3)] = 0.0
    empty = ~((holes > 0) & (holes < np.inf))
    ao = ibao_cl.ssrt(holes, camera, normals=normals, rays=16, steps=8)
    assert np.all(ao[empty] == 1.0) and np.all(np.isfinite(ao)) and ao.min() >= 0.0
    floor_only = np.where(hit.normals[..., 1] > 0.9, depth, np.inf).astype(np.float32)
    assert ibao_cl.ssrt(floor_only, camera, normals=normals, rays=16, steps=8).min() == 1.0


@pytest.mark.parametrize("scene", TRACE_SCENES)
@pytest.mark.parametrize("camera", [TRACE_CAMERA, TRACE_ORTHO], ids=["perspective", "orthographic"])
def test_ssrt_trace(scene, camera):
    depth, normals = TRACE_SCENES[scene](camera).float32()
    params = _params(*PARAMS[0])
    run = trace_kernel("ssrt", depth, camera, normals=normals, local_size=(8, 8), params=params)
    record = []
    twin = _twin(depth, camera, twins.pack_normals(depth, normals, camera), params, record=record)
    expected = twins_hbao.expected_trace(record, run.global_size)
    assert run.trace.size == expected.size
    for field in ("item", "fetch", "x", "y", "buffer"):
        assert np.array_equal(run.trace[field], expected[field]), field
    assert np.array_equal(run.output, twin)
    untraced = ibao_cl.ssrt(depth, camera, normals=normals, radius=params.radius, rays=params.rays,
                            steps=params.steps, thickness=params.thickness, seed=params.seed)
    assert np.array_equal(run.output, untraced)
    assert ssrt_trace_stride(None, params) == 2 + 2 * 8 * 6


def test_a_reference_method_ignores_samples():
    depth, normals = scene_inputs("sphere", PERSPECTIVE, True)
    method = methods.method("ssrt")
    assert method.reference and not any(m.reference for name, m in methods.METHODS.items() if name != "ssrt")
    at_8 = method.run(depth, PERSPECTIVE, normals, radius=1.0, samples=8, rays=8, steps=6)
    at_32 = method.run(depth, PERSPECTIVE, normals, radius=1.0, samples=32, rays=8, steps=6)
    np.testing.assert_array_equal(at_8, at_32)
    np.testing.assert_array_equal(at_8, ibao_cl.ssrt(depth, PERSPECTIVE, normals=normals, radius=1.0, rays=8,
                                                     steps=6))


@pytest.mark.parametrize("kwargs, words", [
    ({"radius": 0.0}, "radius"), ({"radius": math.inf}, "radius"), ({"rays": 0}, "rays"), ({"rays": 1025}, "rays"),
    ({"steps": 0}, "steps"), ({"steps": 257}, "steps"), ({"thickness": 0.0}, "thickness"), ({"thickness": -1.0}, "thickness"),
    ({"thickness": math.nan}, "thickness"), ({"tile": 0}, "tile"), ({"seed": -1}, "seed"),
])
def test_bad_arguments_raise_input_errors(kwargs, words):
    depth, _ = scene_inputs("facing", PERSPECTIVE, True)
    with pytest.raises(InputError, match=words):
        ibao_cl.ssrt(depth, PERSPECTIVE, **kwargs)


@pytest.mark.parametrize("kwargs", [{"rays": 2.5}, {"steps": "8"}, {"thickness": "thin"}])
def test_bad_argument_types(kwargs):
    depth, _ = scene_inputs("facing", PERSPECTIVE, True)
    with pytest.raises((InputError, InputTypeError)):
        ibao_cl.ssrt(depth, PERSPECTIVE, **kwargs)


def test_the_default_thickness_holds_at_the_smallest_radius():
    """Half the smallest radius (1e-6) is below the radius range itself: found by the fuzz."""
    depth = np.full((6, 8), 1e-3, np.float32)
    camera = ibao_cl.Camera.from_fov(8, 6, 60.0)
    ao = ibao_cl.ssrt(depth, camera, radius=1e-6, rays=4, steps=2)
    assert np.all(ao == 1.0)  # a plane facing the camera is open
