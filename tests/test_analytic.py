"""Analytic scenes pin the physics of every method (docs/CONVENTIONS.md section 2).

Planes facing or inclined to the camera are open (no self-occlusion); a
90-degree crease darkens toward its line and is mirror-symmetric when the view
is; a sphere resting on a floor darkens the floor under the contact; a convex
edge does not darken.  The crease profile is compared with the closed form of
the ray-traced reference, A(h) = 1 - (acos a - a sqrt(1 - a^2)) / pi, a = h/R.
"""

import numpy as np
import pytest

import analytic
import ibao_cl
from ibao_cl import methods

#: Every registered method, at its defaults.
METHODS = list(methods.METHODS)
NORMALS = ["given", "reconstructed"]
PERSPECTIVE = ibao_cl.Camera.from_fov(96, 72, 60.0)
ORTHOGRAPHIC = ibao_cl.Camera.orthographic(96, 72, 14.0)


def _run(method, hit, camera, normals_mode):
    depth, normals = hit.float32()
    ao = methods.method(method).run(depth, camera, normals if normals_mode == "given" else None)
    assert ao.dtype == np.float32 and ao.shape == depth.shape
    return ao, depth


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
@pytest.mark.parametrize("camera", [PERSPECTIVE, ORTHOGRAPHIC], ids=["perspective", "orthographic"])
@pytest.mark.parametrize("scene", ["facing", "inclined-30", "inclined-50", "inclined-70"])
def test_planes_are_open(method, normals_mode, camera, scene):
    hit = analytic.named_plane(scene, camera)
    ao, depth = _run(method, hit, camera, normals_mode)
    assert np.isfinite(depth).mean() > 0.5  # the plane fills most of the view
    assert ao.min() >= 0.98


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
def test_a_steep_plane_off_the_axis_of_an_orthographic_view_is_open(method, normals_mode):
    """Normals face an orthographic camera by n_z, not by n . p (which flipped this plane: SSAO 0.47)."""
    camera = ibao_cl.Camera.orthographic(96, 72, 2.0)  # 48 m wide
    hit = analytic.steep_off_axis_plane(camera)
    ao, depth = _run(method, hit, camera, normals_mode)
    assert np.isfinite(depth).sum() > 1000
    assert ao.min() >= 0.98


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
def test_convex_edge_does_not_darken(method, normals_mode):
    camera = PERSPECTIVE
    hit = analytic.convex_edge(camera, tilt=8.0)
    ao, depth = _run(method, hit, camera, normals_mode)
    top = hit.normals[..., 1] > 0.9
    front = hit.normals[..., 2] > 0.9
    assert top.sum() > 500 and front.sum() > 500  # both faces and the edge between them are in view
    assert ao.min() >= 0.98


CREASE_CAMERA = ibao_cl.Camera.from_fov(128, 96, 60.0)
BIN_EDGES = np.arange(0.0, 1.61, 0.2)  # distance from the crease line, in units of R = 1


def _crease_profiles(method, normals_mode):
    hit = analytic.bisected_crease(CREASE_CAMERA)
    ao, _ = _run(method, hit, CREASE_CAMERA, normals_mode)
    distance = analytic.crease_distance(CREASE_CAMERA, hit)
    lower = np.arange(CREASE_CAMERA.height)[:, None] >= CREASE_CAMERA.height // 2

    def profile(side):
        return np.array([ao[side & (distance >= lo) & (distance < hi)].mean()
                         for lo, hi in zip(BIN_EDGES[:-1], BIN_EDGES[1:])])

    return ao, profile(lower), profile(~lower)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
def test_crease_darkens_toward_its_line(method, normals_mode):
    _, floor, wall = _crease_profiles(method, normals_mode)
    for profile in (floor, wall):
        assert profile[0] < profile[-1] - 0.1  # darker at the crease than a radius away
        assert np.all(np.diff(profile) >= -0.03)  # and brightening with the distance
        assert profile[-3:].min() >= 0.98  # beyond the radius the planes are open
    # The closed form is 0.56 in the first bin and 0.98 in the fifth: every
    # method is at least as dark at the crease as halfway to the radius.
    assert floor[0] <= floor[2]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
def test_crease_is_mirror_symmetric(method, normals_mode):
    ao, floor, wall = _crease_profiles(method, normals_mode)
    # SSAO's random kernel and 4x4 rotation tile are symmetric only on
    # average: mirrored rows use other tile rows.  Binned, the raw pass's
    # floor and wall profiles agree to 0.1 (up to 0.07 seen at the crease
    # while tuning the intensity); blurred, to 0.05.
    assert np.abs(floor - wall).max() <= (0.1 if method == "ssao-raw" else 0.05)
    if method == "ibao":
        # IBAO's pattern is symmetric under p -> -p and so is this view (the
        # crease mirrors about its line and about the vertical centre line):
        # pixel (i, j) and pixel (H-1-i, W-1-j) agree to float32 rounding.
        assert np.abs(ao - ao[::-1, ::-1]).max() <= 1e-4


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("normals_mode", NORMALS)
def test_sphere_darkens_the_floor_under_its_contact(method, normals_mode):
    camera = PERSPECTIVE
    hit = analytic.sphere_on_plane(camera)  # radius 0.6 on the floor y = -1 at z = -4
    ao, _ = _run(method, hit, camera, normals_mode)
    floor, contact = analytic.floor_and_contact(camera, hit)
    assert (floor & contact).sum() >= 4
    open_floor = np.median(ao[floor])
    assert open_floor >= 0.98
    assert ao[floor & contact].mean() < open_floor - 0.1
