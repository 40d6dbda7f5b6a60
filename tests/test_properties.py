"""Properties every method keeps on any input: random depth maps and parameters (hypothesis)."""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import ibao_cl
from twin_scenes import INVALID, holes_and_camera

# Few distinct sample counts: each builds its own program once per session.
SAMPLES = st.sampled_from([1, 3, 8, 16])


@st.composite
def scenes(draw):
    height = draw(st.integers(4, 24))
    width = draw(st.integers(4, 24))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    kind = draw(st.sampled_from(["noise", "steps", "smooth"]))
    near, far = draw(st.floats(0.05, 5.0)), draw(st.floats(6.0, 200.0))
    if kind == "noise":
        depth = rng.uniform(near, far, (height, width))
    elif kind == "steps":
        depth = rng.choice([near, (near + far) / 2, far], (height, width))
    else:
        y, x = np.mgrid[0:height, 0:width]
        depth = near + (far - near) * (0.5 + 0.5 * np.sin(x / 3.0) * np.cos(y / 4.0))
    camera = holes_and_camera(draw, rng, depth)
    normals = None
    if draw(st.booleans()):
        normals = rng.normal(size=(height, width, 3))
        normals[rng.random((height, width)) < 0.1] = 0.0  # unusable normals face the camera
    return depth.astype(np.float32), camera, normals


def _run(method, depth, camera, normals, radius, samples):
    if method == "ssao":
        return ibao_cl.ssao(depth, camera, normals=normals, radius=radius, samples=samples)
    if method == "ssao-raw":
        return ibao_cl.ssao(depth, camera, normals=normals, radius=radius, samples=samples, blur=False)
    return ibao_cl.ibao(depth, camera, normals=normals, radius=radius, samples=samples)


METHOD = st.sampled_from(["ssao", "ssao-raw", "ibao"])
RADIUS = st.floats(0.01, 20.0)
SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@SETTINGS
@given(scene=scenes(), method=METHOD, radius=RADIUS, samples=SAMPLES)
def test_output_is_accessibility_and_empty_pixels_are_open(scene, method, radius, samples):
    depth, camera, normals = scene
    ao = _run(method, depth, camera, normals, radius, samples)
    assert ao.dtype == np.float32 and ao.shape == depth.shape
    assert np.all(np.isfinite(ao))
    assert ao.min() >= 0.0 and ao.max() <= 1.0
    empty = ~(np.isfinite(depth) & (depth > 0))
    assert np.all(ao[empty] == 1.0)


@SETTINGS
@given(scene=scenes(), method=METHOD, radius=RADIUS, samples=SAMPLES)
def test_same_input_same_bits(scene, method, radius, samples):
    depth, camera, normals = scene
    first = _run(method, depth, camera, normals, radius, samples)
    second = _run(method, depth.copy(), camera, None if normals is None else normals.copy(), radius, samples)
    assert np.array_equal(first, second)


@SETTINGS
@given(scene=scenes(), method=METHOD, radius=RADIUS, samples=SAMPLES, marker=st.sampled_from(INVALID))
def test_empty_pixels_never_occlude(scene, method, radius, samples, marker):
    """Whatever marks an empty pixel (inf, NaN, 0, negative), the result is the same."""
    depth, camera, normals = scene
    empty = ~(np.isfinite(depth) & (depth > 0))
    recoded = depth.copy()
    recoded[empty] = marker
    assert np.array_equal(_run(method, depth, camera, normals, radius, samples),
                          _run(method, recoded, camera, normals, radius, samples))


@SETTINGS
@given(scene=scenes(), radius=st.integers(1, 4), tolerance=st.floats(0.001, 1.0))
def test_bilateral_keeps_range_and_empty_pixels(scene, radius, tolerance):
    depth, _, _ = scene
    rng = np.random.default_rng(0)
    ao = rng.uniform(0.0, 1.0, depth.shape).astype(np.float32)
    out = ibao_cl.bilateral(ao, depth, blur_radius=radius, depth_tolerance=tolerance)
    assert out.dtype == np.float32 and np.all(np.isfinite(out))
    empty = ~(np.isfinite(depth) & (depth > 0))
    assert np.all(out[empty] == 1.0)
    surface = ~empty
    if surface.any():  # a weighted mean stays within the values it averages
        assert out[surface].min() >= ao[surface].min() - 1e-6
        assert out[surface].max() <= ao[surface].max() + 1e-6
