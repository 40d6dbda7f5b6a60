"""The guard band: ``guard=(gy, gx)`` on every method, ``Camera.with_guard_band`` and ``--guard-band``.

A guarded call must return the full call's inner crop bit for bit; the wide
camera's inner pixels must be the view's own pixels (same rays, same hits);
and the band must matter where it should: an occluder just outside the view
darkens the pixels at the edge it lies beyond.
"""

import numpy as np
import pytest

import analytic
from ibao_cl import cli, methods, scenes
from ibao_cl.camera import Camera
from ibao_cl.errors import InputError, InputTypeError
from ibao_cl.gbuffer import render_gbuffer
from ibao_cl.io import read_depth

CAMERA = Camera.from_fov(44, 30, 60.0)


@pytest.fixture(scope="module")
def bumpy():
    import twin_scenes

    return twin_scenes.bumpy(CAMERA)


@pytest.mark.parametrize("name", list(methods.METHODS))
@pytest.mark.parametrize("guard", [(3, 5), (0, 7), (14, 0)])
def test_guarded_call_is_the_full_calls_inner_crop(bumpy, name, guard):
    method = methods.method(name)
    full = method.run(bumpy.depth, CAMERA, bumpy.normals, radius=0.6, samples=8)
    guarded = method.run(bumpy.depth, CAMERA, bumpy.normals, radius=0.6, samples=8, guard=guard)
    gy, gx = guard
    assert guarded.shape == (CAMERA.height - 2 * gy, CAMERA.width - 2 * gx)
    assert guarded.flags.c_contiguous
    np.testing.assert_array_equal(guarded, full[gy:CAMERA.height - gy, gx:CAMERA.width - gx])


def test_no_guard_is_the_plain_call(bumpy):
    for name in methods.METHODS:
        method = methods.method(name)
        np.testing.assert_array_equal(
            method.run(bumpy.depth, CAMERA, bumpy.normals, radius=0.6, samples=4, guard=(0, 0)),
            method.run(bumpy.depth, CAMERA, bumpy.normals, radius=0.6, samples=4))


@pytest.mark.parametrize("guard, error, words", [
    ((15, 0), InputError, "guard rows must be in [0, 14]"),
    ((0, 22), InputError, "guard columns must be in [0, 21]"),
    ((-1, 0), InputError, "guard rows"),
    ((1.5, 0), InputTypeError, "guard rows must be a non-negative integer"),
    ((True, 0), InputTypeError, "guard rows must be a non-negative integer"),
    ((1, 2, 3), InputTypeError, "guard must be (rows, columns)"),
    (3, InputTypeError, "guard must be (rows, columns)"),
    ("12", InputTypeError, "guard must be (rows, columns)"),
])
def test_bad_guard_is_refused_by_name(bumpy, guard, error, words):
    for name in methods.METHODS:
        with pytest.raises(error) as caught:
            methods.method(name).run(bumpy.depth, CAMERA, bumpy.normals, radius=0.6, samples=4, guard=guard)
        assert words in str(caught.value)


def test_occluder_beyond_the_edge_darkens_only_that_edge():
    """A wall in the band left of the view occludes the view's left columns; without the band it is unseen."""
    fraction = 0.25
    wide, (gy, gx) = CAMERA.with_guard_band(fraction)
    floor = analytic.facing_plane(wide)
    depth = floor.depth.copy()
    normals = floor.normals.copy()
    depth[:, :gx - 1] *= 0.94  # a step 0.3 units towards the camera, ending one pixel before the view's left edge
    inner = depth[gy:-gy, gx:-gx]
    for name in ("ssao", "hbao", "gtao", "ibao"):
        method = methods.method(name)
        banded = method.run(depth, wide, normals, radius=0.6, samples=16, guard=(gy, gx))
        alone = method.run(inner, CAMERA, normals[gy:-gy, gx:-gx], radius=0.6, samples=16)
        assert banded.shape == alone.shape == CAMERA.shape
        left, right = slice(0, 3), slice(-3, None)
        assert banded[:, left].mean() < alone[:, left].mean() - 0.02, name
        np.testing.assert_allclose(banded[:, right].mean(), alone[:, right].mean(), atol=0.01)


