"""Depth encodings converted at the API edge: round trips through real projection matrices."""

import numpy as np
import pytest

import ibao_cl
from ibao_cl.errors import InputError

NEAR, FAR = 0.1, 100.0
DEPTHS = np.geomspace(0.11, 99.0, 40).reshape(5, 8)


def _clip_z(d, matrix):
    """(z_clip / w_clip) of view points at linear depth d under a 4x4 projection matrix."""
    view = np.stack([np.zeros_like(d), np.zeros_like(d), -d, np.ones_like(d)], axis=-1)
    clip = view @ matrix.T
    return clip[..., 2] / clip[..., 3]


def _gl(n, f):  # glFrustum / gluPerspective depth rows
    m = np.zeros((4, 4))
    m[2, 2], m[2, 3], m[3, 2] = -(f + n) / (f - n), -2 * f * n / (f - n), -1.0
    return m


def _d3d(n, f):  # right-handed Direct3D: z in [0, 1]
    m = np.zeros((4, 4))
    m[2, 2], m[2, 3], m[3, 2] = f / (n - f), n * f / (n - f), -1.0
    return m


def _reversed(n, f):  # reversed-Z: 1 at near, 0 at far (infinite far when f is inf)
    m = np.zeros((4, 4))
    if np.isinf(f):
        m[2, 3] = n
    else:
        m[2, 2], m[2, 3] = n / (f - n), n * f / (f - n)
    m[3, 2] = -1.0
    return m


@pytest.mark.parametrize("convention,matrix,far", [
    ("gl", _gl, FAR), ("d3d", _d3d, FAR), ("reversed", _reversed, FAR), ("reversed", _reversed, np.inf),
])
def test_linearize_inverts_the_projection(convention, matrix, far):
    z = _clip_z(DEPTHS, matrix(NEAR, far)).astype(np.float32)
    d = ibao_cl.linearize_depth(z, NEAR, far, convention)
    assert d.dtype == np.float32
    np.testing.assert_allclose(d, DEPTHS, rtol=2e-3 if convention != "reversed" else 1e-5)


@pytest.mark.parametrize("convention,cleared", [("gl", 1.0), ("d3d", 1.0), ("reversed", 0.0)])
def test_cleared_depth_is_no_geometry(convention, cleared):
    z = np.full((2, 2), cleared, np.float32)
    z[0, 0] = np.nan
    assert np.all(np.isinf(ibao_cl.linearize_depth(z, NEAR, FAR, convention)))


@pytest.mark.parametrize("near,far,convention,message", [
    (0.0, 10.0, "gl", "0 < near < far"), (5.0, 1.0, "d3d", "0 < near < far"),
    (0.1, 10.0, "opengl", "convention must be one of"), (0.1, np.inf, "gl", "far must be finite"),
])
def test_linearize_errors(near, far, convention, message):
    with pytest.raises(ValueError, match=message):
        ibao_cl.linearize_depth(np.zeros((2, 2)), near, far, convention)


def test_range_to_depth_perspective():
    camera = ibao_cl.Camera.from_fov(8, 5, 70.0)
    points = camera.unproject(DEPTHS)
    ranges = np.linalg.norm(points, axis=-1)
    ranges[0, 0] = np.inf
    d = ibao_cl.range_to_depth(ranges, camera)
    assert np.isinf(d[0, 0])
    np.testing.assert_allclose(d.ravel()[1:], DEPTHS.ravel()[1:], rtol=1e-6)


def test_range_to_depth_orthographic_is_the_ray_length():
    camera = ibao_cl.Camera.orthographic(8, 5, 10.0)
    np.testing.assert_array_equal(ibao_cl.range_to_depth(DEPTHS, camera), DEPTHS.astype(np.float32))


def test_range_to_depth_checks_the_shape():
    with pytest.raises(ValueError, match="range_map has shape"):
        ibao_cl.range_to_depth(np.ones((4, 4)), ibao_cl.Camera.from_fov(8, 5, 60.0))


@pytest.mark.parametrize("convention,values", [
    ("reversed", [0.5, 2.0, 31.0]), ("d3d", [-0.25, 0.5]), ("gl", [0.0, 1.5]),
])
def test_values_outside_the_buffer_range_are_refused_with_their_span(convention, values):
    """Linear depth (2 to 31 world units) given as a depth buffer is an error, not an image of +inf."""
    z = np.array([values], np.float32)
    bad = [v for v in values if not (-1.0 if convention == "gl" else 0.0) <= v <= 1.0]
    with pytest.raises(InputError, match=rf"{len(bad)} values outside .*span {min(bad):g} to {max(bad):g}"):
        ibao_cl.linearize_depth(z, NEAR, np.inf if convention != "gl" else FAR, convention)