def test_with_guard_band_keeps_the_views_rays():
    for camera in (CAMERA, Camera.orthographic(40, 20, 8.0), Camera(33, 17, 30.0, 25.0, 14.25, 9.5)):
        wide, (gy, gx) = camera.with_guard_band(0.15)
        assert (gy, gx) == (round(0.15 * camera.height), round(0.15 * camera.width))
        assert wide.shape == (camera.height + 2 * gy, camera.width + 2 * gx)
        assert (wide.fx, wide.fy, wide.kind) == (camera.fx, camera.fy, camera.kind)
        for got, want in zip(wide.rays(), camera.rays()):
            np.testing.assert_array_equal(got[gy:gy + camera.height, gx:gx + camera.width], want)
    assert CAMERA.with_guard_band(0.0) == (CAMERA, (0, 0))


@pytest.mark.parametrize("fraction", [-0.1, 1.5, float("nan"), "0.1", True])
def test_with_guard_band_refuses_a_bad_fraction(fraction):
    with pytest.raises(InputError, match="guard band fraction must be a number in"):
        CAMERA.with_guard_band(fraction)


def test_cropped_gbuffer_is_the_views_gbuffer():
    scene = scenes.builtin("spheres")
    camera = scene.camera(40, 24)
    wide, guard = camera.with_guard_band(0.2)
    cropped = render_gbuffer(scene.mesh, wide, scene.pose).cropped(guard, camera)
    plain = render_gbuffer(scene.mesh, camera, scene.pose)
    assert cropped.camera == camera
    for name in ("depth", "normals", "world_positions", "mask", "triangle"):
        np.testing.assert_array_equal(getattr(cropped, name), getattr(plain, name), err_msg=name)
    with pytest.raises(InputError, match="camera expects"):
        render_gbuffer(scene.mesh, wide, scene.pose).cropped((1, 1), camera)


def test_evaluate_with_guard_band_scores_the_view_itself(tmp_path):
    from ibao_cl.quality import evaluate

    scene = scenes.builtin("spheres")
    kw = dict(size=(40, 24), methods=("ssao", "hbao"), samples=(8,), rays=16, cache=tmp_path)
    plain = evaluate(scene, **kw)
    banded = evaluate(scene, **kw, guard_band=0.2)
    np.testing.assert_array_equal(banded.reference, plain.reference)
    wide, guard = plain.camera.with_guard_band(0.2)
    gb = render_gbuffer(scene.mesh, wide, scene.pose)
    for key, image in banded.images.items():
        assert image.shape == (24, 40)
        expected = methods.method(key[0]).run(gb.depth, wide, gb.normals, radius=scene.radius, samples=8,
                                              guard=guard)
        np.testing.assert_array_equal(image, expected)


def test_render_guard_band_writes_the_view_size(tmp_path):
    out, depth_out = tmp_path / "ao.exr", tmp_path / "depth.npy"
    assert cli.main(["render", "--scene", "spheres", "--size", "40x24", "--samples", "8", "--guard-band", "0.2",
                     "--out", str(out), "--depth-out", str(depth_out)]) == 0
    scene = scenes.builtin("spheres")
    camera = scene.camera(40, 24)
    wide, guard = camera.with_guard_band(0.2)
    gb = render_gbuffer(scene.mesh, wide, scene.pose)
    expected = methods.method("ibao").run(gb.depth, wide, gb.normals, radius=scene.radius, samples=8, guard=guard)
    np.testing.assert_array_equal(read_depth(out), expected)
    np.testing.assert_array_equal(np.load(depth_out), render_gbuffer(scene.mesh, camera, scene.pose).depth)


@pytest.mark.parametrize("value", ["-0.1", "2", "wide"])
def test_guard_band_option_refuses_a_bad_fraction(tmp_path, value, capsys):
    with pytest.raises(SystemExit) as caught:
        cli.main(["render", "--scene", "spheres", "--guard-band", value, "--out", str(tmp_path / "a.exr")])
    assert caught.value.code == 2
    assert "--guard-band" in capsys.readouterr().err
    assert not (tmp_path / "a.exr").exists()
